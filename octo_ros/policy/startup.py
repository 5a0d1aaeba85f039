"""Start-up of a graph of node processes: which processes to start again when the graph does not come up.

Before the first step the launcher waits until every link of the graph is discovered (the collector's view,
:meth:`~octo_ros.launch.collector.Collector.missing_nodes`). Now and then a node process's links never come. In
the test suite's 4-segment process graphs (a graph is up in 0.3-3 s) this happened in about one full suite run in
three (the project's CI on ee6a904, a clean-clone CI of session 9, one of two full runs in session 10), each
time at one graph's start: once one segment's chain publisher and its subscription to a neighbour's pose stayed
undiscovered for the whole 90 s wait while the rest of its node was discovered; once, after a start the collector
saw complete, both neighbours of segment_02 never heard it and no state came for 30 s. 400 starts of the same
graph in a loop (a scratch script, not committed) never showed it, so its cause is not known. Discovery that made
no progress for ``stall_after`` wall seconds does not come later: the nodes still missing are started again (a new
process, a new DDS participant, discovered afresh), each at most ``max_restarts`` times, before the launcher gives
up at its discovery timeout. A node that is merely slow (a new interpreter importing numpy and rclpy for seconds)
is not touched while anything else in the graph comes up, since any change in what is missing restarts the count.
The launcher applies the same watch to the second case: segments their neighbours never heard while no state has
been recorded since the start (:meth:`~octo_ros.launch.collector.Collector.never_heard_at_start`).
"""
from __future__ import annotations

from dataclasses import dataclass, field

__all__ = ["StartupWatch"]


@dataclass
class StartupWatch:
    """Decides which nodes to start again while a graph of node processes comes up.

    :ivar stall_after: wall seconds with the same nodes missing before they are started again (> 0).
    :ivar max_restarts: restarts per node during the start-up (>= 0; 0: never).
    :ivar restarts: node name -> times it was started again so far.
    """

    stall_after: float = 15.0
    max_restarts: int = 2
    restarts: dict = field(default_factory=dict)

    def __post_init__(self):
        if not self.stall_after > 0:
            raise ValueError(f"stall_after must be > 0 s, got {self.stall_after!r}")
        if self.max_restarts < 0:
            raise ValueError(f"max_restarts must be >= 0, got {self.max_restarts!r}")
        self._missing = frozenset()
        self._since = None

    def due(self, now: float, missing) -> list:
        """The nodes to start again now.

        :param now: wall time, s (monotonic).
        :param missing: names of the nodes some of whose expected links are not discovered yet.
        :return: sorted names, each counted in :attr:`restarts`; empty while the missing set changes, before it
            has stayed the same for ``stall_after`` s, and for nodes already started again ``max_restarts``
            times. After a restart the wait starts over.
        """
        missing = frozenset(missing)
        if missing != self._missing or self._since is None:
            self._missing, self._since = missing, now
            return []
        if not missing or now - self._since < self.stall_after:
            return []
        self._since = now
        due = sorted(n for n in missing if self.restarts.get(n, 0) < self.max_restarts)
        for n in due:
            self.restarts[n] = self.restarts.get(n, 0) + 1
        return due
