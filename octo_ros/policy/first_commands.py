"""When the real-time simulator's clock starts: once every segment has its first command, or after a wait.

A physical arm at rest does not move before its nervous system has spoken once. The real-time simulator
publishes state 0 and waits, at rest, for the controller's answer to it: its clock starts once every segment has
a command, or, should some stay silent (a segment or the controller not up), once ``wait_s`` has passed. The first
pass through a graph just built takes one or two ticks of 20 ms at N = 20 in one process; a clock started with
state 0 spent them holding while the actuators moved on the first command's later points and the controller's
first answers came late (README "Real time").
"""
from __future__ import annotations

import numpy as np

__all__ = ["FirstCommands"]


class FirstCommands:
    """:param N: number of segments.  :param wait_s: longest wait for the first commands, s (0: start at once).
    :param start_ns: wall time state 0 was published, ns."""

    def __init__(self, N: int, wait_s: float, start_ns: int):
        if not wait_s >= 0:
            raise ValueError(f"the wait for the first commands must be >= 0 s, got {wait_s!r}")
        self.have = np.zeros(int(N), dtype=bool)
        self.wait_ns = int(round(float(wait_s) * 1e9))
        self.start_ns = int(start_ns)

    @property
    def complete(self) -> bool:
        """Every segment has its first command."""
        return bool(self.have.all())

    def offer(self, i: int) -> bool:
        """A command of segment ``i`` (0-based) came; True once every segment has one (the clock starts)."""
        self.have[i] = True
        return self.complete

    def due(self, now_ns: int) -> str | None:
        """At wall time ``now_ns``: ``"start"`` (no wait, every segment commanded, or the wait over: the clock
        starts without the silent ones) or ``"resend"`` (still waiting: publish state 0 again)."""
        if self.complete or int(now_ns) - self.start_ns >= self.wait_ns:
            return "start"
        return "resend"

    def waited_s(self, now_ns: int) -> float:
        """Wall seconds since state 0 was published."""
        return (int(now_ns) - self.start_ns) * 1e-9

    def missing(self) -> np.ndarray:
        """0-based indices of the segments without a first command."""
        return np.flatnonzero(~self.have)
