"""A segment's own forward kinematics (octo_ros.sim.proprioception) against the simulator's, without ROS."""
import numpy as np
import pytest

import octo_ros.sim.proprioception as proprioception
from octo_ros.control import ArmController, ControllerConfig
from octo_ros.kinematics import ArmModel, exp_so3
from octo_ros.kinematics.forward import UnreachableLegsError
from octo_ros.sim import ArmSimulator
from octo_ros.sim.proprioception import Proprioception
from octo_ros.trajectories import get_trajectory


def test_segment_poses_equal_the_simulators_along_a_run():
    """Every segment, solving alone from its own legs and history, finds the simulator's pose at every step
    (through the fold crossings of the switching ellipse)."""
    arm = ArmModel.from_preset("paper", segments=6)
    cfg = ControllerConfig(mode="switching", dt=1e-2)
    ctrl = ArmController(arm, get_trajectory("ellipse"), cfg)
    sim = ArmSimulator(arm, cfg.dt, limits=cfg.limits)
    segs = [Proprioception(arm.subset(i)) for i in range(arm.N)]
    worst = 0.0
    for _ in range(150):
        for i, s in enumerate(segs):
            T = s.solve(sim.legs[i])
            s.push(T)
            worst = max(worst, float(np.abs(T - sim.local_T[i]).max()))
        out = ctrl.step(sim.t, sim.G_T[-1], sim.local_T)
        sim.step(out.leg_rates)
    assert worst < 1e-10


def test_first_solve_starts_at_home_and_reset_forgets():
    arm = ArmModel.from_preset("paper", segments=3)
    one = arm.subset(1)
    s = Proprioception(one)
    home = one.home_local_T()[0]
    np.testing.assert_array_equal(s.guess(), home)
    T = s.solve(one.home_legs()[0])
    np.testing.assert_allclose(T, home, atol=1e-12)
    s.push(T)
    s.push(T)
    s.reset()
    np.testing.assert_array_equal(s.guess(), home)


def test_inverse_of_the_forward_map():
    """solve(legs(T)) = T for a bent pose near the guess (FK inverts IK)."""
    arm = ArmModel.from_preset("paper", segments=2)
    one = arm.subset(0)
    T0 = one.home_local_T()[0]
    s = Proprioception(one)
    s.push(T0)
    T = T0.copy()
    T[:3, 3] += (0.004, -0.003, 0.002)
    c, sn = np.cos(0.03), np.sin(0.03)
    T[:3, :3] = np.array([[1, 0, 0], [0, c, -sn], [0, sn, c]])
    legs = one.leg_lengths(T[None])[0]
    np.testing.assert_allclose(s.solve(legs), T, atol=1e-11)


def test_bad_and_unreachable_legs_raise_the_solvers_errors():
    arm = ArmModel.from_preset("paper", segments=2)
    s = Proprioception(arm.subset(1))
    legs = arm.subset(1).home_legs()[0]
    with pytest.raises(ValueError, match="finite and > 0"):
        s.solve(np.where(np.arange(6) == 2, np.nan, legs))
    with pytest.raises(ValueError, match="finite and > 0"):
        s.solve(np.where(np.arange(6) == 0, -1.0, legs))
    wild = legs.copy()
    wild[0] *= 3.0                       # one leg three times the others: no pose of this segment has it
    with pytest.raises(UnreachableLegsError):
        s.solve(wild)


def test_one_segment_only():
    with pytest.raises(ValueError, match="one segment"):
        Proprioception(ArmModel.from_preset("paper", segments=2))


