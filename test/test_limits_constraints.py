"""Leg limits as constraints (issue 13, part 1): saturation in the null space over the segment twists (SNS,
octo_ros.control.saturation). A step that would break a limit is redistributed over the other degrees of freedom;
the task is scaled only when nothing fits, and each step says whether it was feasible."""

import numpy as np
import pytest

from octo_ros.control import ArmController, ControllerConfig, LegLimits, resolve_twist
from octo_ros.control.saturation import rate_bounds, saturate_in_null_space
from octo_ros.kinematics import ArmModel
from octo_ros.kinematics.jacobian import lever_arms
from octo_ros.sim import ArmSimulator, run
from octo_ros.spec import settings
from octo_ros.trajectories import get_trajectory

from kin_helpers import assert_saturation_valid, bent_arm, random_saturation_problem


def _wide(v_max):
    return LegLimits(l_min=0.01, l_max=5.0, v_max=v_max, margin=0.0)


@pytest.mark.parametrize("second_order", [False, True])
def test_a_step_that_one_leg_cannot_follow_is_redistributed_not_scaled(second_order):
    """v_max at half the unconstrained step's fastest leg (segment 1 of the straight paper arm): the old resolution
    scales the whole step; SNS keeps the task (scale 1, feasible), every leg within v_max and the saturated legs
    at it."""
    arm = ArmModel.from_preset("paper", 20)
    T = arm.home_local_T()
    G_T, legs = arm.chain(T), arm.home_legs()
    v = np.array([0.6, -0.4, 0.3])
    dt = 1e-3
    free = resolve_twist(arm, T, G_T, legs, v, dt, second_order=second_order)
    lim = _wide(0.5 * float(np.max(np.abs(free.leg_rates))))
    old = resolve_twist(arm, T, G_T, legs, v, dt, lim, limit_mode="scale", second_order=second_order)
    assert old.scale < 0.5 and not old.feasible and old.limited_by.startswith("speed")
    res = resolve_twist(arm, T, G_T, legs, v, dt, lim, limit_mode="saturate", second_order=second_order)
    assert res.feasible and res.scale == 1.0 and res.limited_by == "" and res.saturated > 0
    assert np.max(np.abs(res.leg_rates)) <= lim.v_max * (1 + 1e-9)
    # the saturated legs sit at the limit (the linear bound is 0.99 v_max; the exact step is within 1 % of it)
    fastest = np.sort(np.abs(res.leg_rates).ravel())[::-1][:res.saturated]
    assert np.all(fastest >= 0.97 * lim.v_max)
    # the task is done: the tip moves by v dt (to first order; to O(dt^3) with the second-order step)
    tip = arm.chain(res.poses)[-1, :3, 3]
    miss = np.linalg.norm(tip - (G_T[-1, :3, 3] + v * dt))
    assert miss <= (1e-9 if second_order else 1e-2 * np.linalg.norm(v) * dt)
    # the legs still follow the inverse kinematics of a predicted pose (reachable by construction)
    np.testing.assert_allclose(arm.leg_lengths(res.poses), res.setpoints, atol=1e-15)


def test_an_infeasible_request_is_scaled_and_reported():
    """A tip velocity no combination of legs within v_max can give: scaled (direction kept), reported."""
    arm, T, G_T = bent_arm()
    legs = arm.leg_lengths(T)
    v = np.array([20.0, -10.0, 5.0])
    lim = _wide(0.05)
    res = resolve_twist(arm, T, G_T, legs, v, 1e-3, lim, limit_mode="saturate", second_order=True)
    assert not res.feasible and 0.0 < res.scale < 1.0
    assert res.limited_by.startswith("speed seg ")
    assert np.max(np.abs(res.leg_rates)) <= lim.v_max * (1 + 1e-9)
    step = arm.chain(res.poses)[-1, :3, 3] - G_T[-1, :3, 3]
    assert step @ v / (np.linalg.norm(step) * np.linalg.norm(v)) > 0.999      # same direction, shorter
    assert np.linalg.norm(step) == pytest.approx(res.scale * np.linalg.norm(v) * 1e-3, rel=1e-3)


def test_sns_meets_the_task_and_the_bounds_on_a_random_problem():
    """The closed form of one pass: Lambda xi = s v exactly, every leg rate M xi within [lo, hi] (to the linear
    model), saturated legs at a bound, the locked segment still."""
    rng = np.random.default_rng(11)
    N = 6
    blocks = rng.normal(size=(N, 3, 6))
    M = rng.normal(size=(N, 6, 6)) + 3 * np.eye(6)
    v = rng.normal(size=3)
    free = np.linalg.lstsq(np.hstack(list(blocks)), v, rcond=None)[0].reshape(N, 6)
    peak = np.max(np.abs(np.einsum("nij,nj->ni", M, free)))
    hi = np.full((N, 6), 0.8 * peak)
    lo = -hi
    locked = np.zeros(N, bool)
    locked[2] = True
    sat = saturate_in_null_space(blocks, M, v, lo, hi, locked=locked, epsilon=0.0)
    rates = np.einsum("nij,nj->ni", M, sat.twists)
    np.testing.assert_allclose(np.einsum("nij,nj->i", blocks, sat.twists), sat.task_scale * v, atol=1e-12)
    assert np.all(rates <= hi + 1e-12) and np.all(rates >= lo - 1e-12)
    assert np.all(sat.twists[2] == 0.0)
    on = np.isclose(np.abs(rates[sat.saturated]), hi[sat.saturated], rtol=1e-9)
    assert sat.saturated.any() and np.all(on)
    assert 0.0 < sat.task_scale <= 1.0 and sat.feasible == (sat.task_scale == 1.0)
    # an impossible bound (every leg still) leaves the task no room: scale 0, reported
    none = saturate_in_null_space(blocks, M, v, 0 * lo, 0 * hi, epsilon=0.0)
    assert not none.feasible and none.task_scale == 0.0
    np.testing.assert_allclose(np.einsum("nij,nj->ni", M, none.twists), 0.0, atol=1e-12)


