"""The position actuator model (octo_ros.sim.actuator), ROS-free.

Commands are built as the controller builds them: set-points L* = IK(pose (+) xi dt) and feed-forward
v = (L* - Q) / dt, on the ``paper`` preset, where segment 6 sits on the fold and segment 7 is commanded down
to just above it, so that a leg moved past its set-point leaves the reachable set.
"""
import numpy as np
import pytest

from octo_ros.control import ArmController, ControllerConfig, LegLimits, apply_twists
from octo_ros.kinematics import ArmModel, UnreachableLegsError
from octo_ros.sim import ArmSimulator, run
from octo_ros.sim.actuator import PositionActuators, clamp_lengths
from octo_ros.trajectories import get_trajectory

DT = 0.01


@pytest.fixture(scope="module")
def arm():
    return ArmModel.from_preset("paper", segments=10)


def _fold_command(arm, local_T, seed=0):
    """Twists near the fold: segment 7 down to 2 mm above the fold height, segment 6 (on the fold) up and
    down a little, small random twists elsewhere. Returns (set-points (N, 6), rates (N, 6), poses)."""
    rng = np.random.default_rng(seed)
    xi = rng.normal(0.0, 0.02, (arm.N, 6))
    h, hstar = arm.heights(local_T), arm.fold_height()
    xi[6] = 0.0
    xi[6, 2] = -(h[6] - hstar[6] - 0.002) / DT
    xi[5, :3] = (0.0, 0.0, 0.05)
    poses = apply_twists(local_T, xi, DT)
    L = arm.leg_lengths(poses)
    return L, (L - arm.leg_lengths(local_T)) / DT, poses


def _check_between(before, after, L, tol=1e-12):
    """Every leg ended between where it was and its set-point."""
    lo, hi = np.minimum(before, L) - tol, np.maximum(before, L) + tol
    assert np.all((after >= lo) & (after <= hi))


def test_bare_rates_applied_twice_leave_the_reachable_set(arm):
    """The problem the actuator model solves: a rate re-applied for a second interval drives segment 7
    below the fold's leg length."""
    sim = ArmSimulator(arm, DT)
    L, v, _ = _fold_command(arm, sim.local_T)
    sim.step(v)
    with pytest.raises(UnreachableLegsError) as exc:
        sim.step(v)
    assert 7 in exc.value.segments


@pytest.mark.parametrize("mode", ["servo", "feedforward"])
@pytest.mark.parametrize("case", ["on_time_twice", "repeated", "late", "early", "never"])
def test_a_command_never_moves_a_leg_past_its_setpoint(arm, mode, case):
    sim = ArmSimulator(arm, DT, actuator_mode=mode)
    home = sim.legs.copy()
    L, v, _ = _fold_command(arm, sim.local_T)
    if case == "on_time_twice":
        sim.command(DT, L, v)
    elif case == "repeated":
        sim.command(DT, L, v)
        sim.command(DT, L, v)
    elif case == "early":
        sim.command(3 * DT, L, v)
    if case == "late":
        sim.step_command()          # nothing yet: held
        assert np.array_equal(sim.legs, home)
        sim.command(DT, L, v)       # for t = dt, applied over [dt, 2 dt)
    for _ in range(6):
        before = sim.legs.copy()
        rep = sim.step_command()    # raises if the legs left the reachable set
        if case == "never":
            assert rep.held.all() and np.array_equal(sim.legs, home)
        else:
            _check_between(before, sim.legs, L)
            assert not rep.held.any()
    if case != "never":
        assert np.allclose(sim.legs, L, atol=1e-12, rtol=0)   # on the set-point, held there
        assert np.allclose(arm.leg_lengths(sim.local_T), L, atol=1e-9, rtol=0)   # a pose has these legs


