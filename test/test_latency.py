"""Latency compensation (octo_ros.control.latency), ROS-free: the stability bound of the delayed loop, the
latency estimator and the Smith predictor."""
import dataclasses

import numpy as np
import pytest

from octo_ros.control import ArmController, ControllerConfig
from octo_ros.control.latency import (
    ActTicks,
    LatencyCompensator,
    LatencyEstimator,
    StatePredictor,
    delay_gain_bound,
    delay_loop_roots,
    later_points,
    max_stable_delay,
)
from octo_ros.control.resolution import apply_twists
from octo_ros.kinematics import ArmModel
from octo_ros.sim import ArmSimulator
from octo_ros.trajectories import get_trajectory

DT = 0.01


# --------------------------------------------------------------------------- stability bound

@pytest.mark.parametrize("d", range(5))
def test_delay_bound_is_where_a_root_crosses_the_unit_circle(d):
    """z^(d+1) - z^d + K dt = 0 has every root inside the unit circle iff K dt < 2 sin(pi / (2 (2d + 1)))."""
    bound = delay_gain_bound(d)
    assert bound == pytest.approx(2 * np.sin(np.pi / (2 * (2 * d + 1))))
    assert np.max(np.abs(delay_loop_roots(0.999 * bound, d))) < 1.0
    assert np.max(np.abs(delay_loop_roots(1.001 * bound, d))) > 1.0
    # a brute-force scan of K dt agrees with the closed form
    g = np.linspace(0.001, 2.2, 2200)
    stable = [np.max(np.abs(delay_loop_roots(x, d))) < 1.0 for x in g]
    assert g[np.argmin(stable)] == pytest.approx(bound, abs=2e-3)
    # and the recurrence itself decays inside the bound, grows outside
    for gain_dt, grows in ((0.95 * bound, False), (1.05 * bound, True)):
        e = [1.0] * (d + 1)
        for _ in range(4000):
            e.append(e[-1] - gain_dt * e[-1 - d])
        assert (abs(e[-1]) > 1.0) == grows


def test_delay_bound_values_and_the_package_gain():
    assert delay_gain_bound(0) == pytest.approx(2.0)
    assert delay_gain_bound(1) == pytest.approx(1.0)
    assert [round(delay_gain_bound(d), 3) for d in (2, 3, 4)] == [0.618, 0.445, 0.347]
    # K = 20 1/s, dt = 10 ms: K dt = 0.2, stable without prediction up to 7 ticks of delay
    assert max_stable_delay(20.0 * 0.01) == 7
    assert max_stable_delay(1.5) == 0 and max_stable_delay(2.5) == -1


# --------------------------------------------------------------------------- latency estimate

def test_latency_estimator_measures_ticks_from_stamps():
    est = LatencyEstimator(DT, window=20, initial=1)
    assert est.ticks == 1
    for k in range(30):
        est.add(k * DT, (k + 2) * DT + 1e-4)          # jitter well below a tick
    assert est.ticks == 2 and est.seconds == pytest.approx(0.02)
    for k in range(5):                                 # a minority of late samples: the median ignores them
        est.add(k * DT, (k + 9) * DT)
    assert est.ticks == 2
    for k in range(20):                                # the window forgets
        est.add(k * DT, (k + 3) * DT)
    assert est.ticks == 3
    assert LatencyEstimator(DT, quantile=1.0, max_ticks=4).add(0.0, 1.0) == 100
    with pytest.raises(ValueError):
        est.add(0.05, 0.04)


