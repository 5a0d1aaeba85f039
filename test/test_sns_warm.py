"""The SNS warm start (issue 13, controller step): the legs saturated at the previous step start the next one
saturated (octo_ros.control.saturation.saturate_in_null_space(warm=...)); the result must be as valid as the cold
passes' (every leg within its bounds, the saturated ones at theirs, the task met or scaled only when nothing fits),
equal to it when the warm set is the one the cold passes find, and a stale warm set must not change the answer."""

import numpy as np

from octo_ros.control import ArmController, ControllerConfig, LegLimits, resolve_twist
from octo_ros.control.saturation import rate_bounds, saturate_in_null_space
from octo_ros.kinematics import ArmModel
from octo_ros.kinematics.jacobian import lever_arms
from octo_ros.sim import ArmSimulator
from octo_ros.trajectories import get_trajectory

from kin_helpers import assert_saturation_valid, random_saturation_problem

DT = 1e-3


def _problem(v_max_share=0.7, v=(0.6, -0.4, 0.3)):
    """The straight paper arm (no segment near the fold) asked for a tip velocity whose minimum-norm legs exceed
    v_max = ``v_max_share`` of the fastest: (arm, T, G_T, legs, v, limits, blocks, M, lo, hi)."""
    arm = ArmModel.from_preset("paper", 20)
    T = arm.home_local_T()
    G_T, legs = arm.chain(T), arm.home_legs()
    v = np.array(v)
    free = resolve_twist(arm, T, G_T, legs, v, DT)
    lim = LegLimits(l_min=0.01, l_max=5.0, v_max=v_max_share * float(np.max(np.abs(free.leg_rates))), margin=0.0)
    lo, hi = rate_bounds(lim, legs, DT)
    return arm, T, G_T, legs, v, lim, lever_arms(G_T), arm.segment_inverse_jacobian(T), lo, hi


def _check_valid(sat, blocks, M, v, lo, hi):
    """Lambda xi = s v, every leg rate within [lo, hi] (linear model), the legs that reached a bound exactly at it."""
    np.testing.assert_allclose(np.einsum("nij,nj->i", blocks, sat.twists), sat.task_scale * v, atol=1e-12)
    rates = np.einsum("nij,nj->ni", M, sat.twists)
    assert np.all(rates <= hi + 1e-12) and np.all(rates >= lo - 1e-12)
    at = sat.side != 0
    np.testing.assert_allclose(rates[sat.side > 0], hi[sat.side > 0], rtol=1e-9)
    np.testing.assert_allclose(rates[sat.side < 0], lo[sat.side < 0], rtol=1e-9)
    assert np.all(sat.saturated[at])


def test_a_warm_start_from_the_cold_set_gives_the_cold_solution_in_fewer_passes():
    """Started from the saturated set the cold passes end with, the warm passes take the same legs at once: the
    same twists (1e-9), the same set, in two passes (the free solution's check and the one with the set)."""
    arm, T, G_T, legs, v, lim, blocks, M, lo, hi = _problem()
    cold = saturate_in_null_space(blocks, M, v, lo, hi)
    assert cold.feasible and cold.iterations >= 3 and not cold.warm
    assert np.count_nonzero(cold.side) == cold.saturated.sum() > 0      # no segment held at the fold here
    warm = saturate_in_null_space(blocks, M, v, lo, hi, warm=cold.side)
    assert warm.warm and warm.feasible and warm.task_scale == 1.0
    assert warm.iterations == 2 < cold.iterations
    np.testing.assert_allclose(warm.twists, cold.twists, rtol=0, atol=1e-9)
    np.testing.assert_array_equal(warm.side, cold.side)
    _check_valid(warm, blocks, M, v, lo, hi)
    # the resolution (second-order step, exact check of the predicted poses) gives the same command
    a = resolve_twist(arm, T, G_T, legs, v, DT, lim, limit_mode="saturate", second_order=True)
    b = resolve_twist(arm, T, G_T, legs, v, DT, lim, limit_mode="saturate", second_order=True, warm=a.side)
    assert a.feasible and b.feasible and a.saturated == b.saturated > 0
    np.testing.assert_allclose(b.leg_rates, a.leg_rates, rtol=0, atol=1e-9)
    np.testing.assert_allclose(b.setpoints, a.setpoints, rtol=0, atol=1e-12)
    assert np.max(np.abs(b.leg_rates)) <= lim.v_max * (1 + 1e-9)


