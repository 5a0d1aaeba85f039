"""Forward kinematics of one segment: the warm Newton-Raphson of :mod:`.forward` in scalar arithmetic.

A segment node solves its own pose from its own six legs once per control step, warm-started from its
last two poses. On arrays of one segment, numpy's per-call cost is nearly all of the time (each of some
forty calls an iteration costs about a microsecond, the arithmetic in them nanoseconds): this module runs
the same Newton iteration on Python floats, the leg geometry and the inverse Jacobian unrolled over the six
legs and the 6 x 6 system through LAPACK's LU solve (dgesv) directly: a segment node's guess and solve took 52 us
instead of 91 us in its numpy form (``scripts/bench.py``, "one segment's FK", on one day of this machine).

It takes only the common, well-behaved path: full Newton steps that shrink the residual and stay within
the step limits of the batched solver. Anything else (a step that must be shortened by the line search,
a step that must be scaled, a singular Jacobian, no convergence within a few iterations) returns None,
and the caller runs the general solver from the same guess, with its line search, least-squares
fallback and :class:`~octo_ros.kinematics.forward.UnreachableLegsError`. Where both succeed they take the
same steps and agree to the tolerance (round-off apart: the operations are the same, their order is not).

Poses travel here as a position ``(px, py, pz)`` and a row-major rotation ``(r00, r01, ..., r22)`` of floats
(:func:`split_pose` and :func:`join_pose` from and to a (4, 4) array; :func:`mul3` and :func:`transpose3` on the
rotations), the joint layouts as six ``(x, y, z)`` each (:func:`layout_rows`).
"""
import math

import numpy as np
from scipy.linalg.lapack import dgesv

__all__ = ["solve_forward_single", "solve_pose", "layout_rows", "exp_times", "split_pose", "join_pose", "mul3",
           "transpose3"]

_I9 = (1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0)


def split_pose(T):
    """A (4, 4) pose as floats: ((px, py, pz), the 9 entries of R row-major)."""
    (a, b, c, x), (d, e, f, y), (g, h, i, z) = T.tolist()[:3]
    return (x, y, z), (a, b, c, d, e, f, g, h, i)


def join_pose(p, R):
    """(4, 4) array of a position (3 floats) and a rotation (9 floats, row-major): :func:`split_pose` inverted."""
    return np.array([[R[0], R[1], R[2], p[0]], [R[3], R[4], R[5], p[1]], [R[6], R[7], R[8], p[2]],
                     [0.0, 0.0, 0.0, 1.0]])


def transpose3(A):
    """A^T of a 3 x 3 matrix (9 floats, row-major)."""
    a, b, c, d, e, f, g, h, i = A
    return a, d, g, b, e, h, c, f, i


def mul3(A, B):
    """A B of two 3 x 3 matrices (9 floats each, row-major)."""
    a, b, c, d, e, f, g, h, i = A
    j, k, l, m, n, o, p, q, r = B
    return (a * j + b * m + c * p, a * k + b * n + c * q, a * l + b * o + c * r,
            d * j + e * m + f * p, d * k + e * n + f * q, d * l + e * o + f * r,
            g * j + h * m + i * p, g * k + h * n + i * q, g * l + h * o + i * r)


def layout_rows(A_hat, B_hat):
    """The unit-radius joint layouts (each (6, 3)) as the tuples :func:`solve_pose` takes."""
    return (tuple(tuple(r) for r in np.asarray(A_hat, dtype=float).tolist()),
            tuple(tuple(r) for r in np.asarray(B_hat, dtype=float).tolist()))


def _lengths(p, R, c, alpha, A, B):
    """Leg geometry of one segment at (p, R) (Eq. 3 with Eq. 7).

    :param p: (px, py, pz), m.  :param R: the 9 entries of R, row-major.  :param c: volume constant r_a^2 h, m^3.
    :param alpha: r_b / r_a.  :param A, B: the joint layouts (:func:`layout_rows`).
    :return: (h, legs): the height, m, and per leg (R b_k, R b_k - a_k, the leg vector d_k, its length l_k) as
        the 10 floats (Rb_x, Rb_y, Rb_z, o_x, o_y, o_z, d_x, d_y, d_z, l), m (joints at their radii).
    """
    px, py, pz = p
    r00, r01, r02, r10, r11, r12, r20, r21, r22 = R
    h = math.sqrt(px * px + py * py + pz * pz)
    ra = math.sqrt(c / h)
    rb = alpha * ra
    out = []
    for (ax, ay, az), (bx, by, bz) in zip(A, B):
        bx, by, bz = rb * bx, rb * by, rb * bz
        Rbx = r00 * bx + r01 * by + r02 * bz
        Rby = r10 * bx + r11 * by + r12 * bz
        Rbz = r20 * bx + r21 * by + r22 * bz
        ox, oy, oz = Rbx - ra * ax, Rby - ra * ay, Rbz - ra * az
        dx, dy, dz = ox + px, oy + py, oz + pz
        out.append((Rbx, Rby, Rbz, ox, oy, oz, dx, dy, dz, math.sqrt(dx * dx + dy * dy + dz * dz)))
    return h, out


