"""Leg limits as constraints: saturation in the null space over the segment twists.

The SNS algorithm of Flacco, De Luca and Khatib ("Control of redundant robots under hard joint constraints:
saturation in the null space", IEEE T-RO 31(3), 2015, Algorithm 1), written for the twist resolution: the
decision variables are the local segment twists xi (6N), the task is Lambda xi = v (3 rows, the tip velocity)
and the constrained quantities are the leg rates Qdot_i = M_i xi_i (M_i the segment's inverse Jacobian,
:meth:`~octo_ros.kinematics.ArmModel.segment_inverse_jacobian`), each inside per-step bounds
[lo, hi] = [max(-v_max, (l_min - l) / dt), min(v_max, (l_max - l) / dt)].

Each pass solves, for the set S of saturated legs held at their bounds c_S,

    min ||xi - xi_0||^2   s.t.   Lambda xi = s v,   C_S xi = c_S

(xi_0: the secondary tasks). Per segment, C_i = rows S_i of M_i, xi_i = C_i^+ c_i + P_i eta_i with the
projector P_i = I - C_i^+ C_i onto the motions that leave its saturated legs still; then
xi = xi_p + P xi_0 + P Lambda^T G^-1 (s v - Lambda (xi_p + P xi_0)), G = sum_i Lambda_i P_i Lambda_i^T (3 x 3,
damped like :mod:`octo_ros.control.dls`). Writing xi = s a + b, the largest task scale s_max that keeps every
free leg inside its bounds and the leg that sets it come in closed form. If s_max >= 1 the task is feasible
and done; otherwise that leg joins S (at the bound it hits) and the pass repeats. When no set improves any
more (G loses rank, every leg of the motion saturated, or ``max_iter``), the best scale seen is used: the
task is scaled (its direction kept) and the step is reported infeasible.

Fold-safety: M_i is only multiplied, never inverted. The rows of saturated legs are pseudo-inverted only while
they are well conditioned (sigma_min / sigma_max >= 0.01); a segment whose saturated rows are nearly dependent
(near the fold, whose cheap directions lengthen it with its legs nearly still) is instead held as a whole on
the twist it has at that pass, inside its bounds and along the minimum-norm motion. The command stays the
inverse kinematics of the predicted poses, reachable by construction.
"""
from typing import NamedTuple, Optional

import numpy as np

from octo_ros.control.dls import damping_for

#: Most passes of one solve: beyond, the best scale seen is taken (and the step reported infeasible). Measured: 2.4
#: passes on average (at most 6) on reach from paper at N = 20, 9.7 (at most 88) on the ellipse at N = 100; the cap
#: bounds the one-leg fallback (N = 1000 with a v_max that saturates thousands of legs: 1.1 s a step without it).
MAX_PASSES = 48
#: The one-leg passes run after infeasible bulk passes only when those reached this task scale: a step far from
#: feasible (the approach to a distant start, K |E| >> what the legs give) is scaled at once.
FALLBACK_SCALE = 0.8


class Saturation(NamedTuple):
    """A constrained twist solution."""

    twists: np.ndarray       #: (N, 6) segment twists, m/s and rad/s
    task_scale: float        #: s in [0, 1]: the fraction of the task realised (1: feasible)
    feasible: bool           #: the whole task fits within the bounds
    saturated: np.ndarray    #: (N, 6) bool, legs held at a bound
    projectors: np.ndarray   #: (N, 6, 6) P_i of the saturated set (identity for free segments)
    LP: np.ndarray           #: (N, 3, 6) Lambda_i P_i
    G_inv: np.ndarray        #: (3, 3) damped (Lambda P Lambda^T)^-1
    damping: float           #: damping lambda of G
    iterations: int          #: passes made
    critical: tuple = ()     #: (segment, leg, upper) 0-based of the leg that set the scale when infeasible


