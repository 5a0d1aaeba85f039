"""Forward kinematics of the segments: local poses from leg lengths, by Newton-Raphson.

Each segment's six leg lengths fix its pose i-1_T_i only locally (a Gough-Stewart platform has many
assembly modes, and the fold of the isovolumetric rule adds a squat and a tall branch), so the solve is
warm-started from a guess, the last pose in a simulation, and converges to the pose nearest to it.
Convergence is quadratic: about 4 iterations cold, 2-3 warm.

Legs that no pose can reach (shorter than the fold allows, say) raise :class:`UnreachableLegsError`
naming the segment, the legs and the shortfall, never a silent wrong pose or a NaN.
"""
import numpy as np

from octo_ros.kinematics.forward_single import solve_forward_single
from octo_ros.kinematics.legs import inverse_jacobian, leg_geometry_pR
from octo_ros.kinematics.so3 import exp_so3


class UnreachableLegsError(ValueError):
    """Leg lengths that no pose of their segment can produce.

    Attributes: ``segments`` (1-based indices), ``legs`` (n, 6) commanded lengths, m,
    ``closest`` (n, 6) lengths of the nearest reachable pose found, m, ``shortfall`` (n,) largest
    |commanded - closest| per segment, m.
    """

    def __init__(self, segments, legs, closest):
        self.segments = [int(s) for s in segments]
        self.legs = np.asarray(legs, dtype=float)
        self.closest = np.asarray(closest, dtype=float)
        self.shortfall = np.max(np.abs(self.legs - self.closest), axis=-1)
        self._message = None
        super().__init__()

    def __reduce__(self):
        return type(self), (self.segments, self.legs, self.closest)

    def __str__(self):
        # written when first shown: a real-time step that meets legs with no pose raises and catches this several
        # times a tick, and nobody reads most of them (formatting two arrays per segment each time added up)
        if self._message is None:
            self._message = self._text()
        return self._message

    def _text(self):
        """The one-line message: per segment (the first three), which legs are off, by how much, and the nearest
        reachable lengths."""
        parts = []
        for s, L, C, m in zip(self.segments[:3], self.legs, self.closest, self.shortfall):
            diff = L - C
            bad = [k + 1 for k in range(6) if abs(diff[k]) > 0.1 * m]
            kind = "short" if np.all(diff[np.array(bad) - 1] < 0) else (
                "long" if np.all(diff[np.array(bad) - 1] > 0) else "off")
            parts.append(
                f"segment {s}: legs {','.join(map(str, bad))} {'too ' + kind if kind != 'off' else 'inconsistent'}"
                f" by up to {1e3 * m:.3g} mm (commanded {np.array2string(L, precision=4, separator=' ')} m,"
                f" nearest reachable {np.array2string(C, precision=4, separator=' ')} m)")
        more = f" (+{len(self.segments) - 3} more segments)" if len(self.segments) > 3 else ""
        return "unreachable leg lengths: " + "; ".join(parts) + more


#: leg-length residual, m, at which Newton stops (``tol`` of :func:`solve_forward`); legs within it of a pose's
#: legs are solved by that pose: a segment whose legs did not move keeps its pose (the simulator's step, a segment
#: node's own solve), where a solve from the extrapolated motion can land on another pose with the same legs
LEG_TOL = 1e-12
#: line-search halvings of a quick test (:func:`solve_forward` ``max_halvings``): a step of 1/256 of Newton's
QUICK_HALVINGS = 8
#: Newton iterations of a quick solve (the real-time solves of the simulator and of a segment node)
QUICK_ITER = 10
#: the options of a quick solve (:meth:`~octo_ros.kinematics.ArmModel.forward_local`): a few Newton iterations, a
#: short line search, no least squares; it gives up on legs with no pose at a small fraction of the full solve's cost
QUICK_SOLVE = dict(fallback=False, max_iter=QUICK_ITER, max_halvings=QUICK_HALVINGS, slow_ratio=0.5)


