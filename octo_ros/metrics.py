"""Tracking metrics of DESIGN.md section 4, computed from arrays of tip positions.

- :func:`rmse_curve`: rms distance from the tip samples to the reference curve (a dense polyline),
  the ``rmse_curve_m`` figure. Slice the tip samples from the moment the first waypoint is reached
  (:func:`first_reached_index`) before calling it.
- :func:`rmse_time`: rms of the distance between the tip and the time-parametrised reference p_d(t),
  the ``rmse_time_m`` figure.
- :func:`max_error` / :func:`max_error_time`: the largest of those distances, ``max_error_m``.
- :func:`paper_metric`: mean distance from the tip to the waypoint active at each control step,
  ``paper_metric_m`` (the paper's "average tracking error", measured in metres only).
- :func:`percent_of_length`: any of these as a percentage of the initial length L0.

Distances to the curve are exact distances to the piecewise-linear curve through the samples
(its segments, not only its vertices).
"""

from __future__ import annotations

import numpy as np

__all__ = [
    "distance_to_polyline",
    "first_reached_index",
    "max_error",
    "max_error_time",
    "paper_metric",
    "percent_of_length",
    "rmse_curve",
    "rmse_time",
]

# Number of (point, segment) pairs handled at once: each float64 work array of a chunk takes
# 8 * _PAIRS_PER_CHUNK bytes (16 MB); about six live at the peak, so a call stays near 100 MB.
_PAIRS_PER_CHUNK = 2_000_000
# Exact re-evaluation keeps this many best candidate segments per point from the fast screening.
_CANDIDATES = 8


def _as_points(a, what: str) -> np.ndarray:
    arr = np.asarray(a, dtype=float)
    if arr.ndim != 2 or arr.shape[1] != 3:
        raise ValueError(f"{what} must have shape (K, 3), got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{what} must hold finite numbers")
    return arr


def _segment_distance_sq(p: np.ndarray, a: np.ndarray, d: np.ndarray, dd: np.ndarray) -> np.ndarray:
    """Exact squared distances from points p (..., 3) to segments a + u d, u in [0, 1] (..., 3)."""
    w = p - a
    with np.errstate(divide="ignore", invalid="ignore"):
        u = np.where(dd > 0.0, np.einsum("...k,...k->...", w, d) / dd, 0.0)
    u = np.clip(u, 0.0, 1.0)
    r = w - u[..., None] * d
    return np.einsum("...k,...k->...", r, r)