def rate_bounds(limits, legs, dt, shrink=0.99):
    """Per-step bounds on every leg rate: the speed limit and the length limits reached within dt.

    A leg already beyond a length limit may not move further out (its bound on that side is 0).

    :param limits: :class:`~octo_ros.control.limits.LegLimits`.  :param legs: (N, 6) leg lengths, m.
    :param dt: s.  :param shrink: the linear bounds are this fraction of the limits, so that the exact step
        (the inverse kinematics of the predicted poses, which differs from M xi dt by O(dt^2)) stays inside.
    :return: (lo, hi), each (N, 6), m/s.
    """
    v = limits.v_max * shrink
    hi = np.minimum(v, np.maximum(shrink * (limits.hi - legs) / dt, 0.0))
    lo = np.maximum(-v, np.minimum(shrink * (limits.lo - legs) / dt, 0.0))
    return lo, hi


def _damped_inverse(G, epsilon, lambda_max):
    """(G + lambda^2 I)^-1 of the symmetric 3 x 3 G = B B^T, lambda from sigma_min(B) (dls rule); and lambda,
    sigma_min (a lower bound of it, 1 / sqrt(trace G^-1), when that already rules damping out)."""
    try:
        inv = np.linalg.inv(G)
        lower = 1.0 / np.trace(inv)           # <= the smallest eigenvalue of G
        if lower > 0 and np.sqrt(lower) >= epsilon:
            return inv, 0.0, float(np.sqrt(lower))
    except np.linalg.LinAlgError:
        pass
    ev, V = np.linalg.eigh(G)
    sigma_min = float(np.sqrt(max(ev[0], 0.0)))
    lam = damping_for(sigma_min, epsilon, lambda_max)
    with np.errstate(divide="ignore", invalid="ignore"):   # singular and undamped: the caller stops on sigma_min
        inv = (V / (np.maximum(ev, 0.0) + lam * lam)) @ V.T
    return inv, lam, sigma_min


def _rows_pinv(M, S, min_ratio=1e-2):
    """Pseudo-inverses of the saturated rows of segments' M, batched: C_i = the rows S_i of M_i (the others zero),
    C_i^+ = C_i^T (C_i C_i^T)^-1 on those rows (6 x 6, zero columns elsewhere).

    :param M: (n, 6, 6).  :param S: (n, 6) bool, saturated legs.
    :param min_ratio: rows with sigma_min / sigma_max below this are nearly dependent (near the fold, where
        inverting them is the trap of ``leg_pinv``): ``ok`` is False there and the pseudo-inverse is not used.
    :return: (Cp (n, 6, 6), ok (n,) bool).
    """
    C = M * S[:, :, None]
    A = C @ C.transpose(0, 2, 1)
    # the free rows are padded with the largest saturated diagonal entry, which leaves the extreme eigenvalues
    pad = np.max(np.where(S, np.einsum("nii->ni", A), 0.0), axis=1)
    A = A + (~S)[:, :, None] * np.eye(6) * pad[:, None, None]
    ev = np.linalg.eigvalsh(A)
    ok = ev[:, 0] > (min_ratio ** 2) * ev[:, -1]
    Cp = np.zeros_like(C)
    if np.any(ok):
        Cp[ok] = C[ok].transpose(0, 2, 1) @ np.linalg.inv(A[ok]) * S[ok][:, None, :]
    return Cp, ok


