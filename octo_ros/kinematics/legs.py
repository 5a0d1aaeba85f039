"""Leg lengths of every segment (Eq. 3) and the segment inverse Jacobian (Eq. 11, exact).

Segment i joins base point a_k = r_a,i A_hat_k (in F_{i-1}) to platform point b_k = alpha r_a,i B_hat_k
(in F_i); with its local pose (p, R) = i-1_T_i the leg vector is d_k = p + R b_k - a_k and the leg length
l_k = ||d_k||. (Eq. 3 prints the first term as p where p^T p is meant: DESIGN.md E3.) The base radius
r_a,i follows the pose through Eq. 7, so leg lengths depend on ||p|| through the radii too.

Segment twists are linear-first, xi = (v, w), the velocity of the origin of F_i and the angular
velocity of F_i relative to F_{i-1}, both in F_{i-1} coordinates: p' = v, R' = [w] R.
"""
from typing import NamedTuple

import numpy as np

from octo_ros.kinematics.isovolumetric import base_radius


class LegGeometry(NamedTuple):
    """Everything about the legs of all segments at one pose (arrays over segments first)."""

    h: np.ndarray   #: (N,) segment heights ||p_i||, m
    p: np.ndarray   #: (N, 3) local positions p_i, m
    r_a: np.ndarray  #: (N,) base radii (Eq. 7), m
    a: np.ndarray   #: (N, 6, 3) base joints a_k in F_{i-1}, m
    Rb: np.ndarray  #: (N, 6, 3) platform joints R b_k in F_{i-1} axes (relative to the origin of F_i), m
    d: np.ndarray   #: (N, 6, 3) leg vectors p + R b_k - a_k, m
    l: np.ndarray   #: (N, 6) leg lengths, m
    u: np.ndarray   #: (N, 6, 3) unit leg directions s_k of Eq. 11


def leg_geometry(local_T, c, alpha, A_hat, B_hat):
    """Joint positions, leg vectors and lengths of all segments at local poses (Eq. 3 with Eq. 7).

    :param local_T: (N, 4, 4) local poses i-1_T_i.
    :param c: (N,) volume constants r_a^2 h, m^3 (see :func:`octo_ros.kinematics.isovolumetric.volume_constant`).
    :param alpha: ratio r_b / r_a.
    :param A_hat: (6, 3) unit-radius base points.  :param B_hat: (6, 3) unit-radius platform points.
    :return: a :class:`LegGeometry`.
    """
    local_T = np.asarray(local_T, dtype=float)
    return leg_geometry_pR(local_T[:, :3, 3], local_T[:, :3, :3], c, alpha, A_hat, B_hat)


def leg_geometry_pR(p, R, c, alpha, A_hat, B_hat):
    """:func:`leg_geometry` from positions (N, 3) and rotations (N, 3, 3) instead of 4x4 poses."""
    h = np.sqrt(np.einsum("ni,ni->n", p, p))
    r_a = base_radius(h, c)
    a = r_a[:, None, None] * A_hat[None]
    Rb = (alpha * r_a)[:, None, None] * np.matmul(B_hat, np.swapaxes(R, 1, 2))
    d = p[:, None, :] + Rb - a
    l = np.sqrt(np.einsum("nki,nki->nk", d, d))
    u = d / l[..., None]
    return LegGeometry(h, p, r_a, a, Rb, d, l, u)


def leg_lengths(local_T, c, alpha, A_hat, B_hat):
    """Leg lengths only (Eq. 3 with Eq. 7): (N, 6), m. Cheaper than :func:`leg_geometry`."""
    local_T = np.asarray(local_T, dtype=float)
    p = local_T[:, :3, 3]
    r_a = base_radius(np.sqrt(np.einsum("ni,ni->n", p, p)), c)
    d = (alpha * r_a)[:, None, None] * np.matmul(B_hat, np.swapaxes(local_T[:, :3, :3], 1, 2))
    d += p[:, None, :]
    d -= r_a[:, None, None] * A_hat
    return np.sqrt(np.einsum("nki,nki->nk", d, d))


def inverse_jacobian(g, frozen_radii=False):
    """Segment inverse Jacobians M_i: dL_i = M_i xi_i, leg rates from the local twist (Eq. 11 inverted).

    Row k is [u_k - (u_k . (R b_k - a_k)) / (2 h) p_hat,  (R b_k) x u_k]: the first term is the paper's
    s_k, the second corrects for the radii moving with ||p|| (Eq. 7, DESIGN.md E5).

    :param g: :class:`LegGeometry` at the pose.
    :param frozen_radii: drop the radius coupling (the paper's Eq. 11 assumption).
    :return: (N, 6, 6) matrices, m/m and m/rad.
    """
    lin = g.u
    if not frozen_radii:
        coef = np.einsum("nki,nki->nk", g.u, g.Rb - g.a) / (2.0 * g.h[:, None])
        p_hat = g.p / g.h[:, None]
        lin = g.u - coef[..., None] * p_hat[:, None, :]
    ang = _cross(g.Rb, g.u)
    return np.concatenate([lin, ang], axis=-1)


def _cross(a, b):
    """Cross products of (..., 3) arrays (faster than np.cross for small stacked vectors)."""
    out = np.empty(np.broadcast_shapes(a.shape, b.shape))
    a0, a1, a2 = a[..., 0], a[..., 1], a[..., 2]
    b0, b1, b2 = b[..., 0], b[..., 1], b[..., 2]
    out[..., 0] = a1 * b2 - a2 * b1
    out[..., 1] = a2 * b0 - a0 * b2
    out[..., 2] = a0 * b1 - a1 * b0
    return out
