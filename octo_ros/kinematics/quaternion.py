"""Unit quaternions <-> rotation matrices, batched, in ROS order (x, y, z, w).

ROS-free (numpy only). A quaternion q = (x, y, z, w) with w the scalar part represents the
rotation R = exp([omega]) with q = (sin(theta/2) * omega_hat, cos(theta/2)). q and -q are the
same rotation; :func:`rotation_to_quaternion` returns the one with w >= 0 (for w == 0, a rotation
by exactly pi, the sign of the first non-zero of x, y, z is left as computed).

Both functions accept any leading batch shape ``(...)`` and never loop over it in Python.
"""

from __future__ import annotations

import numpy as np

__all__ = ["rotation_to_quaternion", "quaternion_to_rotation", "DEFAULT_UNIT_TOL"]

#: Default tolerance on | ||q|| - 1 | accepted by :func:`quaternion_to_rotation`.
DEFAULT_UNIT_TOL = 1e-6


def rotation_to_quaternion(R: np.ndarray) -> np.ndarray:
    """Rotation matrices to unit quaternions (Shepperd's method, vectorised).

    :param R: rotation matrices, shape (..., 3, 3) (columns are the axes of the rotated frame
        expressed in the reference frame, i.e. R = R_ref_body).
    :return: unit quaternions, shape (..., 4), order (x, y, z, w), with w >= 0.
    :raises ValueError: if R is not of shape (..., 3, 3) or holds NaN/inf.

    For each matrix the branch is chosen by the largest of (trace, R00, R11, R22), so the
    square root is always taken of a number >= 1 and the result is accurate to round-off for
    every rotation, including rotations by pi (trace = -1).
    """
    R = np.asarray(R, dtype=float)
    if R.ndim < 2 or R.shape[-2:] != (3, 3):
        raise ValueError(f"rotation_to_quaternion: expected shape (..., 3, 3), got {R.shape}")
    if not np.all(np.isfinite(R)):
        raise ValueError("rotation_to_quaternion: R holds NaN or inf")
    r00, r01, r02 = R[..., 0, 0], R[..., 0, 1], R[..., 0, 2]
    r10, r11, r12 = R[..., 1, 0], R[..., 1, 1], R[..., 1, 2]
    r20, r21, r22 = R[..., 2, 0], R[..., 2, 1], R[..., 2, 2]
    trace = r00 + r11 + r22
    # Four candidate vectors, each proportional to q (candidate k equals 4 q_k q). Shape (..., 4, 4):
    # axis -2 is the branch (w, x, y, z largest), axis -1 the components (x, y, z, w).
    cand = np.stack(
        [
            np.stack([r21 - r12, r02 - r20, r10 - r01, 1.0 + trace], axis=-1),
            np.stack([1.0 + r00 - r11 - r22, r01 + r10, r02 + r20, r21 - r12], axis=-1),
            np.stack([r01 + r10, 1.0 - r00 + r11 - r22, r12 + r21, r02 - r20], axis=-1),
            np.stack([r02 + r20, r12 + r21, 1.0 - r00 - r11 + r22, r10 - r01], axis=-1),
        ],
        axis=-2,
    )
    branch = np.argmax(np.stack([trace, r00, r11, r22], axis=-1), axis=-1)
    q = np.take_along_axis(cand, branch[..., None, None], axis=-2)[..., 0, :]
    q = q / np.linalg.norm(q, axis=-1, keepdims=True)
    return np.where(q[..., 3:4] < 0.0, -q, q)


def quaternion_to_rotation(q: np.ndarray, tol: float = DEFAULT_UNIT_TOL) -> np.ndarray:
    """Unit quaternions to rotation matrices.

    :param q: quaternions, shape (..., 4), order (x, y, z, w). Must be unit to within ``tol``.
    :param tol: accepted | ||q|| - 1 | (dimensionless). Within it, q is normalised before use.
    :return: rotation matrices, shape (..., 3, 3).
    :raises ValueError: (one line) if q is not of shape (..., 4), holds NaN/inf, or is not unit.
    """
    q = np.asarray(q, dtype=float)
    if q.ndim < 1 or q.shape[-1] != 4:
        raise ValueError(f"quaternion_to_rotation: expected shape (..., 4), got {q.shape}")
    if not np.all(np.isfinite(q)):
        raise ValueError("quaternion_to_rotation: q holds NaN or inf")
    norm = np.linalg.norm(q, axis=-1)
    dev = np.abs(norm - 1.0)
    if np.any(dev > tol):
        worst = np.unravel_index(int(np.argmax(dev)), dev.shape) if dev.ndim else ()
        raise ValueError(
            f"quaternion_to_rotation: non-unit quaternion, |q| = {float(norm[worst]):.9g}"
            f" at index {tuple(int(i) for i in worst)} (tolerance {tol:g})"
        )
    q = q / norm[..., None]
    x, y, z, w = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    xx, yy, zz = x * x, y * y, z * z
    xy, xz, yz = x * y, x * z, y * z
    wx, wy, wz = w * x, w * y, w * z
    R = np.empty(q.shape[:-1] + (3, 3))
    R[..., 0, 0] = 1.0 - 2.0 * (yy + zz)
    R[..., 0, 1] = 2.0 * (xy - wz)
    R[..., 0, 2] = 2.0 * (xz + wy)
    R[..., 1, 0] = 2.0 * (xy + wz)
    R[..., 1, 1] = 1.0 - 2.0 * (xx + zz)
    R[..., 1, 2] = 2.0 * (yz - wx)
    R[..., 2, 0] = 2.0 * (xz - wy)
    R[..., 2, 1] = 2.0 * (yz + wx)
    R[..., 2, 2] = 1.0 - 2.0 * (xx + yy)
    return R