def test_a_segment_started_again_lands_on_the_side_of_the_fold_it_was_on(tmp_path):
    """The legs of a segment stretched to 1.2 h* also fit a squat pose (the fold): solved from home (squat for
    segment 1 of the paper arm) they give that squat pose; solved from the pose the segment kept before it was
    started again (PoseMemory, 10 % off) they give the right one."""
    from octo_ros.kinematics import ArmModel
    from octo_ros.sim.proprioception import PoseMemory, Proprioception

    m = ArmModel.from_preset("paper", 20).subset(0)
    h_star = float(m.fold_height()[0])
    T = m.home_local_T()[0]
    T[2, 3] = 1.2 * h_star
    legs = m.leg_lengths(T[None])[0]
    assert Proprioception(m).solve(legs)[2, 3] < h_star                  # from home: the other side
    memory = PoseMemory(tmp_path / "segment_01_pose.json", h_star, period=1.0)
    kept = T.copy()
    kept[2, 3] = 1.32 * h_star
    assert memory.update(2.0, kept)                                      # the first: written
    assert not memory.update(2.5, kept)                                  # same side, within the period
    squat = kept.copy()
    squat[2, 3] = 0.9 * h_star
    assert memory.update(2.6, squat) and memory.update(2.7, kept)        # a change of side: at once
    assert memory.update(3.8, kept)                                      # the period
    p = Proprioception(m)
    p.start_from(PoseMemory(memory.path, h_star).load())
    np.testing.assert_allclose(p.solve(legs), T, atol=1e-9)
    (tmp_path / "segment_01_pose.json").write_text("{")
    assert PoseMemory(memory.path, h_star).load() is None               # unreadable: start from home


def test_a_solve_the_extrapolated_motion_misleads_walks_the_chord_from_the_last_legs():
    """Real time can give a segment a jerky history (late commands, legs stopped short near the fold): the
    extrapolated guess then leads Newton and least squares astray, where the simulator (which walks the chord of
    the legs, ArmSimulator._along_chord) found the pose. The segment walks the same chord from its last legs and
    finds the pose the new legs came from. Every trial of a seeded set whose extrapolated guess fails is
    recovered to 1e-9, and there are such trials."""
    m = ArmModel.from_preset("paper", 20).subset(4)
    home = m.home_local_T()[0]
    rng = np.random.default_rng(4)
    misled = 0
    for _ in range(20):
        T = home.copy()
        T[:3, :3] = exp_so3(rng.normal(scale=0.15, size=3)) @ home[:3, :3]
        T[:3, 3] = home[:3, 3] * rng.uniform(0.3, 1.5) + rng.normal(scale=0.01, size=3)
        T_next = T.copy()
        T_next[:3, :3] = exp_so3(rng.normal(scale=0.05, size=3)) @ T[:3, :3]
        T_next[:3, 3] = T[:3, 3] + rng.normal(scale=0.01, size=3)
        wild = T.copy()
        wild[:3, :3] = exp_so3(rng.normal(scale=0.6, size=3)) @ T[:3, :3]
        wild[:3, 3] = T[:3, 3] * rng.uniform(0.2, 3)
        legs, legs_next = m.leg_lengths(T[None])[0], m.leg_lengths(T_next[None])[0]
        p = Proprioception(m)
        p.push(wild)
        p.push(wild)
        p.push(T, legs)                  # the history extrapolates far from T
        try:
            m.forward_local(legs_next[None], guess=p.guess()[None])
            continue
        except UnreachableLegsError:
            misled += 1
        got = p.solve(legs_next)
        assert np.abs(got - T_next).max() <= 1e-9
    assert misled >= 1


