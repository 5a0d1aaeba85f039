"""Leg limits: length range and speed limit, and the null-space task that keeps legs inside.

Two ways to give them:

- **absolute** (``LegLimits(l_min, l_max, v_max, margin)``): one range for every leg of every segment, m;
- **relative to the arm** (:meth:`LegLimits.for_arm`, the default of the parameter files and the nodes): each
  segment's range follows its own size, l_min_i = ``l_min_ratio`` x the shortest home leg of segment i and
  l_max_i = ``l_max_ratio`` x its longest home leg, with a band ``margin_ratio`` x (l_max_i - l_min_i). A home
  pose is then inside its limits by construction, for any N and either preset. An absolute value given for
  one of l_min / l_max / margin replaces the relative one for every segment (the user's absolute limits win).
  The speed limit v_max is always absolute (m/s): it is the actuators' rating.

The relative defaults cover, with about 1.5x of headroom, every leg length seen in the switching runs of the
five trajectories without limits (measured, README "Limits that scale with the arm"): legs went from 0.57 to
4.6 x their segment's home legs at N = 20, and from 0.032 to 6.9 x at N = 100 (paper preset with alpha = 0.95,
the default before alpha followed N, whose segment 1 is 19 um tall and deep on the squat side of the fold);
hence l_min_ratio = 0.02 and l_max_ratio = 6 (the reach checked before a run, every leg of every segment at its
l_max, is then 37.8 m at N = 20 from ``paper``, 30 m with the former absolute l_max = 1.5 m).

v_max = 10 m/s lets all five paper trajectories run from both presets at N = 20 and slows only the first
40 ms of ``reach`` from the ``paper`` home, where K |E| = 90 m/s asks segment 1 for 133 m/s.
"""
from dataclasses import dataclass, field
from functools import cached_property
from typing import Optional

import numpy as np

#: Defaults of the relative limits (see the module docstring).
L_MIN_RATIO = 0.02
L_MAX_RATIO = 6.0
MARGIN_RATIO = 0.02
V_MAX = 10.0


def _per_segment(x):
    """(N, 1) column of a per-segment array (for (N, 6) leg arrays), or the scalar itself."""
    return x if np.ndim(x) == 0 else np.asarray(x, dtype=float)[:, None]