def _step_limits(xi, h):
    """Scale Newton steps so that no segment moves more than half its height or turns over 0.5 rad."""
    # the common (warm) case: every component far inside both limits, nothing to scale
    if np.abs(xi).max() < min(0.25 * float(h.min()), 0.25):
        return xi
    v = np.sqrt(np.einsum("ni,ni->n", xi[:, :3], xi[:, :3]))
    w = np.sqrt(np.einsum("ni,ni->n", xi[:, 3:], xi[:, 3:]))
    scale = np.minimum(1.0, np.minimum(0.5 * h / np.maximum(v, 1e-300), 0.5 / np.maximum(w, 1e-300)))
    return xi * scale[:, None]


def _apply(p, R, xi):
    """Pose update of the twist convention: p + v, exp([w]) R."""
    return p + xi[:, :3], exp_so3(xi[:, 3:]) @ R


def solve_forward(legs, p, R, c, alpha, A_hat, B_hat, tol=LEG_TOL, max_iter=40, accept_tol=1e-9, index=None,
                  fallback=True, max_halvings=30, slow_ratio=None):
    """Newton-Raphson on the local poses of all segments at once.

    :param legs: (N, 6) leg lengths, m.
    :param p: (N, 3) initial local positions, m.  :param R: (N, 3, 3) initial rotations.
    :param c: (N,) volume constants, m^3.  :param alpha: r_b / r_a.
    :param A_hat: (6, 3), B_hat: (6, 3) unit-radius joint layout.
    :param tol: leg-length residual that ends Newton, m.
    :param max_iter: Newton iterations before the least-squares fallback.
    :param accept_tol: residual still accepted after the fallback (at the fold Newton is only linear), m.
    :param index: (N,) 1-based segment numbers for error messages (default 1..N).
    :param fallback: run the least-squares fallback on segments Newton leaves above ``tol`` (default); False:
        those raise at once (a quick test of legs that may have no pose; near the fold, where Newton is only
        linear, reachable legs may then be refused).
    :param max_halvings: halvings of the line search before a segment counts as stalled (no step along the
        Newton direction lowers its residual). Legs with no pose stall at every iteration, so a quick test
        passes fewer (:data:`QUICK_HALVINGS`): a stalled segment needs no step of 1e-9 of Newton's to say so.
    :param slow_ratio: from the third iteration on, a segment whose residual falls by less than this factor in an
        iteration counts as stalled too (None: never). Newton from a warm start converges quadratically; legs with
        no pose creep toward the edge of the leg map instead, and a quick test (:data:`QUICK_SOLVE`) need not follow
        them for all its iterations (near the fold, where Newton is only linear, reachable legs may be refused).
    :return: (p (N, 3), R (N, 3, 3), iterations).
    :raises UnreachableLegsError: when no pose reproduces some segment's legs to accept_tol.

    One segment (N = 1, a segment node's own solve) first tries the unbatched fast path
    :func:`.forward_single.solve_forward_single`, which takes the same Newton steps when no step needs
    shortening or scaling and hands over to the general iteration below otherwise.
    """
    if len(legs) == 1:
        fast = solve_forward_single(legs[0], p[0], R[0], c[0], alpha, A_hat, B_hat, tol=tol,
                                    max_iter=min(max_iter, 6))
        if fast is not None:
            return fast[0][None], fast[1][None], fast[2]
    geom = leg_geometry_pR(p, R, c, alpha, A_hat, B_hat)
    e = legs - geom.l
    err = np.max(np.abs(e), axis=1)
    stalled = np.zeros(len(legs), dtype=bool)
    it = 0
    while it < max_iter:
        active = (err > tol) & ~stalled
        if not np.any(active):
            break
        it += 1
        M = inverse_jacobian(geom)
        try:
            xi = np.linalg.solve(M, e[..., None])[..., 0]
        except np.linalg.LinAlgError:
            xi = np.einsum("nij,nj->ni", np.linalg.pinv(M), e)
        xi[~active] = 0.0
        xi = _step_limits(xi, geom.h)
        step = np.ones(len(legs))
        for _ in range(max_halvings):
            p_c, R_c = _apply(p, R, xi * step[:, None])
            g_c = leg_geometry_pR(p_c, R_c, c, alpha, A_hat, B_hat)
            e_c = legs - g_c.l
            err_c = np.max(np.abs(e_c), axis=1)
            worse = (err_c > err) & active
            if not np.any(worse):
                break
            step[worse] *= 0.5
        else:
            # no step improves these segments: keep their pose and leave them to the fallback
            stalled |= worse
            keep = worse
            p_c = np.where(keep[:, None], p, p_c)
            R_c = np.where(keep[:, None, None], R, R_c)
            g_c = _regeom(g_c, geom, keep)
            e_c = np.where(keep[:, None], e, e_c)
            err_c = np.where(keep, err, err_c)
        if slow_ratio is not None and it >= 3:
            stalled |= active & (err_c > tol) & (err_c > slow_ratio * err)
        p, R, geom, e, err = p_c, R_c, g_c, e_c, err_c
    bad = err > tol
    if np.any(bad) and not fallback:
        idx = np.arange(1, len(legs) + 1) if index is None else np.asarray(index)
        raise UnreachableLegsError(idx[bad], legs[bad], legs[bad] - e[bad])
    if np.any(bad):
        p, R, err = _least_squares(legs, p, R, c, alpha, A_hat, B_hat, bad, tol)
        still = err > accept_tol
        if np.any(still):
            idx = np.arange(1, len(legs) + 1) if index is None else np.asarray(index)
            closest = leg_geometry_pR(p[still], R[still], c[still], alpha, A_hat, B_hat).l
            raise UnreachableLegsError(idx[still], legs[still], closest)
    return p, R, it


