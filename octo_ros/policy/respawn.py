"""What a supervisor does when a node's process exits: respawn it, leave it dead, or end the run.

The rule of a robot's bringup (ros2 launch's ``respawn``, ``respawn_delay`` and ``respawn_max_retries``):
a node that exits is started again after ``delay`` seconds, at most ``max_retries`` times over the run
(negative: without limit), unless respawning is off. A node the run cannot go on without (``critical``: the
simulator holds the arm's state, and a new one would start the arm over) ends the run instead. The graph
itself copes with the gap meanwhile (segments bridge a silent neighbour, the simulator holds a segment that
is not commanded, the controller holds or continues): the supervisor only decides about processes.

Times are the caller's (monotonic wall seconds); nothing here touches a process.
"""
from __future__ import annotations

from typing import NamedTuple, Optional

__all__ = ["RespawnPolicy", "Exit"]


class Exit(NamedTuple):
    """The decision about one exit."""

    node: str
    code: Optional[int]     #: exit status (negative: killed by that signal), None if unknown
    t: float                #: when the exit was seen, caller's s
    action: str             #: "respawn" | "dead" (left dead) | "end" (the run ends)
    at: Optional[float]     #: respawn: when it is due, caller's s
    reason: str             #: one line: why this action

    def text(self) -> str:
        """One line a person can act on: which node, how it ended, what happens now."""
        how = ("exited" if self.code is None else f"exited with code {self.code}" if self.code >= 0
               else f"was killed by signal {-self.code}")
        return f"node process {self.node} {how}; {self.reason}"


class RespawnPolicy:
    """Respawn decisions for the node processes of one run (see the module docstring).

    :param respawn: start an exited node again (default True).
    :param delay: seconds between the exit and the new start (>= 0).
    :param max_retries: respawns allowed per node over the run (< 0: no limit).
    :param critical: nodes whose exit ends the run.
    """

    def __init__(self, respawn: bool = True, delay: float = 0.5, max_retries: int = 5,
                 critical=("simulator",)):
        if not delay >= 0:
            raise ValueError(f"respawn delay must be >= 0 s, got {delay!r}")
        self.respawn = bool(respawn)
        self.delay = float(delay)
        self.max_retries = int(max_retries)
        self.critical = frozenset(critical)
        self.retries = {}            # node -> respawns so far
        self.pending = {}            # node -> when its respawn is due
        self.exits = []              # every Exit, in order
        self.respawned = []          # (node, t) of every respawn started

    def exited(self, node: str, code: Optional[int], t: float) -> Exit:
        """A node's process exited at ``t``: the decision (also kept in :attr:`exits`)."""
        done = self.retries.get(node, 0)
        if node in self.critical:
            ex = Exit(node, code, t, "end", None, "the run cannot go on without it: ending the run")
        elif not self.respawn:
            ex = Exit(node, code, t, "dead", None, "respawn is off (--no-respawn): it stays down")
        elif 0 <= self.max_retries <= done:
            ex = Exit(node, code, t, "dead", None, f"respawned {done} time(s) already (respawn max retries "
                      f"{self.max_retries}): it stays down")
        else:
            at = t + self.delay
            self.pending[node] = at
            ex = Exit(node, code, t, "respawn", at, f"respawning it in {self.delay:g} s "
                      f"(respawn {done + 1}" + (f" of {self.max_retries})" if self.max_retries >= 0 else ")"))
        self.exits.append(ex)
        return ex

    def due(self, t: float) -> list:
        """The nodes whose respawn is due at ``t`` (each is counted as respawned and no longer pending)."""
        names = sorted(n for n, at in self.pending.items() if at <= t)
        for n in names:
            del self.pending[n]
            self.retries[n] = self.retries.get(n, 0) + 1
            self.respawned.append((n, t))
        return names