@pytest.mark.parametrize("quantile", [0.0, 0.3, 0.5, 0.9, 1.0])
def test_latency_estimate_is_numpys_quantile_rounded_up(quantile):
    """The estimate is ceil(numpy.quantile(samples, q)) (linear interpolation) of the whole-tick samples in the
    window, for any count of samples, spread and quantile."""
    rng = np.random.default_rng(7)
    for _ in range(200):
        est = LatencyEstimator(DT, window=int(rng.integers(1, 60)), quantile=quantile)
        for d in rng.integers(0, int(rng.integers(1, 12)), size=int(rng.integers(1, 80))):
            est.add(0.0, d * DT)
        want = int(np.ceil(np.quantile(np.asarray(est.samples, dtype=float), quantile) - 1e-9))
        assert est.ticks == want, (est.samples, quantile)


# --------------------------------------------------------------------------- prediction

@pytest.fixture(scope="module")
def arm():
    return ArmModel.from_preset("paper", segments=20)


def _controller(arm, mode="tracking"):
    return ArmController(arm, get_trajectory("ellipse"), ControllerConfig(mode=mode, dt=DT))


def test_latency_zero_is_the_controller_itself(arm):
    a, b = _controller(arm), _controller(arm)
    comp = LatencyCompensator(b, latency=0)
    sim = ArmSimulator(arm, DT)
    for _ in range(5):
        out = a.step(sim.t, sim.G_T[-1], sim.local_T)
        cmd = comp.step(sim.t, sim.G_T[-1], sim.local_T)
        assert np.array_equal(out.leg_rates, cmd.output.leg_rates)
        assert np.array_equal(cmd.setpoints[0], out.leg_setpoints) and cmd.stamps[0] == pytest.approx(sim.t + DT)
        sim.command(cmd.stamps, cmd.setpoints, cmd.rates)
        sim.step_command()


@pytest.mark.parametrize("delay", [1, 3])
def test_prediction_is_the_arm_at_the_time_the_command_acts(arm, delay):
    """Commands in flight for d ticks, through the actuators: the arm predicted at t_k + d dt is the arm the
    simulator reaches then, through the first 0.6 s of the ellipse from the paper home, while segments move
    across the fold (segment 6 starts on it)."""
    ctrl = _controller(arm)
    comp = LatencyCompensator(ctrl, latency=delay, horizon=2)
    sim = ArmSimulator(arm, DT, limits=ctrl.config.limits)
    preds, arriving, crossed = {}, {}, 0
    branch = arm.branch(sim.local_T)
    for k in range(60):
        if k in preds:
            assert np.abs(preds.pop(k) - sim.local_T).max() < 1e-8
        cmd = comp.step(sim.t, sim.G_T[-1], sim.local_T)
        assert cmd.t_act == pytest.approx(sim.t + delay * DT)
        assert cmd.prediction.in_flight == (min(k, delay) if k else 0)
        for poses, setpoints in zip(cmd.poses, cmd.setpoints):
            assert np.allclose(arm.leg_lengths(poses), setpoints, atol=1e-12)
        preds[k + delay] = cmd.prediction.local_T
        arriving[k + delay] = cmd
        c = arriving.pop(k, None)
        if c is not None:
            sim.command(c.stamps, c.setpoints, c.rates)
        sim.step_command()
        b = arm.branch(sim.local_T)
        crossed += int(np.count_nonzero(b != branch))
        branch = b
    assert crossed >= 1


def test_setpoint_prediction_is_what_forward_kinematics_of_the_setpoints_finds(arm):
    """With "setpoints" actuators the prediction is the pose the last command in flight drives to (no
    forward kinematics); the general path (forward kinematics of the set-points from the moved pose, here
    through an identical legs_after model) finds the same poses, across the fold."""
    ctrl_a, ctrl_b = _controller(arm), _controller(arm)
    fast = LatencyCompensator(ctrl_a, latency=2, horizon=2)
    slow = LatencyCompensator(ctrl_b, latency=2, horizon=2,
                              legs_after=lambda tick, legs, setpoints, rates: setpoints)
    sim = ArmSimulator(arm, DT, limits=ctrl_a.config.limits)
    arriving = {}
    for k in range(40):
        a = fast.step(sim.t, sim.G_T[-1], sim.local_T)
        b = slow.step(sim.t, sim.G_T[-1], sim.local_T)
        assert a.prediction.in_flight == b.prediction.in_flight
        assert np.abs(a.prediction.local_T - b.prediction.local_T).max() < 1e-10
        assert np.abs(a.prediction.G_T_tip - b.prediction.G_T_tip).max() < 1e-10
        arriving[k + 2] = a
        c = arriving.pop(k, None)
        if c is not None:
            sim.command(c.stamps, c.setpoints, c.rates)
        sim.step_command()


