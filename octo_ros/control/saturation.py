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
the twist it has at that pass along the minimum-norm motion, shortened (direction kept) until every one of its
legs is inside its bounds. (Before, that twist was taken as it was; at a pass whose scale is 0, a free leg
already outside its bounds, it broke them, the exact check after the solve caught it and the step was solved
again with tightened bounds, up to three times, and then scaled although a combination existed.) The command
stays the inverse kinematics of the predicted poses, reachable by construction.

Warm start (:func:`saturate_in_null_space`, ``warm``): the legs saturated at the previous step join the first
pass while the free solution still pushes them to (within :data:`WARM_TIGHT` of) the same bound, so that a step
that saturates the same legs as the last one takes two passes (the free solution's check, the pass with the set)
instead of 2-8. The state lives in the caller (:class:`~octo_ros.control.controller.ArmController`, cleared by
its ``reset``); a warm start that ends infeasible gives way to the cold passes.

Cost (README "Controller step"): a pass is about 40 small numpy calls (~0.1 ms at N = 20 on the project's
machine), so the time of a constrained step is set by its number of passes (on the warm-started saturated steps of
the v_max = 0.5 m/s ellipse at N = 20, scripts/profile_step.py: 2.14 warm-started, 4.15 cold on the same inputs).
"""
import math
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
_EYE6 = np.eye(6)
#: Warm start: a leg saturated at the previous step joins the first pass while the free solution's rate is beyond its
#: bound or within this fraction of max(|lo|, |hi|) of it, i.e. still at least half way there and on the same side.
#: Passes per warm-started saturated step of the v_max = 0.5 m/s ellipse at N = 20 (the run of scripts/profile_step.py
#: with each value): 2.61 with 0.1, 2.14 with 0.3 and 0.5; a stricter value drops the legs that join at the second
#: cold pass. (With 0.2 the switching reach from paper met a fold branch change, README "Controller step"; with 0.3
#: the same run had 5 steps whose legs the simulator's forward kinematics met with another pose, 13 um from the
#: predicted one, of a 5 mm tall segment 2: the tip missed by up to 1 mm.)
WARM_TIGHT = 0.5


class Saturation(NamedTuple):
    """A constrained twist solution."""

    twists: np.ndarray       #: (N, 6) segment twists, m/s and rad/s
    task_scale: float        #: s in [0, 1]: the fraction of the task realised (1: feasible)
    feasible: bool           #: the whole task fits within the bounds
    saturated: np.ndarray    #: (N, 6) bool, legs held at a bound
    PLt: np.ndarray          #: (N, 6, 3) P_i Lambda_i^T of the saturated set (Lambda_i^T for free segments)
    G_inv: np.ndarray        #: (3, 3) damped (Lambda P Lambda^T)^-1
    damping: float           #: damping lambda of G
    iterations: int          #: passes made
    critical: tuple = ()     #: (segment, leg, upper) 0-based of the leg that set the scale when infeasible
    side: Optional[np.ndarray] = None   #: (N, 6) int8: +1 / -1 a leg that reached hi / lo and is held there, 0 the
                                        #: others (the warm start of the next step, :func:`saturate_in_null_space`)
    warm: bool = False       #: the first pass took legs from the warm start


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
    # the inverse by cofactors in plain floats (a 3 x 3 costs less so than through LAPACK), used only while G is
    # well conditioned (the sum of its 2 x 2 principal minors at least 1e-4 trace^2 and the bound below at least
    # 1e-4 trace: else both the determinant and the minors may be round-off, e.g. for a G of rank 1 or 2, and
    # their ratio meaningless) and no damping is due; otherwise the eigendecomposition decides
    (a, b, c), (d, e, f), (g, h, i) = G.tolist()
    A, B, C = e * i - f * h, f * g - d * i, d * h - e * g
    det = a * A + b * B + c * C
    if det > 0:
        D, E, F, G_, H, I_ = c * h - b * i, a * i - c * g, b * g - a * h, b * f - c * e, c * d - a * f, a * e - b * d
        minors, trace = A + E + I_, a + e + i
        lower = det / minors if minors >= 1e-4 * trace * trace else 0.0   # 1 / trace G^-1 <= its least eigenvalue
        if lower >= 1e-4 * trace and lower > 0 and math.sqrt(lower) >= epsilon:
            return np.array([[A, D, G_], [B, E, H], [C, F, I_]]) / det, 0.0, math.sqrt(lower)
    ev, V = np.linalg.eigh(G)
    sigma_min = float(np.sqrt(max(ev[0], 0.0)))
    lam = damping_for(sigma_min, epsilon, lambda_max)
    with np.errstate(divide="ignore", invalid="ignore"):   # singular and undamped: the caller stops on sigma_min
        inv = (V / (np.maximum(ev, 0.0) + lam * lam)) @ V.T
    return inv, lam, sigma_min


def saturate_in_null_space(blocks, M, v, lo, hi, xi0=None, locked=None, epsilon=1e-3, lambda_max=0.05,
                           max_iter=None, rank_tol=1e-9, bulk=True, warm=None):
    """SNS over the segment twists (module docstring): the twists closest to ``xi0`` that realise s v with every
    leg rate inside [lo, hi] and the largest s <= 1.

    Legs join the saturated set per pass; only their segments' projectors change, so a pass updates the terms
    P_i Lambda_i^T, z_i (and M_i times them) of those segments and G = sum_i Lambda_i P_i Lambda_i^T, Lambda z,
    and re-evaluates the leg rates Qdot = s M P Lambda^T G^-1 v + M z - M P Lambda^T G^-1 Lambda z of all legs in
    O(N) (:func:`_sns`). When every leg that can move is saturated the passes stop at once (no room is left).

    **Warm start** (``warm``: the previous step's :attr:`Saturation.side`). Legs saturated at the previous step
    very likely saturate now: the first pass saturates, besides the legs the free solution pushes past a bound,
    those of ``warm`` whose free rate is still beyond or within :data:`WARM_TIGHT` of the same bound (a stale leg,
    one the free solution now keeps well inside, is dropped), and the passes go on from there exactly as the cold
    ones (every free leg inside its bounds, the saturated ones at theirs, the fold rule). A warm start that ends
    infeasible is discarded and the cold passes run from the free solution: the task is scaled only when they
    find no room either. A warm solution may hold a leg at its bound that the cold passes would have left just
    inside it (it is then a different, equally valid, point of the same constraints).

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
    :param warm: (N, 6) int, +1 / -1 for legs saturated at hi / lo at the previous step, 0 otherwise, or None
        (cold start). Used with ``bulk`` only.
    :return: a :class:`Saturation`.
    """
    if bulk:
        args = (blocks, M, v, lo, hi, xi0, locked, epsilon, lambda_max, max_iter, rank_tol, True)
        sat = None
        if warm is not None and np.any(warm):
            sat = _sns(*args, warm=warm)
            if sat.warm and sat.feasible:
                return sat
            if sat.warm:                  # the warm start found no room: the cold passes decide
                sat = None                # (nothing taken from it: that was the cold passes already)
        if sat is None:
            sat = _sns(*args)
        if sat.feasible or sat.task_scale < FALLBACK_SCALE:
            return sat
        one = _sns(blocks, M, v, lo, hi, xi0, locked, epsilon, lambda_max, max_iter, rank_tol, False)
        return one if one.task_scale >= sat.task_scale else sat
    return _sns(blocks, M, v, lo, hi, xi0, locked, epsilon, lambda_max, max_iter, rank_tol, False)


def _sns(blocks, M, v, lo, hi, xi0, locked, epsilon, lambda_max, max_iter, rank_tol, bulk, min_ratio=1e-2,
         warm=None):
    """The SNS passes of :func:`saturate_in_null_space`.

    Each segment keeps E_i = [P_i Lambda_i^T | z_i] (6 x 4) and H_i = M_i E_i, so that a pass is a handful of
    batched products: the leg rates at scale s are H (s [G^-1 v; 0] + [-G^-1 r; 1]) with [G | r] = sum_i Lambda_i
    E_i, and the twists E (...) alike. A pass rebuilds E_i, H_i only of the segments whose saturated set grew,
    from B_i = [Lambda_i^T | xi0_i] and the saturated rows C_i = S_i M_i: with W_i = (C_i C_i^T)^-1 (C_i B_i -
    [0 | c_i]), E_i = B_i - M_i^T W_i and H_i = M_i B_i - M_i M_i^T W_i (C_i C_i^T from M_i M_i^T masked, one
    batched eigendecomposition gives both its inverse and the conditioning test of the fold rule).

    :param min_ratio: saturated rows with sigma_min / sigma_max below this are nearly dependent (near the fold,
        where inverting them is the trap of ``leg_pinv``): that segment is held on its current twist instead,
        scaled (if needed) into its bounds.
    :param warm: (N, 6) int, the previous step's saturated sides (:func:`saturate_in_null_space`), or None.
    """
    N = len(M)
    M = np.asarray(M, dtype=float)
    B = np.empty((N, 6, 4))
    B[:, :, :3] = np.swapaxes(blocks, 1, 2)
    B[:, :, 3] = 0.0 if xi0 is None else xi0
    movable = None
    if locked is not None and np.any(locked):
        locked = np.asarray(locked, dtype=bool)
        B[locked] = 0.0
        movable = ~locked
    Lt = B[:, :, :3]                                            # Lambda_i^T (zero for locked segments)
    MB = M @ B
    E, H = B.copy(), MB.copy()
    Gr = np.einsum("nji,njk->ik", Lt, E)                       # [G | r], G = Lambda P Lambda^T, r = Lambda z
    S = np.zeros((N, 6), dtype=bool)
    up = np.zeros((N, 6), dtype=bool)                          # saturated at hi (else lo)
    joined = np.zeros((N, 6), dtype=bool)                      # legs saturated at a bound they reached (not
                                                               # the other legs of a segment held near the fold)
    warmed = False
    cS = np.zeros((N, 6))
    coef = np.zeros((4, 2))                                    # rates = H (s coef[:, 0] + coef[:, 1])
    coef[3, 1] = 1.0
    best = None
    trace = float(Gr[0, 0] + Gr[1, 1] + Gr[2, 2])
    rank_tol = max(rank_tol, 1e-6 * math.sqrt(max(trace, 0.0)))   # relative to the free task
    max_iter = min(6 * N + 1, MAX_PASSES) if max_iter is None else int(max_iter)
    it = 0
    with np.errstate(divide="ignore", invalid="ignore"):
        for it in range(1, max_iter + 1):
            G_inv, lam, sigma_min = _damped_inverse(Gr[:, :3], epsilon, lambda_max)
            if sigma_min < rank_tol:        # the saturated set leaves the task no room
                break
            coef[:3, 0] = G_inv @ v
            coef[:3, 1] = -(G_inv @ Gr[:, 3])
            c = H @ coef
            ca, cb = c[..., 0], c[..., 1]
            rising, above = ca > 0, cb > hi
            s_leg = (np.where(rising, hi, lo) - cb) / ca
            s_leg[ca == 0] = np.inf
            # a free leg already outside its bounds at s = 0 has to be saturated first
            outside = above | (cb < lo)
            s_leg[outside] = -np.inf
            s_leg[S] = np.inf
            j = int(np.argmin(s_leg))
            s_max = float(s_leg.flat[j])
            if s_max >= 1.0:
                return Saturation(E @ coef.sum(axis=1), 1.0, True, S, E[:, :, :3], G_inv, lam, it, (),
                                  _sides(joined, up), warmed)
            upper = np.where(outside, above, rising)
            i, k = divmod(j, 6)
            if best is None or s_max > best[0]:
                best = (s_max, E.copy(), coef.copy(), S.copy(), G_inv, lam, (i, k, bool(upper[i, k])),
                        joined.copy(), up.copy())
            # saturate leg k of segment i at the bound it reaches (bulk: and every free leg the full task pushes
            # past a bound); only those segments' terms change
            if bulk:
                new = s_leg < 1.0
                idx = np.flatnonzero(new.any(axis=1))
            else:
                new = np.zeros((N, 6), dtype=bool)
                new[i, k] = True
                idx = np.array([i])
            if it == 1 and bulk and warm is not None:
                # warm start: the previous step's saturated legs still at (or beyond) the same bound by the free
                # solution join the first pass
                r1 = ca + cb
                tol = WARM_TIGHT * np.maximum(hi, -lo)
                cand = ((warm > 0) & (r1 >= hi - tol)) | ((warm < 0) & (r1 <= lo + tol))
                cand &= ~new
                if movable is not None:
                    cand &= movable[:, None]
                if cand.any():
                    warmed = True
                    upper = np.where(cand, warm > 0, upper)
                    new = new | cand
                    idx = np.flatnonzero(new.any(axis=1))
            cS = np.where(new, np.where(upper, hi, lo), cS)
            up = np.where(new, upper, up)
            S |= new
            joined |= new
            if S.all() if movable is None else S[movable].all():
                it += 1                     # every leg that moves is saturated: no room left (G = 0)
                break
            s_now = min(max(s_max, 0.0), 1.0)
            Mi, Si = M[idx], S[idx]
            MMt = Mi @ np.swapaxes(Mi, 1, 2)
            A = MMt * (Si[:, :, None] & Si[:, None, :])         # C_i C_i^T, the free rows padded with the
            pad = np.einsum("nii->ni", A).max(axis=1)           # largest saturated diagonal entry (keeps the
            A += _EYE6 * (pad[:, None] * ~Si)[:, :, None]        # extreme eigenvalues)
            ev, V = np.linalg.eigh(A)
            ok = ev[:, 0] > (min_ratio ** 2) * ev[:, -1]
            Y = MB[idx]
            Y[:, :, 3] -= cS[idx]
            Y *= Si[:, :, None]
            W = (V / ev[:, None, :]) @ (np.swapaxes(V, 1, 2) @ Y)
            E_new = B[idx] - np.swapaxes(Mi, 1, 2) @ W
            H_new = MB[idx] - MMt @ W
            if not ok.all():
                # near the fold: hold the whole segment on the twist it has now (along the minimum-norm motion at
                # s_now), scaled into its bounds, never inverting its nearly dependent rows
                held = ~ok
                h = idx[held]
                xi_now = E[h] @ (s_now * coef[:, 0] + coef[:, 1])
                rates = np.einsum("nij,nj->ni", Mi[held], xi_now)
                # the largest factor by which a leg exceeds its bound (rates / hi > 1 above, rates / lo > 1 below;
                # 0 / 0 of a still leg at a zero bound is NaN and ignored), and gamma = 1 / that
                over = np.fmax.reduce(np.fmax(rates / hi[h], rates / lo[h]), axis=1)
                gamma = (1.0 / np.fmax(over, 1.0))[:, None]
                E_new[held] = 0.0
                E_new[held, :, 3] = gamma * xi_now
                H_new[held] = 0.0
                H_new[held, :, 3] = gamma * rates
                S[h] = True
            Gr += np.einsum("nji,njk->ik", Lt[idx], E_new - E[idx])
            E[idx], H[idx] = E_new, H_new
    if best is None:                     # not even the free problem has room: hold still
        return Saturation(np.zeros((N, 6)), 0.0, False, S, E[:, :, :3], np.zeros((3, 3)), 0.0, it, (),
                          np.zeros((N, 6), dtype=np.int8), warmed)
    s_best, E_b, coef_b, S_b, G_inv_b, lam_b, critical, joined_b, up_b = best
    s_b = min(max(s_best, 0.0), 1.0)
    twists = E_b @ (s_b * coef_b[:, 0] + coef_b[:, 1])
    return Saturation(twists, s_b, False, S_b, E_b[:, :, :3], G_inv_b, lam_b, it, critical, _sides(joined_b, up_b),
                      warmed)


def _sides(joined, up):
    """(N, 6) int8: +1 / -1 for the legs that reached hi / lo and joined the saturated set, 0 for the others."""
    side = np.where(up, 1, -1).astype(np.int8)
    side[~joined] = 0
    return side


def project_correction(sat: Saturation, miss, dt):
    """A tip correction ``miss`` (m, over dt) as twists that leave the saturated legs still:
    P Lambda^T G^-1 miss / dt, (N, 6)."""
    return sat.PLt @ (sat.G_inv @ (np.asarray(miss, dtype=float) / dt))


def leg_rate_violation(rates, lo, hi, tol=0.0) -> Optional[tuple]:
    """(segment, leg) 0-based of the worst leg rate outside [lo - tol, hi + tol], or None."""
    over = np.maximum(rates - hi, lo - rates)
    j = int(np.argmax(over))
    return divmod(j, 6) if over.flat[j] > tol else None
