"""The node graph's policies, without rclpy (octo_ros.policy): stamp pairing, segment loss with Eq. 15 recovery,
the watchdogs and the simulator's lock-step barrier."""
import numpy as np
import pytest

from octo_ros.kinematics import ArmModel, exp_so3, make_T
from octo_ros.kinematics.chain import chain, recover_local
from octo_ros.kinematics.quaternion import matrix_pq, pq_to_matrices
from octo_ros.policy import (
    ChainBypass,
    Condition,
    LimitWatch,
    LockStepBarrier,
    RespawnPolicy,
    SegmentLossPolicy,
    StampPairing,
    StepCheck,
)
from octo_ros.policy.faults import Fault, FaultSchedule, fault_summary, parse_fault

RNG = np.random.default_rng(5)


def _bent_arm(N=5):
    arm = ArmModel.from_preset("paper", segments=N)
    T = arm.home_local_T()
    w = RNG.normal(scale=0.15, size=(N, 3))
    T = make_T(exp_so3(w) @ T[:, :3, :3], T[:, :3, 3] + RNG.normal(scale=0.005, size=(N, 3)))
    return arm, T


# --------------------------------------------------------------------------- Eq. 15, one segment unknown

@pytest.mark.parametrize("i", [0, 2, 4])
def test_recover_local_is_the_inverse_of_the_chain(i):
    arm, T = _bent_arm()
    G_T_0 = make_T(exp_so3(np.array([0.1, -0.2, 0.3])), np.array([0.5, 0.0, -1.0]))
    G_T = chain(T, G_T_0)
    other = T.copy()
    other[i] = np.eye(4)                       # the unknown one: anything
    got = recover_local(G_T[-1], other, i, G_T_0)
    assert np.allclose(got, T[i], atol=1e-12)


# --------------------------------------------------------------------------- pairing

def test_pairing_lockstep_waits_for_the_tip_of_the_same_stamp():
    p = StampPairing(max_age_ns=0)
    p.add_chain(10, ("c10",), wall_ns=1)
    assert p.pair(10).kind == "wait"
    assert not p.add_tip(5, "t5")              # no chain stamped 5
    assert p.pair(10).kind == "wait"           # an older tip does not answer a lock-step state
    assert p.add_tip(10, "t10")
    got = p.pair(10)
    assert got.kind == "control" and got.chain == ("c10",) and got.tip == "t10" and got.tip_ns == 10
    assert p.pair(10).kind == "wait" and 10 not in p.chains   # answered: forgotten


def test_pairing_with_an_age_uses_the_newest_tip_within_it_or_holds():
    p = StampPairing(max_age_ns=30)
    p.add_tip(70, "t70")
    p.add_tip(90, "t90")
    p.add_chain(100, ("c",), wall_ns=0)
    got = p.pair(100)
    assert got.kind == "control" and got.tip == "t90" and got.tip_ns == 90   # its own stamp, for Eq. 15 there
    p.add_chain(200, ("c2",), wall_ns=0)
    assert p.pair(200).kind == "stale"         # newest tip 90 is 110 ns older than the state
    assert 200 not in p.chains


def test_pairing_silent_camera_holds_and_arrival_is_the_first():
    p = StampPairing()
    p.add_chain(10, ("a",), wall_ns=5)
    p.add_chain(10, ("a",), wall_ns=9)          # a resend keeps its first arrival
    p.add_chain(20, ("b",), wall_ns=7)
    assert p.waiting(after_ns=5) == [10, 20]
    assert p.first_arrival(p.waiting(5), now_ns=100) == 5
    assert p.pair(20, vision_silent=True).kind == "silent"
    assert p.chains == {}                        # 10 and 20 answered by holding


def test_pairing_keeps_a_bounded_number():
    p = StampPairing(keep=10, trim_to=3)
    for s in range(20):
        p.add_chain(s, (s,), wall_ns=s)
        p.add_tip(1000 + s, s)
    assert len(p.chains) <= 10 and len(p.tips) <= 10 and max(p.chains) == 19


# --------------------------------------------------------------------------- segment loss

def _rows(T):
    return np.stack([matrix_pq(t) for t in T])