def test_prediction_carries_a_measured_error_once(arm):
    """A command lost in flight: the arm lags; the next prediction starts from the measurement, so the
    lag is in it (not counted twice) and the set-points bring the arm back."""
    pred = StatePredictor(arm, DT)
    T0 = arm.home_local_T()
    T1 = T0.copy()
    T1[:, 2, 3] += 1e-4
    L1 = arm.leg_lengths(T1)
    pred.remember(1, T0, T1, L1, (L1 - arm.leg_lengths(T0)) / DT)
    tip0 = arm.chain(T0)[-1]
    p = pred.predict(0.0, T0, tip0, DT)
    assert np.abs(p.local_T - T1).max() < 1e-10 and p.in_flight == 1
    assert np.allclose(p.G_T_tip, arm.chain(T1)[-1], atol=1e-10)
    # the command for tick 1 was lost: measured at tick 1, the arm is still at T0; nothing is in flight
    p = pred.predict(DT, T0, tip0, DT)
    assert np.array_equal(p.local_T, T0) and p.in_flight == 0


def _later_points_one_by_one(arm, T1, L1, twists, trend, count, dt, limits):
    """The definition of a command's later points, stepped point by point (as the compensator did before)."""
    poses, legs = [T1], [L1]
    for h in range(1, count + 1):
        nxt = None
        if trend is not None:
            nxt = apply_twists(poses[-1], twists + h * trend, dt)
            L = arm.leg_lengths(nxt)
            if limits is not None and np.abs(L - legs[-1]).max() > limits.v_max * dt:
                nxt, trend = None, None
        if nxt is None:
            nxt = apply_twists(poses[-1], twists, dt)
            L = arm.leg_lengths(nxt)
        poses.append(nxt)
        legs.append(L)
    return np.array(poses[1:]), np.array(legs[1:])


@pytest.mark.parametrize("case", ["trend", "no trend", "trend outruns the legs", "no limits"])
def test_later_points_in_one_batch_are_the_point_by_point_ones_bit_for_bit(arm, case):
    """The horizon's poses and legs computed in batched calls equal the point-by-point definition exactly, with
    the trend, without it, when the trend is dropped part way (v_max), and without limits."""
    rng = np.random.default_rng(3)
    T1 = arm.home_local_T()
    L1 = arm.leg_lengths(T1)
    twists = rng.normal(scale=[0.05, 0.05, 0.05, 0.5, 0.5, 0.5], size=(arm.N, 6))
    trend = None if case == "no trend" else rng.normal(scale=[0.01, 0.01, 0.01, 0.1, 0.1, 0.1], size=(arm.N, 6))
    limits = None if case == "no limits" else ControllerConfig().limits
    if case == "trend outruns the legs":     # legs at 3 m/s: the trend's first point within it, its last not
        trend = trend * 40.0
        limits = dataclasses.replace(limits, v_max=3.0)
    want = _later_points_one_by_one(arm, T1, L1, twists, trend, 4, DT, limits)
    got = later_points(arm, T1, L1, twists, trend, 4, DT, limits)
    np.testing.assert_array_equal(got[0], want[0])
    np.testing.assert_array_equal(got[1], want[1])
    if case == "trend outruns the legs":   # the trend is dropped part way: its first point is within v_max, not all
        full = _later_points_one_by_one(arm, T1, L1, twists, trend, 4, DT, None)[1]
        steps = np.abs(np.diff(np.concatenate([L1[None], full]), axis=0)).max(axis=(1, 2))
        assert steps[0] <= limits.v_max * DT < steps.max()