def test_early_setpoint_is_approached_along_the_feed_forward(arm):
    """A point for t + 3 dt with the feed-forward that reaches it then: one third of the way per step."""
    act = PositionActuators(arm.N, DT)
    Q = arm.home_legs()
    L = Q + 0.003
    act.command(3 * DT, L, (L - Q) / (3 * DT))
    legs = Q
    for k in range(3):
        legs, rep = act.advance(k * DT, legs)
        assert np.allclose(legs, Q + 0.001 * (k + 1), atol=1e-12, rtol=0)
        assert not rep.stale.any()
    legs, _ = act.advance(3 * DT, legs)
    assert np.allclose(legs, L, atol=1e-12, rtol=0)


def test_a_command_that_acts_later_waits_while_the_one_before_runs(arm):
    """A command whose first point is for a later step than this one (it acts from its stamp, t*_1 - dt) waits:
    the step follows the command before it while that one has a point for it, as ros2_control's joint trajectory
    controller runs a trajectory stamped in the future from its stamp on. Before, the new command's first point
    was met early along its feed-forward, leg by leg, which mixes two poses where legs slow down or turn: the
    loop with every command a tick early missed by up to 3 mm at the tip, and by 17.6 mm at the start of
    tracking, where the feed-forward is the motion and the arm is at rest (test_latency.py)."""
    act = PositionActuators(arm.N, DT)
    Q = arm.home_legs()
    old = np.stack([Q + 0.001 * (h + 1) for h in range(4)])
    act.command(DT * np.arange(1, 5), old, np.full((4,) + Q.shape, 0.1))
    legs, _ = act.advance(0.0, Q)                                   # the old command's first point
    new = np.stack([Q - 0.001 * (h + 1) for h in range(3)])         # acts from 3 dt: points for 4, 5, 6 dt
    act.command(DT * np.arange(4, 7), new, np.full((3,) + Q.shape, -0.1))
    for k in (1, 2):
        legs, rep = act.advance(k * DT, legs)
        assert np.allclose(legs, old[k], atol=1e-12, rtol=0)       # the old command runs until the new acts
        assert not rep.stale.any()
    for k in range(3):
        legs, _ = act.advance((3 + k) * DT, legs)
        assert np.allclose(legs, new[k], atol=1e-12, rtol=0)
    # with nothing of the command before it left for the step, an early point is met along its feed-forward
    act = PositionActuators(arm.N, DT)
    act.command(DT, old[0], np.full(Q.shape, 0.1))
    legs, _ = act.advance(0.0, Q)
    act.command(4 * DT, Q + 0.004, np.full(Q.shape, 0.1))
    legs, _ = act.advance(DT, legs)
    assert np.allclose(legs, Q + 0.002, atol=1e-12, rtol=0)        # L* - v (t* - t - dt) = 4 mm - 2 mm


def test_v_max_bounds_every_leg_and_keeps_the_segment_on_its_chord(arm):
    limits = LegLimits(v_max=0.05)
    act = PositionActuators(arm.N, DT, limits)
    Q = arm.home_legs()
    L = Q + np.linspace(0.0, 0.004, 6)[None, :] * np.arange(1, arm.N + 1)[:, None] / arm.N
    act.command(DT, L, (L - Q) / DT)
    legs = Q
    for k in range(12):
        nxt, rep = act.advance(k * DT, legs)
        assert np.all(np.abs(nxt - legs) <= limits.v_max * DT * (1 + 1e-9))
        moved = nxt - legs
        # each slowed segment moves by one fraction of its remaining step: on the chord to L*
        frac = moved[:, -1] / np.where(L[:, -1] - legs[:, -1] != 0, L[:, -1] - legs[:, -1], 1.0)
        ok = np.abs(L[:, -1] - legs[:, -1]) > 0
        assert np.allclose(moved[ok], frac[ok, None] * (L - legs)[ok], atol=1e-15)
        if k == 0:
            assert rep.speed_clamped[-1].any() and not rep.speed_clamped[0].any()
        legs = nxt
    assert np.allclose(legs, L, atol=1e-12, rtol=0)


