"""Acceptance of the tip controllers (Section III) and unit checks of their parts.

The acceptance runs use the paper's values from the package's settings (N = 20, K = 20, gamma = 0.05,
m = 21, T = 5 s, dt = 1 ms) and the default leg limits of config/limits.yaml, from both home presets.
Each of the 20 runs (five trajectories x two presets x two modes) is made once per session and shared
by the tests that look at it; together they take about 75 s on one core (2-3 s per switching run,
4-6 s per tracking run), so the paper's dt = 1 ms is used as is.
"""

import math

import numpy as np
import pytest

from octo_ros.control import ArmController, ControllerConfig, LegLimits, damped_solve, resolve_twist
from octo_ros.control.dls import damping_for
from octo_ros.kinematics import ArmModel
from octo_ros.sim import ArmSimulator, run
from octo_ros.spec import settings
from octo_ros.trajectories import BUILTIN_NAMES, get_trajectory

PRESETS = ("paper", "equal_length")
_RUNS = {}


def _paper_values(**overrides):
    values = settings.defaults()
    values.update(overrides)
    return values


def _acceptance_run(preset, mode, name, resolution="twist"):
    """One run with the package's default settings (the paper's values), cached for the session."""
    key = (preset, mode, name, resolution)
    if key not in _RUNS:
        values = _paper_values(**{"arm.preset": preset, "controller.mode": mode,
                                  "controller.resolution": resolution})
        arm = settings.arm_from(values)
        limits = settings.leg_limits_from(values)
        cfg = settings.controller_config_from(values, limits)
        assert (arm.N, cfg.gain, cfg.gamma, cfg.waypoints, cfg.duration, cfg.dt) == (20, 20.0, 0.05, 21, 5.0, 1e-3)
        ctrl = ArmController(arm, get_trajectory(name), cfg)
        _RUNS[key] = (arm, ctrl, run(arm, ctrl, time_limit=30.0))
    return _RUNS[key]


def _no_nan(result):
    for arr in (result.t, result.tip, result.target):
        assert np.all(np.isfinite(arr))
    for key, value in result.summary.items():
        if isinstance(value, float):
            assert math.isfinite(value), key


# --------------------------------------------------------------------------- acceptance

def _check_default_limits(preset, name, s, mode="switching"):
    """The default leg limits (v_max = 10 m/s) touch only the first ~0.4 s of switching on reach from the paper
    home, where K |E| = 90 m/s asks segment 1 for 133 m/s: the controller redistributes those steps over the other
    legs and scales the ones nothing fits (infeasible, reported), the actuators never clamp, and every other run
    is untouched (tracking approaches p_d(0) at most at approach_speed = 5 m/s)."""
    assert s["clamped_leg_steps"] == 0
    if (preset, name, mode) == ("paper", "reach", "switching"):
        assert 0 < s["limited_steps"] < 600
    else:
        assert s["limited_steps"] == 0


@pytest.mark.parametrize("preset", PRESETS)
@pytest.mark.parametrize("name", BUILTIN_NAMES)
def test_switching_reaches_every_waypoint(preset, name):
    arm, ctrl, res = _acceptance_run(preset, "switching", name)
    s = res.summary
    assert res.converged and s["converged"], res.stop_reason
    assert s["waypoints_reached"] == 21
    assert [d["index"] for d in res.dwell] == list(range(21))
    assert s["rmse_curve_m"] <= 0.020
    assert s["rmse_curve_pct_L0"] <= 0.4
    assert s["volume_drift_max"] <= 1e-9
    _check_default_limits(preset, name, s)
    _no_nan(res)


def test_steps_after_done_count_no_waypoint_again():
    """A node answers every state after ``done`` (real time: the states in flight); the last waypoint, where the
    tip stays, is counted once, and each later step says done with the last waypoint (before: one more entry in
    dwell at every such step, a real-time switching run of fetch said 25 of 21 waypoints)."""
    values = _paper_values(**{"controller.mode": "switching", "dt": 0.01})
    arm = settings.arm_from(values)
    ctrl = ArmController(arm, get_trajectory("line"),
                         settings.controller_config_from(values, settings.leg_limits_from(values)))
    res = run(arm, ctrl, time_limit=30.0)                 # a run of its own: the cached ones are shared
    assert res.converged and len(ctrl.dwell) == 21
    sim_tip = np.eye(4)
    sim_tip[:3, 3] = ctrl.P[-1] + 1e-3                  # still at the last waypoint
    local_T = arm.home_local_T()
    for k in range(5):
        out = ctrl.step(10.0 + 1e-3 * k, sim_tip, local_T)
        assert out.status == "done" and out.waypoint == 20
    assert [d["index"] for d in ctrl.dwell] == list(range(21))


