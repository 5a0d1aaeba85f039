"""What the controller does while segments are missing from the chain (DESIGN.md section 3, faults).

A segment that falls silent is bridged by the one above it, which relays the chain with a gap there (an
all-NaN pose). The controller never commands a segment it cannot hear (the simulator holds it still), and by
``policy``:

- ``hold``: every state is answered with zero rates for the segments heard, the whole arm held, until the
  chain is whole again;
- ``continue``: tracking goes on with the others. The lost segment's legs are held, so its pose is fixed: it is
  recovered once, when the segment is first missed, by Eq. 15 from the tip pose and the other N-1 local poses
  (:func:`octo_ros.kinematics.chain.recover_local`) when it is the only gap, else its last pose heard.

Either way a lost segment is told where the controller believes it is (:meth:`SegmentLossPolicy.estimates`,
published on ``segment_NN/pose_hint``): a segment that lost its pose (its legs have no pose from its own
history, :class:`~octo_ros.sim.proprioception.Proprioception`) starts its search there.

Poses are (7,) rows (px, py, pz, qx, qy, qz, qw), as they travel in the chain.
"""
from __future__ import annotations

from typing import NamedTuple, Optional

import numpy as np

from octo_ros.kinematics.chain import recover_local
from octo_ros.kinematics.quaternion import matrix_pq, pq_to_matrices

__all__ = ["LossVerdict", "SegmentLossPolicy", "POLICIES"]

#: The values of ``on_segment_loss``.
POLICIES = ("hold", "continue")

_IDENTITY_ROW = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0)


class LossVerdict(NamedTuple):
    """The answer for one state."""

    pq: Optional[np.ndarray]   #: (N, 7) poses to control with (the lost ones as held), or None: hold the arm
    why: str                   #: why the arm is held ("" when pq is given)
    newly: np.ndarray          #: (N,) bool, segments lost at this state
    back: np.ndarray           #: (N,) bool, segments heard again at this state


class SegmentLossPolicy:
    """The lost-segment bookkeeping of the controller.

    :param G_T_0: (4, 4) pose of the arm's base.  :param N: number of segments.
    :param policy: ``hold`` or ``continue`` (may be changed at run time).
    """

    def __init__(self, G_T_0, N: int, policy: str = "hold"):
        if policy not in POLICIES:
            raise ValueError(f"on_segment_loss = {policy!r}; valid: {', '.join(POLICIES)}")
        self.G_T_0 = np.asarray(G_T_0, dtype=float)
        self.N = int(N)
        self.policy = policy
        self.reset()

    def reset(self) -> None:
        """Forget every pose heard and every loss."""
        self.known = np.full((self.N, 7), np.nan)   # newest pose heard of each segment (a lost one: as held)
        self.lost = np.zeros(self.N, dtype=bool)     # segments missing from the chain, as last answered
        self.residual = 0.0                          # |p| Eq. 15 recovery - last pose heard of a lost segment, m

    def heard(self, pq: np.ndarray, gaps: np.ndarray) -> None:
        """A chain arrived: remember the poses it carries."""
        self.known[~gaps] = pq[~gaps]

    def update(self, pq: np.ndarray, gaps: np.ndarray, G_T_tip: np.ndarray) -> LossVerdict:
        """The state with chain ``pq`` (N, 7) and ``gaps`` (N,) bool, measured tip pose ``G_T_tip`` (4, 4)."""
        newly = gaps & ~self.lost
        back = self.lost & ~gaps
        if newly.any() and gaps.sum() == 1:
            i = int(np.flatnonzero(gaps)[0])
            before = self.known[i].copy()
            self.known[i] = matrix_pq(self._eq15(pq, i, G_T_tip))
            if np.all(np.isfinite(before)):
                self.residual = float(np.linalg.norm(self.known[i, :3] - before[:3]))
        self.lost = gaps.copy()
        if not gaps.any():
            return LossVerdict(pq, "", newly, back)
        names = ", ".join(self.lost_names())
        if self.policy == "hold" or gaps.all():
            return LossVerdict(None, f"{names} lost (gap in the chain); on_segment_loss = {self.policy}", newly, back)
        if not np.all(np.isfinite(self.known[gaps])):
            return LossVerdict(None, f"{names} lost before its pose was ever heard", newly, back)
        return LossVerdict(np.where(gaps[:, None], self.known, pq), "", newly, back)

    def estimates(self, pq: np.ndarray, gaps: np.ndarray, G_T_tip: np.ndarray, commanded=None):
        """Where each segment missing from this state's chain is believed to be: the pose hints of the lost segments.

        The only gap: Eq. 15 from this state's tip and the other N-1 poses (:func:`~octo_ros.kinematics.chain.
        recover_local`), exact while the tip is (the arm held still by ``hold``, or moving with an exact tip). With
        several gaps Eq. 15 has too many unknowns: the pose the last command sent to the segment drives it to
        (``commanded``; a lost segment gets no command, so its legs end on that command's last set-points where
        v_max let them), else its last pose heard.

        :param pq: (N, 7) the chain's poses (NaN rows at the gaps).  :param gaps: (N,) bool.
        :param G_T_tip: (4, 4) the tip pose of the state.
        :param commanded: (N, 4, 4) the pose of each segment's last command (NaN: none), or None.
        :return: (indices (k,) 0-based, poses (k, 4, 4)) of the gaps with an estimate (k may be 0).
        """
        idx = np.flatnonzero(gaps)
        if len(idx) == 1 and np.all(np.isfinite(G_T_tip)):
            return idx, self._eq15(pq, int(idx[0]), G_T_tip)[None]
        poses = np.full((len(idx), 4, 4), np.nan) if commanded is None else np.asarray(commanded, dtype=float)[idx]
        use_heard = ~np.isfinite(poses).all(axis=(1, 2)) & np.isfinite(self.known[idx]).all(axis=1)
        if use_heard.any():
            poses[use_heard] = pq_to_matrices(self.known[idx[use_heard]])
        ok = np.isfinite(poses).all(axis=(1, 2))
        return idx[ok], poses[ok]

    def _eq15(self, pq, i, G_T_tip):
        """(4, 4) segment i's (0-based) local pose by Eq. 15 from the tip and the chain ``pq`` (N, 7), its row i
        ignored (:func:`~octo_ros.kinematics.chain.recover_local`)."""
        filled = pq.copy()
        filled[i] = _IDENTITY_ROW
        return recover_local(G_T_tip, pq_to_matrices(filled), i, self.G_T_0)

    def lost_names(self) -> list:
        """``segment_NN`` of every segment lost."""
        return [f"segment_{i + 1:02d}" for i in np.flatnonzero(self.lost)]
