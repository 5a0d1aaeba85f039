"""The controller's bypass of a silent last segment: segment N has no segment above it to bridge it.

The controller hears only segment N's chain. When that chain stays away ``timeout`` while tip poses keep
coming (a tip pose newer than the last chain has been waiting that long), it starts *listening* to segment
N-1's chain too; once N-1's chain has been ahead of N's for ``timeout`` more, segment N counts as *silent* and
N-1's chains are used with a gap at N (an all-NaN pose: the segment-loss policy then holds or continues,
:mod:`octo_ros.policy.segment_loss`). As soon as a chain of segment N comes again, the bypass ends.

Times are wall ns of a monotonic clock; stamps are integer ns. The class only decides; the node subscribes,
unsubscribes and logs what :meth:`ChainBypass.watch` and the ``on_*`` methods return.
"""
from __future__ import annotations

from typing import Optional

__all__ = ["ChainBypass"]


class ChainBypass:
    """:param timeout: wall s (the controller's ``chain_timeout``)."""

    def __init__(self, timeout: float):
        self.timeout_ns = int(round(float(timeout) * 1e9))
        self.newest_chain_ns = -1     # stamp of the newest chain of segment N
        self.newest_tip_ns = -1       # stamp of the newest tip pose
        self.listening = False        # subscribed to segment N-1's chain
        self.silent = False           # segment N counts as silent: N-1's chains are used with a gap
        self._tip_ahead = None        # wall ns since the first tip pose newer than the last chain of N
        self._bypass_ahead = None     # wall ns since N-1's chain is newer than N's
        self._pending = {}            # stamp ns -> chain of N-1 (with the gap) not used yet

    def on_chain(self, ns: int, restart: bool = False) -> bool:
        """A chain of segment N: it is heard (its chain may lag the tip poses, in real time by N hops, but it
        is not silent). Returns True when a bypass was on and ends now (unsubscribe)."""
        self.newest_chain_ns = ns if restart else max(ns, self.newest_chain_ns)
        self._tip_ahead = None
        if not self.listening:
            return False
        self.stop()
        return True

    def on_tip(self, ns: int, now_ns: int, restart: bool = False) -> None:
        """A tip pose stamped ``ns`` arrived at wall time ``now_ns``."""
        if ns > self.newest_tip_ns or restart:
            self.newest_tip_ns = ns
        if self._tip_ahead is None and ns > self.newest_chain_ns:
            self._tip_ahead = now_ns

    def on_bypass_chain(self, ns: int, chain, now_ns: int, answered_ns: int) -> Optional[tuple]:
        """A chain of segment N-1 (already with the gap at N) stamped ``ns``: returns it to be used now (segment N
        silent), or None (kept for when N turns silent, or too old)."""
        if ns <= answered_ns or ns <= self.newest_chain_ns:
            return None
        if self._bypass_ahead is None:
            self._bypass_ahead = now_ns
        if self.silent:
            return chain
        self._pending = {ns: chain}
        return None

    def watch(self, now_ns: int):
        """The periodic check: ``("listen", waited s)`` when the bypass should start, ``("silent", waited s,
        (ns, chain) or None)`` when segment N turns silent (with the newest N-1 chain to use), else None."""
        if (not self.listening and self._tip_ahead is not None and self.newest_chain_ns >= 0
                and now_ns - self._tip_ahead >= self.timeout_ns):
            self.listening = True
            return ("listen", (now_ns - self._tip_ahead) * 1e-9)
        if (self.listening and not self.silent and self._bypass_ahead is not None
                and now_ns - self._bypass_ahead >= self.timeout_ns):
            self.silent = True
            newest = None
            if self._pending:
                ns = max(self._pending)
                newest = (ns, self._pending[ns])
            self._pending = {}
            return ("silent", (now_ns - self._bypass_ahead) * 1e-9, newest)
        return None

    def stop(self) -> None:
        """End the bypass (segment N is heard again, or the node starts over)."""
        self.listening = False
        self.silent = False
        self._bypass_ahead = None
        self._pending = {}