@pytest.mark.parametrize("realtime", [False, True])
def test_states_that_come_ticks_apart_are_solved_on_the_fast_path(monkeypatch, realtime):
    """In real time a segment's states can come 1 and 3 ticks apart (ticks the simulator stepped unpublished,
    states a busy node missed). With their stamps, each segment of the reach's approach from the paper home
    (N = 20, dt = 10 ms, 5 m/s) guesses over the gap the states came at: every state gets a pose with its legs,
    the simulator's on all but a handful (two poses with the same legs: at the fold, on a segment pressed
    flat), and Newton's fast path takes all but a few. Guessing one step on instead (no stamps) loses
    states for good (segment 1 found no pose for its legs, as a real-time graph's segment_01 did once; in real time
    its quick solves from the last pose find one) and lands others on poses far from the simulator's. The same in
    lock-step and in real time (``realtime``: the simulator's real-time solves)."""
    arm = ArmModel.from_preset("paper", segments=20)
    cfg = ControllerConfig(mode="tracking", dt=1e-2)
    ctrl = ArmController(arm, get_trajectory("reach"), cfg)
    sim = ArmSimulator(arm, cfg.dt, limits=cfg.limits)
    states = []
    for k in range(120):
        if k < 3 or k % 4 in (0, 1):
            states.append((k, sim.legs.copy(), sim.local_T.copy()))
        sim.step(ctrl.step(sim.t, sim.G_T[-1], sim.local_T).leg_rates)
    solve_fast = proprioception.solve_pose
    result = {}
    for stamped in (True, False):
        fast_failed = []

        def counted(*a, failed=fast_failed, **k):
            r = solve_fast(*a, **k)
            if r is None:
                failed.append(1)
            return r

        monkeypatch.setattr(proprioception, "solve_pose", counted)
        segs = [Proprioception(arm.subset(i), realtime=realtime) for i in range(arm.N)]
        lost, off, legs_err = 0, [], 0.0
        for k, legs, T_sim in states:
            for i, s in enumerate(segs):
                t = k if stamped else None
                try:
                    T = s.solve(legs[i], t)
                except UnreachableLegsError:
                    lost += 1
                    continue
                s.push(T, legs[i], t)
                off.append(float(np.abs(T - T_sim[i]).max()))
                legs_err = max(legs_err, float(np.abs(arm.subset(i).leg_lengths(T[None])[0] - legs[i]).max()))
        result[stamped] = lost, np.array(off), len(fast_failed), legs_err
    lost, off, fast_failed, legs_err = result[True]
    assert lost == 0 and legs_err <= 1e-9
    assert np.count_nonzero(off > 1e-9) <= 3 and off.max() <= 1e-3
    assert fast_failed <= 5
    lost, off, fast_failed, _ = result[False]
    assert off.max() > 0.1 and fast_failed > 50 and (lost > 0 or realtime)


def test_a_lost_segment_finds_its_pose_again_and_searches_only_now_and_then(monkeypatch):
    """A segment whose legs once got no pose is lost: the poses it kept no longer describe its legs (in a real-time
    graph the arm moved on while it rejected its states; its segment_07 once rejected every state for 30 s). Its
    next state is searched afresh (quick solves from the guess, the last pose, home and their mirrors across the
    fold) and gets its pose; while its legs still have none, the full search runs at the first state and every
    RECOVER_EVERY after, and the states between cost no solve beyond Newton's fast path."""
    m = ArmModel.from_preset("paper", 20).subset(6)
    home = m.home_local_T()[0]
    legs0 = m.leg_lengths(home[None])[0]
    bad = legs0.copy()
    bad[0] *= 3.0                                           # no pose has these legs
    far = home.copy()
    far[:3, :3] = exp_so3(np.array([0.3, -0.2, 0.1])) @ home[:3, :3]
    far[:3, 3] = (0.05, 0.0, 1.6 * m.fold_height()[0])
    legs_far = m.leg_lengths(far[None])[0]
    p = Proprioception(m)
    p.push(home, legs0)
    with pytest.raises(UnreachableLegsError):
        p.solve(bad)
    assert p.failures == 1
    np.testing.assert_allclose(p.solve(legs_far), far, atol=1e-9)
    p.push(far, legs_far)
    assert p.failures == 0
    solves = []
    full = type(m).forward_local

    def counted(self, *a, **k):
        solves.append(p.failures)
        return full(self, *a, **k)

    monkeypatch.setattr(type(m), "forward_local", counted)
    with pytest.raises(UnreachableLegsError):
        p.solve(bad)                                        # lost: the normal path, then the chord
    solves.clear()
    for _ in range(9):
        with pytest.raises(UnreachableLegsError) as exc:
            p.solve(bad)
        assert "segment 7" in str(exc.value)
    assert sorted(set(solves)) == [2, 5, 10]                # searched at those states only
    # five quick starts each, and at the first search, where none gives a pose, a patient Newton from the last pose,
    # home and home pressed above and below its base plane (then at every PATIENT_EVERY-th search only)
    assert len(solves) == 3 * 5 + 4


