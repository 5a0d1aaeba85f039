"""Unit quaternions <-> rotation matrices, batched, in ROS order (x, y, z, w).

ROS-free (numpy only). A quaternion q = (x, y, z, w) with w the scalar part represents the
rotation R = exp([omega]) with q = (sin(theta/2) * omega_hat, cos(theta/2)). q and -q are the
same rotation; :func:`rotation_to_quaternion` returns the one with w >= 0 (for w == 0, a rotation
by exactly pi, the sign of the first non-zero of x, y, z is left as computed).

Both functions accept any leading batch shape ``(...)`` and never loop over it in Python.
"""

from __future__ import annotations

import math

import numpy as np

__all__ = ["rotation_to_quaternion", "quaternion_to_rotation", "DEFAULT_UNIT_TOL", "quaternion_xyzw", "matrix_pq",
           "pq_matrix", "pq_to_matrices"]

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


# --------------------------------------------------------------------------- poses as (7,) rows
# A pose travels in a geometry_msgs Pose / Transform as (px, py, pz, qx, qy, qz, qw). The forms below are the
# per-message fast paths of the two functions above (Python floats for a single pose, fewer numpy calls for
# a stack), with the same conventions; test_quaternion checks them against scipy.spatial.transform.Rotation.


def quaternion_xyzw(R) -> tuple:
    """Unit quaternion (x, y, z, w), w >= 0, of one rotation matrix (3, 3): Shepperd's method on Python
    floats, the same branch rule as :func:`rotation_to_quaternion` (which
    costs ~50 us per call through numpy for a single matrix; this ~3 us)."""
    (r00, r01, r02), (r10, r11, r12), (r20, r21, r22) = R[0, :3].tolist(), R[1, :3].tolist(), R[2, :3].tolist()
    tr = r00 + r11 + r22
    m = max(tr, r00, r11, r22)
    if m == tr:
        q = (r21 - r12, r02 - r20, r10 - r01, 1.0 + tr)
    elif m == r00:
        q = (1.0 + r00 - r11 - r22, r01 + r10, r02 + r20, r21 - r12)
    elif m == r11:
        q = (r01 + r10, 1.0 - r00 + r11 - r22, r12 + r21, r02 - r20)
    else:
        q = (r02 + r20, r12 + r21, 1.0 - r00 - r11 + r22, r10 - r01)
    n = (q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3]) ** 0.5
    if q[3] < 0.0:
        n = -n
    return (q[0] / n, q[1] / n, q[2] / n, q[3] / n)


def matrix_pq(T) -> np.ndarray:
    """(4, 4) transform -> (7,) row (px, py, pz, qx, qy, qz, qw) as it travels in a Pose/Transform."""
    return np.array(T[:3, 3].tolist() + list(quaternion_xyzw(T)))


def pq_to_matrices(pq: np.ndarray) -> np.ndarray:
    """(n, 7) rows (px, py, pz, qx, qy, qz, qw) -> (n, 4, 4) transforms (checked: finite, unit quaternions).

    R = (w^2 - v.v) I + 2 v v^T + 2 w [v] for the normalised q = (v, w): the formula of
    :func:`quaternion_to_rotation` in a third of the numpy calls.

    :raises ValueError: (one line) naming a bad row: the first with NaN or inf, else the least unit quaternion.
    """
    pq = np.asarray(pq, dtype=float).reshape(-1, 7)
    if not np.isfinite(pq).all():
        raise ValueError(f"pose {int(np.argmin(np.all(np.isfinite(pq), axis=1)))} holds NaN or inf")
    norm = np.sqrt(np.einsum("ij,ij->i", pq[:, 3:], pq[:, 3:]))
    if len(pq) and np.any(np.abs(norm - 1.0) > DEFAULT_UNIT_TOL):
        bad = int(np.argmax(np.abs(norm - 1.0)))
        raise ValueError(f"pose {bad}: non-unit quaternion, |q| = {norm[bad]:.9g}")
    q = pq[:, 3:] / norm[:, None]
    v, w = q[:, :3], q[:, 3]
    T = np.zeros((len(pq), 4, 4))
    R = T[:, :3, :3]
    np.multiply(v[:, :, None], 2.0 * v[:, None, :], out=R)
    R[:, _DIAG, _DIAG] += (w * w - np.einsum("ij,ij->i", v, v))[:, None]
    wv = (2.0 * w)[:, None] * v
    R[:, _ROW, _COL] += wv[:, _AXIS] * _SIGN
    T[:, :3, 3] = pq[:, :3]
    T[:, 3, 3] = 1.0
    return T


_DIAG = np.arange(3)
# 2 w [v]: entry (row, col) gets sign * 2 w v[axis]
_ROW, _COL = np.array([0, 0, 1, 1, 2, 2]), np.array([1, 2, 0, 2, 0, 1])
_AXIS, _SIGN = np.array([2, 1, 2, 0, 1, 0]), np.array([-1.0, 1.0, 1.0, -1.0, -1.0, 1.0])


def pq_matrix(pq) -> np.ndarray:
    """(px, py, pz, qx, qy, qz, qw) with a unit quaternion (normalised here) -> (4, 4) transform, on Python
    floats (the inverse of :func:`matrix_pq`)."""
    px, py, pz, x, y, z, w = (float(v) for v in pq)
    n = math.sqrt(x * x + y * y + z * z + w * w)
    x, y, z, w = x / n, y / n, z / n, w / n
    return np.array([[1.0 - 2.0 * (y * y + z * z), 2.0 * (x * y - z * w), 2.0 * (x * z + y * w), px],
                     [2.0 * (x * y + z * w), 1.0 - 2.0 * (x * x + z * z), 2.0 * (y * z - x * w), py],
                     [2.0 * (x * z - y * w), 2.0 * (y * z + x * w), 1.0 - 2.0 * (x * x + y * y), pz],
                     [0.0, 0.0, 0.0, 1.0]])