def test_stale_command_goes_to_its_setpoint_and_holds_it(arm):
    """Feed-forward mode: a leg behind its set-point with no feed-forward left waits while the point is
    fresh, then, past max_command_age, goes to it within v_max and holds it (reported stale)."""
    act = PositionActuators(arm.N, DT, LegLimits(), max_command_age=0.02, mode="feedforward")
    Q = arm.home_legs()
    L = Q + 0.001
    act.command(DT, L, np.zeros_like(L))
    legs = Q
    stale = []
    for k in range(5):
        legs, rep = act.advance(k * DT, legs)
        stale.append(bool(rep.stale.all()))
        if k < 3:
            assert np.array_equal(legs, Q)
    assert stale == [False, False, False, True, True]
    assert np.array_equal(legs, L)
    # servo mode: a fresh on-time point is reached at once
    act = PositionActuators(arm.N, DT, LegLimits(), max_command_age=0.02)
    act.command(DT, L, np.zeros_like(L))
    legs, rep = act.advance(0.0, Q)
    assert np.array_equal(legs, L) and not rep.stale.any()


def test_older_command_is_ignored_and_hold_holds(arm):
    act = PositionActuators(arm.N, DT)
    Q = arm.home_legs()
    act.command(2 * DT, Q + 0.002, np.full_like(Q, 0.1))
    taken = act.command(DT, Q - 0.002, np.full_like(Q, -0.2))
    assert not taken.any()
    hold = np.zeros(arm.N, bool)
    hold[3] = True
    legs, rep = act.advance(0.0, Q, hold=hold)
    assert np.array_equal(legs[3], Q[3]) and rep.held[3] and not rep.held[2]
    assert np.allclose(legs[2], Q[2] + 0.001, atol=1e-12)


def test_horizon_covers_a_lost_command(arm):
    """A command of three points: the actuators follow them one per step, then hold the last."""
    act = PositionActuators(arm.N, DT)
    Q = arm.home_legs()
    pts = np.stack([Q + 0.001 * (h + 1) for h in range(3)])
    act.command(DT * np.arange(1, 4), pts, np.full((3,) + Q.shape, 0.1))
    legs = Q
    for k in range(5):
        legs, _ = act.advance(k * DT, legs)
        assert np.allclose(legs, pts[min(k, 2)], atol=1e-12)
    # a shorter command later replaces it (the store keeps its size)
    act.command(6 * DT, Q, np.zeros_like(Q))
    legs, _ = act.advance(5 * DT, legs)
    assert np.allclose(legs, Q, atol=1e-12)


def test_length_limits(arm):
    limits = LegLimits(l_min=0.2, l_max=0.3)
    legs = np.array([[0.19, 0.21, 0.25, 0.29, 0.31, 0.25]])
    nxt, clamped = clamp_lengths(legs, legs + np.array([[-0.01, -0.02, 0.0, 0.02, 0.01, 0.0]]), limits)
    assert np.allclose(nxt, [[0.19, 0.2, 0.25, 0.3, 0.31, 0.25]])
    assert clamped.tolist() == [[True, True, False, True, True, False]]


@pytest.mark.parametrize("mode", ["tracking", "switching"])
def test_lock_step_through_the_actuators_equals_bare_rates(arm, mode):
    """octo_ros.sim.run commands set-points through the actuators; the old loop integrated the rates."""
    def controller():
        return ArmController(arm, get_trajectory("ellipse"), ControllerConfig(mode=mode, dt=0.005))

    res = run(arm, controller(), time_limit=1.0)
    ctrl = controller()
    sim = ArmSimulator(arm, 0.005, limits=ctrl.config.limits)
    tips = []
    while True:
        out = ctrl.step(sim.t, sim.G_T[-1], sim.local_T)
        tips.append(sim.G_T[-1, :3, 3].copy())
        if out.done or out.stopped or sim.t >= 1.0 - 1e-12:
            break
        assert np.allclose(out.leg_setpoints, arm.leg_lengths(sim.local_T) + out.leg_rates * 0.005, atol=1e-13)
        sim.step(out.leg_rates)
    assert len(tips) == len(res.tip)
    assert np.max(np.linalg.norm(np.asarray(tips) - res.tip, axis=1)) <= 1e-9