def test_a_stale_warm_set_still_gives_the_right_answer():
    """Legs no longer saturating: saturated at the previous step on the other side, or on a side the free solution
    now keeps well inside, or anywhere when the free solution fits. They are dropped, and the answer is the cold
    one (bit for bit: the warm start took nothing)."""
    arm, T, G_T, legs, v, lim, blocks, M, lo, hi = _problem()
    cold = saturate_in_null_space(blocks, M, v, lo, hi)
    # every leg the cold passes saturate, on the other side
    flipped = saturate_in_null_space(blocks, M, v, lo, hi, warm=-cold.side)
    # the same legs for the opposite tip velocity: this step's free solution moves them away from those bounds
    reverse = saturate_in_null_space(blocks, M, -v, lo, hi)
    away = saturate_in_null_space(blocks, M, v, lo, hi, warm=reverse.side)
    for sat in (flipped, away):
        assert not sat.warm and sat.feasible
        np.testing.assert_array_equal(sat.twists, cold.twists)
        np.testing.assert_array_equal(sat.side, cold.side)
        _check_valid(sat, blocks, M, v, lo, hi)
    # a slow step fits as it is: every leg marked saturated at the bound it would approach is dropped
    slow = saturate_in_null_space(blocks, M, 0.1 * v, lo, hi, warm=np.ones((arm.N, 6), dtype=np.int8))
    assert slow.feasible and not slow.warm and not slow.saturated.any() and slow.iterations == 1
    np.testing.assert_array_equal(slow.twists, saturate_in_null_space(blocks, M, 0.1 * v, lo, hi).twists)


def test_warm_starts_on_random_problems_are_valid_and_never_less_feasible():
    """Warm sets from a nearby previous step, partly stale, on random problems (locked segments, held segments,
    bounds from far to tight): the result
    meets the task it reports within the bounds; it is feasible whenever the cold passes are (a warm start that
    finds no room gives way to them), and then exactly theirs."""
    rng = np.random.default_rng(7)
    used = 0
    for trial in range(200):
        N, blocks, M, v, locked, lo, hi = random_saturation_problem(rng, trial)
        # the previous step: a nearby tip velocity; and some of its legs flipped or added at random (stale)
        prev = saturate_in_null_space(blocks, M, v + 0.2 * np.linalg.norm(v) * rng.normal(size=3), lo, hi,
                                      locked=locked, epsilon=0.0)
        noise = rng.integers(-1, 2, size=(N, 6)).astype(np.int8) * (rng.random((N, 6)) < 0.15)
        warm = np.where(noise != 0, noise, prev.side).astype(np.int8)
        cold = saturate_in_null_space(blocks, M, v, lo, hi, locked=locked, epsilon=0.0)
        sat = saturate_in_null_space(blocks, M, v, lo, hi, locked=locked, epsilon=0.0, warm=warm)
        used += sat.warm
        assert_saturation_valid(sat, blocks, M, v, lo, hi, locked, trial)
        assert sat.feasible or not cold.feasible, trial
        if not sat.warm:
            np.testing.assert_array_equal(sat.twists, cold.twists)
        if locked is not None:
            assert np.all(sat.twists[locked] == 0.0) and not sat.side[locked].any()
    assert used >= 20     # the warm start was taken (on 33 of the 200)


def _run(ctrl, arm, lim, steps):
    sim = ArmSimulator(arm, DT, limits=lim)
    outs, warm = [], 0
    for _ in range(steps):
        out = ctrl.step(sim.t, sim.G_T[-1], sim.local_T)
        warm += ctrl._warm is not None
        outs.append(out)
        sim.command(sim.t + sim.dt, out.leg_setpoints, out.leg_rates)
        sim.step_command()
    return outs, warm


def test_the_warm_start_is_per_controller_cleared_by_reset_and_repeatable():
    """The warm set is the controller's state: two controllers on the same inputs give the same outputs, and a
    reset one repeats its first run exactly (reset clears the warm set)."""
    arm = ArmModel.from_preset("paper", 20)
    lim = LegLimits.for_arm(arm, v_max=0.5)
    # the approach to the start unlimited: its steps are the saturated ones the warm start is taken on
    cfg = ControllerConfig(mode="tracking", dt=DT, duration=2.5, limits=lim, approach_speed=0.0)
    a = ArmController(arm, get_trajectory("ellipse"), cfg)
    b = ArmController(arm, get_trajectory("ellipse"), cfg)
    first, warm = _run(a, arm, lim, 120)
    assert warm > 20 and sum(o.saturated > 0 and o.feasible for o in first) > 10
    other, _ = _run(b, arm, lim, 120)
    a.reset()
    assert a._warm is None
    again, _ = _run(a, arm, lim, 120)
    for x, y, z in zip(first, other, again):
        np.testing.assert_array_equal(x.leg_rates, y.leg_rates)
        np.testing.assert_array_equal(x.leg_rates, z.leg_rates)
        assert x.saturated == y.saturated == z.saturated and x.feasible == y.feasible == z.feasible
        assert max(float(np.max(np.abs(x.leg_rates))), 0.0) <= 0.5 * (1 + 1e-9)