def test_continue_recovers_a_lost_segment_by_eq15_and_holds_it():
    arm, T = _bent_arm()
    pol = SegmentLossPolicy(arm.G_T_0, arm.N, "continue")
    pq = _rows(T)
    gaps = np.zeros(arm.N, dtype=bool)
    pol.heard(pq, gaps)
    v = pol.update(pq, gaps, arm.chain(T)[-1])
    assert v.pq is not None and not v.newly.any() and not v.back.any()
    gaps[2] = True
    gapped = pq.copy()
    gapped[2] = np.nan
    pol.heard(gapped, gaps)
    v = pol.update(gapped, gaps, arm.chain(T)[-1])
    assert v.newly[2] and v.why == ""
    assert np.allclose(pq_to_matrices(v.pq), T, atol=1e-12)   # the recovered pose is the true one
    assert pol.residual < 1e-12 and pol.lost_names() == ["segment_03"]
    gaps[2] = False
    v = pol.update(pq, gaps, arm.chain(T)[-1])
    assert v.back[2] and not pol.lost.any()


def test_hold_and_never_heard_hold_the_arm():
    arm, T = _bent_arm()
    pq = _rows(T)
    gaps = np.zeros(arm.N, dtype=bool)
    gaps[[1, 3]] = True
    hold = SegmentLossPolicy(arm.G_T_0, arm.N, "hold")
    v = hold.update(np.where(gaps[:, None], np.nan, pq), gaps, arm.chain(T)[-1])
    assert v.pq is None and "segment_02, segment_04 lost" in v.why and "hold" in v.why
    cont = SegmentLossPolicy(arm.G_T_0, arm.N, "continue")
    v = cont.update(np.where(gaps[:, None], np.nan, pq), gaps, arm.chain(T)[-1])
    assert v.pq is None and "ever heard" in v.why     # two gaps: no Eq. 15, and no pose heard before
    with pytest.raises(ValueError, match="on_segment_loss"):
        SegmentLossPolicy(arm.G_T_0, arm.N, "panic")


@pytest.mark.parametrize("policy", ["hold", "continue"])
def test_the_pose_hint_of_the_only_gap_is_its_eq15_pose(policy):
    """SegmentLossPolicy.estimates: with one gap, the lost segment's hint is its pose by Eq. 15 from the state's tip
    and the other poses (the true pose, under either policy, on an arm moved since the segment was last heard)."""
    arm, T = _bent_arm()
    G_T_0 = make_T(exp_so3(np.array([0.1, -0.2, 0.3])), np.array([0.5, 0.0, -1.0]))
    pol = SegmentLossPolicy(G_T_0, arm.N, policy)
    pol.heard(_rows(T), np.zeros(arm.N, dtype=bool))
    _, moved = _bent_arm()                                   # the arm moved on before the segment was lost
    gaps = np.zeros(arm.N, dtype=bool)
    gaps[3] = True
    gapped = np.where(gaps[:, None], np.nan, _rows(moved))
    idx, poses = pol.estimates(gapped, gaps, chain(moved, G_T_0)[-1])
    assert idx.tolist() == [3] and np.abs(poses[0] - moved[3]).max() <= 1e-12
    idx, poses = pol.estimates(gapped, gaps, np.full((4, 4), np.nan))          # no tip: the last pose heard
    assert idx.tolist() == [3] and np.abs(poses[0] - T[3]).max() <= 1e-12


def test_the_pose_hints_of_several_gaps_are_their_commands_poses_else_the_last_heard():
    """With several gaps Eq. 15 cannot say: each lost segment's hint is the pose of its last command, else its last
    pose heard; a segment never heard and never commanded gets none."""
    arm, T = _bent_arm()
    pol = SegmentLossPolicy(arm.G_T_0, arm.N, "hold")
    heard = np.zeros(arm.N, dtype=bool)
    heard[4] = True                                          # segment 5 never heard before the loss
    pol.heard(_rows(T), heard)
    _, commanded = _bent_arm()
    commanded[[1, 4]] = np.nan                               # segments 2 and 5: no command yet
    gaps = np.zeros(arm.N, dtype=bool)
    gaps[[0, 1, 4]] = True
    idx, poses = pol.estimates(np.where(gaps[:, None], np.nan, _rows(T)), gaps, arm.chain(T)[-1], commanded)
    assert idx.tolist() == [0, 1]
    assert np.abs(poses[0] - commanded[0]).max() <= 1e-12 and np.abs(poses[1] - T[1]).max() <= 1e-12
    idx, _ = pol.estimates(_rows(T), np.zeros(arm.N, dtype=bool), arm.chain(T)[-1], commanded)
    assert idx.size == 0                                     # no gap, no hint


# --------------------------------------------------------------------------- watchdogs