#: held legs of two real-time switching `reach` runs at 10 ms (paper, N = 20), by segment (0-based): the segment was
#: lost, the whole arm held, and it rejected every state for the rest of the run. The four poses of each are mirror
#: pairs through the base plane, 13-55 mm tall and sheared 0.06-0.18 m sideways; no quick solve from home reaches
#: them, nor (segment 7) the general solve
_HELD_LEGS = {5: np.array([0.2597, 0.3105, 0.1083, 0.2064, 0.3733, 0.1183]),
              6: np.array([0.187, 0.3091, 0.3562, 0.3525, 0.1822, 0.4793])}


@pytest.mark.parametrize("index", sorted(_HELD_LEGS))
@pytest.mark.parametrize("patient", [True, False])
def test_a_lost_segment_whose_legs_only_a_patient_newton_reaches_finds_its_pose(monkeypatch, patient, index):
    """The search of a lost segment (Proprioception._recover) tries a patient Newton (PATIENT_SOLVE), from the last
    pose and home, where no quick solve gives a pose: the held legs of a real run, searched from a history at home
    (no quick solve from home, from its mirror across the fold or from the guess reaches them), get their pose, from
    home or from home pressed to a third of the fold height. Without it (the quick solves only, as before) the
    search fails, as it did at every state of those runs."""
    from octo_ros.sim import proprioception as prop

    if not patient:
        monkeypatch.setattr(prop, "PATIENT_SOLVE", prop.QUICK_SOLVE)
    m = ArmModel.from_preset("paper", 20).subset(index)
    home = m.home_local_T()[0]
    legs0 = m.leg_lengths(home[None])[0]
    held = _HELD_LEGS[index]
    p = Proprioception(m, realtime=True)
    p.push(home, legs0, 0)
    bad = legs0.copy()
    bad[0] *= 3.0
    with pytest.raises(UnreachableLegsError):
        p.solve(bad, 10_000_000)                    # lost: its error is the one a failed search raises
    if not patient:
        with pytest.raises(UnreachableLegsError):
            p._recover(held, home)
        return
    T = p._recover(held, home)
    assert np.abs(m.leg_lengths(T[None])[0] - held).max() <= 1e-9
    assert np.linalg.norm(T[:2, 3]) > 0.05 and 0.01 < abs(T[2, 3]) < 0.06    # a sheared, squashed pose


def _pose(row):
    return np.vstack([np.reshape(row, (3, 4)), [0.0, 0.0, 0.0, 1.0]])


#: segment 6 (paper, N = 20) at t = 1.46, 1.47, 1.48 and 1.49 s of fetch's switching approach in real time at 10 ms
#: (regular states): near flat (35-21 mm tall; its fold height is 133 mm)
_FLAT = [
    [0.958572532828244, 0.007555727198219611, 0.2847483279911426, 0.003935410532474986, 0.0005542234224505237,
     0.9995967751688747, -0.02838978528245718, 0.009658559024372388, -0.2848480158674854, 0.0273714825775313,
     0.9581818250195862, 0.04778425069987446],
    [0.9662854544130302, 0.007852259551099812, 0.257353380801081, -0.025860049577090993, -0.0016712735333541502,
     0.9997050752414157, -0.024227450987096628, 0.014937938249633829, -0.25746772115078953, 0.02298052559228402,
     0.9660135961822286, 0.035177334434310696],
    [0.9573131378197143, 0.010507030284940724, 0.28886183284117756, -0.04807534401721468, -0.0015182104730822015,
     0.999508113665105, -0.031324523213979744, 0.02153372447107945, -0.2890488733670007, 0.02954882454878823,
     0.9568582004524248, 0.024042054600800195],
    [0.9779320445794525, 0.008518324296334357, 0.2087495014026001, -0.060227961396308045, -0.005662576403885375,
     0.9998820861284936, -0.014274069770121713, 0.022999439762602842, -0.20884647809604479, 0.012777010233799683,
     0.9778649684881668, 0.02102018056061852],
]