# --------------------------------------------------------------------------- legs with no pose (real time)

def test_legs_with_no_pose_raise_or_stop_short_along_the_chord():
    """A goal no pose of segment 2 has (one leg three times its length): "raise" refuses the step and keeps
    the state; "shorten" moves that segment's legs along the straight line toward the goal as far as poses
    go, reports it blocked, and moves the other segments as commanded."""
    arm = ArmModel.from_preset("paper", segments=3)
    dt = 0.01
    sim = ArmSimulator(arm, dt)
    Q = sim.legs.copy()
    T = arm.home_local_T()
    T[:, 2, 3] *= 1.01                               # every segment 1 % taller: reachable goals
    goal = arm.leg_lengths(T)
    goal[1, 0] = 3.0 * Q[1, 0]                       # segment 2: no pose has this leg
    sim.command(dt, goal, (goal - Q) / dt)
    with pytest.raises(UnreachableLegsError):
        sim.step_command()
    assert sim.k == 0 and np.array_equal(sim.legs, Q)
    rep = sim.step_command(blocked="shorten")
    assert rep.blocked.tolist() == [False, True, False]
    assert sim.k == 1
    np.testing.assert_allclose(sim.legs[[0, 2]], goal[[0, 2]], atol=1e-12)
    np.testing.assert_allclose(sim.local_T[[0, 2]], T[[0, 2]], atol=1e-10)
    f = (sim.legs[1] - Q[1]) / (goal[1] - Q[1])      # one fraction of the chord for all six legs
    assert 0.0 <= f[0] < 1.0 and np.allclose(f, f[0])
    np.testing.assert_allclose(arm.leg_lengths(sim.local_T), sim.legs, atol=1e-9)   # the legs have that pose


def test_a_segment_blocked_at_the_same_goal_again_stays_where_it_stopped_without_a_solve(monkeypatch):
    """Real time: the segment the structure stopped short heads for the same goal at the next tick (no new
    command): it stays where it stopped, reported blocked, and is not solved again (only the others are, from
    where they are); a new goal with a pose moves it on."""
    arm = ArmModel.from_preset("paper", segments=3)
    dt = 0.01
    sim = ArmSimulator(arm, dt)
    Q = sim.legs.copy()
    T = arm.home_local_T()
    T[:, 2, 3] *= 1.01
    goal = arm.leg_lengths(T)
    goal[1, 0] = 3.0 * Q[1, 0]                       # segment 2: no pose has this leg
    sim.command(dt, goal, (goal - Q) / dt)
    assert sim.step_command(blocked="shorten").blocked.tolist() == [False, True, False]
    stopped_legs, stopped_T = sim.legs[1].copy(), sim.local_T[1].copy()
    solved = []
    real = ArmModel.forward_local

    def counted(model, legs, *args, **kwargs):
        solved.append(np.asarray(legs).copy())
        return real(model, legs, *args, **kwargs)

    monkeypatch.setattr(ArmModel, "forward_local", counted)
    rep = sim.step_command(blocked="shorten")        # the command is stale now: the same set-points again
    assert rep.blocked.tolist() == [False, True, False]
    assert np.array_equal(sim.legs[1], stopped_legs) and np.array_equal(sim.local_T[1], stopped_T)
    assert len(solved) == 1 and np.array_equal(solved[0][1], stopped_legs)   # one solve, it from where it is
    T2 = sim.local_T.copy()
    T2[1, 0, 3] += 1e-4                               # a reachable goal for segment 2
    goal2 = arm.leg_lengths(T2)
    sim.command(3 * dt, goal2, np.zeros_like(goal2))
    rep = sim.step_command(blocked="shorten")
    assert not rep.blocked.any()
    np.testing.assert_allclose(sim.legs, goal2, atol=1e-12)


