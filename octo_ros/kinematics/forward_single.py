"""Forward kinematics of one segment: the warm Newton-Raphson of :mod:`.forward` without batch overhead.

A segment node solves its own pose from its own six legs once per control step, warm-started from its
last two poses. The batched solver spends most of that time on numpy call overhead for arrays with a
leading axis of 1 (about 100 us an iteration); this module runs the same Newton iteration on a (6, 3)
geometry with scalar arithmetic for the scalars, about 6x faster.

It takes only the common, well-behaved path: full Newton steps that shrink the residual and stay within
the step limits of the batched solver. Anything else (a step that must be shortened by the line search,
a step that must be scaled, a singular Jacobian, no convergence within a few iterations) returns None,
and the caller runs the general solver from the same guess, with its line search, least-squares
fallback and :class:`~octo_ros.kinematics.forward.UnreachableLegsError`. Where both succeed they take the
same steps and agree to the tolerance.
"""
import math

import numpy as np
from scipy.linalg.lapack import dgesv

_NEXT = np.array([1, 2, 0])   # cross product index pattern: (a x b)_i = a_{i+1} b_{i+2} - a_{i+2} b_{i+1}
_PREV = np.array([2, 0, 1])


def _lengths(p, R, c, alpha, A_hat, B_hat):
    """Leg geometry of one segment at (p, R) (Eq. 3 with Eq. 7).

    :return: (h, Rb (6, 3), Rb - a (6, 3), d (6, 3), l (6,)): height, platform joints R b_k, joint
        offsets R b_k - a_k, leg vectors and leg lengths, m.
    """
    h = math.sqrt(float(p @ p))
    r_a = math.sqrt(c / h)
    Rb = (B_hat @ R.T) * (alpha * r_a)
    Rb_a = Rb - A_hat * r_a
    d = Rb_a + p
    return h, Rb, Rb_a, d, np.sqrt(np.einsum("ki,ki->k", d, d))


def _amax(x) -> float:
    """max |x_k| of a short vector, NaN if any is NaN (as numpy's): plain Python, a third of numpy's call cost."""
    v = x.tolist()
    if sum(v) != sum(v):
        return math.nan
    return max(max(v), -min(v))


def _inverse_jacobian(h, p, Rb, Rb_a, d, l):
    """M of one segment (rows [u_k - (u_k . (R b_k - a_k)) / (2h) p_hat, (R b_k) x u_k], Eq. 11 exact).

    :return: (6, 6) dL = M xi, linear first.
    """
    u = d / l[:, None]
    coef = np.einsum("ki,ki->k", u, Rb_a) * (0.5 / (h * h))
    M = np.empty((6, 6))
    M[:, :3] = u - coef[:, None] * p
    M[:, 3:] = Rb.take(_NEXT, 1) * u.take(_PREV, 1) - Rb.take(_PREV, 1) * u.take(_NEXT, 1)
    return M


def _exp(w):
    """Rodrigues' formula for one rotation vector w (3,), rad: (3, 3) exp([w])."""
    x, y, z = float(w[0]), float(w[1]), float(w[2])
    th2 = x * x + y * y + z * z
    if th2 < 1e-12:
        A, B = 1.0 - th2 / 6.0, 0.5 - th2 / 24.0
    else:
        th = math.sqrt(th2)
        A, B = math.sin(th) / th, (1.0 - math.cos(th)) / th2
    diag = 1.0 - B * th2
    return np.array([[diag + B * x * x, B * x * y - A * z, B * x * z + A * y],
                     [B * x * y + A * z, diag + B * y * y, B * y * z - A * x],
                     [B * x * z - A * y, B * y * z + A * x, diag + B * z * z]])


def solve_forward_single(legs, p, R, c, alpha, A_hat, B_hat, tol=1e-12, max_iter=6, slow_ratio=None):
    """Newton-Raphson on the local pose of one segment, the fast path of :func:`.forward.solve_forward`.

    :param legs: (6,) leg lengths, m.
    :param p: (3,) initial local position, m.  :param R: (3, 3) initial rotation.
    :param c: volume constant r_a^2 h of the segment, m^3.  :param alpha: r_b / r_a.
    :param A_hat: (6, 3), B_hat: (6, 3) unit-radius joint layout.
    :param tol: leg-length residual that ends Newton, m.
    :param max_iter: iterations before giving up to the general solver.
    :param slow_ratio: None, or hand over where from the third iteration on the residual falls by less than this
        factor (as :func:`.forward.solve_forward`'s ``slow_ratio``: Newton that converges slowly is outside the
        basin of the guess, and the quick solve of the simulator's real-time step gives up there).
    :return: (p (3,), R (3, 3), iterations), or None when the general solver must take over.
    """
    c = float(c)
    h, Rb, Rb_a, d, l = _lengths(p, R, c, alpha, A_hat, B_hat)
    e = legs - l
    err = _amax(e)
    for it in range(max_iter + 1):
        if err <= tol:
            return p, R, it
        if it == max_iter:
            return None
        # LAPACK's LU solve directly: numpy.linalg.solve spends 3x as long checking a 6x6 system
        xi, info = dgesv(_inverse_jacobian(h, p, Rb, Rb_a, d, l), e)[2:]
        if info != 0:
            return None
        # the batched solver would scale this step or search along it: leave it to the batched solver
        if not _amax(xi) < min(0.25 * h, 0.25):
            return None
        p_c, R_c = p + xi[:3], _exp(xi[3:]) @ R
        h, Rb, Rb_a, d, l = _lengths(p_c, R_c, c, alpha, A_hat, B_hat)
        e = legs - l
        err_c = _amax(e)
        if not err_c <= err or (slow_ratio is not None and it >= 2 and tol < err_c > slow_ratio * err):
            return None
        p, R, err = p_c, R_c, err_c
    return None
