"""The ROS-free model of the real-time loop (octo_ros.sim.delayed): dt = 10 ms, the ellipse, tracking,
N = 20, the paper preset, the command computed from state k acting over [t_{k+d}, t_{k+d+1})."""
from types import SimpleNamespace

import numpy as np
import pytest

from octo_ros.control import ArmController, ControllerConfig
from octo_ros.kinematics import ArmModel
from octo_ros.sim import run
from octo_ros.sim.delayed import DropAfterSwitch, LostBursts, run_delayed
from octo_ros.trajectories import get_trajectory

DT = 0.01
_CACHE = {}


@pytest.fixture(scope="module")
def arm():
    return ArmModel.from_preset("paper", segments=20)


def _controller(arm):
    return ArmController(arm, get_trajectory("ellipse"), ControllerConfig(mode="tracking", dt=DT))


def _lock_step(arm):
    if "lock" not in _CACHE:
        _CACHE["lock"] = run(arm, _controller(arm), time_limit=30.0)
    return _CACHE["lock"]


def _finite(res):
    assert np.all(np.isfinite(res.tip)) and res.summary["nonfinite_steps"] == 0


def test_no_delay_is_lock_step(arm):
    lock = _lock_step(arm)
    res = run_delayed(arm, _controller(arm), delay=0, time_limit=30.0)
    assert len(res.tip) == len(lock.tip)
    assert np.max(np.linalg.norm(res.tip - lock.tip, axis=1)) <= 1e-9
    assert res.summary["rmse_time_m"] == pytest.approx(lock.summary["rmse_time_m"], rel=1e-6)


@pytest.mark.parametrize("semantics", ["setpoints", "rates"])
def test_one_tick_late_with_prediction_tracks_as_lock_step(arm, semantics):
    lock = _lock_step(arm).summary["rmse_time_m"]
    res = run_delayed(arm, _controller(arm), delay=1, semantics=semantics, predict=True, time_limit=30.0)
    s = res.summary
    assert res.converged, res.stop_reason
    assert s["rmse_time_m"] <= 2.0 * lock
    assert s["unreachable_steps"] == 0
    _finite(res)


def test_lost_commands_with_setpoints_keep_legs_reachable(arm):
    lock = _lock_step(arm).summary["rmse_time_m"]
    res = run_delayed(arm, _controller(arm), delay=1, semantics="setpoints", predict=True, loss=0.05, seed=1,
                      horizon=2, time_limit=30.0)
    s = res.summary
    assert res.converged and s["lost_commands"] > 10
    assert s["unreachable_steps"] == 0
    # lock-step tracking is second order now (about 1 um here); a lost command costs more than that, so the
    # bound is the first-order loop's error (0.14 mm) or three times lock-step, whichever is larger
    assert s["rmse_time_m"] <= max(3.0 * lock, 1.4e-4)
    _finite(res)


def test_one_tick_late_bare_rates_without_prediction_reach_unreachable_legs(arm):
    """The failure the set-points and the prediction remove (DESIGN.md section 7). The first second shows it (43
    unreachable-leg steps, 9000x lock-step's rms); each such step costs the simulator's full solve, and the 30 s limit
    this test had (the run ends at 5.6 s) took 136 s of the suite's 950 s on a slow day."""
    res = run_delayed(arm, _controller(arm), delay=1, semantics="rates", predict=False, time_limit=1.0)
    assert res.summary["unreachable_steps"] > 0
    assert res.summary["rmse_time_m"] > 10 * _lock_step(arm).summary["rmse_time_m"]


def test_drop_after_switch_loses_the_commands_after_each_new_waypoint():
    """count commands from the after-th step after each step whose waypoint changed; none before the first."""
    class Out:
        def __init__(self, waypoint):
            self.waypoint = waypoint

    wps = [0, 0, 1, 1, 1, 1, 2, 3, 3, 3, 3]
    drop = DropAfterSwitch(2)
    assert [i for i, w in enumerate(wps) if drop(Out(w))] == [3, 4, 7, 8, 9]
    drop = DropAfterSwitch(1, after=0)
    assert [i for i, w in enumerate(wps) if drop(Out(w))] == [2, 6, 7]
    with pytest.raises(ValueError):
        DropAfterSwitch(-1)


def test_commands_lost_after_each_waypoint_switch_cost_switching_little(arm):
    """Switching (Eq. 21) one tick late, the three commands after each waypoint switch lost: the actuators follow
    the commands in flight across the jump of the twists. Their later points apply the twists again there
    (control.latency.smooth_trend), and the run stays within 1.2 x lock-step's rms to the curve and 2 x its max
    error; with the trend of the jump (h + 1 times the new twists at point h + 1) it ended at 78 mm, 432 mm max
    (README, "Real time")."""
    def switching():
        return ArmController(arm, get_trajectory("ellipse"), ControllerConfig(mode="switching", dt=DT))

    lock = run(arm, switching(), time_limit=30.0).summary
    res = run_delayed(arm, switching(), delay=1, semantics="setpoints", predict=True, horizon=5,
                      drop=DropAfterSwitch(3), time_limit=30.0)
    s = res.summary
    assert res.converged, res.stop_reason
    assert s["waypoints_reached"] == lock["waypoints_reached"] == 21
    assert s["lost_commands"] == 3 * 20 and s["unreachable_steps"] == 0
    assert s["rmse_curve_m"] <= 1.2 * lock["rmse_curve_m"], (s["rmse_curve_m"], lock["rmse_curve_m"])
    assert s["max_error_m"] <= 2.0 * lock["max_error_m"], (s["max_error_m"], lock["max_error_m"])
    _finite(res)


def test_lost_bursts_lose_commands_in_a_row_after_regulation():
    """LostBursts (scripts/rt_model.py --burst): none lost while regulating, then ``count`` in a row at the end of
    every ``every`` steps."""
    drop = LostBursts(2, every=5)
    statuses = ["regulating"] * 3 + ["tracking"] * 10
    lost = [drop(SimpleNamespace(status=s)) for s in statuses]
    assert lost == [False] * 3 + [False, False, False, True, True] * 2
    assert not any(LostBursts(0)(SimpleNamespace(status="tracking")) for _ in range(40))
    with pytest.raises(ValueError, match="count <= every"):
        LostBursts(6, every=5)