def _regeom(g_new, g_old, keep_old):
    """A LegGeometry taking the rows of ``g_old`` where ``keep_old`` and of ``g_new`` elsewhere."""
    return type(g_old)(*[np.where(keep_old.reshape((-1,) + (1,) * (a.ndim - 1)), b, a)
                         for a, b in zip(g_new, g_old)])


def _least_squares(legs, p, R, c, alpha, A_hat, B_hat, mask, tol, max_iter=200):
    """Levenberg-Marquardt on the segments in ``mask``: the pose nearest to their legs.

    :return: (p, R, err) with the masked rows updated; err (N,) the final max |residual|, m.
    """
    p = p.copy()
    R = R.copy()
    idx = np.flatnonzero(mask)
    pm, Rm, cm, Lm = p[idx], R[idx], c[idx], legs[idx]
    g = leg_geometry_pR(pm, Rm, cm, alpha, A_hat, B_hat)
    e = Lm - g.l
    cost = np.einsum("nk,nk->n", e, e)
    mu = np.full(len(idx), 1e-6)
    for _ in range(max_iter):
        if np.all(np.max(np.abs(e), axis=1) <= tol):
            break
        M = inverse_jacobian(g)
        H = np.einsum("nki,nkj->nij", M, M)
        grad = np.einsum("nki,nk->ni", M, e)
        scale = np.trace(H, axis1=1, axis2=2) / 6.0 + 1e-300
        A = H + (mu * scale)[:, None, None] * np.eye(6)
        try:
            xi = np.linalg.solve(A, grad[..., None])[..., 0]
        except np.linalg.LinAlgError:
            xi = np.einsum("nij,nj->ni", np.linalg.pinv(A), grad)
        xi = _step_limits(xi, g.h)
        p_c, R_c = _apply(pm, Rm, xi)
        g_c = leg_geometry_pR(p_c, R_c, cm, alpha, A_hat, B_hat)
        e_c = Lm - g_c.l
        cost_c = np.einsum("nk,nk->n", e_c, e_c)
        better = cost_c < cost
        pm = np.where(better[:, None], p_c, pm)
        Rm = np.where(better[:, None, None], R_c, Rm)
        e = np.where(better[:, None], e_c, e)
        cost = np.where(better, cost_c, cost)
        g = _regeom(g_c, g, ~better)
        mu = np.where(better, mu * 0.3, mu * 10.0)
        if np.all(mu > 1e12):
            break
    p[idx], R[idx] = pm, Rm
    err = np.zeros(len(legs))
    err[idx] = np.max(np.abs(e), axis=1)
    return p, R, err