def test_shorten_equals_raise_when_every_goal_has_a_pose():
    arm = ArmModel.from_preset("paper", segments=4)
    a, b = ArmSimulator(arm, 0.01), ArmSimulator(arm, 0.01)
    T = arm.home_local_T()
    for k in range(1, 6):
        T[:, 0, 3] += 2e-4 * np.arange(1, 5)
        goal = arm.leg_lengths(T)
        for s in (a, b):
            s.command(k * 0.01, goal, np.zeros_like(goal))
        a.step_command()
        rep = b.step_command(blocked="shorten")
        assert not rep.blocked.any()
        np.testing.assert_array_equal(a.local_T, b.local_T)


@pytest.mark.parametrize("name", ["line", "ellipse", "sinusoid", "reach", "fetch"])
def test_the_real_time_step_keeps_the_poses_lock_step_finds(name):
    """Given the same commands, the real-time step ("shorten": lock-step's warm starts, quick) gives lock-step's
    poses, to 1e-9 m, at every step of the five trajectories from the paper home at dt = 20 ms, approach included
    (at the first step of fetch the extrapolated motion misleads Newton for segment 6 and both take the last poses),
    and no segment is blocked."""
    arm = ArmModel.from_preset("paper", segments=20)
    dt = 0.02
    ctrl = ArmController(arm, get_trajectory(name), ControllerConfig(mode="tracking", dt=dt, duration=5.0))
    lock, quick = ArmSimulator(arm, dt, limits=ctrl.config.limits), ArmSimulator(arm, dt, limits=ctrl.config.limits)
    for _ in range(400):
        out = ctrl.step(lock.t, lock.G_T[-1], lock.local_T)
        if out.done or out.stopped:
            break
        for s in (lock, quick):
            s.command(s.t + dt, out.leg_setpoints, out.leg_rates)
        lock.step_command()
        rep = quick.step_command(blocked="shorten")
        assert not rep.blocked.any()
        assert np.abs(quick.local_T - lock.local_T).max() < 1e-9
        assert np.array_equal(quick.legs, lock.legs)
    assert out.done


def test_a_late_command_runs_late_on_its_set_points_within_v_max(arm):
    """A three-point command that comes two ticks late: its point for now is two ticks of motion away at v_max,
    so the segment takes the latest earlier point within one tick's reach (a set-point, a pose), then the next;
    where even the first point is out of reach the chord clamp takes over as before."""
    limits = LegLimits(v_max=0.1)
    act = PositionActuators(arm.N, DT, limits)
    Q = arm.home_legs()
    step = 0.1 * DT                                    # one tick of motion at v_max
    pts = np.stack([Q + step * (h + 1) for h in range(3)])
    act.command(DT * np.arange(1, 4), pts, np.full((3,) + Q.shape, 0.1))
    legs, rep = act.advance(2 * DT, Q)                 # the step [2 dt, 3 dt): its point is the third
    assert np.array_equal(legs, pts[0]) and not rep.speed_clamped.any()     # the first instead, exactly
    legs, rep = act.advance(3 * DT, legs)             # every stamp in the past: the last point, one tick away
    assert np.allclose(legs, pts[1], atol=1e-15) and not rep.speed_clamped.any()
    legs, _ = act.advance(4 * DT, legs)
    assert np.allclose(legs, pts[2], atol=1e-15)
    # a command whose every point is farther than a tick: along the chord toward its point, at v_max
    far = np.stack([legs + 3 * step * (h + 1) for h in range(3)])
    act.command(DT * np.arange(6, 9), far, np.zeros_like(far))
    nxt, rep = act.advance(7 * DT, legs)
    assert rep.speed_clamped.all()
    assert np.all(np.abs(nxt - legs) <= step * (1 + 1e-9))