@pytest.mark.parametrize("bulk", [True, False])
def test_sns_does_the_task_it_reports_on_many_random_problems(bulk):
    """Whatever the saturated sets come to (up to 5 of a segment's 6 legs, a G = Lambda P Lambda^T of rank 1 or 2,
    locked segments, held segments): Lambda xi = s v with the scale reported, and every leg rate within its bounds
    (a held segment too)."""
    rng = np.random.default_rng(5)
    for trial in range(150):
        N, blocks, M, v, locked, lo, hi = random_saturation_problem(rng, trial)
        sat = saturate_in_null_space(blocks, M, v, lo, hi, locked=locked, epsilon=0.0, bulk=bulk)
        assert_saturation_valid(sat, blocks, M, v, lo, hi, locked, trial)


def test_rate_bounds_hold_lengths_and_speed():
    lim = LegLimits(l_min=0.1, l_max=0.5, v_max=2.0, margin=0.0)
    legs = np.array([[0.3, 0.4995, 0.1002, 0.6, 0.05, 0.3]])
    lo, hi = rate_bounds(lim, legs, 1e-3, shrink=1.0)
    np.testing.assert_allclose(hi[0], [2.0, 0.5, 2.0, 0.0, 2.0, 2.0], atol=1e-9)   # 0.5 mm left; beyond: 0
    np.testing.assert_allclose(lo[0], [-2.0, -2.0, -0.2, -2.0, 0.0, -2.0], atol=1e-9)


def test_a_tight_speed_limit_is_tracked_within_the_bound():
    """The ellipse in T = 2.5 s asks the legs for up to 1.2 m/s; with v_max = 0.5 m/s every tracking step is
    feasible, the legs saturate and never break the limit (the actuators never clamp), and the tip follows p_d(t)
    as closely as without the limit (2x its rms at most)."""
    values = settings.defaults()
    # the approach to the start unlimited (Eq. 17 as it is): its K |E| is what the tight legs cannot give
    values.update({"controller.mode": "tracking", "controller.duration": 2.5, "controller.approach_speed": 0.0})
    arm = settings.arm_from(values)

    def tracked(v_max):
        values["limits.v_max"] = v_max
        lim = settings.leg_limits_from(values)
        ctrl = ArmController(arm, get_trajectory("ellipse"), settings.controller_config_from(values, lim))
        outs = []
        step = ctrl.step

        def recording(*a, **k):
            out = step(*a, **k)
            outs.append(out)
            return out

        ctrl.step = recording
        res = run(arm, ctrl, sim=ArmSimulator(arm, 1e-3, limits=lim), time_limit=20.0)
        return res, outs

    free, _ = tracked(1e3)
    res, outs = tracked(0.5)
    assert res.converged, res.stop_reason
    tracking = [o for o in outs if o.status == "tracking"]
    assert all(o.feasible for o in tracking)
    assert sum(o.saturated > 0 for o in tracking) > 100
    assert max(float(np.max(np.abs(o.leg_rates))) for o in outs) <= 0.5 * (1 + 1e-9)
    assert res.summary["clamped_leg_steps"] == 0
    assert res.summary["rmse_time_m"] <= 2.0 * free.summary["rmse_time_m"]
    # the regulation to the start (K |E| far above what 0.5 m/s legs give) is where the infeasible steps are
    assert res.summary["infeasible_steps"] == sum(not o.feasible for o in outs) > 0
    assert all(o.status == "regulating" for o in outs if not o.feasible)
    assert res.summary["rmse_feasible_m"] <= res.summary["rmse_time_m"] * 1.01


def test_the_limit_mode_is_a_controller_parameter():
    """The node graph's controller declares CONTROLLER_SPECS and builds its config with controller_config_from: the
    same resolution through its parameters."""
    assert settings.SPECS_BY_NAME["controller.limit_mode"].default == "saturate"
    cfg = settings.controller_config_from({"controller.limit_mode": "scale"})
    assert cfg.limit_mode == "scale"
    with pytest.raises(ValueError, match="limit mode 'clip' unknown"):
        ControllerConfig(limit_mode="clip")
    assert lever_arms is not None
