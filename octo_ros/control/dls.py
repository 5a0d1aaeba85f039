"""Damped least squares for wide matrices: a pseudo-inverse that damps only near a singularity.

For A (3, n) the minimum-norm solution of A x = y is x = A^T (A A^T + lambda^2 I)^-1 y. The damping
switches on smoothly when the smallest singular value sigma_min falls below ``epsilon``
(Maciejewski-Klein / Nakamura): lambda^2 = (1 - (sigma_min / epsilon)^2) lambda_max^2, and is zero
otherwise, so away from singularities the solution is the exact Moore-Penrose one.
"""
import math
from typing import NamedTuple

import numpy as np


class DampedSolve(NamedTuple):
    """A damped minimum-norm solve of A x = y."""

    x: np.ndarray          #: (n,) solution
    damping: float         #: lambda used (0 away from singularities)
    condition: float       #: sigma_max / sigma_min of A (inf when rank deficient)
    sigma_min: float       #: smallest singular value of A
    AAt_inv: np.ndarray    #: (r, r) (A A^T + lambda^2 I)^-1, reused for null-space projections


def damping_for(sigma_min, epsilon, lambda_max):
    """Damping factor lambda for a smallest singular value (0 when sigma_min >= epsilon)."""
    if sigma_min >= epsilon or epsilon <= 0:
        return 0.0
    return float(lambda_max * np.sqrt(1.0 - (sigma_min / epsilon) ** 2))


def damped_solve(A, y, epsilon=1e-3, lambda_max=0.05, AAt=None):
    """Minimum-norm solution of A x = y with damping near singularities.

    :param A: (r, n) matrix, r <= n.
    :param y: (r,) right-hand side.
    :param epsilon: singular value below which damping starts, in the units of A.
    :param lambda_max: damping at sigma_min = 0, in the units of A.
    :param AAt: (r, r) A A^T if already computed (it is O(n) to form, so callers with block structure
        pass it in).
    :return: a :class:`DampedSolve`.
    """
    AAt = A @ A.T if AAt is None else AAt
    ev, V = np.linalg.eigh(AAt)
    ev_min = max(float(ev[0]), 0.0)
    sigma_min = math.sqrt(ev_min)
    cond = math.sqrt(float(ev[-1]) / ev_min) if ev_min > 0 else float("inf")
    lam = damping_for(sigma_min, epsilon, lambda_max)
    if ev_min + lam * lam > 1e-300:    # the smallest denominator: every entry of the inverse is finite
        inv = (V / (np.maximum(ev, 0.0) + lam * lam)) @ V.T
    else:
        with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
            inv = (V / (np.maximum(ev, 0.0) + lam * lam)) @ V.T
        if not np.all(np.isfinite(inv)):   # exactly singular and no damping configured
            inv = np.linalg.pinv(AAt)
    return DampedSolve(A.T @ (inv @ y), lam, cond, float(sigma_min), inv)