def test_in_real_time_a_slow_newton_from_the_guess_gives_way_to_the_last_pose():
    """A near-flat segment's guess that Newton leaves only slowly lies outside its basin: the simulator's real-time
    step (quick solves, ``slow_ratio``) gives up on it and solves from the last pose, and so does the segment in
    real time; the full solve from the guess (lock-step's) ends on a pose of the same legs 0.85 mm away."""
    one = ArmModel.from_preset("paper", segments=20).subset(5)
    T = np.array([_pose(r) for r in _FLAT])
    L = one.leg_lengths(T)
    for realtime, near in ((True, True), (False, False)):
        s = Proprioception(one, realtime=realtime)
        for k in range(3):
            s.push(T[k], L[k], 1_460_000_000 + 10_000_000 * k)
        got = s.solve(L[3], 1_490_000_000)
        np.testing.assert_allclose(one.leg_lengths(got[None])[0], L[3], atol=1e-11)
        assert (np.abs(got - T[3]).max() < 1e-6) == near      # the other pose: 8.5e-4 away


#: segment 6 (paper, N = 20) of a one-process switching `reach` in real time at 10 ms: lost at t = 17.4 s with these
#: legs (as its rejections printed them, 4 digits; whole arm held, on_segment_loss: hold) and rejected for the 30 s
#: until the stall watch ended the run. They have eight poses, sheared 0.15-0.28 m; none is reached from home, from the
#: pressed home or by the general solve. _HINTED is one of them (rows 0-2 of the 4 x 4 pose)
_LOST_LEGS = np.array([0.4337, 0.3252, 0.4049, 0.3222, 0.1221, 0.2728])
_HINTED = [0.5059426776391187, 0.317938692752077, -0.8018335204981514, 0.20087224052115357, -0.5949479985580846,
           -0.5444463712405432, -0.5912825279464416, 0.11298640084770468, -0.6245469445566831, 0.7762043136276076,
           -0.08630166597932001, 0.1414652890125477]


def _lost_segment_6():
    """Segment 6's Proprioception with a history at home, lost (a state with legs that have no pose)."""
    m = ArmModel.from_preset("paper", 20).subset(5)
    home = m.home_local_T()[0]
    legs0 = m.leg_lengths(home[None])[0]
    p = Proprioception(m, realtime=True)
    p.push(home, legs0, 0)
    bad = legs0.copy()
    bad[0] *= 3.0
    with pytest.raises(UnreachableLegsError):
        p.solve(bad, 10_000_000)
    return m, p, home


def test_a_lost_segment_starts_from_the_controllers_pose_hint():
    """The legs of a real run's lost segment that its own search never solves get their pose from the controller's
    estimate (Proprioception.hint, the pose hint of SegmentLossPolicy.estimates): Newton's fast path from a hint 1 mm
    and 0.01 rad off lands on the pose nearest to it, at the next state, of the eight poses the legs have."""
    m, p, home = _lost_segment_6()
    assert np.abs(m.leg_lengths(_pose(_HINTED)[None])[0] - _LOST_LEGS).max() <= 1e-12   # an exact pose of the legs
    with pytest.raises(UnreachableLegsError):
        p._recover(_LOST_LEGS, home, patient=True)                     # its own search: no start leads there
    truth = _pose(_HINTED)
    hint = truth.copy()
    hint[:3, :3] = exp_so3(np.array([[0.01, 0.0, 0.0]]))[0] @ truth[:3, :3]
    hint[:3, 3] += 1e-3
    assert p.hint(hint) and p.hints == 1
    T = p.solve(_LOST_LEGS, 20_000_000)
    assert np.abs(m.leg_lengths(T[None])[0] - _LOST_LEGS).max() <= 1e-9
    assert np.abs(T - truth).max() <= 1e-9                             # the hinted one of the eight
    assert p.from_hint == 1
    p.push(T, _LOST_LEGS, 20_000_000)
    assert p.failures == 0 and p._hint is None                         # found: the hint is forgotten