@pytest.mark.parametrize("preset", PRESETS)
@pytest.mark.parametrize("name", BUILTIN_NAMES)
def test_tracking_follows_the_timed_reference(preset, name):
    arm, ctrl, res = _acceptance_run(preset, "tracking", name)
    s = res.summary
    assert res.converged, res.stop_reason
    assert s["rmse_time_m"] <= 1e-4
    assert s["max_error_m"] <= 1e-3
    assert s["volume_drift_max"] <= 1e-9
    _check_default_limits(preset, name, s, "tracking")
    # the tracking phase lasts T = 5 s and ends on the curve's end point
    tracking = np.flatnonzero(np.isin(np.asarray(res.status), ("tracking", "done")))
    assert res.t[tracking[-1]] - res.t[tracking[0]] == pytest.approx(5.0, abs=2e-3)
    assert np.linalg.norm(res.tip[-1] - get_trajectory(name).position(1.0)) <= 1e-3
    _no_nan(res)


@pytest.mark.parametrize("name", BUILTIN_NAMES)
def test_leg_pinv_from_paper_fails_cleanly(name):
    arm, ctrl, res = _acceptance_run("paper", "switching", name, resolution="leg_pinv")
    s = res.summary
    assert not res.converged and not s["converged"]
    assert s["steps"] <= 5  # fails within the first steps (DESIGN.md, the fold)
    assert "unreachable" in res.stop_reason and "segment" in res.stop_reason
    assert 1 <= s["stop_segment"] <= arm.N
    assert f"segment {s['stop_segment']}" in res.stop_reason
    assert "\n" not in res.stop_reason
    _no_nan(res)


# --------------------------------------------------------------------------- Eq. 25

@pytest.mark.parametrize("preset", PRESETS)
@pytest.mark.parametrize("name", BUILTIN_NAMES)
def test_dwell_times_follow_eq25(preset, name):
    """Eq. 25 predicts T_i = (1/K) ln(||E_ti|| / gamma) for the continuous loop E' = -K E.

    The loop runs in discrete time, E_{k+1} = (1 - K dt) E_k, and a switch is seen at the first control
    step inside the ball, so the observed dwell is ceil(c T_i / dt) dt with c = K dt / -ln(1 - K dt)
    (= 0.990 for K dt = 0.02): observed - c T_i lies in [0, dt). That holds for 209 of the 210
    waypoints (-0.1 dt slack for round-off); the twist resolution realises J_v Qdot = v only to first
    order, and the one exception (sinusoid from paper, waypoint 12, while segments cross the fold) is
    2.4 ms late on 131 ms, so every waypoint must be within c T_i + dt + 1.5 % T_i. Against Eq. 25
    itself the observed dwell is then within (1 - c) T_i + dt + 1.5 % T_i (about 2.5 % + 1 ms).
    """
    arm, ctrl, res = _acceptance_run(preset, "switching", name)
    K, dt = ctrl.config.gain, ctrl.config.dt
    c = K * dt / -math.log(1.0 - K * dt)
    assert len(res.dwell) == 21
    exact = 0
    checked = 0
    for d in res.dwell:
        pred, obs = d["predicted_s"], d["observed_s"]
        if (preset, name) == ("paper", "reach") and d["index"] == 0:
            # the approach to the first waypoint is slowed by the leg speed limit (v_max = 10 m/s, see
            # _check_default_limits) on the steps nothing fits (12 since the held segments of SNS keep inside
            # their bounds: 0.26 ms late): Eq. 25 assumes the unconstrained loop, so it can only be late
            assert obs >= c * pred - 0.1 * dt
            continue
        checked += 1
        assert pred > 0.05, d  # every waypoint starts outside its ball (gamma <= ||E_ti||, as Eq. 25 needs)
        assert -0.1 * dt <= obs - c * pred <= dt + 0.015 * pred, d
        assert abs(obs - pred) <= (1.0 - c) * pred + dt + 0.015 * pred, d
        exact += -0.1 * dt <= obs - c * pred <= 1.1 * dt
    assert exact >= checked - 1
    # the dwell times add up to the completion time
    assert sum(d["observed_s"] for d in res.dwell) == pytest.approx(res.dwell[-1]["t_reached"], abs=1e-9)