def saturate_in_null_space(blocks, M, v, lo, hi, xi0=None, locked=None, epsilon=1e-3, lambda_max=0.05,
                           max_iter=None, rank_tol=1e-9, bulk=True):
    """SNS over the segment twists (module docstring): the twists closest to ``xi0`` that realise s v with every
    leg rate inside [lo, hi] and the largest s <= 1.

    One leg joins the saturated set per pass; only its segment's projector changes, so a pass updates
    G = sum_i Lambda_i P_i Lambda_i^T, K_i = M_i P_i Lambda_i^T and M_i z_i of that segment and re-evaluates
    the leg rates Qdot = s K G^-1 v + M z - K G^-1 Lambda z of all legs in O(N).

    :param blocks: (N, 3, 6) lever-arm blocks Lambda_i (:func:`~octo_ros.kinematics.jacobian.lever_arms`).
    :param M: (N, 6, 6) segment inverse Jacobians, Qdot_i = M_i xi_i.
    :param v: (3,) desired tip velocity, m/s.
    :param lo, hi: (N, 6) leg-rate bounds, m/s (:func:`rate_bounds`); lo <= 0 <= hi.
    :param xi0: (N, 6) preferred twists (secondary tasks), or None (minimum norm).
    :param locked: (N,) bool, segments held still, or None.
    :param epsilon, lambda_max: damping of G (as :func:`~octo_ros.control.dls.damped_solve`), m.
    :param max_iter: passes before the best scale so far is taken (default: 6N + 1, every leg may saturate,
        at most :data:`MAX_PASSES`).
    :param rank_tol: sigma_min(Lambda P) below which the saturated set leaves the task no room, m (at least 1e-6
        of the free problem's sqrt(trace Lambda Lambda^T)).
    :param bulk: each pass saturates every free leg that the full task would push past a bound (fewer passes);
        when that ends infeasible with a scale of at least :data:`FALLBACK_SCALE`, the one-leg-per-pass SNS runs
        from the start (it may find room the bulk passes gave away) and the better of the two is taken.
    :return: a :class:`Saturation`.
    """
    if bulk:
        sat = _sns(blocks, M, v, lo, hi, xi0, locked, epsilon, lambda_max, max_iter, rank_tol, True)
        if sat.feasible or sat.task_scale < FALLBACK_SCALE:
            return sat
        one = _sns(blocks, M, v, lo, hi, xi0, locked, epsilon, lambda_max, max_iter, rank_tol, False)
        return one if one.task_scale >= sat.task_scale else sat
    return _sns(blocks, M, v, lo, hi, xi0, locked, epsilon, lambda_max, max_iter, rank_tol, False)


