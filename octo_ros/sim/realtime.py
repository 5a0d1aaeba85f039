"""The real-time loop's bookkeeping, ROS-free: which ticks are due, which were late or skipped, and how old the
commands the actuators followed were.

A physical arm does not wait for its nervous system: its actuators move every tick whether or not a new
command came. The simulator's real-time loop therefore steps once per tick of *wall* time. When a cycle
overruns (the process was busy or descheduled), the ticks it missed are still simulated (the arm moved on
under its actuators) but their states are not published: they are *skipped*, counted and reported, and the
loop goes on at the next tick of the wall-clock schedule, so it never accumulates lag and simulated time
keeps pace with wall time (:class:`TickSchedule`).

:class:`RealTimeStats` gathers the figures every real-time run reports: ticks, late ticks (skipped, or
stepped more than ``late_fraction`` of a tick after their due time) and their share, the age of the command
each segment followed at each tick (p50 / p99 / max, ms), the stale and held segment-steps, and simulated
over wall time.

:class:`AnswerGate` decides which stepped ticks publish their state: no more states than ``in_flight`` wait for the
graph's answer at once, so that no state queues behind another (see the class).
"""
from __future__ import annotations

import math

import numpy as np

__all__ = ["MAX_SKIPPED_PUBLISHED", "AnswerGate", "TickSchedule", "RealTimeStats"]

#: the most ticks before the newest whose joint states a late real-time simulator callback publishes with it (the
#: newest of them), and a segment's joint_states subscription holds them and the newest (depth + 1): a segment
#: solves them in order (SimulatorNode ``publish_skipped``); a longer stall is still a gap
MAX_SKIPPED_PUBLISHED = 7


class TickSchedule:
    """The wall-clock schedule of the real-time loop: tick j is due at ``start + j dt``.

    :param dt: tick, s.  :param start_ns: wall time of tick 0, ns (monotonic clock).
    :param late_fraction: a tick stepped more than this fraction of dt after its due time is late.
    :param max_catch_up: at most this many missed ticks are simulated at once; beyond that the schedule is
        moved on (simulated time then falls behind wall time, and the run reports it).
    """

    def __init__(self, dt: float, start_ns: int, late_fraction: float = 0.5, max_catch_up: int = 100):
        if not (math.isfinite(dt) and dt > 0):
            raise ValueError(f"tick dt must be a finite number > 0 s, got {dt!r}")
        self.dt_ns = int(round(dt * 1e9))
        self.start_ns = int(start_ns)
        self.late_ns = int(round(late_fraction * self.dt_ns))
        self.max_catch_up = int(max_catch_up)
        self.next_tick = 1          # the next tick to step (tick 0 is the initial state)
        self.dropped = 0            # ticks neither simulated nor published (past max_catch_up)

    def due(self, now_ns: int):
        """The ticks to step at wall time ``now_ns``.

        :return: (steps, skipped, late): ``steps`` ticks to simulate now (0 if none is due yet), of which the
            first ``skipped`` = steps - 1 are not published; ``late`` of them count as late (the skipped ones,
            and the last one if it is stepped more than ``late_fraction`` of a tick after its due time).
        """
        due_tick = (int(now_ns) - self.start_ns) // self.dt_ns          # the newest tick whose time has come
        steps = due_tick - self.next_tick + 1
        if steps <= 0:
            return 0, 0, 0
        if steps > self.max_catch_up:
            self.dropped += steps - self.max_catch_up
            self.start_ns += (steps - self.max_catch_up) * self.dt_ns  # move the schedule on
            steps = self.max_catch_up
        last_due = self.start_ns + (self.next_tick + steps - 1) * self.dt_ns
        late_last = int(now_ns) - last_due > self.late_ns
        self.next_tick += steps
        return steps, steps - 1, steps - 1 + int(late_last)


