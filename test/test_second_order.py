"""Second-order tracking (issue 13, part 2): the twist resolution predicts the tip of the whole chain of moved
poses and corrects its step, so that the tip moves by v dt to O(dt^3) and the tracking error is O(dt^2)."""

import numpy as np
import pytest

from octo_ros.control import ArmController, ControllerConfig, resolve_twist
from octo_ros.control.resolution import chain_product, predicted_tip
from octo_ros.kinematics import ArmModel, exp_so3, make_T, prefix_products
from octo_ros.sim import ArmSimulator, run
from octo_ros.trajectories import get_trajectory

from kin_helpers import bent_arm


@pytest.mark.parametrize("n", [1, 2, 3, 7, 8, 20])
def test_chain_product_is_the_last_prefix_product(n):
    rng = np.random.default_rng(n)
    T = make_T(exp_so3(rng.normal(0, 1, (n, 3))), rng.normal(0, 1, (n, 3)))
    np.testing.assert_allclose(chain_product(T), prefix_products(T)[-1], atol=1e-12)


def test_predicted_tip_is_where_the_simulated_arm_goes():
    """The prediction is exact: the set-points are the inverse kinematics of the predicted poses, so the arm the
    simulator reaches (forward kinematics of those legs) has that tip."""
    arm, T, G_T = bent_arm()
    sim = ArmSimulator(arm, 1e-3, legs=arm.leg_lengths(T))
    sim.history.push(T)            # warm start from this pose
    res = resolve_twist(arm, sim.local_T, sim.G_T, sim.legs, np.array([0.4, -0.3, 0.2]), 1e-3, second_order=True)
    tip = predicted_tip(sim.G_T[0], res.poses)
    np.testing.assert_allclose(tip, arm.chain(res.poses)[-1, :3, 3], atol=1e-13)
    sim.command(sim.t + sim.dt, res.setpoints, res.leg_rates)
    sim.step_command()
    np.testing.assert_allclose(sim.G_T[-1, :3, 3], tip, atol=1e-10)


@pytest.mark.parametrize("preset", ["paper", "equal_length"])
def test_one_step_tip_miss_is_third_order_with_the_correction(preset):
    """|p_tip(pose (+) xi dt) - (p_tip + v dt)|: O(dt^2) from Lambda xi = v alone (halving dt quarters it), O(dt^3)
    after the second-order correction (halving dt divides it by 8), and far smaller at dt = 1 ms."""
    arm, T, G_T = bent_arm(preset)
    legs = arm.leg_lengths(T)
    v = np.array([0.6, -0.4, 0.3])
    miss = {True: [], False: []}
    dts = (4e-3, 2e-3, 1e-3)
    for second in (False, True):
        for dt in dts:
            res = resolve_twist(arm, T, G_T, legs, v, dt, second_order=second)
            miss[second].append(np.linalg.norm(predicted_tip(G_T[0], res.poses) - (G_T[-1, :3, 3] + v * dt)))
    first, second = np.array(miss[False]), np.array(miss[True])
    assert np.all(first[:-1] / first[1:] == pytest.approx(4.0, rel=0.05))
    assert np.all(second[:-1] / second[1:] > 7.0)
    assert second[-1] < 1e-3 * first[-1]


def test_the_correction_keeps_the_velocity_and_the_null_space():
    """The correction is a minimum-norm twist in the row space of Lambda: as dt -> 0 the corrected twists tend to
    the first-order ones (their difference is O(dt))."""
    arm, T, G_T = bent_arm()
    legs = arm.leg_lengths(T)
    v = np.array([0.6, -0.4, 0.3])
    diff = []
    for dt in (2e-3, 1e-3):
        a = resolve_twist(arm, T, G_T, legs, v, dt, second_order=False).twists
        b = resolve_twist(arm, T, G_T, legs, v, dt, second_order=True).twists
        diff.append(np.linalg.norm(b - a) / np.linalg.norm(a))
    assert diff[0] < 0.05 and diff[0] / diff[1] == pytest.approx(2.0, rel=0.1)


def _steady_error(dt, second_order, preset="paper", duration=1.0):
    """Largest tip error in time once the start transient has decayed (tau >= 0.3 s, 6 time constants)."""
    arm = ArmModel.from_preset(preset, 20)
    cfg = ControllerConfig(mode="tracking", dt=dt, duration=duration, second_order=second_order, limits=None,
                           start_tolerance=1e-9)
    ctrl = ArmController(arm, get_trajectory("ellipse"), cfg)
    res = run(arm, ctrl, time_limit=5.0)
    assert res.converged, res.stop_reason
    tau = res.t - ctrl.t_track0
    late = (tau >= 0.3) & np.isin(np.asarray(res.status), ("tracking", "done"))
    return float(np.max(np.linalg.norm(res.tip[late] - res.target[late], axis=1)))


def test_tracking_error_is_second_order_in_dt():
    """Halving dt halves the steady tracking error of the first-order step and quarters that of the second-order
    one (ellipse, T = 1 s, N = 20)."""
    e1 = [_steady_error(dt, False) for dt in (2e-3, 1e-3)]
    e2 = [_steady_error(dt, True) for dt in (2e-3, 1e-3)]
    assert e1[0] / e1[1] == pytest.approx(2.0, rel=0.15)
    assert e2[0] / e2[1] > 3.5
    assert e2[1] < 0.02 * e1[1]