@dataclass(frozen=True)
class LegLimits:
    """Actuator limits of every leg.

    :ivar l_min: shortest leg, m (with per-segment limits: the smallest of them).
    :ivar l_max: longest leg, m (with per-segment limits: the largest of them).
    :ivar v_max: largest leg speed |dl/dt|, m/s.
    :ivar margin: width of the band inside each length limit where the null-space task acts, m (with
        per-segment limits: the smallest).
    :ivar segment_l_min, segment_l_max, segment_margin: (N,) per-segment values, m, or None (absolute limits:
        the scalars hold for every segment). Made by :meth:`for_arm`.
    """

    l_min: float = 0.08
    l_max: float = 1.5
    v_max: float = V_MAX
    margin: float = 0.02
    segment_l_min: Optional[np.ndarray] = field(default=None, compare=False, repr=False)
    segment_l_max: Optional[np.ndarray] = field(default=None, compare=False, repr=False)
    segment_margin: Optional[np.ndarray] = field(default=None, compare=False, repr=False)

    def __post_init__(self):
        for name in ("l_min", "l_max", "v_max"):
            v = getattr(self, name)
            if not np.isfinite(v) or v <= 0:
                raise ValueError(f"leg limit {name} must be finite and > 0, got {v!r}")
        lo, hi, m = np.broadcast_arrays(*(np.atleast_1d(np.ravel(x)).astype(float)
                                          for x in (self.lo, self.hi, self.band)))
        where = (lambda i: f" at segment {i + 1}") if self.per_segment else (lambda i: "")
        bad = np.flatnonzero(~(lo < hi))
        if bad.size:
            i = bad[0]
            raise ValueError(f"leg limits need l_min < l_max{where(i)}, got l_min={lo[i]:g} l_max={hi[i]:g}")
        bad = np.flatnonzero(~((m >= 0) & (2 * m < hi - lo)))
        if bad.size:
            raise ValueError(f"leg limit margin {m[bad[0]]:g}{where(bad[0])} must be >= 0 and leave room between "
                             "the limits")

    @classmethod
    def for_arm(cls, arm, l_min=None, l_max=None, v_max=V_MAX, margin=None, l_min_ratio=L_MIN_RATIO,
                l_max_ratio=L_MAX_RATIO, margin_ratio=MARGIN_RATIO):
        """Limits that scale with the arm: each segment's range relative to its own home legs.

        :param arm: :class:`~octo_ros.kinematics.ArmModel`.
        :param l_min, l_max, margin: absolute values, m, that replace the relative ones for every segment
            (None: relative).  :param v_max: m/s (absolute).
        :param l_min_ratio: l_min_i = ratio x the shortest home leg of segment i, in (0, 1].
        :param l_max_ratio: l_max_i = ratio x the longest home leg of segment i, >= 1.
        :param margin_ratio: band width = ratio x (l_max_i - l_min_i), in [0, 0.5).
        :return: a :class:`LegLimits`; plain absolute limits when l_min, l_max and margin are all given.
        :raises ValueError: ratios out of range, or limits that contradict each other (one line).
        """
        if not 0 < l_min_ratio <= 1:
            raise ValueError(f"leg limit l_min_ratio must be in (0, 1], got {l_min_ratio!r}")
        if not 1 <= l_max_ratio < np.inf:
            raise ValueError(f"leg limit l_max_ratio must be finite and >= 1, got {l_max_ratio!r}")
        if not 0 <= margin_ratio < 0.5:
            raise ValueError(f"leg limit margin_ratio must be in [0, 0.5), got {margin_ratio!r}")
        if l_min is not None and l_max is not None and margin is not None:
            return cls(float(l_min), float(l_max), float(v_max), float(margin))
        home = arm.home_legs()
        lo = np.full(arm.N, float(l_min)) if l_min is not None else l_min_ratio * home.min(axis=1)
        hi = np.full(arm.N, float(l_max)) if l_max is not None else l_max_ratio * home.max(axis=1)
        m = np.full(arm.N, float(margin)) if margin is not None else margin_ratio * np.maximum(hi - lo, 0.0)
        return cls(float(lo.min()), float(hi.max()), float(v_max), float(m.min()), lo, hi, m)

    # ------------------------------------------------------------------ per-segment views
    @property
    def per_segment(self):
        """True when the length limits differ between segments (made by :meth:`for_arm`)."""
        return self.segment_l_min is not None

    @property
    def lo(self):
        """l_min as an (N, 1) column (per-segment limits) or a scalar, m."""
        return self.l_min if self.segment_l_min is None else _per_segment(self.segment_l_min)

    @property
    def hi(self):
        """l_max as an (N, 1) column (per-segment limits) or a scalar, m."""
        return self.l_max if self.segment_l_max is None else _per_segment(self.segment_l_max)

    @property
    def band(self):
        """margin as an (N, 1) column (per-segment limits) or a scalar, m."""
        return self.margin if self.segment_margin is None else _per_segment(self.segment_margin)

    def l_max_of_segments(self, N):
        """(N,) l_max of every segment, m (e.g. for the reach of the straight arm)."""
        return np.broadcast_to(np.ravel(self.hi) if self.per_segment else self.l_max, (N,)).astype(float)

    # ------------------------------------------------------------------ tasks and clamps
    def band_rates(self, legs, gain):
        """Leg rates that push legs inside the band [l_min + margin, l_max - margin] (zero inside it).

        :param legs: (N, 6) leg lengths, m.  :param gain: 1/s.
        :return: (N, 6) rates, m/s.
        """
        lo, hi = self._band_limits
        return gain * (np.clip(legs, lo, hi) - legs)

    @cached_property
    def _band_limits(self):
        """(l_min + margin, l_max - margin), columns (N, 1) or scalars, m (computed once: the limits are frozen)."""
        return self.lo + self.band, self.hi - self.band

    def clamp_lengths(self, legs, legs_next):
        """Stop legs at the length limits: a leg moving past l_min / l_max stops there, one already beyond it
        (e.g. at home) stays where it is and never jumps to the limit.

        :param legs: (N, 6) current leg lengths, m.  :param legs_next: (N, 6) lengths the step would give, m.
        :return: (legs (N, 6) m, clamped (N, 6) bool).
        """
        lo, hi = self.lo, self.hi
        length = ((legs_next < lo) & (legs_next < legs)) | ((legs_next > hi) & (legs_next > legs))
        if np.any(length):
            legs_next = np.where(length & (legs_next < lo), np.maximum(np.minimum(lo, legs), legs_next), legs_next)
            legs_next = np.where(length & (legs_next > hi), np.minimum(np.maximum(hi, legs), legs_next), legs_next)
        return legs_next, length

    def violations(self, legs, tol=0.0):
        """Boolean (N, 6) mask of legs outside [l_min, l_max] (by more than ``tol``)."""
        return (legs < self.lo - tol) | (legs > self.hi + tol)
