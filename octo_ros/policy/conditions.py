"""Conditions that are reported when they start and when they end, never once per step.

A node that sees a condition at every step (segments held, late ticks, a stale command) hands its per-step
verdict to a :class:`Condition`; the condition says when to speak: once when it starts, and once when it
ends, with how many steps it lasted and over how long. A healthy run therefore prints nothing, and a run
with a fault prints two lines per episode, whatever its length.
"""
from __future__ import annotations

from typing import NamedTuple, Optional

__all__ = ["Condition", "ConditionEvent"]


class ConditionEvent(NamedTuple):
    """A change of a condition: ``kind`` is ``started`` or ``ended``."""

    kind: str
    what: str          #: what the condition is about (e.g. the names of the segments held), as last seen
    steps: int         #: steps it has lasted (ended: in all)
    since: float       #: when it started (the caller's time, e.g. sim s)
    duration: float    #: how long it lasted (ended), in the caller's time
    episodes: int      #: episodes so far, this one included

    def text(self, name: str) -> str:
        """One line: ``<name> started: <what>`` or ``<name> ended after N step(s) (D s): <what>``."""
        if self.kind == "started":
            return f"{name} started at t = {self.since:g} s: {self.what}"
        return (f"{name} ended after {self.steps} step(s) ({self.duration:.3g} s, episode {self.episodes}): "
                f"{self.what}")


class Condition:
    """A condition seen step by step; :meth:`update` returns an event when it starts or ends.

    Short flickers are merged: the condition ends only after it has been absent for ``hysteresis`` steps in a
    row (0: at the first step without it), so a condition that comes back at once continues its episode.

    :param hysteresis: steps without the condition before it counts as ended.
    """

    def __init__(self, hysteresis: int = 0):
        self.hysteresis = int(hysteresis)
        self.active = False
        self.steps = 0          # steps of the current episode with the condition
        self.total_steps = 0    # steps with the condition over the run
        self.episodes = 0
        self._since = 0.0
        self._absent = 0
        self._what = ""
        self._last_seen = 0.0

    def update(self, present: bool, t: float, what: str = "") -> Optional[ConditionEvent]:
        """The verdict of one step at time ``t``; ``what`` says what the condition is about when present."""
        if present:
            self.total_steps += 1
            self._absent = 0
            self._last_seen = t
            if what:
                self._what = what
            if not self.active:
                self.active, self.steps, self._since = True, 1, t
                self.episodes += 1
                return ConditionEvent("started", what, 1, t, 0.0, self.episodes)
            self.steps += 1
            return None
        if not self.active:
            return None
        self._absent += 1
        if self._absent <= self.hysteresis:
            return None
        self.active = False
        return ConditionEvent("ended", self._what, self.steps, self._since, self._last_seen - self._since,
                              self.episodes)