@pytest.mark.parametrize("second_late", [False, True])
def test_a_second_step_for_the_same_tick_follows_the_trend_of_the_tick_before(arm, second_late):
    """When the latency estimate falls by a tick, two steps are for the same tick a: the answer to state k - 1,
    delayed a tick (it acts from t_k), and the answer to state k. The second's later points follow the trend of its
    twists against those of the tick before, as every other step's do, not against the first step's (for the same
    tick: no trend, the twists again). Here, on the ellipse at 20 ms, the tick after the second step runs on its
    second point (the next answer late, ``second_late``) or on the next answer (on time): the tip stays within
    O(dt^3) of the reference's jerk of lock-step's path. With the twists again it missed by O(dt^2) of the
    reference's acceleration, 0.65-0.77 mm, three times in one two-process run (README, "Real time")."""
    dt = 0.02
    cfg = ControllerConfig(mode="tracking", dt=dt)

    def track(comp, sim, until):
        while sim.t < until - 1e-9:
            cmd = comp.step(sim.t, sim.G_T[-1], sim.local_T)
            sim.command(cmd.stamps, cmd.setpoints, cmd.rates)
            sim.step_command()

    ref_ctrl = ArmController(arm, get_trajectory("ellipse"), cfg)
    ref_comp, ref = LatencyCompensator(ref_ctrl, latency=0, horizon=5), ArmSimulator(arm, dt, limits=cfg.limits)
    ctrl = ArmController(arm, get_trajectory("ellipse"), cfg)
    comp, sim = LatencyCompensator(ctrl, latency=0, horizon=5), ArmSimulator(arm, dt, limits=cfg.limits)
    track(comp, sim, 2.0)                          # well into the tracking phase, where the tip moves at ~1 m/s
    assert ctrl.phase == "tracking"
    # state k - 1 answered a tick late: the tick k - 1 -> k runs on the previous command's second point
    late = comp.step(sim.t, sim.G_T[-1], sim.local_T, t_act=sim.t + dt)
    sim.step_command()
    sim.command(late.stamps, late.setpoints, late.rates)
    # state k answered in time, for the same tick
    second = comp.step(sim.t, sim.G_T[-1], sim.local_T)
    assert second.t_act == pytest.approx(late.t_act)
    sim.command(second.stamps, second.setpoints, second.rates)
    sim.step_command()
    if second_late:
        comp.step(sim.t, sim.G_T[-1], sim.local_T, t_act=sim.t + dt)    # computed, but after the tick
        sim.step_command()                         # on the second command's second point
    else:
        track(comp, sim, sim.t + dt)
    track(ref_comp, ref, sim.t)
    assert abs(ref.t - sim.t) < 1e-9
    off = float(np.linalg.norm(sim.G_T[-1][:3, 3] - ref.G_T[-1][:3, 3]))
    assert off <= 50e-6, off             # 3 um in time, 14 um on the second point; 0.78 mm with the twists again


