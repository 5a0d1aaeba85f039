"""Rigid transforms (4x4 homogeneous matrices), batched: inverse and the prefix product.

The prefix product is a Hillis-Steele scan: log2(N) batched matrix products instead of a Python
loop over N segments.
"""
import numpy as np


def make_T(R, p):
    """Homogeneous transforms from rotations and translations.

    :param R: (..., 3, 3) rotation matrices.
    :param p: (..., 3) translations, m.
    :return: (..., 4, 4) transforms.
    """
    R = np.asarray(R, dtype=float)
    p = np.asarray(p, dtype=float)
    lead = R.shape[:-2]
    T = np.zeros((lead if lead == p.shape[:-1] else np.broadcast_shapes(lead, p.shape[:-1])) + (4, 4))
    T[..., :3, :3] = R
    T[..., :3, 3] = p
    T[..., 3, 3] = 1.0
    return T


def inv_T(T):
    """Inverse of rigid transforms, (R, p)^-1 = (R^T, -R^T p).

    :param T: (..., 4, 4) transforms.
    :return: (..., 4, 4) inverses.
    """
    T = np.asarray(T, dtype=float)
    Rt = np.swapaxes(T[..., :3, :3], -1, -2)
    return make_T(Rt, -np.einsum("...ij,...j->...i", Rt, T[..., :3, 3]))


def prefix_products(T):
    """Running products P_i = T_1 T_2 ... T_i along the first axis (a parallel scan).

    :param T: (N, 4, 4) transforms.
    :return: (N, 4, 4) products, P[0] = T[0], P[-1] = T[0] ... T[N-1].
    """
    P = np.array(T, dtype=float, copy=True)
    n = len(P)
    d = 1
    while d < n:
        P[d:] = P[:-d] @ P[d:]
        d *= 2
    return P
