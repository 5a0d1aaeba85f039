"""Tests of octo_ros.kinematics.quaternion (ROS-free)."""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from octo_ros.kinematics.quaternion import (
    matrix_pq,
    pq_matrix,
    pq_to_matrices,
    quaternion_to_rotation,
    quaternion_xyzw,
    rotation_to_quaternion,
)


def rodrigues(axis, angle):
    """Rotation matrices from unit axes (..., 3) and angles (...,) in rad, independently of the module."""
    axis = np.asarray(axis, dtype=float)
    angle = np.asarray(angle, dtype=float)
    K = np.zeros(axis.shape[:-1] + (3, 3))
    K[..., 0, 1], K[..., 0, 2] = -axis[..., 2], axis[..., 1]
    K[..., 1, 0], K[..., 1, 2] = axis[..., 2], -axis[..., 0]
    K[..., 2, 0], K[..., 2, 1] = -axis[..., 1], axis[..., 0]
    s = np.sin(angle)[..., None, None]
    c = np.cos(angle)[..., None, None]
    return np.eye(3) + s * K + (1.0 - c) * (K @ K)


def random_axes(rng, n):
    v = rng.normal(size=(n, 3))
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def test_known_case_90_deg_about_z():
    R = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
    q = rotation_to_quaternion(R)
    np.testing.assert_allclose(q, [0.0, 0.0, np.sqrt(0.5), np.sqrt(0.5)], atol=1e-15)
    np.testing.assert_allclose(quaternion_to_rotation(q), R, atol=1e-15)


def test_identity_and_180_about_x():
    np.testing.assert_allclose(rotation_to_quaternion(np.eye(3)), [0, 0, 0, 1], atol=0)
    Rx = np.diag([1.0, -1.0, -1.0])
    q = rotation_to_quaternion(Rx)
    np.testing.assert_allclose(np.abs(q), [1, 0, 0, 0], atol=1e-15)


def test_round_trip_random_rotations_batched():
    rng = np.random.default_rng(0)
    axes = random_axes(rng, 2000)
    angles = rng.uniform(-np.pi, np.pi, size=2000)
    R = rodrigues(axes, angles).reshape(40, 50, 3, 3)
    q = rotation_to_quaternion(R)
    assert q.shape == (40, 50, 4)
    np.testing.assert_allclose(np.linalg.norm(q, axis=-1), 1.0, atol=1e-14)
    assert np.all(q[..., 3] >= 0.0)
    np.testing.assert_allclose(quaternion_to_rotation(q), R, atol=1e-14)
    # Against the axis-angle definition q = (sin(theta/2) n, cos(theta/2)) up to sign.
    expected = np.concatenate(
        [np.sin(angles / 2)[:, None] * axes, np.cos(angles / 2)[:, None]], axis=-1
    )
    expected *= np.sign(expected[:, 3:4])
    np.testing.assert_allclose(q.reshape(-1, 4), expected, atol=1e-13)


@pytest.mark.parametrize("eps", [0.0, 1e-9, -1e-9, 1e-5])
def test_rotations_near_and_at_180_deg(eps):
    rng = np.random.default_rng(1)
    axes = random_axes(rng, 500)
    # Include the coordinate axes, where several diagonal entries tie.
    axes = np.concatenate([np.eye(3), -np.eye(3), axes])
    R = rodrigues(axes, np.full(len(axes), np.pi - eps))
    q = rotation_to_quaternion(R)
    np.testing.assert_allclose(quaternion_to_rotation(q), R, atol=1e-13)
    np.testing.assert_allclose(np.abs(q[:, :3]), np.abs(axes) * np.cos(eps / 2), atol=1e-12)
    assert np.all(q[:, 3] >= 0.0)


