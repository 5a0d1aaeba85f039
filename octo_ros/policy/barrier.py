"""The simulator's lock-step barrier: state k is stepped once every segment not lost has answered it.

Each segment's command for the current state is offered as it comes; the step is taken once every segment
holds one or is *lost* (its command did not come within the simulator's ``command_timeout``: it is held still
and no longer waited for, until a command for it comes again). The run is *armed* once a step was taken with
every segment answering: only then can a silent segment be declared lost (start-up discovery is not a loss).
"""
from __future__ import annotations

import numpy as np

__all__ = ["LockStepBarrier"]


class LockStepBarrier:
    """:param N: number of segments. A command is whatever the simulator steps with (kept as given)."""

    def __init__(self, N: int):
        self.N = int(N)
        self.cmd = [None] * self.N                           # commands answering the current state
        self.have = np.zeros(self.N, dtype=bool)
        self.lost = np.zeros(self.N, dtype=bool)
        self.armed = False

    def offer(self, i: int, command) -> bool:
        """The command of segment ``i`` (0-based) for the current state; True when the state can be stepped."""
        self.cmd[i] = command
        self.have[i] = True
        return self.ready()

    def ready(self) -> bool:
        """Some segment answered and every one answered or is lost."""
        return bool(self.have.any() and (self.have | self.lost).all())

    def take(self):
        """The commands to step with and the segments to hold: ([command or None for a lost segment] * N,
        (N,) bool or None); the barrier waits for the next state."""
        lost = self.lost
        cmd = [None if lost[i] else c for i, c in enumerate(self.cmd)]
        self.cmd = [None] * self.N
        self.have[:] = False
        if not lost.any():
            self.armed = True
        return cmd, (lost.copy() if lost.any() else None)

    def missing(self) -> np.ndarray:
        """0-based indices of the segments neither answered nor lost."""
        return np.flatnonzero(~self.have & ~self.lost)

    def mark_missing_lost(self) -> np.ndarray:
        """Declare every segment still without a command lost; returns the newly lost (N,) bool."""
        newly = ~self.have & ~self.lost
        self.lost |= newly
        return newly

    def rejoin(self, i: int) -> bool:
        """A command of segment ``i`` (0-based) came: True if it was lost (the barrier waits for it again)."""
        was = bool(self.lost[i])
        self.lost[i] = False
        return was

    def overdue(self, waited: float, since_sent: float, command_timeout: float, resend_period: float):
        """What to do about a state whose commands are not all in: ``"lose"`` (the run is armed and the state was
        published ``command_timeout`` ago: declare the missing segments lost), ``"resend"`` (it was last sent
        ``resend_period`` ago: publish it again, as at start-up discovery), or None. Nothing while every segment
        is lost (the simulator then paces itself).

        :param waited: s since the state was first published.  :param since_sent: s since it was last sent.
        :param command_timeout: s (0: never lose).  :param resend_period: s.
        """
        if self.lost.all():
            return None
        if self.armed and command_timeout > 0 and waited >= command_timeout:
            return "lose"
        if since_sent >= resend_period:
            return "resend"
        return None

    def skip(self) -> None:
        """Forget the commands offered for the current state (it is stepped some other way)."""
        self.have[:] = False
        self.cmd = [None] * self.N