# --------------------------------------------------------------------------- Eq. 17

@pytest.mark.parametrize("gain", [10.0, 20.0])
def test_regulator_converges_exponentially_at_rate_K(gain):
    """Eq. 19: E' = -K E. The discrete loop decays by (1 - K dt) per step: rate -ln(1 - K dt) / dt."""
    arm = ArmModel.from_preset("paper", 20)
    dt = 1e-3
    target = (0.6, -0.4, 4.5)
    cfg = ControllerConfig(mode="regulate", gain=gain, dt=dt, target=target, start_tolerance=1e-7,
                           limits=settings.leg_limits_from(settings.defaults()))
    res = run(arm, ArmController(arm, get_trajectory("ellipse"), cfg), time_limit=5.0)
    assert res.converged, res.stop_reason
    e = np.linalg.norm(res.tip - np.asarray(target), axis=1)
    assert np.all(np.diff(e) < 0)  # monotone
    fit = (e < 0.3) & (e > 1e-6)
    slope, _ = np.polyfit(res.t[fit], np.log(e[fit]), 1)
    rate = -math.log(1.0 - gain * dt) / dt
    assert slope == pytest.approx(-rate, rel=0.01)
    assert slope == pytest.approx(-gain, rel=0.03)
    # and the error direction stays put (a straight line to the target, as E' = -K E says)
    u = (res.tip - np.asarray(target)) / e[:, None]
    assert np.min(u[fit] @ u[0]) > 0.999


# --------------------------------------------------------------------------- resolution

def _bent_state(preset="paper", steps=300):
    """A bent, twisted arm: a few hundred steps of the switching tracker on the sinusoid."""
    arm = ArmModel.from_preset(preset, 20)
    ctrl = ArmController(arm, get_trajectory("sinusoid"), ControllerConfig(mode="switching", limits=None))
    sim = ArmSimulator(arm, 1e-3)
    for _ in range(steps):
        out = ctrl.step(sim.t, sim.G_T[-1], sim.local_T)
        sim.step(out.leg_rates)
    angles = np.arccos(np.clip((np.trace(sim.local_T[:, :3, :3], axis1=1, axis2=2) - 1.0) / 2.0, -1.0, 1.0))
    assert np.linalg.norm(sim.G_T[-1, :3, 3] - [0.0, 0.0, arm.length0]) > 0.3 and angles.sum() > 0.05
    return arm, sim


@pytest.mark.parametrize("preset", PRESETS)
def test_twist_resolution_realises_the_tip_velocity_to_first_order(preset):
    arm, sim = _bent_state(preset)
    J = arm.tip_jacobian(sim.local_T)
    v = np.array([0.3, -0.2, 0.15])
    errors = []
    for dt in (1e-3, 1e-4):
        res = resolve_twist(arm, sim.local_T, sim.G_T, sim.legs, v, dt)
        assert res.scale == 1.0 and np.all(np.isfinite(res.leg_rates))
        errors.append(np.linalg.norm(J @ res.leg_rates.ravel() - v) / np.linalg.norm(v))
    assert errors[0] < 1e-2
    assert errors[1] < errors[0] / 5  # the residual is O(dt): first order
    # the tracker's command during tracking: J_v Qdot = feed-forward - K E
    traj = get_trajectory("ellipse")
    cfg = ControllerConfig(mode="tracking", limits=None)
    ctrl = ArmController(arm, traj, cfg)
    ctrl.phase, ctrl.t_track0 = "tracking", 0.0
    t = 1.234
    out = ctrl.step(t, sim.G_T[-1], sim.local_T)
    p_d, _ = traj.at_time(t, cfg.duration)
    p_next, _ = traj.at_time(t + cfg.dt, cfg.duration)
    v_des = (p_next - p_d) / cfg.dt - cfg.gain * (sim.G_T[-1, :3, 3] - p_d)
    np.testing.assert_allclose(out.target, p_d)
    assert np.linalg.norm(J @ out.leg_rates.ravel() - v_des) <= 1e-2 * np.linalg.norm(v_des)