def distance_to_polyline(points, polyline) -> np.ndarray:
    """Distance from each point to the nearest point of a piecewise-linear curve.

    The curve is the chain of straight segments joining consecutive vertices; a point's distance
    is the minimum over the segments of its distance to the segment (to its interior or to an end).

    :param points: The query points, (K, 3), m
    :param polyline: The vertices of the curve, (M, 3), m, M >= 1 (M = 1 is a single point)
    :return: The distances, (K,), m

    Method: a fast screening ranks the segments for each point by the expanded form
    |w|^2 - 2u w.d + u^2 |d|^2 (matrix products over chunks of points, memory bounded by
    _PAIRS_PER_CHUNK pairs); the best few candidates are then re-evaluated from the differences
    directly, without cancellation. Points whose screening cannot exclude the remaining segments
    within the round-off bound are evaluated exactly against every segment, so the result is the
    exact minimum.
    """
    p = _as_points(points, "points")
    v = _as_points(polyline, "polyline")
    if v.shape[0] == 0:
        raise ValueError("polyline must have at least one vertex")
    if p.shape[0] == 0:
        return np.zeros(0)
    # Work about the curve's centroid to shrink the magnitudes entering the expanded form.
    c = v.mean(axis=0)
    p = p - c
    v = v - c
    if v.shape[0] == 1:
        return np.linalg.norm(p - v[0], axis=1)
    a = v[:-1]
    d = v[1:] - v[:-1]
    dd = np.einsum("ij,ij->i", d, d)
    aa = np.einsum("ij,ij->i", a, a)
    ad = np.einsum("ij,ij->i", a, d)
    nseg = a.shape[0]
    ncand = min(_CANDIDATES, nseg)
    inv_dd = np.divide(1.0, dd, out=np.zeros_like(dd), where=dd > 0.0)
    scale = max(float(np.max(np.abs(p))), float(np.max(np.abs(v))), 1e-300)
    tol = 1e-11 * scale * scale  # bound on the round-off of the expanded squared distance

    out = np.empty(p.shape[0])
    chunk = max(1, _PAIRS_PER_CHUNK // nseg)
    for lo in range(0, p.shape[0], chunk):
        q = p[lo:lo + chunk]
        qq = np.einsum("ij,ij->i", q, q)
        wd = q @ d.T
        wd -= ad  # w.d with w = q - a
        u = wd * inv_dd
        np.clip(u, 0.0, 1.0, out=u)
        # |w|^2 = |q|^2 - 2 q.a + |a|^2
        sq = q @ a.T
        sq *= -2.0
        sq += qq[:, None]
        sq += aa
        # |w - u d|^2 = |w|^2 - 2 u w.d + u^2 |d|^2 = |w|^2 + u (u |d|^2 - 2 w.d)
        wd *= -2.0
        wd += u * dd
        wd *= u
        sq += wd
        del wd, u
        if ncand < nseg:
            cand = np.argpartition(sq, ncand, axis=1)[:, : ncand + 1]
            rows = np.arange(q.shape[0])[:, None]
            cvals = sq[rows, cand]
            order = np.argsort(cvals, axis=1)
            cand = np.take_along_axis(cand, order, axis=1)
            excluded_min = np.take_along_axis(cvals, order, axis=1)[:, ncand]
            cand = cand[:, :ncand]
        else:
            cand = np.broadcast_to(np.arange(nseg), (q.shape[0], nseg))
            excluded_min = np.full(q.shape[0], np.inf)
        del sq
        exact = _segment_distance_sq(q[:, None, :], a[cand], d[cand], dd[cand]).min(axis=1)
        doubtful = np.flatnonzero(excluded_min - tol <= exact + tol)
        for i in doubtful:
            exact[i] = _segment_distance_sq(q[i], a, d, dd).min()
        out[lo:lo + q.shape[0]] = np.sqrt(exact)
    return out


def rmse_curve(tip, curve) -> float:
    """Root mean square distance from the tip samples to the reference curve.

    :param tip: The tip positions, (K, 3), m, K >= 1
    :param curve: The densely sampled reference curve, (M, 3), m (e.g. Trajectory.dense())
    :return: sqrt(mean_k dist(tip_k, curve)^2), m
    """
    dist = distance_to_polyline(tip, curve)
    if dist.size == 0:
        raise ValueError("rmse_curve needs at least one tip sample")
    return float(np.sqrt(np.mean(dist * dist)))


def max_error(tip, curve) -> float:
    """Largest distance from the tip samples to the reference curve.

    :param tip: The tip positions, (K, 3), m, K >= 1
    :param curve: The densely sampled reference curve, (M, 3), m
    :return: max_k dist(tip_k, curve), m
    """
    dist = distance_to_polyline(tip, curve)
    if dist.size == 0:
        raise ValueError("max_error needs at least one tip sample")
    return float(dist.max())


def _pointwise(tip, other, what: str) -> np.ndarray:
    a = _as_points(tip, "tip")
    b = _as_points(other, what)
    if a.shape != b.shape:
        raise ValueError(f"tip {a.shape} and {what} {b.shape} must have the same shape (K, 3)")
    if a.shape[0] == 0:
        raise ValueError("at least one tip sample is needed")
    return np.linalg.norm(a - b, axis=1)


def rmse_time(tip, desired) -> float:
    """Root mean square of the tracking error against a time-parametrised reference.

    :param tip: The tip positions p_tip(t_k), (K, 3), m
    :param desired: The desired positions p_d(t_k) at the same instants, (K, 3), m
    :return: sqrt(mean_k ||p_tip(t_k) - p_d(t_k)||^2), m
    """
    e = _pointwise(tip, desired, "desired")
    return float(np.sqrt(np.mean(e * e)))


def max_error_time(tip, desired) -> float:
    """Largest tracking error against a time-parametrised reference.

    :param tip: The tip positions p_tip(t_k), (K, 3), m
    :param desired: The desired positions p_d(t_k), (K, 3), m
    :return: max_k ||p_tip(t_k) - p_d(t_k)||, m
    """
    return float(_pointwise(tip, desired, "desired").max())


def paper_metric(tip, active_waypoint) -> float:
    """The paper's average tracking error: mean distance from the tip to the active waypoint.

    :param tip: The tip positions at the control steps, (K, 3), m
    :param active_waypoint: The waypoint p_d^(i) active at each step (Eq. 21), (K, 3), m
    :return: mean_k ||p_tip,k - p_d,k^(i)||, m
    """
    return float(_pointwise(tip, active_waypoint, "active_waypoint").mean())


def first_reached_index(tip, waypoint, gamma: float) -> int | None:
    """Index of the first tip sample inside the gamma-ball of a waypoint (Eq. 20-21).

    :param tip: The tip positions, (K, 3), m
    :param waypoint: The waypoint, (3,), m
    :param gamma: The ball radius, m, > 0
    :return: The smallest k with ||tip_k - waypoint|| <= gamma, or None if it is never reached
    """
    a = _as_points(tip, "tip")
    w = np.asarray(waypoint, dtype=float).reshape(3)
    if not gamma > 0.0:
        raise ValueError(f"gamma must be > 0 m, got {gamma!r}")
    inside = np.flatnonzero(np.linalg.norm(a - w, axis=1) <= gamma)
    return int(inside[0]) if inside.size else None


def percent_of_length(value_m: float, length_m: float) -> float:
    """A length as a percentage of the arm's initial length L0.

    :param value_m: The length, m
    :param length_m: L0, m, > 0
    :return: 100 value / L0, %
    """
    if not length_m > 0.0:
        raise ValueError(f"length_m must be > 0, got {length_m!r}")
    return 100.0 * float(value_m) / float(length_m)
