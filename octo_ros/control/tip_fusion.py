"""The tip pose of a state from a camera that measures it late or seldom: Eq. 15 used as stamped.

A tip camera at 30 Hz with 20 ms latency hands the controller, at the state t_k, a tip pose taken at some
t_c up to ~50 ms earlier. Used as if it were of t_k, it puts the tip where it was: on the ellipse at 1.5 m/s
that is 50-75 mm behind, and the whole arm's global frames (Eq. 15 back from that tip) are moved with it
(71 mm rms in lock-step with ``config/examples/camera_30hz.yaml`` before this module).

What the camera measures that the segments cannot is where the arm is in the world: the base frame. The
segments' chain of local poses at the camera's own stamp gives it, Eq. 15 down to segment 0:

    oMbase(t_c) = oMtip(t_c) (0M1(t_c) ... N-1MN(t_c))^-1

and the tip at the state t_k is that base carried up the chain of t_k (Eq. 8):

    oMtip(t_k) = oMbase 0M1(t_k) ... N-1MN(t_k).

With an exact camera of the same stamp this is the measured tip (the controller then uses it as is). With a
noisy one, ``tau`` > 0 low-pass filters the base estimates over the camera's measurements (time constant tau,
simulated s; position averaged, rotation moved along the geodesic): the base of a fixed arm does not move, so
the filter removes the noise without adding lag to the tip, which still moves with the chain at every state.
A base that does move (a mobile platform) is followed with lag ~tau; keep tau at 0 there.
"""
from __future__ import annotations

import math

import numpy as np

from octo_ros.kinematics.chain import back_propagate, chain
from octo_ros.kinematics.so3 import exp_so3, log_so3

__all__ = ["TipFusion"]


class TipFusion:
    """The base frame from stamped camera tips and the chains of the same stamps; the tip of any later chain.

    :param tau: time constant of the base estimate's low-pass filter, s (0: each measurement replaces it).
    :param keep: chains kept by stamp for tips that come after them (at least the camera's age in states).
    """

    def __init__(self, tau: float = 0.0, keep: int = 64):
        if not (tau >= 0.0 and math.isfinite(tau)):
            raise ValueError(f"tau must be a finite number of seconds >= 0, got {tau!r}")
        self.tau = float(tau)
        self.keep = int(keep)
        self.reset()

    def reset(self) -> None:
        """Forget the chains, the pending tips and the base estimate (a restart)."""
        self._chains: dict = {}      # stamp ns -> (N, 4, 4) local poses
        self._tips: dict = {}        # stamp ns -> (4, 4) oMtip waiting for its chain
        self.oMbase = None           # (4, 4) the base estimate, or None before the first pair
        self.base_ns = -1            # stamp of the newest measurement in it
        self.updates = 0             # measurements used

    def add_chain(self, ns: int, local_T) -> None:
        """The complete chain ((N, 4, 4) local poses i-1_T_i, no gap) of the state stamped ``ns`` (int ns);
        a camera tip of that stamp waiting for it updates the base."""
        self._chains[ns] = np.asarray(local_T, dtype=float)
        if len(self._chains) > self.keep:
            for old in sorted(self._chains)[:-self.keep]:
                del self._chains[old]
        oMtip = self._tips.pop(ns, None)
        if oMtip is not None:
            self._update(ns, oMtip)

    def add_tip(self, ns: int, oMtip) -> None:
        """A camera tip pose ((4, 4) oMtip) stamped ``ns``: used now if its chain is known, else when it comes."""
        oMtip = np.asarray(oMtip, dtype=float)
        if ns in self._chains:
            self._update(ns, oMtip)
            return
        self._tips[ns] = oMtip
        if len(self._tips) > self.keep:
            for old in sorted(self._tips)[:-self.keep]:
                del self._tips[old]

    def _update(self, ns: int, oMtip) -> None:
        """Eq. 15 at the camera's stamp: the base of this measurement, filtered into the estimate."""
        if ns <= self.base_ns:
            return                       # an older measurement than the estimate's: nothing new
        new = back_propagate(oMtip, self._chains[ns])[0]
        old = self.oMbase
        if old is None or self.tau == 0.0:
            self.oMbase = new
        else:
            w = 1.0 - math.exp(-(ns - self.base_ns) * 1e-9 / self.tau)
            out = np.array(old)
            out[:3, 3] += w * (new[:3, 3] - old[:3, 3])
            out[:3, :3] = old[:3, :3] @ exp_so3(w * log_so3(old[:3, :3].T @ new[:3, :3]))
            self.oMbase = out
        self.base_ns = ns
        self.updates += 1

    def tip(self, local_T):
        """Eq. 8 from the base estimate: (4, 4) oMtip of the chain ``local_T`` ((N, 4, 4)), or None before the
        first measurement was paired with its chain."""
        if self.oMbase is None:
            return None
        return chain(local_T, self.oMbase)[-1]