def test_limit_watch_begins_after_stuck_time_without_progress_and_ends_once():
    w = LimitWatch(stuck_time=0.5)
    events = [w.update(t, 1.0, limited=True) for t in np.arange(0.0, 0.61, 0.1)]
    assert events.count("began") == 1 and w.unreachable
    assert w.update(0.7, 1.0, limited=True) is None      # said once
    assert w.update(0.8, 1.0, limited=False) == "ended" and not w.unreachable
    w2 = LimitWatch(stuck_time=0.5)
    for t in np.arange(0.0, 2.0, 0.1):                  # progress (1 % per step) never makes it unreachable
        assert w2.update(t, 0.98 ** (t * 10), limited=True) is None


def test_step_check_finds_another_step_once():
    ok = StepCheck(dt=0.001, states=5)
    assert all(ok.check(k * 1_000_000) is None for k in range(10)) and ok.problem == ""
    bad = StepCheck(dt=0.001, states=5)
    found = [bad.check(k * 2_000_000) for k in range(10)]
    assert sum(f is not None for f in found) == 1 and "0.002 s apart" in bad.problem


# --------------------------------------------------------------------------- lock-step barrier

def test_barrier_steps_when_every_segment_answered_or_is_lost():
    b = LockStepBarrier(3)
    assert not b.offer(0, np.ones(6)) and not b.offer(2, 2 * np.ones(6))
    assert list(b.missing()) == [1]
    assert b.offer(1, 3 * np.ones(6))
    cmd, hold = b.take()
    assert hold is None and b.armed and [c[0] for c in cmd] == [1, 3, 2]
    b.offer(0, np.ones(6))
    newly = b.mark_missing_lost()
    assert list(np.flatnonzero(newly)) == [1, 2] and b.ready()
    cmd, hold = b.take()
    assert list(hold) == [False, True, True] and cmd[1] is None and cmd[2] is None and cmd[0][0] == 1
    assert b.rejoin(1) and not b.rejoin(1)
    assert not b.offer(0, np.ones(6))              # waits for segment 2 again, not for 3 (still lost)
    assert b.offer(1, np.ones(6))


# --------------------------------------------------------------------------- conditions

def test_condition_speaks_when_it_starts_and_when_it_ends_with_a_count():
    c = Condition()
    said = [c.update(present, t * 0.01, "segment_03") for t, present in
            enumerate([False, True, True, True, False, False, True, False])]
    kinds = [(e.kind, e.steps) for e in said if e is not None]
    assert kinds == [("started", 1), ("ended", 3), ("started", 1), ("ended", 1)]
    ended = [e for e in said if e is not None and e.kind == "ended"][0]
    assert ended.episodes == 1 and abs(ended.duration - 0.02) < 1e-12
    assert "ended after 3 step(s)" in ended.text("holding") and "segment_03" in ended.text("holding")
    assert c.total_steps == 4 and c.episodes == 2


def test_condition_hysteresis_merges_flickers():
    c = Condition(hysteresis=2)
    seq = [True, False, True, False, False, True, False, False, False]
    events = [c.update(p, float(t)) for t, p in enumerate(seq)]
    assert [e.kind for e in events if e is not None] == ["started", "ended"]
    assert c.episodes == 1 and c.total_steps == 3


# --------------------------------------------------------------------------- the last segment's bypass

S = 1_000_000_000


def test_bypass_listens_then_uses_the_chain_below_once_segment_n_is_silent_and_ends_when_it_is_heard():
    b = ChainBypass(timeout=1.0)
    b.on_chain(10, restart=False)
    b.on_tip(10, now_ns=0)
    assert b.watch(5 * S) is None                 # the tip is not newer than the chain: nothing waits
    b.on_tip(20, now_ns=1 * S)                    # a tip pose newer than the last chain...
    assert b.watch(int(1.5 * S)) is None
    ev = b.watch(2 * S)                            # ... for 1 s: listen to segment N-1's chain too
    assert ev[0] == "listen" and ev[1] == 1.0 and b.listening and not b.silent
    assert b.on_bypass_chain(30, "c30", now_ns=2 * S, answered_ns=0) is None    # kept, N not silent yet
    assert b.on_bypass_chain(40, "c40", now_ns=int(2.5 * S), answered_ns=0) is None
    ev = b.watch(3 * S)                            # N-1 ahead of N for 1 s: N silent, the newest chain to use
    assert ev[0] == "silent" and ev[2] == (40, "c40") and b.silent
    assert b.on_bypass_chain(50, "c50", now_ns=3 * S, answered_ns=40) == "c50"   # used at once now
    assert b.on_bypass_chain(45, "old", now_ns=3 * S, answered_ns=50) is None    # older than answered
    assert b.on_chain(60) is True and not b.listening and not b.silent           # N heard: bypass ends
    assert b.on_chain(70) is False