def _sns(blocks, M, v, lo, hi, xi0, locked, epsilon, lambda_max, max_iter, rank_tol, bulk):
    """The SNS passes of :func:`saturate_in_null_space`."""
    N = len(M)
    eye = np.eye(6)
    P = np.repeat(eye[None], N, axis=0)
    xp = np.zeros((N, 6))
    z0 = np.zeros((N, 6)) if xi0 is None else np.array(xi0, dtype=float)
    blocks = np.asarray(blocks, dtype=float)
    if locked is not None and np.any(locked):
        locked = np.asarray(locked, dtype=bool)
        P[locked] = 0.0
        z0[locked] = 0.0
        blocks = blocks * (~locked)[:, None, None]
    z = np.einsum("nij,nj->ni", P, z0)
    LP = np.einsum("nij,njk->nik", blocks, P)                  # Lambda_i P_i
    K = np.einsum("nij,nkj->nik", M, LP)                       # M_i P_i Lambda_i^T (P symmetric)
    G = np.einsum("nij,nkj->ik", LP, blocks)
    Mz = np.einsum("nij,nj->ni", M, z)
    r = np.einsum("nij,nj->i", blocks, z)
    S = np.zeros((N, 6), dtype=bool)
    cS = np.zeros((N, 6))
    best = None
    rank_tol = max(rank_tol, 1e-6 * float(np.sqrt(max(np.trace(G), 0.0))))   # relative to the free task
    max_iter = min(6 * N + 1, MAX_PASSES) if max_iter is None else int(max_iter)
    it = 0
    for it in range(1, max_iter + 1):
        G_inv, lam, sigma_min = _damped_inverse(G, epsilon, lambda_max)
        if sigma_min < rank_tol:        # the saturated set leaves the task no room
            break
        gv, gr = G_inv @ v, G_inv @ r
        ca = K @ gv
        cb = Mz - K @ gr
        with np.errstate(divide="ignore", invalid="ignore"):
            s_leg = (np.where(ca > 0, hi, lo) - cb) / ca
        s_leg[ca == 0] = np.inf
        # a free leg already outside its bounds at s = 0 has to be saturated first
        outside = (cb > hi) | (cb < lo)
        s_leg[outside] = -np.inf
        s_leg[S] = np.inf
        j = int(np.argmin(s_leg))
        s_max = float(s_leg.flat[j])
        if s_max >= 1.0:
            twists = z + np.einsum("nji,j->ni", LP, gv - gr)
            return Saturation(twists, 1.0, True, S, P, LP, G_inv, lam, it)
        i, k = divmod(j, 6)
        upper = bool(cb[i, k] > hi[i, k] if outside[i, k] else ca[i, k] > 0)
        if best is None or s_max > best[0]:
            s_b = min(max(s_max, 0.0), 1.0)
            twists = z + np.einsum("nji,j->ni", LP, s_b * gv - gr)
            best = (s_max, twists, S.copy(), P.copy(), LP.copy(), G_inv, lam, (i, k, upper))
        # saturate leg k of segment i at the bound it reaches (bulk: and every free leg the full task pushes past
        # a bound); only those segments' terms change
        S[i, k] = True
        cS[i, k] = hi[i, k] if upper else lo[i, k]
        segments = [i]
        if bulk:
            over = ~S & (s_leg < 1.0)
            if np.any(over):
                cS[over] = np.where(outside[over], np.where(cb[over] > hi[over], hi[over], lo[over]),
                                    np.where(ca[over] > 0, hi[over], lo[over]))
                S |= over
                segments = np.flatnonzero(over.any(axis=1) | (np.arange(N) == i))
        s_now = min(max(s_max, 0.0), 1.0)
        idx = np.asarray(segments)
        Cp, ok = _rows_pinv(M[idx], S[idx])
        # near the fold: hold the whole segment on the twist it has now (inside its bounds at s_now, along the
        # minimum-norm motion), never inverting its nearly dependent rows
        xi_now = z[idx] + np.einsum("nji,j->ni", LP[idx], s_now * gv - gr)
        Cm = M[idx] * S[idx][:, :, None]
        P_new = np.where(ok[:, None, None], eye - Cp @ Cm, 0.0)
        xp_new = np.where(ok[:, None], np.einsum("nij,nj->ni", Cp, np.where(S[idx], cS[idx], 0.0)), xi_now)
        S[idx[~ok]] = True
        z_new = xp_new + np.einsum("nij,nj->ni", P_new, z0[idx])
        r += np.einsum("nij,nj->i", blocks[idx], z_new - z[idx])
        LP_new = np.einsum("nij,njk->nik", blocks[idx], P_new)
        G += np.einsum("nij,nkj->ik", LP_new - LP[idx], blocks[idx])
        P[idx], xp[idx], z[idx], LP[idx] = P_new, xp_new, z_new, LP_new
        K[idx] = np.einsum("nij,nkj->nik", M[idx], LP_new)
        Mz[idx] = np.einsum("nij,nj->ni", M[idx], z_new)
    if best is None:                     # not even the free problem has room: hold still
        return Saturation(np.zeros((N, 6)), 0.0, False, S, P, LP, np.zeros((3, 3)), 0.0, it, ())
    s_best, twists, S_b, P_b, LP_b, G_inv_b, lam_b, critical = best
    return Saturation(twists, min(max(s_best, 0.0), 1.0), False, S_b, P_b, LP_b, G_inv_b, lam_b, it, critical)


def project_correction(sat: Saturation, miss, dt):
    """A tip correction ``miss`` (m, over dt) as twists that leave the saturated legs still:
    P Lambda^T G^-1 miss / dt, (N, 6)."""
    return np.einsum("nji,j->ni", sat.LP, sat.G_inv @ (np.asarray(miss, dtype=float) / dt))


def leg_rate_violation(rates, lo, hi, tol=0.0) -> Optional[tuple]:
    """(segment, leg) 0-based of the worst leg rate outside [lo - tol, hi + tol], or None."""
    over = np.maximum(rates - hi, lo - rates)
    j = int(np.argmax(over))
    return divmod(j, 6) if over.flat[j] > tol else None