def test_quaternion_to_rotation_is_orthonormal_and_sign_invariant():
    rng = np.random.default_rng(2)
    q = rng.normal(size=(300, 4))
    q /= np.linalg.norm(q, axis=-1, keepdims=True)
    R = quaternion_to_rotation(q)
    np.testing.assert_allclose(R @ np.swapaxes(R, -1, -2), np.broadcast_to(np.eye(3), R.shape), atol=1e-14)
    np.testing.assert_allclose(np.linalg.det(R), 1.0, atol=1e-14)
    np.testing.assert_allclose(quaternion_to_rotation(-q), R, atol=0)
    q_back = rotation_to_quaternion(R)
    np.testing.assert_allclose(q_back, q * np.sign(q[:, 3:4]), atol=1e-14)


def test_single_quaternion_shapes():
    assert quaternion_to_rotation([0.0, 0.0, 0.0, 1.0]).shape == (3, 3)
    assert rotation_to_quaternion(np.eye(3)).shape == (4,)


def test_rejects_non_unit_quaternion_with_one_line():
    with pytest.raises(ValueError) as info:
        quaternion_to_rotation(np.array([[0.0, 0.0, 0.0, 1.0], [0.0, 0.0, 0.0, 1.01]]))
    message = str(info.value)
    assert "\n" not in message
    assert "non-unit" in message and "1.01" in message and "(1,)" in message
    # Within tolerance it is accepted; tolerance is adjustable.
    quaternion_to_rotation([0.0, 0.0, 0.0, 1.0 + 5e-7])
    with pytest.raises(ValueError):
        quaternion_to_rotation([0.0, 0.0, 0.0, 1.0 + 5e-7], tol=1e-8)
    with pytest.raises(ValueError):
        quaternion_to_rotation([0.0, 0.0, 0.0, 0.0])


def test_rejects_bad_shapes_and_nan():
    with pytest.raises(ValueError, match="shape"):
        quaternion_to_rotation(np.zeros(3))
    with pytest.raises(ValueError, match="NaN"):
        quaternion_to_rotation([np.nan, 0.0, 0.0, 1.0])
    with pytest.raises(ValueError, match="shape"):
        rotation_to_quaternion(np.eye(4))
    with pytest.raises(ValueError, match="NaN"):
        rotation_to_quaternion(np.full((3, 3), np.inf))


# --------------------------------------------------------------------------- against scipy.spatial.transform.Rotation
# Rotation.as_quat() is (x, y, z, w) like ROS, of either sign; the module returns the quaternion with w >= 0.

def canonical(q):
    """q with w >= 0 (q and -q are the same rotation)."""
    q = np.asarray(q, dtype=float)
    return np.where(q[..., 3:4] < 0.0, -q, q)


def assert_same_quaternion(q, ref, atol):
    """q equals ref up to the sign; q has w >= 0, and equals canonical(ref) unless w ~ 0 (rotations by pi)."""
    q, ref = np.asarray(q, dtype=float), canonical(ref)
    assert np.all(q[..., 3] >= 0.0)
    err = np.minimum(np.abs(q - ref).max(axis=-1), np.abs(q + ref).max(axis=-1))
    assert err.max() <= atol, err.max()
    far_from_pi = ref[..., 3] > 10 * atol
    assert np.abs(q - ref)[far_from_pi].max(initial=0.0) <= atol


def scipy_cases():
    """(name, Rotation) sets: random, pi about axes (from_rotvec: w = cos(pi/2) ~ 6e-17; w exactly 0 is
    test_rotations_by_exactly_pi_against_scipy), within 1e-12..1e-3 of pi, just beyond pi, identity, tiny."""
    axes = np.concatenate([np.eye(3), -np.eye(3), random_axes(np.random.default_rng(7), 200),
                           [[1.0, 1.0, 0.0], [0.0, 1.0, -1.0], [1.0, 1.0, 1.0], [-1.0, 2.0, -3.0]]])
    axes /= np.linalg.norm(axes, axis=1, keepdims=True)
    return [
        ("random", Rotation.random(500, random_state=1234)),
        ("pi", Rotation.from_rotvec(np.pi * axes)),
        ("near_pi", Rotation.from_rotvec(np.repeat(np.pi - np.array([1e-12, 1e-9, 1e-6, 1e-3]), len(axes))[:, None]
                                         * np.tile(axes, (4, 1)))),
        ("beyond_pi", Rotation.from_rotvec((np.pi + 1e-7) * axes)),
        ("identity", Rotation.identity(3)),
        ("tiny", Rotation.from_rotvec(1e-10 * axes)),
    ]


