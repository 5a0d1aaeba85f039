"""Rotations: the SO(3) exponential and logarithm, batched over leading axes.

Orientation errors in this package are rotation vectors (the log map), never Euler-angle
differences.
"""
import numpy as np


def skew(w):
    """Cross-product matrix [w] of vectors.

    :param w: (..., 3) vectors.
    :return: (..., 3, 3) matrices with [w] x = w x x.
    """
    w = np.asarray(w, dtype=float)
    S = np.zeros(w.shape[:-1] + (3, 3))
    S[..., 0, 1] = -w[..., 2]
    S[..., 0, 2] = w[..., 1]
    S[..., 1, 0] = w[..., 2]
    S[..., 1, 2] = -w[..., 0]
    S[..., 2, 0] = -w[..., 1]
    S[..., 2, 1] = w[..., 0]
    return S


#: [w]x flattened row-major as w @ _SKEW_OF (3, 9): (0,1) = -w2, (0,2) = w1, (1,0) = w2, (1,2) = -w0, (2,0) = -w1,
#: (2,1) = w0.
_SKEW_OF = np.zeros((3, 9))
_SKEW_OF[2, 1] = _SKEW_OF[0, 5] = _SKEW_OF[1, 6] = -1.0
_SKEW_OF[1, 2] = _SKEW_OF[2, 3] = _SKEW_OF[0, 7] = 1.0


def exp_so3(w):
    """Rodrigues' formula: the rotation matrix of rotation vectors.

    :param w: (..., 3) rotation vectors (axis times angle), rad.
    :return: (..., 3, 3) rotation matrices exp([w]).
    """
    w = np.asarray(w, dtype=float)
    th2 = np.einsum("...i,...i->...", w, w)
    th = np.sqrt(th2)
    small = th2 < 1e-12
    if np.any(small):
        safe = np.where(small, 1.0, th)
        # Taylor series below 1e-6 rad keeps full precision without division by ~0.
        A = np.where(small, 1.0 - th2 / 6.0, np.sin(safe) / safe)
        B = np.where(small, 0.5 - th2 / 24.0, (1.0 - np.cos(safe)) / (safe * safe))
    else:
        A = np.sin(th) / th
        B = (1.0 - np.cos(th)) / (th * th)
    # [w]^2 = w w^T - |w|^2 I, so R = (1 - B th^2) I + A [w] + B w w^T
    R = (B[..., None, None] * w[..., :, None]) * w[..., None, :]
    R += ((A[..., None] * w) @ _SKEW_OF).reshape(R.shape)
    R += (1.0 - B * th2)[..., None, None] * np.eye(3)
    return R


def log_so3(R):
    """Rotation vector of rotation matrices (inverse of :func:`exp_so3`), angle in [0, pi].

    :param R: (..., 3, 3) rotation matrices.
    :return: (..., 3) rotation vectors, rad.
    """
    R = np.asarray(R, dtype=float)
    tr = np.trace(R, axis1=-2, axis2=-1)
    c = np.clip(0.5 * (tr - 1.0), -1.0, 1.0)
    th = np.arccos(c)
    v = np.stack([R[..., 2, 1] - R[..., 1, 2], R[..., 0, 2] - R[..., 2, 0], R[..., 1, 0] - R[..., 0, 1]], -1)
    s = np.sin(th)
    small = th < 1e-6
    factor = np.where(small, 0.5 + th * th / 12.0, th / (2.0 * np.where(small, 1.0, s)))
    w = factor[..., None] * v
    # Near pi, sin(th) ~ 0: take the axis from the symmetric part instead.
    near_pi = th > np.pi - 1e-4
    if np.any(near_pi):
        Rn = R[near_pi]
        B = 0.5 * (Rn + np.swapaxes(Rn, -1, -2)) - np.cos(th[near_pi])[..., None, None] * np.eye(3)
        k = np.argmax(np.diagonal(B, axis1=-2, axis2=-1), axis=-1)
        axis = B[np.arange(len(k)), k]
        axis /= np.linalg.norm(axis, axis=-1, keepdims=True)
        sign = np.sign(np.einsum("...i,...i->...", axis, v[near_pi]))
        sign[sign == 0] = 1.0
        w[near_pi] = axis * (sign * th[near_pi])[..., None]
    return w