def test_the_last_tracking_command_holds_where_the_reference_ends(arm):
    """The tracking reference stops at its end point at full speed, and the step after it (done) holds. The last
    tracking command's later points hold the pose its first point reaches (the reference's end) instead of going on
    with the motion: when the done step's answer comes after its tick, the arm stays at the end point. Before, it
    followed the last command's second point a tick of the reference past the end (35.6 mm on the ellipse at 20 ms,
    a two-process run's bag) and stayed there. Commands earlier on move all their points."""
    dt = 0.02
    cfg = ControllerConfig(mode="tracking", dt=dt)
    ctrl = ArmController(arm, get_trajectory("ellipse"), cfg)
    comp, sim = LatencyCompensator(ctrl, latency=0, horizon=5), ArmSimulator(arm, dt, limits=cfg.limits)
    moved = 0
    while True:
        t = sim.t
        cmd = comp.step(t, sim.G_T[-1], sim.local_T)
        last = ctrl.phase == "tracking" and t - ctrl.t_track0 >= cfg.duration - dt - 1e-9
        if ctrl.phase == "tracking" and t - ctrl.t_track0 < cfg.duration - 5 * dt - 1e-9:
            moved += bool(np.abs(cmd.setpoints[4] - cmd.setpoints[3]).max() > 1e-6)
        sim.command(cmd.stamps, cmd.setpoints, cmd.rates)
        sim.step_command()
        if last:
            break
    assert moved > 100                           # the tracking commands' last points move
    assert all(np.array_equal(cmd.setpoints[h], cmd.setpoints[0]) for h in range(1, 5))
    end = get_trajectory("ellipse").position(1.0)
    at_end = float(np.linalg.norm(sim.G_T[-1][:3, 3] - end))
    sim.step_command()                           # the done step's answer after its tick: on the second point
    assert float(np.linalg.norm(sim.G_T[-1][:3, 3] - end)) <= at_end + 1e-9 <= 50e-6


def test_a_late_first_tracking_command_starts_tracking_when_the_arm_leaves(arm):
    """The tracking reference leaves its start point at full speed. When the first tracking step's command comes
    after its tick (real time), that tick runs on the regulation's last point, at rest, and the tip would be a tick
    of the reference behind (35.5 mm on the ellipse at 20 ms, a two-process run's bag), caught up by the loop's gain.
    A tip still at the start point while the reference has left it starts tracking again at that step
    (ArmController._reference, START_WAIT): the arm then follows the reference as lock-step does, a tick later. In
    lock-step the tip leaves with the reference and nothing changes (test_graph.py: lock-step equals the ROS-free
    loop; test_control.py: the tracking phase lasts T)."""
    dt = 0.02
    cfg = ControllerConfig(mode="tracking", dt=dt)
    ctrl = ArmController(arm, get_trajectory("ellipse"), cfg)
    comp, sim = LatencyCompensator(ctrl, latency=0, horizon=5), ArmSimulator(arm, dt, limits=cfg.limits)
    while True:
        cmd = comp.step(sim.t, sim.G_T[-1], sim.local_T)
        if ctrl.phase == "tracking":
            break                                  # the first tracking step: its command comes after the tick
        sim.command(cmd.stamps, cmd.setpoints, cmd.rates)
        sim.step_command()
    t_start = ctrl.t_track0
    sim.step_command()                             # on the regulation's second point
    sim.command(cmd.stamps, cmd.setpoints, cmd.rates)
    errors = []
    for _ in range(10):
        cmd = comp.step(sim.t, sim.G_T[-1], sim.local_T)
        errors.append(float(np.linalg.norm(cmd.output.tip_error)))
        sim.command(cmd.stamps, cmd.setpoints, cmd.rates)
        sim.step_command()
    assert ctrl.t_track0 == pytest.approx(t_start + dt)          # tracking started a tick later
    assert max(errors) <= 50e-6, errors                         # 35.5 mm without the restart