CASES = scipy_cases()
CASE_IDS = [name for name, _ in CASES]


@pytest.mark.parametrize("name, rot", CASES, ids=CASE_IDS)
def test_rotation_to_quaternion_matches_scipy(name, rot):
    R = rot.as_matrix()
    q = rotation_to_quaternion(R)
    assert q.shape == (len(rot), 4)
    assert_same_quaternion(q, rot.as_quat(), atol=2e-15)
    # batched over extra leading axes too
    np.testing.assert_array_equal(rotation_to_quaternion(R.reshape(1, -1, 3, 3))[0], q)


@pytest.mark.parametrize("name, rot", CASES, ids=CASE_IDS)
def test_quaternion_to_rotation_matches_scipy(name, rot):
    for q in (rot.as_quat(), -rot.as_quat()):
        np.testing.assert_allclose(quaternion_to_rotation(q), rot.as_matrix(), rtol=0, atol=3e-15)


@pytest.mark.parametrize("name, rot", CASES, ids=CASE_IDS)
def test_quaternion_xyzw_matches_scipy_and_the_batched_form(name, rot):
    R = rot.as_matrix()
    q = np.array([quaternion_xyzw(Ri) for Ri in R])
    assert_same_quaternion(q, rot.as_quat(), atol=2e-15)
    # the same branch rule as rotation_to_quaternion: the same numbers up to round-off, including the sign at pi
    np.testing.assert_allclose(q, rotation_to_quaternion(R), rtol=0, atol=1e-15)
    assert all(type(v) is float for v in quaternion_xyzw(R[0]))


@pytest.mark.parametrize("name, rot", CASES, ids=CASE_IDS)
def test_pose_rows_match_scipy(name, rot):
    n = len(rot)
    p = np.random.default_rng(len(name)).normal(size=(n, 3))
    T = np.zeros((n, 4, 4))
    T[:, :3, :3] = rot.as_matrix()
    T[:, :3, 3] = p
    T[:, 3, 3] = 1.0
    rows = np.array([matrix_pq(Ti) for Ti in T])
    assert rows.shape == (n, 7)
    np.testing.assert_array_equal(rows[:, :3], p)
    assert_same_quaternion(rows[:, 3:], rot.as_quat(), atol=2e-15)
    # pq_matrix and pq_to_matrices invert matrix_pq, and agree with scipy for either sign of q
    np.testing.assert_allclose(np.array([pq_matrix(r) for r in rows]), T, rtol=0, atol=3e-15)
    np.testing.assert_allclose(pq_to_matrices(rows), T, rtol=0, atol=3e-15)
    ref = np.concatenate([p, rot.as_quat()], axis=1)
    flipped = np.concatenate([p, -rot.as_quat()], axis=1)
    for pq in (ref, flipped):
        np.testing.assert_allclose(pq_to_matrices(pq), T, rtol=0, atol=3e-15)
        np.testing.assert_allclose(np.array([pq_matrix(r) for r in pq]), T, rtol=0, atol=3e-15)
    # and back: matrix_pq(pq_to_matrices(rows)) gives the rows again
    again = np.array([matrix_pq(Ti) for Ti in pq_to_matrices(rows)])
    np.testing.assert_allclose(again, rows, rtol=0, atol=3e-15)


