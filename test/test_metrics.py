"""Tracking metrics (DESIGN.md section 4) against hand cases and brute-force references."""

import math
import tracemalloc

import numpy as np
import pytest

from octo_ros.metrics import (
    distance_to_polyline,
    first_reached_index,
    max_error,
    max_error_time,
    paper_metric,
    percent_of_length,
    rmse_curve,
    rmse_time,
)
from octo_ros.trajectories import get_trajectory


def test_hand_case_point_off_the_middle_of_a_segment():
    poly = np.array([[0.0, 0.0, 0.0], [2.0, 0.0, 0.0], [2.0, 2.0, 0.0]])
    pts = np.array([
        [1.0, -0.3, 0.4],  # over the middle of the first segment: distance 0.5, no vertex is that close
        [3.0, 1.0, 0.0],  # beside the middle of the second segment: 1.0
        [-3.0, 4.0, 0.0],  # beyond the first vertex: distance to it, 5.0
        [2.0, 1.0, 0.0],  # on the curve
        [1.5, 0.5, 0.0],  # inside the corner: 0.5 to both segments
    ])
    d = distance_to_polyline(pts, poly)
    np.testing.assert_allclose(d, [0.5, 1.0, 5.0, 0.0, 0.5], atol=1e-15)
    # A vertex-only distance would be wrong for the first point: sqrt(1 + 0.25) > 0.5.
    assert np.min(np.linalg.norm(poly - pts[0], axis=1)) > 1.1


def test_single_vertex_and_degenerate_segments():
    d = distance_to_polyline([[3.0, 4.0, 0.0]], [[0.0, 0.0, 0.0]])
    np.testing.assert_allclose(d, [5.0])
    poly = np.array([[0.0, 0.0, 0.0], [0.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, 0.0, 1.0]])
    np.testing.assert_allclose(distance_to_polyline([[1.0, 0.0, 0.5], [0, 0, 3.0]], poly), [1.0, 2.0])
    assert distance_to_polyline(np.zeros((0, 3)), poly).shape == (0,)


def _brute_force(points, polyline, per_segment=2001):
    """Reference: the minimum distance to many points sampled on every segment (includes the ends)."""
    u = np.linspace(0.0, 1.0, per_segment)
    a, b = polyline[:-1], polyline[1:]
    dense = (a[:, None, :] + u[None, :, None] * (b - a)[:, None, :]).reshape(-1, 3)
    return np.array([np.min(np.linalg.norm(dense - p, axis=1)) for p in points])


def test_against_brute_force_dense_sampling():
    rng = np.random.default_rng(7)
    poly = np.cumsum(rng.normal(0.0, 1.0, (30, 3)), axis=0)
    pts = poly[rng.integers(0, 30, 200)] + rng.normal(0.0, 1.5, (200, 3))
    d = distance_to_polyline(pts, poly)
    ref = _brute_force(pts, poly)
    # Sampling at spacing |segment| / 2000 (< 3 mm here) overestimates a distance d by at most
    # spacing^2 / (8 d) + ... and never underestimates it, so the exact value is slightly below.
    assert np.all(d <= ref + 1e-12)
    spacing = np.linalg.norm(np.diff(poly, axis=0), axis=1).max() / 2000
    assert np.max(ref - d) < spacing


def test_exact_against_per_segment_formula_on_a_dense_curve():
    """The fast screening must find the same minimum as an exhaustive exact evaluation."""
    rng = np.random.default_rng(3)
    curve = get_trajectory("sinusoid").dense(4001)
    pts = curve[rng.integers(0, 4001, 300)] + rng.normal(0.0, 0.02, (300, 3))
    pts[:50] = curve[rng.integers(0, 4001, 50)]  # exactly on vertices
    a = curve[:-1]
    dv = np.diff(curve, axis=0)
    dd = np.einsum("ij,ij->i", dv, dv)
    ref = np.empty(len(pts))
    for k, p in enumerate(pts):
        w = p - a
        u = np.clip(np.einsum("ij,ij->i", w, dv) / dd, 0, 1)
        ref[k] = np.min(np.linalg.norm(w - u[:, None] * dv, axis=1))
    d = distance_to_polyline(pts, curve)
    np.testing.assert_allclose(d, ref, rtol=1e-12, atol=1e-15)
    assert np.all(d[:50] == 0.0)


def test_large_case_stays_under_200_mb():
    rng = np.random.default_rng(1)
    curve = get_trajectory("ellipse").dense(4001)
    noise = rng.normal(0.0, 0.05, (5000, 3))
    pts = curve[rng.integers(0, 4001, 5000)] + noise
    tracemalloc.start()
    try:
        d = distance_to_polyline(pts, curve)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert d.shape == (5000,)
    assert peak < 200e6, f"peak {peak / 1e6:.0f} MB"
    # Each point is a vertex moved by the noise n, so its distance is at most |n|.
    assert np.all(d <= np.linalg.norm(noise, axis=1) + 1e-12)
    assert np.mean(d) > 0.01


def test_rmse_curve_and_max_error_on_an_offset_circle():
    # A circle of radius 1 in z = 0 and tip samples on a circle of radius 1.1 directly outside it:
    # every distance is 0.1 up to the chord error of the polyline (1 - cos(pi/4000) ~ 3e-7).
    th = np.linspace(0.0, 2 * np.pi, 4001)
    curve = np.stack([np.cos(th), np.sin(th), np.zeros_like(th)], axis=1)
    phi = np.linspace(0.0, 2 * np.pi, 997)
    tip = np.stack([1.1 * np.cos(phi), 1.1 * np.sin(phi), np.zeros_like(phi)], axis=1)
    assert rmse_curve(tip, curve) == pytest.approx(0.1, abs=1e-6)
    assert max_error(tip, curve) == pytest.approx(0.1, abs=1e-6)
    # Mixed distances: rms of (0, 0.3, 0.4) is sqrt(0.25/3).
    tip2 = np.array([[1.0, 0, 0], [0, 1.3, 0], [-1.0, 0, 0.4]])
    assert rmse_curve(tip2, curve) == pytest.approx(math.sqrt(0.25 / 3), abs=1e-6)
    assert max_error(tip2, curve) == pytest.approx(0.4, abs=1e-9)


def test_time_metrics_and_paper_metric():
    tip = np.array([[0.0, 0, 0], [1, 0, 0], [0, 0, 0], [0, 0, 0]])
    des = np.array([[0.0, 0, 0], [0, 0, 0], [0, 3, 4], [0, 0, 2]])
    # errors 0, 1, 5, 2
    assert rmse_time(tip, des) == pytest.approx(math.sqrt((0 + 1 + 25 + 4) / 4))
    assert max_error_time(tip, des) == pytest.approx(5.0)
    assert paper_metric(tip, des) == pytest.approx(2.0)
    with pytest.raises(ValueError, match="same shape"):
        rmse_time(tip, des[:3])
    with pytest.raises(ValueError, match=r"\(K, 3\)"):
        paper_metric(tip[:, :2], des[:, :2])


def test_first_reached_index_and_percent():
    tip = np.array([[0.0, 0, 0], [0.5, 0, 0], [0.96, 0, 0], [1.0, 0, 0]])
    assert first_reached_index(tip, [1.0, 0, 0], 0.05) == 2
    assert first_reached_index(tip, [5.0, 0, 0], 0.05) is None
    assert percent_of_length(0.015, 5.0) == pytest.approx(0.3)