def test_damped_least_squares_only_near_singularities():
    rng = np.random.default_rng(7)
    U, _ = np.linalg.qr(rng.normal(size=(3, 3)))
    V, _ = np.linalg.qr(rng.normal(size=(8, 3)))
    y = rng.normal(size=3)
    eps, lam_max = 1e-3, 0.05

    def A_of(sigmas):
        return U @ np.diag(sigmas) @ V.T

    # well conditioned: no damping, the exact Moore-Penrose solution
    A = A_of([2.0, 1.0, 0.5])
    sol = damped_solve(A, y, eps, lam_max)
    assert sol.damping == 0.0
    np.testing.assert_allclose(sol.x, np.linalg.pinv(A) @ y, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(A @ sol.x, y, atol=1e-12)
    assert sol.condition == pytest.approx(4.0)
    # just above epsilon: still undamped (the damping switches on continuously at epsilon)
    assert damped_solve(A_of([2.0, 1.0, 1.0001 * eps]), y, eps, lam_max).damping == 0.0
    assert damping_for(eps, eps, lam_max) == 0.0
    # near a singularity: lambda^2 = (1 - (s/eps)^2) lambda_max^2, the small direction is damped
    s_min = 1e-4
    A = A_of([2.0, 1.0, s_min])
    sol = damped_solve(A, y, eps, lam_max)
    lam = lam_max * math.sqrt(1.0 - (s_min / eps) ** 2)
    assert sol.damping == pytest.approx(lam)
    s = np.array([2.0, 1.0, s_min])
    np.testing.assert_allclose(sol.x, V @ ((s / (s * s + lam * lam)) * (U.T @ y)), rtol=1e-9)
    assert np.linalg.norm(sol.x) < 1e-2 * np.linalg.norm(np.linalg.pinv(A) @ y)
    # rank deficient: finite, maximal damping, infinite condition number
    sol = damped_solve(A_of([2.0, 1.0, 0.0]), y, eps, lam_max)
    assert np.all(np.isfinite(sol.x)) and sol.damping == pytest.approx(lam_max) and math.isinf(sol.condition)


# --------------------------------------------------------------------------- robustness

@pytest.mark.parametrize("where", ["tip", "local"])
def test_controller_stops_with_a_reason_on_nan_input(where):
    arm = ArmModel.from_preset("paper", 20)
    ctrl = ArmController(arm, get_trajectory("ellipse"), ControllerConfig())
    sim = ArmSimulator(arm, 1e-3)
    ok = ctrl.step(0.0, sim.G_T[-1], sim.local_T)
    assert ok.status == "tracking" and np.any(ok.leg_rates)
    G_tip, local = sim.G_T[-1].copy(), sim.local_T.copy()
    if where == "tip":
        G_tip[0, 3] = np.nan
    else:
        local[4, 2, 3] = np.nan
    for k in range(3):  # it stays stopped, and never emits a NaN
        out = ctrl.step(1e-3 * (k + 1), G_tip if k == 0 else sim.G_T[-1], local if k == 0 else sim.local_T)
        assert out.stopped and "finite" in out.reason
        assert out.leg_rates.shape == (20, 6) and np.all(out.leg_rates == 0.0)
        for arr in (out.target, out.tip_error):
            assert np.all(np.isfinite(arr))
        assert math.isfinite(out.condition) and math.isfinite(out.damping) and math.isfinite(out.scale)


def test_leg_limits_scale_a_step_and_keep_its_direction():
    arm, sim = _bent_state("paper")
    v = np.array([2.0, -1.0, 1.5])
    dt = 1e-3
    free = resolve_twist(arm, sim.local_T, sim.G_T, sim.legs, v, dt, limits=None)
    peak = float(np.max(np.abs(free.leg_rates)))
    # speed limit at a third of the step's fastest leg
    lim = LegLimits(l_min=0.01, l_max=5.0, v_max=peak / 3.0, margin=0.0)
    res = resolve_twist(arm, sim.local_T, sim.G_T, sim.legs, v, dt, limits=lim)
    assert 0.0 < res.scale < 0.5 and res.limited_by.startswith("speed seg")
    assert np.max(np.abs(res.leg_rates)) <= lim.v_max * (1 + 1e-9)
    np.testing.assert_allclose(res.twists, res.scale * free.twists, rtol=1e-12, atol=1e-15)
    J = arm.tip_jacobian(sim.local_T)
    tip_v = J @ res.leg_rates.ravel()
    assert tip_v @ v / (np.linalg.norm(tip_v) * np.linalg.norm(v)) > 0.999  # same direction, shorter
    # length limit just beyond the longest leg: the step is shortened so that no leg passes l_max
    legs_next = sim.legs + free.leg_rates * dt
    grow = legs_next.max() - sim.legs.max()
    assert grow > 0
    lim = LegLimits(l_min=0.01, l_max=float(sim.legs.max() + 0.3 * grow), v_max=1e6, margin=0.0)
    res = resolve_twist(arm, sim.local_T, sim.G_T, sim.legs, v, dt, limits=lim)
    assert 0.0 < res.scale < 1.0 and res.limited_by.startswith("l_max seg")
    assert np.max(sim.legs + res.leg_rates * dt) <= lim.l_max + 1e-12
    np.testing.assert_allclose(res.twists, res.scale * free.twists, rtol=1e-12, atol=1e-15)


@pytest.mark.parametrize("limit_mode", ["saturate", "scale"])
def test_a_slow_actuator_is_respected_not_broken(limit_mode):
    """reach from paper needs 133 m/s legs in its first 40 ms; with v_max = 10 m/s it still arrives. The default
    (saturate) redistributes those steps over the other legs and scales only the ones nothing fits (reported as
    infeasible); the former resolution (scale) scales every such step."""
    arm = ArmModel.from_preset("paper", 20)
    lim = LegLimits(l_min=0.08, l_max=1.5, v_max=10.0, margin=0.02)
    cfg = ControllerConfig(mode="switching", limits=lim, limit_mode=limit_mode)
    sim = ArmSimulator(arm, cfg.dt, limits=lim)
    peak = [0.0]
    step = sim.step_command

    def recording_step(*a, **k):
        legs = sim.legs.copy()
        rep = step(*a, **k)
        peak[0] = max(peak[0], float(np.max(np.abs(sim.legs - legs))) / cfg.dt)
        return rep

    sim.step_command = recording_step
    res = run(arm, ArmController(arm, get_trajectory("reach"), cfg), sim=sim, time_limit=10.0)
    s = res.summary
    assert res.converged and s["waypoints_reached"] == 21, res.stop_reason
    assert s["infeasible_steps"] == s["limited_steps"]
    if limit_mode == "scale":
        assert s["limited_steps"] > 300 and s["saturated_steps"] == 0  # the approach was slowed down ...
    else:
        assert s["saturated_steps"] > 100 and 0 < s["limited_steps"] < 150   # ... or mostly redistributed
    assert s["clamped_leg_steps"] == 0  # by the controller, so the actuators never had to clamp
    assert peak[0] <= lim.v_max * (1 + 1e-9)
    assert s["rmse_curve_m"] <= 0.020


def test_the_approach_to_the_start_is_capped_at_approach_speed():
    """Tracking fetch from the paper home (p_d(0) 7.1 m from the tip): the approach moves the tip at most at
    approach_speed, which binds, and tracking then starts as usual; with 0 (unlimited) Eq. 17 asks K |E| =
    140 m/s at the first step."""
    arm = ArmModel.from_preset("paper", segments=20)
    dt = 0.01
    peak = {}
    for cap in (5.0, 0.0):
        cfg = ControllerConfig(mode="tracking", dt=dt, duration=1.0, approach_speed=cap)
        res = run(arm, ArmController(arm, get_trajectory("fetch"), cfg), time_limit=10.0)
        assert res.converged, res.stop_reason
        approach = np.flatnonzero(np.asarray(res.status) == "regulating")
        speed = np.linalg.norm(np.diff(res.tip[approach[0]:approach[-1] + 2], axis=0), axis=1) / dt
        peak[cap] = float(speed.max())
    assert 0.98 * 5.0 <= peak[5.0] <= 1.01 * 5.0
    assert peak[0.0] > 50.0


def test_a_bad_approach_speed_is_refused_in_one_line():
    with pytest.raises(ValueError, match=r"approach_speed must be a finite number >= 0 m/s \(0: unlimited\), got -1"):
        ControllerConfig(approach_speed=-1.0)