def test_rotations_by_exactly_pi_against_scipy():
    """R = 2 a a^T - I (trace exactly -1 for the coordinate axes): w = 0, q = +-(a, 0) in all three forms."""
    axes = np.concatenate([np.eye(3), -np.eye(3), [[0.6, 0.8, 0.0], [0.0, -0.6, 0.8], [2 / 3, 2 / 3, 1 / 3]],
                           random_axes(np.random.default_rng(3), 100)])
    R = 2.0 * axes[:, :, None] * axes[:, None, :] - np.eye(3)
    ref = Rotation.from_matrix(R).as_quat()
    q = rotation_to_quaternion(R)
    assert_same_quaternion(q, ref, atol=2e-15)
    assert_same_quaternion(q, np.concatenate([axes, np.zeros((len(axes), 1))], axis=1), atol=2e-15)
    assert np.all(q[:6, 3] == 0.0)
    np.testing.assert_allclose(np.array([quaternion_xyzw(Ri) for Ri in R]), q, rtol=0, atol=1e-15)
    np.testing.assert_allclose(quaternion_to_rotation(q), R, rtol=0, atol=3e-15)
    T = np.zeros((len(R), 4, 4))
    T[:, :3, :3], T[:, 3, 3] = R, 1.0
    rows = np.array([matrix_pq(Ti) for Ti in T])
    np.testing.assert_allclose(pq_to_matrices(rows), T, rtol=0, atol=3e-15)
    np.testing.assert_allclose(np.array([pq_matrix(r) for r in rows]), T, rtol=0, atol=3e-15)


def test_pq_forms_normalise_within_tolerance():
    rot = Rotation.random(50, random_state=5)
    p = np.random.default_rng(5).normal(size=(50, 3))
    pq = np.concatenate([p, rot.as_quat() * (1.0 + 5e-7)], axis=1)
    T = pq_to_matrices(pq)
    np.testing.assert_allclose(T[:, :3, :3], rot.as_matrix(), rtol=0, atol=3e-15)
    np.testing.assert_allclose(np.array([pq_matrix(r)[:3, :3] for r in pq]), rot.as_matrix(), rtol=0, atol=3e-15)


def test_pq_to_matrices_shapes():
    assert pq_to_matrices(np.zeros((0, 7))).shape == (0, 4, 4)
    np.testing.assert_array_equal(pq_to_matrices([1.0, 2.0, 3.0, 0.0, 0.0, 0.0, 1.0]),
                                  [[[1, 0, 0, 1], [0, 1, 0, 2], [0, 0, 1, 3], [0, 0, 0, 1]]])


def _one_line_error(pq):
    with pytest.raises(ValueError) as info:
        pq_to_matrices(pq)
    message = str(info.value)
    assert "\n" not in message
    return message


@pytest.mark.parametrize("column", range(7))
@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_pq_to_matrices_rejects_nan_naming_the_row(column, bad):
    rows = np.tile([0.1, 0.2, 0.3, 0.0, 0.0, 0.0, 1.0], (5, 1))
    rows[3, column] = bad
    assert _one_line_error(rows) == "pose 3 holds NaN or inf"
    rows[1, column] = bad
    assert _one_line_error(rows) == "pose 1 holds NaN or inf"     # the first bad row


@pytest.mark.parametrize("scale", [0.0, 0.5, 1.0 - 2e-6, 1.0 + 2e-6, 2.0])
def test_pq_to_matrices_rejects_non_unit_naming_the_row(scale):
    rows = np.concatenate([np.zeros((4, 3)), Rotation.random(4, random_state=9).as_quat()], axis=1)
    rows[2, 3:] *= scale
    message = _one_line_error(rows)
    assert message.startswith("pose 2: non-unit quaternion, |q| = ")
    assert float(message.rsplit("= ", 1)[1]) == pytest.approx(scale, abs=1e-8)
    rows[2, 3:] = Rotation.random(random_state=10).as_quat() * (1.0 + 5e-7)
    assert pq_to_matrices(rows).shape == (4, 4, 4)       # within the tolerance: accepted