class AnswerGate:
    """Which ticks publish their state: at most ``in_flight`` states published and not yet answered.

    The graph is a pipeline: the segments' chain, then the controller. In one process its callbacks run on one core
    in the order their messages came, so when a state costs more than a tick, the states published at every tick
    queue behind each other: each hop of a state's chain waits for one pass through a queue that holds a hop of every
    other state in flight. At N = 20, dt = 10 ms, one process, the controller answered states 12-22 ticks old
    (``latency_ticks_p50``) while 69-75 % of the simulator's own ticks, queued behind the same work, were late
    (README, "One state at a time"). A tick that would put more than ``in_flight`` unanswered states into the graph is
    therefore stepped as every tick is (the arm moves on under its actuators) but its state is *held*; the next tick
    after the answer publishes its own (the held ones never go out: they *waited*, counted). One state at a time
    (``in_flight`` = 1) leaves the chain's hops nothing to wait for but each other; two, which might let the
    segments' process solve one while the controller's answers the other in the two-process split, measured worse
    there and in one process. Where the graph answers within a tick the gate never closes.

    With ``release`` a held state goes out as soon as the answer comes, stamped with its tick (*deferred*, counted):
    the graph then works on the newest state at its own pace, and where it needs less than two ticks per state the
    states stay a tick apart, which near the fold tells a segment's pose from its mirror (held to the next tick, two
    ticks apart, the ``line`` in the split missed by 4 mm in each of four runs, its segments' reports of the other
    pose corrected 12-68 times a run). It is off by default: released, the reach lagged its reference by about a
    tick (17-21 mm rms) in 6 of 9 runs at 10 ms, with the controller's own error as large (a cause not found), and
    the executor, seldom idle, let more ticks come late (README, "One state at a time").

    An *answer* is a command with a stamp newer than any before, or a second command of a segment at the newest
    stamp (the controller stamps the N commands of one answer alike; :meth:`answered`); it retires the oldest state
    in flight. Every tick is published regardless when:

    - ``max_wait`` ticks in a row waited (an answer may be lost): the next is published (a *timeout*, counted), and
      the states in flight before it count as lost;
    - ``FREE_AFTER`` timeouts in a row came without an answer (nobody is commanding: no controller yet, a commander
      in standby): every tick is published until an answer comes;
    - ``max_wait`` is 0.

    :param max_wait: ticks in a row a state may wait (0: the gate is always open).
    :param in_flight: states published and not yet answered, at most (>= 1).
    :param release: a state held goes out when the answer comes (else the next tick's does).
    """

    #: timeouts in a row without an answer after which every tick is published until one comes
    FREE_AFTER = 3

    def __init__(self, max_wait: int, in_flight: int = 1, release: bool = False):
        if int(max_wait) != max_wait or max_wait < 0:
            raise ValueError(f"max_wait must be a whole number of ticks >= 0, got {max_wait!r}")
        if int(in_flight) != in_flight or in_flight < 1:
            raise ValueError(f"in_flight must be a whole number of states >= 1, got {in_flight!r}")
        self.max_wait, self.in_flight, self.release = int(max_wait), int(in_flight), bool(release)
        self.waited = 0           # ticks whose state was never published (held, then replaced by the next tick's)
        self.deferred = 0         # ticks whose state was held and published when the answer came
        self.timeouts = 0         # ticks published after max_wait ticks in a row waited
        self.holding = False      # the newest state stepped is held (not published yet)
        self._outstanding = 0     # states published and not answered yet
        self._in_row = 0          # ticks that waited since the last publication
        self._unanswered = 0      # timeouts in a row without an answer
        self._last = -math.inf    # stamp of the newest answer, ns
        self._seen = set()        # the segments commanded at that stamp

    def answered(self, segment: int, stamp_ns: int) -> bool:
        """A command of ``segment`` stamped ``stamp_ns`` came. An answer (the oldest state in flight is answered) is
        a command newer than every one before, or one of a segment already commanded at the newest stamp (the
        controller answered a newer state for the same tick: its act time never goes back); the other commands of
        the same answer, and older ones, change nothing.

        :return: whether the state held now is to be published at once (deferred): it is then in flight.
        """
        if stamp_ns < self._last or (stamp_ns == self._last and segment not in self._seen):
            if stamp_ns == self._last:
                self._seen.add(segment)
            return False
        self._last, self._seen = stamp_ns, {segment}
        self._outstanding = max(0, self._outstanding - 1)
        self._unanswered = 0
        if self.release and self.holding and self._outstanding < self.in_flight:
            self.holding = False
            self._outstanding += 1
            self._in_row = 0
            self.waited -= 1
            self.deferred += 1
            return True
        return False

    def sent(self) -> None:
        """A state was published outside the gate (state 0, which the clock starts from; the state at the time
        limit): in flight, and no state is held."""
        self._outstanding += 1
        self.holding = False

    @property
    def free(self) -> bool:
        """Whether every tick is published now (the last ``FREE_AFTER`` timeouts came without an answer)."""
        return self._unanswered >= self.FREE_AFTER

    def publish(self) -> bool:
        """The tick stepped now, the newest: whether its state is published now (else it is held, counted as
        waiting until :meth:`answered` releases it). A state still held from the tick before is replaced by it."""
        self.holding = False
        if self.max_wait == 0 or self.free:
            return True
        if self._outstanding < self.in_flight:
            self._outstanding += 1
            self._in_row = 0
            return True
        if self._in_row >= self.max_wait:
            self._outstanding = 1         # the states before it count as lost
            self._in_row = 0
            self._unanswered += 1
            self.timeouts += 1
            return True
        self._in_row += 1
        self.waited += 1
        self.holding = True
        return False