def _inverse_jacobian(h, p, legs):
    """M of one segment, rows [u_k - (u_k . (R b_k - a_k)) / (2h) p_hat, (R b_k) x u_k] (Eq. 11 exact).

    :param h: height, m.  :param p: (px, py, pz), m.  :param legs: the per-leg tuples of :func:`_lengths`.
    :return: (6, 6) array, dL = M xi, linear first.
    """
    px, py, pz = p
    k = 0.5 / (h * h)
    rows = []
    for Rbx, Rby, Rbz, ox, oy, oz, dx, dy, dz, l in legs:
        ux, uy, uz = dx / l, dy / l, dz / l
        f = (ux * ox + uy * oy + uz * oz) * k
        rows.append((ux - f * px, uy - f * py, uz - f * pz, Rby * uz - Rbz * uy, Rbz * ux - Rbx * uz,
                     Rbx * uy - Rby * ux))
    return np.array(rows)


def exp_times(w, R):
    """exp([w]) R (Rodrigues' formula) for a rotation vector ``w`` (wx, wy, wz), rad, and R (9 floats, row-major;
    None: exp([w]) itself).

    :return: the 9 entries of the product, row-major.
    """
    x, y, z = w
    th2 = x * x + y * y + z * z
    if th2 < 1e-12:
        A, B = 1.0 - th2 / 6.0, 0.5 - th2 / 24.0
    else:
        th = math.sqrt(th2)
        A, B = math.sin(th) / th, (1.0 - math.cos(th)) / th2
    diag = 1.0 - B * th2
    E = (diag + B * x * x, B * x * y - A * z, B * x * z + A * y,
         B * x * y + A * z, diag + B * y * y, B * y * z - A * x,
         B * x * z - A * y, B * y * z + A * x, diag + B * z * z)
    return E if R is None else mul3(E, R)


def _exp(w):
    """Rodrigues' formula for one rotation vector w (3,), rad: (3, 3) exp([w])."""
    return np.array(exp_times((float(w[0]), float(w[1]), float(w[2])), None)).reshape(3, 3)


def _amax(x) -> float:
    """max |x_k| of a short vector (array or list), NaN if any is NaN (as numpy's): plain Python, a third of numpy's
    call cost."""
    v = x.tolist() if isinstance(x, np.ndarray) else x
    if sum(v) != sum(v):
        return math.nan
    return max(max(v), -min(v))


def solve_pose(legs, p, R, c, alpha, A, B, tol=1e-12, max_iter=6, slow_ratio=None):
    """Newton-Raphson on the local pose of one segment, on floats (:func:`solve_forward_single`'s core).

    :param legs: the six leg lengths, m (a sequence of floats).
    :param p: (px, py, pz) initial local position, m.  :param R: the 9 entries of the initial rotation, row-major.
    :param c: volume constant r_a^2 h of the segment, m^3.  :param alpha: r_b / r_a.
    :param A, B: the unit-radius joint layouts (:func:`layout_rows`).
    :param tol, max_iter, slow_ratio: as :func:`solve_forward_single`.
    :return: (p (3 floats), R (9 floats, row-major), iterations), or None when the general solver must take over.
    """
    h, geo = _lengths(p, R, c, alpha, A, B)
    e = [lk - g[9] for lk, g in zip(legs, geo)]
    err = _amax(e)
    for it in range(max_iter + 1):
        if err <= tol:
            return p, R, it
        if it == max_iter:
            return None
        # LAPACK's LU solve directly: numpy.linalg.solve spends 3x as long checking a 6x6 system
        xi, info = dgesv(_inverse_jacobian(h, p, geo), e)[2:]
        if info != 0:
            return None
        xi = xi.tolist()
        # the batched solver would scale this step or search along it: leave it to the batched solver
        if not _amax(xi) < min(0.25 * h, 0.25):
            return None
        p_c = (p[0] + xi[0], p[1] + xi[1], p[2] + xi[2])
        R_c = exp_times(xi[3:], R)
        h, geo = _lengths(p_c, R_c, c, alpha, A, B)
        e = [lk - g[9] for lk, g in zip(legs, geo)]
        err_c = _amax(e)
        if not err_c <= err or (slow_ratio is not None and it >= 2 and tol < err_c > slow_ratio * err):
            return None
        p, R, err = p_c, R_c, err_c
    return None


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
    A, B = layout_rows(A_hat, B_hat)
    out = solve_pose(np.asarray(legs, dtype=float).tolist(), tuple(np.asarray(p, dtype=float).tolist()),
                     tuple(np.asarray(R, dtype=float).ravel().tolist()), float(c), float(alpha), A, B, tol=tol,
                     max_iter=max_iter, slow_ratio=slow_ratio)
    if out is None:
        return None
    return np.array(out[0]), np.array(out[1]).reshape(3, 3), out[2]