def test_bypass_never_starts_while_chains_keep_coming_even_lagging_the_tip():
    """Real time: the chain of N always lags the tip poses (N hops against two), yet it is heard."""
    b = ChainBypass(timeout=1.0)
    for k in range(300):                           # 3 s of ticks at 10 ms, the chain two ticks behind the tip
        now = k * 10_000_000
        b.on_tip(k, now_ns=now)
        b.on_chain(k - 2)
        assert b.watch(now) is None
    assert not b.listening


def test_pairing_overdue_says_the_camera_is_silent_once_a_chain_waited_the_timeout():
    p = StampPairing()
    assert p.overdue(after_ns=-1, now_ns=0, timeout_ns=10) is None
    p.add_chain(5, ("a",), wall_ns=100)
    p.add_chain(6, ("b",), wall_ns=104)
    assert p.overdue(after_ns=-1, now_ns=105, timeout_ns=10) is None
    assert p.overdue(after_ns=-1, now_ns=110, timeout_ns=10) == (6, 10)    # newest waiting, waited since the first
    assert p.overdue(after_ns=6, now_ns=200, timeout_ns=10) is None          # answered already


def test_barrier_overdue_resends_at_start_up_and_loses_once_armed():
    b = LockStepBarrier(2)
    assert b.overdue(waited=5.0, since_sent=0.5, command_timeout=1.5, resend_period=1.0) is None
    assert b.overdue(waited=5.0, since_sent=1.0, command_timeout=1.5, resend_period=1.0) == "resend"  # not armed
    b.offer(0, "c")
    b.offer(1, "c")
    b.take()                                         # armed: every segment answered once
    assert b.overdue(waited=1.5, since_sent=0.0, command_timeout=1.5, resend_period=1.0) == "lose"
    assert b.overdue(waited=9.0, since_sent=9.0, command_timeout=0.0, resend_period=1.0) == "resend"   # never lose
    b.mark_missing_lost()
    assert b.overdue(waited=9.0, since_sent=9.0, command_timeout=1.5, resend_period=1.0) is None   # all lost: paced


# --------------------------------------------------------------------------- the launcher's supervision

def test_respawn_after_the_delay_then_counted():
    pol = RespawnPolicy(delay=0.5, max_retries=2)
    ex = pol.exited("segment_05", -9, 10.0)
    assert ex.action == "respawn" and ex.at == 10.5
    assert ex.text() == ("node process segment_05 was killed by signal 9; respawning it in 0.5 s (respawn 1 of 2)")
    assert pol.due(10.4) == [] and pol.due(10.5) == ["segment_05"] and pol.due(11.0) == []
    assert pol.exited("segment_05", 1, 20.0).action == "respawn"
    assert pol.due(21.0) == ["segment_05"]
    third = pol.exited("segment_05", 0, 30.0)
    assert third.action == "dead" and "respawned 2 time(s) already" in third.reason
    assert "exited with code 0" in third.text()
    assert [e.action for e in pol.exits] == ["respawn", "respawn", "dead"]
    assert pol.retries == {"segment_05": 2}


def test_respawn_off_leaves_it_dead_and_the_simulator_ends_the_run():
    off = RespawnPolicy(respawn=False)
    assert off.exited("controller", -9, 1.0).action == "dead"
    assert "--no-respawn" in off.exits[-1].reason and off.due(100.0) == []
    on = RespawnPolicy(max_retries=-1, delay=0.0)
    end = on.exited("simulator", -9, 1.0)
    assert end.action == "end" and "cannot go on" in end.text()
    for k in range(20):                      # no limit
        assert on.exited("tip_vision", 1, float(k)).action == "respawn"
        assert on.due(float(k)) == ["tip_vision"]
    with pytest.raises(ValueError, match="delay"):
        RespawnPolicy(delay=-1.0)


# --------------------------------------------------------------------------- faults from the command line