def test_the_real_time_jump_search_runs_only_where_the_last_pose_disagrees(monkeypatch):
    """A motion that changes (a late command, a segment started again) sets off the jump test of ArmSimulator.
    _nearest on every segment: lock-step searches them all (ten warm starts each, in full); the real-time step
    (quick) first solves them from their last poses and searches only the one that landed elsewhere, here
    segment 4 put on its mirror across the fold (the same legs). Both keep the poses the legs came from."""
    import octo_ros.sim.simulator as simulator
    from octo_ros.kinematics.forward import QUICK_SOLVE

    arm = ArmModel.from_preset("paper", segments=10)
    sim = ArmSimulator(arm, DT)
    xi, turn = np.zeros((arm.N, 6)), np.zeros((arm.N, 6))
    xi[:, 2], xi[:, 3] = 0.05, 0.05            # up, turning about x
    turn[:, 2], turn[:, 4] = -0.3, 0.3         # then down, turning about y
    for _ in range(2):
        T = apply_twists(sim.local_T, xi, DT)
        sim._store(arm.leg_lengths(T), T)
    predicted = sim.history.guess()
    T_new = apply_twists(sim.local_T, turn, DT)
    legs = arm.leg_lengths(T_new)
    solved = arm.forward_local(legs, guess=predicted)
    assert np.abs(solved - T_new).max() <= 1e-10
    j = 3
    G = solved[j].copy()
    G[2, 3] = 2 * arm.fold_height()[j] - G[2, 3]
    G[:2, 3] *= 0.5
    mirror = arm.subset(j).forward_local(legs[j][None], guess=G[None])[0]
    assert abs(mirror[2, 3] - solved[j][2, 3]) > 0.1                      # another pose with the same legs
    jumped = solved.copy()
    jumped[j] = mirror
    searched = []
    starts = simulator._warm_starts
    monkeypatch.setattr(simulator, "_warm_starts", lambda model, *a: (searched.append(list(model.index)),
                                                                     starts(model, *a))[1])
    quick = QUICK_SOLVE
    for poses, lock_step, real_time in [(solved, list(range(1, 11)), None), (jumped, list(range(1, 11)), [4])]:
        for opts, expected in [(None, lock_step), (quick, real_time)]:
            searched.clear()
            kept = sim._nearest(legs, poses, predicted, quick=opts)
            assert np.abs(kept - T_new).max() <= 1e-10
            assert searched == ([] if expected is None else [expected])


def test_a_segment_blocked_again_at_a_new_goal_with_no_pose_stays_and_walks_the_chord_now_and_then(monkeypatch):
    """Real time: a segment the structure stopped short gets a new goal that has no pose either (a command computed
    for where the arm was meant to be): it stays where it stopped, reported blocked, with one quick solve and no
    walk along the chord, but for every RECHORD-th step blocked in a row, where it walks the chord as at first; the
    other segments move as commanded throughout."""
    arm = ArmModel.from_preset("paper", segments=3)
    dt = 0.01
    sim = ArmSimulator(arm, dt)
    Q = sim.legs.copy()
    T = arm.home_local_T()
    walks = []
    chord = ArmSimulator._along_chord
    monkeypatch.setattr(ArmSimulator, "_along_chord", lambda self, *a: (walks.append(self.k), chord(self, *a))[1])
    for k in range(1, 10):
        T[:, 2, 3] *= 1.001                           # the others: reachable goals, a new one every step
        goal = arm.leg_lengths(T)
        goal[1, 0] = (3.0 + 0.01 * k) * Q[1, 0]       # segment 2: a new goal, no pose has it
        sim.command(k * dt, goal, np.zeros_like(goal))
        before = sim.legs[1].copy()
        rep = sim.step_command(blocked="shorten")
        assert rep.blocked.tolist() == [False, True, False]
        np.testing.assert_allclose(sim.legs[[0, 2]], goal[[0, 2]], atol=1e-12)
        if sim.k - 1 not in walks:
            assert np.array_equal(sim.legs[1], before)
    assert walks == [0, 4, 8]                          # the first blocked step, then every RECHORD = 4th
    np.testing.assert_allclose(arm.leg_lengths(sim.local_T), sim.legs, atol=1e-9)