def _first_tracking_command_late(arm, start_margin, late=1, dt=0.01, steps=20, early=False):
    """The loop one tick late (latency 1: the command computed at state k acts from k + 1, delivered during tick
    k), except the first tracking step's command, which comes ``late`` ticks after the tick it was computed for
    (``early``: every command comes before tick k instead, a tick before it acts, and is followed early). Returns
    the recorded error of every state after it, |tip(t_a) - target reported for t_a|, m, as the run record pairs
    them, and the controller."""
    cfg = ControllerConfig(mode="tracking", dt=dt)
    ctrl = ArmController(arm, get_trajectory("ellipse"), cfg)
    comp = LatencyCompensator(ctrl, latency=1, horizon=10, start_margin=start_margin)
    sim = ArmSimulator(arm, dt, limits=cfg.limits)
    targets, errors, held, first = {}, [], [], None
    while first is None or len(errors) < steps:
        cmd = comp.step(sim.t, sim.G_T[-1], sim.local_T)
        tick = int(round(cmd.t_act / dt))
        targets[tick] = np.array(cmd.output.target, dtype=float)
        if early:
            sim.command(cmd.stamps, cmd.setpoints, cmd.rates)
            first = cmd if first is None and ctrl.phase == "tracking" else first
        sim.step_command()
        now = int(round(sim.t / dt))
        if first is not None and now in targets:
            errors.append(float(np.linalg.norm(sim.G_T[-1, :3, 3] - targets[now])))
        due = [c for c, at in held if at <= now]
        held = [(c, at) for c, at in held if at > now]
        for c in due:                                         # after the tick it was computed for
            sim.command(c.stamps, c.setpoints, c.rates)
        if early:
            continue
        if first is None and ctrl.phase == "tracking":
            first = cmd
            held.append((cmd, now + late - 1))
        elif held:
            held.append((cmd, held[-1][1]))                   # behind the late one (a stalled process)
        else:
            sim.command(cmd.stamps, cmd.setpoints, cmd.rates)
    return errors, ctrl


@pytest.mark.parametrize("late", [1, 3])
def test_the_command_that_starts_tracking_is_put_off_in_real_time(arm, late):
    """The tracking reference leaves its start point at full speed, and the commands before it regulate at rest.
    With latency, the controller steps on the arm predicted from its own commands, and a first tracking command
    that came a tick late left the tip a tick of the reference behind for a state: 17.8 mm on the ellipse at
    10 ms (one-process real-time runs, their tip.csv and bag), ~0.9 mm of a run's rms by itself. With
    ``start_margin`` M (the controller node's ``tracking_start_margin``, 3, in real time) that step's command acts
    M ticks later: the ticks between run on the regulation's points, where the reference still is, and a first
    command up to M ticks late costs nothing."""
    missed, _ = _first_tracking_command_late(arm, start_margin=0, late=late)
    assert max(missed) > 10e-3, missed                    # the miss this guards against (17.8 mm)
    errors, ctrl = _first_tracking_command_late(arm, start_margin=3, late=late)
    assert max(errors) <= 50e-6, errors
    assert ctrl.phase == "tracking"


def test_commands_that_come_a_tick_before_they_act_are_followed_as_on_time(arm):
    """Every command a tick early (the latency estimate a tick too high): each waits while the one before it runs
    (PositionActuators, test_actuator.py), and the loop tracks as with commands on time, start of tracking
    included. Met early along their feed-forward instead, they missed by 17.6 mm at the start of tracking (the
    motion run back from a tip at rest) and by up to 2.96 mm further on."""
    for margin in (0, 3):
        errors, _ = _first_tracking_command_late(arm, start_margin=margin, early=True, steps=60)
        assert max(errors) <= 20e-6, (margin, max(errors))


