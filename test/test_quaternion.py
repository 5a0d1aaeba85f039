"""Tests of octo_ros.kinematics.quaternion (ROS-free)."""

import numpy as np
import pytest

from octo_ros.kinematics.quaternion import quaternion_to_rotation, rotation_to_quaternion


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
