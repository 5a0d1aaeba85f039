"""The real-time loop's bookkeeping without ROS (octo_ros.sim.realtime): the wall-clock schedule never
accumulates lag, and the figures count what happened."""
import math

import numpy as np
import pytest

from octo_ros.sim.realtime import AnswerGate, RealTimeStats, TickSchedule

MS = 1_000_000


def test_schedule_steps_each_due_tick_once_and_skips_overruns():
    s = TickSchedule(0.01, start_ns=0)
    assert s.due(5 * MS) == (0, 0, 0)                 # tick 1 is not due yet
    assert s.due(10 * MS + 100) == (1, 0, 0)          # on time
    assert s.due(12 * MS) == (0, 0, 0)                # nothing new
    assert s.due(26 * MS) == (1, 0, 1)                # tick 2 stepped 6 ms late (> half a tick): late
    assert s.due(51 * MS) == (3, 2, 2)                # ticks 3, 4, 5 due: two skipped (not published)
    assert s.due(60 * MS) == (1, 0, 0) and s.next_tick == 7   # back on the schedule: no lag carried


def test_schedule_moves_on_past_max_catch_up():
    s = TickSchedule(0.01, start_ns=0, max_catch_up=5)
    steps, skipped, late = s.due(1000 * MS)            # 100 ticks due after a freeze
    assert (steps, skipped) == (5, 4) and s.dropped == 95
    assert s.due(1010 * MS) == (1, 0, 0)               # the schedule moved on; the next tick is on time


def test_stats_count_ticks_ages_and_segments():
    st = RealTimeStats(N=3, dt=0.01)
    st.add_slots(1, 0, 0)
    st.add_step(np.array([0.0, 0.0, np.inf]), stale=np.zeros(3, bool), held=np.array([False, False, True]))
    st.add_slots(3, 2, 2)
    for _ in range(3):
        st.add_step(np.array([0.03, 0.0, 0.0]), stale=np.array([True, False, False]), held=np.zeros(3, bool))
    sm = st.summary(sim_time_s=0.04, wall_time_s=0.04)
    assert (sm["ticks"], sm["published_ticks"], sm["skipped_ticks"], sm["late_ticks"]) == (4, 2, 2, 2)
    assert sm["late_share"] == 0.5 and sm["held_segment_steps"] == 1 and sm["stale_segment_steps"] == 3
    assert sm["command_age_max_ms"] == 30.0 and abs(sm["command_age_p50_ms"]) <= 0.1   # 0.1 ms histogram bins
    assert math.isclose(sm["command_age_p99_ms"], 30.0, abs_tol=0.1)
    assert sm["sim_per_wall"] == 1.0
    empty = RealTimeStats(N=2, dt=0.01).summary(0.0, 0.0)
    assert empty["command_age_p50_ms"] is None and empty["sim_per_wall"] is None and empty["late_share"] == 0.0


def _run_gate(gate, answers, ticks):
    """Publish decisions of ``gate`` over ``ticks`` ticks; ``answers``: the ticks after whose decision an answer (a
    command stamped with that tick, for each of three segments) comes."""
    out = []
    for k in range(ticks):
        out.append(gate.publish())
        if k in answers:
            for _ in range(3):           # the N commands of one answer share its stamp: one answer
                gate.answered(k)
    return out


def test_answer_gate_publishes_the_tick_after_each_answer():
    """One state in flight, each answered a tick and a half after it was published: every other tick publishes;
    answered within the tick: every tick; two in flight: every tick."""
    g = AnswerGate(max_wait=3)
    got = _run_gate(g, answers={1, 3, 5, 7}, ticks=9)      # the answer to tick 0's state comes after tick 1, ...
    assert got == [True, False, True, False, True, False, True, False, True]
    assert g.waited == 4 and g.timeouts == 0
    fast = AnswerGate(max_wait=3)
    assert _run_gate(fast, answers=set(range(20)), ticks=20) == [True] * 20 and fast.waited == 0
    two = AnswerGate(max_wait=3, in_flight=2)
    # answers a tick and a half late: tick 0's after tick 1, tick 1's after tick 2, ...
    assert _run_gate(two, answers=set(range(1, 20)), ticks=20) == [True] * 20 and two.waited == 0


def test_answer_gate_counts_an_answer_once_and_never_an_older_stamp():
    g = AnswerGate(max_wait=5)
    g.sent()                                        # state 0, published before the clock runs
    assert not g.publish()                          # tick 1 waits for its answer
    g.answered(10)                                  # ... which comes
    assert g.publish()                              # tick 2: in flight
    g.answered(10)                                  # the other commands of that answer: nothing
    assert not g.publish()
    g.answered(20)
    g.answered(20)
    g.answered(15)                                  # an older stamp: a straggler, not an answer
    assert g.publish() and not g.publish()          # one answer: one more state, then the gate waits
    g.answered(21)
    assert g.publish() and g.waited == 3


def test_answer_gate_waits_at_most_max_wait_then_runs_free_until_an_answer():
    """No answer: max_wait ticks wait, the next publishes (a timeout); after FREE_AFTER timeouts in a row every tick
    publishes, until an answer closes the gate again."""
    g = AnswerGate(max_wait=2)
    got = [g.publish() for _ in range(13)]
    # tick 0 goes into the graph; no answer: two ticks wait, the third is published (a timeout), and so on
    assert got[:10] == [True, False, False, True, False, False, True, False, False, True]
    assert g.timeouts == 3 and g.waited == 6 and g.free
    assert got[10:] == [True, True, True]          # free: nobody answers
    g.answered(100)
    assert not g.free
    assert [g.publish() for _ in range(4)] == [True, False, False, True] and g.timeouts == 4


def test_answer_gate_zero_wait_publishes_every_tick_and_bad_settings_are_refused():
    g = AnswerGate(max_wait=0)
    assert all(g.publish() for _ in range(10)) and g.waited == 0 and g.timeouts == 0
    for bad in (-1, 1.5):
        with pytest.raises(ValueError, match="max_wait"):
            AnswerGate(max_wait=bad)
    for bad in (0, 2.5):
        with pytest.raises(ValueError, match="in_flight"):
            AnswerGate(max_wait=3, in_flight=bad)


def test_stats_count_waiting_ticks_as_neither_published_nor_skipped():
    st = RealTimeStats(N=2, dt=0.01, answer_wait=2)
    for _ in range(4):                 # no answer: the first tick goes out, two wait, the fourth is a timeout
        st.add_slots(1, 0, 0)
        st.answers.publish()
    sm = st.summary(0.04, 0.04)
    assert (sm["ticks"], sm["published_ticks"], sm["waiting_ticks"], sm["answer_timeouts"]) == (4, 2, 2, 1)
    assert sm["skipped_ticks"] == 0 and sm["late_ticks"] == 0
