"""Leg limits: length range and speed limit, and the null-space task that keeps legs inside.

The defaults let all five paper trajectories run from both presets (measured without limits over the
20 runs of N = 20, K = 20, dt = 1 ms: legs 0.140 m to 1.133 m; leg speeds below 3.7 m/s except the
first 40 ms of ``reach`` from the ``paper`` home, where K |E| = 90 m/s asks segment 1 for 133 m/s).
With v_max = 10 m/s that approach is slowed by the controller (it scales the step and reports it), the
run still reaches all waypoints, and nothing else is touched.
"""
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class LegLimits:
    """Actuator limits of every leg.

    :ivar l_min: shortest leg, m.  :ivar l_max: longest leg, m.
    :ivar v_max: largest leg speed |dl/dt|, m/s.
    :ivar margin: width of the band inside each length limit where the null-space task acts, m.
    """

    l_min: float = 0.08
    l_max: float = 1.5
    v_max: float = 10.0
    margin: float = 0.02

    def __post_init__(self):
        for name in ("l_min", "l_max", "v_max"):
            v = getattr(self, name)
            if not np.isfinite(v) or v <= 0:
                raise ValueError(f"leg limit {name} must be finite and > 0, got {v!r}")
        if self.l_min >= self.l_max:
            raise ValueError(f"leg limits need l_min < l_max, got l_min={self.l_min} l_max={self.l_max}")
        if self.margin < 0 or 2 * self.margin >= self.l_max - self.l_min:
            raise ValueError(f"leg limit margin {self.margin} must be >= 0 and leave room between the limits")

    def band_rates(self, legs, gain):
        """Leg rates that push legs inside the band [l_min + margin, l_max - margin] (zero inside it).

        :param legs: (N, 6) leg lengths, m.  :param gain: 1/s.
        :return: (N, 6) rates, m/s.
        """
        lo = self.l_min + self.margin
        hi = self.l_max - self.margin
        return gain * (np.clip(legs, lo, hi) - legs)

    def clamp_lengths(self, legs, legs_next):
        """Stop legs at the length limits: a leg moving past l_min / l_max stops there, one already beyond it
        (e.g. at home) stays where it is and never jumps to the limit.

        :param legs: (N, 6) current leg lengths, m.  :param legs_next: (N, 6) lengths the step would give, m.
        :return: (legs (N, 6) m, clamped (N, 6) bool).
        """
        lo, hi = self.l_min, self.l_max
        length = ((legs_next < lo) & (legs_next < legs)) | ((legs_next > hi) & (legs_next > legs))
        if np.any(length):
            legs_next = np.where(length & (legs_next < lo), np.maximum(np.minimum(lo, legs), legs_next), legs_next)
            legs_next = np.where(length & (legs_next > hi), np.minimum(np.maximum(hi, legs), legs_next), legs_next)
        return legs_next, length

    def violations(self, legs, tol=0.0):
        """Boolean (N, 6) mask of legs outside [l_min, l_max] (by more than ``tol``)."""
        return (legs < self.l_min - tol) | (legs > self.l_max + tol)
