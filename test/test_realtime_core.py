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


def _run_gate(gate, delay, ticks):
    """The gate in time: a tick at every whole time k steps state k, and each state published is answered
    ``delay`` ticks after its publication (``None``: never). Returns [(state k, publication time)]."""
    out = [(0, 0.0)]                                   # state 0, published before the clock runs
    gate.sent()
    answers = [] if delay is None else [delay]
    held = None
    for k in range(1, ticks + 1):
        while answers and answers[0] < k:              # answers before this tick
            t = answers.pop(0)
            if gate.answered(1, int(round(t * 1000))) and held is not None:
                out.append((held, t))
                answers.append(t + delay)
                held = None
        if gate.publish():
            out.append((k, float(k)))
            if delay is not None:
                answers.append(k + delay)
            held = None
        else:
            held = k
        answers.sort()
    return out


def test_answer_gate_holds_a_state_until_the_next_tick_after_the_answer():
    """One state in flight, by default: a state whose tick comes before the answer to the last one is held; the
    answer releases nothing, the next tick publishes its own state."""
    g = AnswerGate(max_wait=3)
    g.sent()
    assert not g.publish() and g.holding
    assert not g.answered(1, 10) and g.holding      # answered: nothing goes out now ...
    assert g.publish() and (g.waited, g.deferred) == (1, 0)   # ... the next tick does


def test_answer_gate_with_release_publishes_a_held_state_when_the_answer_comes():
    """One state in flight, ``release``: a state whose tick comes before the answer to the last one is held and
    published when that answer comes (deferred), or replaced by the next tick's (it waited)."""
    g = AnswerGate(max_wait=3, release=True)
    g.sent()                                        # state 0, published before the clock runs
    assert not g.publish() and g.holding            # tick 1: held, state 0 not answered yet
    assert g.answered(1, 10)                        # the answer: tick 1's state goes out now
    assert (g.deferred, g.waited, g.holding) == (1, 0, False)
    assert not g.answered(2, 10)                    # the other commands of that answer: nothing
    assert not g.publish()                          # tick 2: held
    assert not g.publish()                          # tick 3 replaces it: tick 2's state never goes out
    assert (g.waited, g.deferred) == (2, 1)         # tick 3's counts as waiting while it is held
    assert not g.answered(1, 5)                     # an older stamp: a straggler, not an answer
    assert g.answered(1, 20) and (g.waited, g.deferred) == (1, 2)
    g.answered(1, 30)                               # answered within the tick: nothing held, the next tick goes out
    assert g.publish() and g.timeouts == 0
    assert not g.publish()                          # held: the state before is in flight
    assert g.answered(1, 30) and g.deferred == 3    # a second answer for the same tick (its act time held back)


def test_answer_gate_keeps_one_state_in_flight_at_the_graph_s_pace():
    """Answers 0.4 tick after each state: every tick published at its tick. 1.4 ticks: every other tick, at its
    tick; with ``release`` every state is the newest one the arm had when the graph was free, one at a time, about
    one per 1.4 ticks, none waiting past the next tick. Two in flight with 1.4 ticks: every tick at its tick."""
    fast = _run_gate(AnswerGate(max_wait=3), 0.4, 30)
    assert [k for k, _ in fast] == list(range(31)) and all(t == k for k, t in fast)
    held = _run_gate(AnswerGate(max_wait=3), 1.4, 30)
    assert [k for k, _ in held] == list(range(0, 31, 2)) and all(t == k for k, t in held)
    g = AnswerGate(max_wait=3, release=True)
    slow = _run_gate(g, 1.4, 70)
    ks, ts = np.array([k for k, _ in slow]), np.array([t for _, t in slow])
    assert np.all(np.diff(ks) >= 1) and np.all(np.diff(ts) > 0)
    assert np.all(ts - ks < 1.0)                    # published within a tick of its own tick
    assert np.all(np.diff(ts)[1:] >= 1.4 - 1e-9)    # never before the answer to the one before
    assert 70 / 1.4 - 3 <= len(slow) <= 70 / 1.4 + 3 and g.timeouts == 0
    # every tick comes before the answer to the state before it: each is held, then published or replaced
    assert g.deferred == len(slow) - 1 and g.deferred + g.waited == 70
    two = _run_gate(AnswerGate(max_wait=3, in_flight=2), 1.4, 30)
    assert [k for k, _ in two] == list(range(31))


def test_answer_gate_waits_at_most_max_wait_then_runs_free_until_an_answer():
    """No answer: max_wait ticks wait, the next publishes (a timeout); after FREE_AFTER timeouts in a row every tick
    publishes, until an answer closes the gate again."""
    g = AnswerGate(max_wait=2)
    got = [g.publish() for _ in range(13)]
    # tick 0 goes into the graph; no answer: two ticks wait, the third is published (a timeout), and so on
    assert got[:10] == [True, False, False, True, False, False, True, False, False, True]
    assert g.timeouts == 3 and g.waited == 6 and g.free
    assert got[10:] == [True, True, True]          # free: nobody answers
    g.answered(1, 100)
    assert not g.free
    assert [g.publish() for _ in range(4)] == [True, False, False, True] and g.timeouts == 4
    assert _run_gate(AnswerGate(max_wait=2), None, 12)[-3:] == [(10, 10.0), (11, 11.0), (12, 12.0)]


def test_answer_gate_zero_wait_publishes_every_tick_and_bad_settings_are_refused():
    g = AnswerGate(max_wait=0)
    assert all(g.publish() for _ in range(10)) and g.waited == 0 and g.timeouts == 0 and not g.holding
    for bad in (-1, 1.5):
        with pytest.raises(ValueError, match="max_wait"):
            AnswerGate(max_wait=bad)
    for bad in (0, 2.5):
        with pytest.raises(ValueError, match="in_flight"):
            AnswerGate(max_wait=3, in_flight=bad)


def test_stats_count_waiting_ticks_as_neither_published_nor_skipped():
    st = RealTimeStats(N=2, dt=0.01, answers=AnswerGate(max_wait=2))
    for _ in range(4):                 # no answer: the first tick goes out, two wait, the fourth is a timeout
        st.add_slots(1, 0, 0)
        st.answers.publish()
    sm = st.summary(0.04, 0.04)
    assert (sm["ticks"], sm["published_ticks"], sm["waiting_ticks"], sm["answer_timeouts"]) == (4, 2, 2, 1)
    assert sm["skipped_ticks"] == 0 and sm["late_ticks"] == 0 and sm["deferred_ticks"] == 0