@pytest.mark.parametrize("forward", [False, True])
def test_a_prediction_and_a_later_one_from_one_measurement(arm, forward):
    """StatePredictor.predict with ``then``: the arm at t_a and at a later t_b from one reconciliation of the
    measurement, each equal to a prediction asked for that time alone (the pose of the last command in flight,
    and forward kinematics tick by tick)."""
    dt = 0.01
    cfg = ControllerConfig(mode="tracking", dt=dt)
    ctrl = ArmController(arm, get_trajectory("ellipse"), cfg)
    legs_after = (lambda tick, legs, setpoints, rates: setpoints) if forward else None   # FK of the legs
    comp = LatencyCompensator(ctrl, latency=1, horizon=4, legs_after=legs_after)
    sim = ArmSimulator(arm, dt, limits=cfg.limits)
    for _ in range(30):
        cmd = comp.step(sim.t, sim.G_T[-1], sim.local_T)
        sim.command(cmd.stamps, cmd.setpoints, cmd.rates)
        sim.step_command()
    pred = comp.predictor
    t_k = sim.t
    saved, base = dict(pred.sent), pred._base
    alone_a = pred.predict(t_k, sim.local_T, sim.G_T[-1], t_k + dt)
    pred.sent, pred._base = dict(saved), base
    alone_b = pred.predict(t_k, sim.local_T, sim.G_T[-1], t_k + 3 * dt)
    pred.sent, pred._base = dict(saved), base
    both = pred.predict(t_k, sim.local_T, sim.G_T[-1], t_k + dt, then=t_k + 3 * dt)
    assert alone_b.in_flight > alone_a.in_flight > 0
    for one, two in zip((alone_a, alone_b), both):
        assert one.tick == two.tick and one.in_flight == two.in_flight
        np.testing.assert_array_equal(one.local_T, two.local_T)
        np.testing.assert_array_equal(one.G_T_tip, two.G_T_tip)
    with pytest.raises(ValueError, match="t_a <= then"):
        pred.predict(t_k, sim.local_T, sim.G_T[-1], t_k + dt, then=t_k)


def test_a_wait_longer_than_the_command_holds_and_the_motion_comes_with_its_end(arm):
    """start_margin at least H: the steps more than H - 1 ticks before the reference starts hold for all their
    points (a command never carries motion for a tick the reference has not reached), the later ones carry it."""
    dt, H, margin = 0.01, 4, 6
    cfg = ControllerConfig(mode="tracking", dt=dt)
    ctrl = ArmController(arm, get_trajectory("ellipse"), cfg)
    comp = LatencyCompensator(ctrl, latency=1, horizon=H, start_margin=margin)
    sim = ArmSimulator(arm, dt, limits=cfg.limits)
    waits, errors = [], []
    while len(errors) < 20:
        cmd = comp.step(sim.t, sim.G_T[-1], sim.local_T)
        if ctrl.phase == "tracking":
            a = int(round(cmd.t_act / dt))
            start = int(round(ctrl.t_track0 / dt))
            if a < start:
                moved = np.abs(cmd.setpoints - cmd.setpoints[0]).max(axis=(1, 2))
                waits.append((start - a, moved))
            else:
                errors.append(float(np.linalg.norm(cmd.output.tip_error)))
        sim.command(cmd.stamps, cmd.setpoints, cmd.rates)
        sim.step_command()
    assert [w for w, _ in waits] == list(range(margin, 0, -1))
    for w, moved in waits:
        assert np.all(moved[:min(w, H)] == 0.0), (w, moved)           # the points of the wait hold
        assert w >= H or moved[w] > 1e-4, (w, moved)                  # then the motion
    assert max(errors) <= 50e-6, errors


def test_act_ticks_round_down_and_never_go_back():
    """ActTicks: t_a = t_k + d dt with d the whole ticks to the arm's time now plus a tenth of a tick; an estimate
    that steps back (a newer /clock) acts from the last command's tick, which the simulator takes as that command
    again, where a command stamped before it was refused as from the past with a warning."""
    dt = 10_000_000
    ticks = ActTicks(dt)
    assert ticks.act_ns(50 * dt, 50 * dt) == (50 * dt, 0)                 # lock-step-like: no latency
    assert ticks.act_ns(51 * dt, 53 * dt + dt // 2) == (53 * dt, 2)       # 2.5 ticks on: rounded down
    assert ticks.act_ns(52 * dt, 54 * dt - dt // 20) == (54 * dt, 2)      # within a tenth of a tick: the next one
    assert ticks.act_ns(53 * dt, 53 * dt) == (54 * dt, 0)                 # the estimate stepped back: not before 54
    ticks.reset()                                                          # a simulator that restarted
    assert ticks.act_ns(0, 0) == (0, 0)