def test_a_search_with_a_hint_keeps_the_pose_nearest_to_it():
    """A search (_recover) starts from the hint first and keeps the pose nearest to it: a hint 2 cm off, beyond the
    fast path's reach, still gives the hinted pose, not another of the eight."""
    m, p, home = _lost_segment_6()
    truth = _pose(_HINTED)
    hint = truth.copy()
    hint[:3, 3] += 0.02
    p.hint(hint)
    T = p._recover(_LOST_LEGS, home, patient=True)
    assert np.abs(T - truth).max() <= 1e-9


def test_a_hint_is_ignored_unless_the_segment_is_lost():
    """A segment that has its pose takes no hint (a hint only helps a lost segment find its pose)."""
    m = ArmModel.from_preset("paper", 20).subset(5)
    home = m.home_local_T()[0]
    p = Proprioception(m, realtime=True)
    assert not p.hint(_pose(_HINTED))
    p.push(home, m.leg_lengths(home[None])[0], 0)
    assert not p.hint(_pose(_HINTED)) and p._hint is None and p.hints == 0


def _fold_pair():
    """Segment 1 (paper, N = 20) 6 mm below its fold, tilted 0.02 rad, and the other pose of its legs, above."""
    from octo_ros.kinematics import make_T
    m = ArmModel.from_preset("paper", 20).subset(0)
    R = exp_so3(np.array([[0.02, 0.0, 0.0]]))[0]
    below = make_T(R, R[:, 2] * (float(m.fold_height()[0]) - 0.006))
    return m, below, m.across_fold(below[None])[0][0]


def test_the_controllers_word_on_the_other_pose_of_our_legs_replaces_our_motion():
    """correct(): the other pose of the newest state's legs replaces the three poses kept (the next guess starts
    there); refused for a state newer than ours, for a pose without our legs, for NaN, and while lost."""
    m, below, above = _fold_pair()
    legs = m.leg_lengths(below[None])[0]
    p = Proprioception(m)
    p.push(p.solve(legs, 10), legs, 10)
    assert np.abs(p.T - below).max() < 1e-9
    assert not p.correct(above, 20)                           # a state we have not solved
    off = above.copy()
    off[2, 3] += 1e-3
    assert not p.correct(off, 10)                             # not our legs
    nan = above.copy()
    nan[0, 3] = np.nan
    assert not p.correct(nan, 10)
    assert not p.correct(below, 10) and p.corrections == 0    # ours already
    assert p.correct(above, 10) and p.corrections == 1
    assert np.abs(p.T - above).max() < 1e-9 and p.T_prev is p.T and p.stamps == (10, 10, 10)
    nxt = above.copy()
    nxt[:3, 3] *= 1.0 + 0.0005 / m.heights(above[None])[0]
    T = p.solve(m.leg_lengths(nxt[None])[0], 20)
    assert np.abs(T - nxt).max() < 1e-9                       # on from the upper pose
    # an older state's word: our newest legs solved again from it
    q = Proprioception(m)
    q.push(q.solve(legs, 10), legs, 10)
    l2 = m.leg_lengths(below[None] * 1.0)[0]
    q.push(q.solve(l2, 20), l2, 20)
    assert not q.correct(above, 15)                           # not a state we kept
    assert not q.correct(off, 10)                             # not our legs at that state
    assert q.correct(above, 10) and np.abs(q.T - above).max() < 1e-9 and q.stamps == (20, 20, 20)
    lost = Proprioception(m)
    lost.push(lost.solve(legs, 10), legs, 10)
    lost.failures = 1
    assert not lost.correct(above, 10)