def test_parse_fault_and_its_one_line_errors():
    assert parse_fault("kill:segment_05@2.0", 20) == Fault("kill", "segment_05", 2.0, 0.0)
    assert parse_fault("freeze:controller@1.5+2", 20) == Fault("freeze", "controller", 1.5, 2.0)
    assert parse_fault("silence:tip_vision@3+0.5").text() == "silence:tip_vision@3+0.5"
    for text, words in [("kill:segment_05", "KIND:NODE@T"), ("explode:segment_05@1", "unknown kind"),
                        ("kill:arm@1", "unknown node"), ("kill:segment_21@1", "segment_01..segment_20"),
                        ("freeze:segment_02@1", "needs a duration"), ("kill:segment_02@1+2", "takes no duration"),
                        ("kill:segment_02@-1", ">= 0"), ("kill:segment_02@soon", "numbers of seconds"),
                        ("silence:controller@1+1", "for the camera")]:
        with pytest.raises(ValueError, match=words) as info:
            parse_fault(text, 20)
        assert "\n" not in str(info.value) and text in str(info.value)


def test_fault_schedule_hands_out_each_action_once_in_time_order():
    sched = FaultSchedule([parse_fault("freeze:segment_03@4+1"), parse_fault("kill:segment_02@2")])
    assert sched.due(1.99) == []
    assert [(a.what, a.node) for a in sched.due(2.0)] == [("kill", "segment_02")]
    assert [(a.what, a.node) for a in sched.due(4.5)] == [("stop", "segment_03")]
    assert [(a.what, a.node) for a in sched.due(10.0)] == [("cont", "segment_03")]
    assert sched.due(20.0) == [] and sched.pending == 0


def test_fault_summary_names_who_detected_it_when_it_resumed_and_the_errors():
    sched = FaultSchedule([parse_fault("freeze:segment_03@1+1")])
    t = np.arange(0, 4.0, 0.01)
    err = np.where((t >= 1.0) & (t < 2.2), 2e-3, 1e-4)
    for action in sched.due(1.0):
        sched.done(action, 1.0, 100.0)
    statuses = [
        (100.0, 1.0, "launcher", "WARN", "fault freeze:segment_03@1+1 at t = 1 s: SIGSTOP sent",
         {"node": "segment_03", "action": "fault stop"}),
        (100.3, 1.0, "segment_04", "WARN", "neighbour trouble: segment_03 silent for 0.2 s", {}),
        (100.4, 1.0, "segment_02", "WARN", "neighbour trouble: segment_03 silent for 0.2 s", {}),
        (101.2, 1.1, "controller", "WARN", "tracking; continuing without segment_03 (held)",
         {"lost": '["segment_03"]'}),
        (101.3, 1.1, "tip_vision", "WARN", "something else", {}),
    ]
    for action in sched.due(2.0):
        sched.done(action, 2.0, 102.0)
    statuses.append((102.5, 2.2, "controller", "OK", "tracking", {"lost": "[]"}))
    (row,) = fault_summary(sched.applied, statuses, t, err, t0_wall=99.0)
    assert row["fault"] == "freeze:segment_03@1+1" and row["applied_s"] == 1.0 and row["applied_wall_s"] == 1.0
    assert [(d["by"], d["after_s"]) for d in row["detected"]] == [("segment_04", 0.3), ("segment_02", 0.4),
                                                                   ("controller", 1.2)]
    assert row["ended_s"] == 2.0 and row["resumed_s"] == 2.2
    assert row["tip_error_during_mm"] == 2.0 and row["tip_error_after_mm"] == 0.1


def test_the_real_time_clock_starts_on_every_first_command_or_after_the_wait():
    """The arm waits at rest for its first commands: state 0 is sent again while some segment is silent; the
    clock starts once every segment has a command (the same segment twice is one), or at the end of the wait
    with the silent ones named; a wait of 0 starts at once, a negative one is refused."""
    from octo_ros.policy import FirstCommands

    first = FirstCommands(3, 2.0, start_ns=1_000)
    assert first.due(1_000 + 10**9) == "resend"
    assert not first.offer(0) and not first.offer(0) and not first.offer(2)
    assert first.missing().tolist() == [1]
    assert first.offer(1) and first.complete and first.due(1_000) == "start"
    late = FirstCommands(3, 2.0, start_ns=0)
    late.offer(1)
    assert late.due(2 * 10**9 - 1) == "resend" and late.due(2 * 10**9) == "start"
    assert late.missing().tolist() == [0, 2] and late.waited_s(5 * 10**8) == 0.5
    assert FirstCommands(3, 0.0, start_ns=0).due(0) == "start"
    with pytest.raises(ValueError, match="first commands must be >= 0 s"):
        FirstCommands(3, -1.0, start_ns=0)