class RealTimeStats:
    """Figures of a real-time run, accumulated tick by tick.

    :param N: number of segments.  :param dt: tick, s.
    :param answers: the :class:`AnswerGate` deciding which stepped ticks publish (its waiting and deferred ticks
        and timeouts are among the figures; default: one that publishes every tick).
    :param age_bin_s: resolution of the command-age histogram, s.  :param age_max_s: its range (older ages
        count in the last bin; the maximum is kept exactly).
    """

    def __init__(self, N: int, dt: float, answers: AnswerGate | None = None, age_bin_s: float = 1e-4,
                 age_max_s: float = 2.0):
        self.N, self.dt = int(N), float(dt)
        self.ticks = 0                  # tick slots of the schedule (published, skipped or waiting)
        self.late = 0
        self.skipped = 0
        self.answers = AnswerGate(0) if answers is None else answers   # which stepped ticks publish
        self.stale_segment_steps = 0    # segment-steps whose command was older than max_command_age
        self.held_segment_steps = 0     # segment-steps with no command at all (or held on purpose)
        self.age_max = -math.inf
        self.age_min = math.inf
        self._bin = float(age_bin_s)
        self._offset = 0.5              # ages from -0.5 s (early commands) up
        self._hist = np.zeros(int(math.ceil((age_max_s + self._offset) / self._bin)) + 1, dtype=np.int64)
        self._quantiles = {}            # q -> (samples counted when computed, value): recomputed every 1 % more
        self._count = 0

    def add_slots(self, steps: int, skipped: int, late: int) -> None:
        """The schedule stepped ``steps`` ticks at once, ``skipped`` of them unpublished, ``late`` late."""
        self.ticks += int(steps)
        self.skipped += int(skipped)
        self.late += int(late)

    def add_step(self, age_s: np.ndarray, stale: np.ndarray, held: np.ndarray) -> None:
        """One simulated tick: the age (t + dt - t*) of the point each commanded segment followed, s (inf: none),
        and the (N,) stale and held flags of the actuators' report."""
        held = np.asarray(held, dtype=bool)
        self.held_segment_steps += int(held.sum())
        self.stale_segment_steps += int(np.asarray(stale, dtype=bool).sum())
        a = np.asarray(age_s, dtype=float)[~held]
        a = a[np.isfinite(a)]
        if a.size:
            self._count += a.size
            self.age_max = max(self.age_max, float(a.max()))
            self.age_min = min(self.age_min, float(a.min()))
            idx = np.clip(((a + self._offset) / self._bin).astype(np.int64), 0, len(self._hist) - 1)
            np.add.at(self._hist, idx, 1)

    def age_quantile(self, q: float) -> float:
        """The ``q`` quantile of the command ages, s (nan before any). Recomputed once the samples have grown by
        1 % since the last time (a report per tick would otherwise sum the histogram every tick)."""
        total = self._count
        if total == 0:
            return math.nan
        seen, value = self._quantiles.get(q, (0, math.nan))
        if total > 1.01 * seen:
            k = int(np.searchsorted(np.cumsum(self._hist), q * total, side="left"))
            value = (k + 0.5) * self._bin - self._offset
            self._quantiles[q] = (total, value)
        return min(max(value, self.age_min), self.age_max)     # a bin's centre, within the ages seen

    def summary(self, sim_time_s: float, wall_time_s: float) -> dict:
        """The figures, JSON-ready: ticks, published / late / skipped / waiting / deferred ticks, late_share, answer
        timeouts, command age p50 / p99 / max (ms), stale and held segment-steps, and simulated / wall time."""
        def ms(x):
            return None if not math.isfinite(x) else 1e3 * x

        return {
            "ticks": self.ticks,
            "published_ticks": self.ticks - self.skipped - self.answers.waited,
            "late_ticks": self.late,
            "late_share": self.late / self.ticks if self.ticks else 0.0,
            "skipped_ticks": self.skipped,
            "waiting_ticks": self.answers.waited,
            "deferred_ticks": self.answers.deferred,
            "answer_timeouts": self.answers.timeouts,
            "command_age_p50_ms": ms(self.age_quantile(0.5)),
            "command_age_p99_ms": ms(self.age_quantile(0.99)),
            "command_age_max_ms": ms(self.age_max),
            "stale_segment_steps": self.stale_segment_steps,
            "held_segment_steps": self.held_segment_steps,
            "sim_per_wall": sim_time_s / wall_time_s if wall_time_s > 0 else None,
        }
