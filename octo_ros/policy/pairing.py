"""The controller's input rule: each state's chain paired with a tip pose by stamp.

A state is answered once its chain (the N local poses, stamp t_k) and a tip pose are both in:

- ``max_age_ns`` = 0 (lock-step): the tip pose of the same stamp t_k; the state waits for it.
- ``max_age_ns`` > 0 (a camera with rate or latency): the newest tip pose stamped in [t_k - max_age, t_k],
  at once; without one the state is answered by holding the arm (``stale``).
- while the camera is silent (the node's tip watchdog decides): a state without its tip pose is held (``silent``).

Chains remember when they first arrived (a resent chain keeps its first time), so that the tip watchdog
measures how long a chain has waited.
"""
from __future__ import annotations

from typing import NamedTuple, Optional

__all__ = ["Pairing", "StampPairing"]


class Pairing(NamedTuple):
    """What to do with a state: ``kind`` is ``wait`` (nothing yet), ``control`` (chain and tip given), ``stale``
    (no tip pose within the age: hold) or ``silent`` (the camera is silent: hold)."""

    kind: str
    chain: Optional[tuple] = None   #: (pq (N, 7), gaps (N,)) of the state
    tip: Optional[object] = None    #: the tip pose row (7,) paired with it
    tip_ns: int = -1                #: the stamp of that tip pose (the chain's own in lock-step; older with an age)


class StampPairing:
    """Chains and tip poses waiting for each other, keyed by stamp (integer ns).

    :param max_age_ns: 0, or the oldest tip pose (ns before the chain's stamp) that may answer a state.
    :param keep: at most this many chains / tip poses are kept; past it the oldest are dropped down to ``trim_to``.
    """

    def __init__(self, max_age_ns: int = 0, keep: int = 1000, trim_to: int = 100):
        self.max_age_ns = int(max_age_ns)
        self.keep, self.trim_to = int(keep), int(trim_to)
        self.chains: dict = {}     # stamp ns -> (pq, gaps) waiting for a tip pose
        self.arrival: dict = {}    # stamp ns -> wall ns the chain first arrived
        self.tips: dict = {}       # stamp ns -> tip pose row waiting for its chain

    def add_chain(self, ns: int, chain: tuple, wall_ns: int) -> None:
        """A chain for the state ``ns`` (first arrival at ``wall_ns``; a resend keeps the first)."""
        self.chains[ns] = chain
        self.arrival.setdefault(ns, wall_ns)
        if len(self.chains) > self.keep:
            for old in sorted(self.chains)[:-self.trim_to]:
                del self.chains[old]
                self.arrival.pop(old, None)

    def add_tip(self, ns: int, row) -> bool:
        """A tip pose stamped ``ns``; True if a chain of that stamp waits for it."""
        self.tips[ns] = row
        if len(self.tips) > self.keep:
            for old in sorted(self.tips)[:-self.trim_to]:
                del self.tips[old]
        return ns in self.chains

    def pair(self, ns: int, vision_silent: bool = False) -> Pairing:
        """The verdict for state ``ns``; a state answered (control or hold) is forgotten with the ones before it."""
        chain = self.chains.get(ns)
        if chain is None:
            return Pairing("wait")
        tip = self.tips.get(ns)
        if tip is None and vision_silent:
            self.forget(ns)
            return Pairing("silent", chain)
        if tip is None and self.max_age_ns > 0:
            older = [s for s in self.tips if ns - self.max_age_ns <= s <= ns]
            if not older:
                self.forget(ns)
                return Pairing("stale", chain)
            tip_ns = max(older)
            tip = self.tips[tip_ns]
        else:
            tip_ns = ns
        if tip is None:
            return Pairing("wait")
        self.forget(ns)
        return Pairing("control", chain, tip, tip_ns)

    def forget(self, ns: int) -> None:
        """Drop the chains up to ``ns`` and the tip poses too old for any later state."""
        for s in [s for s in self.chains if s <= ns]:
            del self.chains[s]
            self.arrival.pop(s, None)
        for s in [s for s in self.tips if s < ns - self.max_age_ns]:
            del self.tips[s]

    def waiting(self, after_ns: int) -> list:
        """Stamps of the chains after ``after_ns`` still waiting for a tip pose."""
        return [s for s in self.chains if s > after_ns]

    def overdue(self, after_ns: int, now_ns: int, timeout_ns: int):
        """The camera's silence: (newest waiting stamp, wall ns waited) when a chain after ``after_ns`` has waited
        ``timeout_ns`` for its tip pose, else None."""
        waiting = self.waiting(after_ns)
        if not waiting:
            return None
        waited = now_ns - self.first_arrival(waiting, now_ns)
        return (max(waiting), waited) if waited >= timeout_ns else None

    def first_arrival(self, stamps, now_ns: int) -> int:
        """The earliest wall ns at which one of the chains ``stamps`` arrived (``now_ns`` if none is known)."""
        return min((self.arrival.get(s, now_ns) for s in stamps), default=now_ns)

    def clear(self, keep_tip_stamps=(0,)) -> None:
        """Forget every chain, and every tip pose but those stamped ``keep_tip_stamps`` (a restart)."""
        self.chains.clear()
        self.arrival.clear()
        self.tips = {s: m for s, m in self.tips.items() if s in keep_tip_stamps}
