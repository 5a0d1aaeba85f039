"""Redundancy resolution: from a desired tip velocity to the leg rates of all 6N legs.

Two resolutions, chosen by name:

- ``twist`` (default): the minimum-norm *segment twists* xi through the lever-arm matrix Lambda
  (3 x 6N, Lambda Lambda^T >= N I, so always well conditioned), then each segment's legs are commanded
  toward the exact inverse kinematics of its predicted pose, Qdot = (IK(pose (+) xi dt) - Q) / dt.
  To first order J_v Qdot = Lambda xi = v, so the paper's closed-loop analysis (Eqs. 18-25) holds, but
  no segment inverse Jacobian is inverted, so segments pass through the fold.
- ``leg_pinv``: the paper's Qdot = J_v^+ v (Eq. 17) on the legs, with the exact J_v (or the paper's
  frozen-radius one). Near the fold J_v has huge columns, the minimum-norm solution loves them and
  commands legs no pose can reach; the resolution then reports :class:`ResolutionError`.

Both scale the whole step down, keeping its direction, so that leg speeds and lengths stay inside
:class:`~octo_ros.control.limits.LegLimits`, and report the scale.

**Second order** (``twist``, ``second_order=True``, the default). Lambda xi = v holds for the velocities, but a
step of finite length dt moves the tip by the whole chain of moved poses, p_tip(pose (+) xi dt) = p_tip +
Lambda xi dt + O(dt^2) (a lower segment's rotation swings every segment above it along an arc). The
resolution predicts that tip exactly, from the predicted local poses and the base frame of Eq. 15
(:func:`predicted_tip`), and corrects the twists once by the minimum-norm solution of the residual,
xi += Lambda^+ (p_tip + v dt - p_tip(pose (+) xi dt)) / dt, with the same (Lambda Lambda^T)^-1. The tip then
lands on p_tip + v dt to O(dt^3) per step: the discrete loop is e_{k+1} = (1 - K dt) e_k + O(dt^3) and a
tracking error of O(dt^2) (it was O(dt): 0.14-0.30 mm at T = 1.5 s, README "Second-order tracking").
"""
from typing import NamedTuple, Optional

import numpy as np

from octo_ros.control.dls import damped_solve
from octo_ros.control.saturation import project_correction, rate_bounds, saturate_in_null_space
from octo_ros.kinematics.forward import UnreachableLegsError
from octo_ros.kinematics.jacobian import leg_space_blocks, lever_arms, stack_blocks
from octo_ros.kinematics.so3 import exp_so3

RESOLUTIONS = ("twist", "leg_pinv")
#: How the twist resolution meets the leg limits: redistribute (SNS, :mod:`octo_ros.control.saturation`) or scale.
LIMIT_MODES = ("saturate", "scale")


class ResolutionError(RuntimeError):
    """The resolution cannot produce a command: ``segment`` (1-based or None) and a one-line reason."""

    def __init__(self, reason, segment=None):
        self.reason = reason
        self.segment = segment
        super().__init__(reason)


class Resolution(NamedTuple):
    """A resolved command."""

    leg_rates: np.ndarray   #: (N, 6) commanded leg rates, m/s
    twists: np.ndarray      #: (N, 6) local segment twists (v, w) the command realises, m/s and rad/s
    damping: float          #: damped-least-squares lambda used
    condition: float        #: condition number of the resolved matrix
    scale: float            #: factor (0, 1] applied to respect leg limits (1: none)
    limited_by: str         #: "" or which limit scaled the step, e.g. "speed seg 3 leg 2"
    setpoints: Optional[np.ndarray] = None   #: (N, 6) leg set-points Q* for t + dt, m (legs + rates dt)
    poses: Optional[np.ndarray] = None       #: (N, 4, 4) local poses whose inverse kinematics is Q* (None if
                                             #: not known: leg_pinv without check_reachable)
    feasible: bool = True                    #: the whole task was realised within the limits (scale 1)
    saturated: int = 0                       #: legs held at a limit by the redistribution (SNS)
    side: Optional[np.ndarray] = None        #: (N, 6) int8 the SNS's saturated sides (+1 hi, -1 lo), the warm
                                             #: start of the next step (``warm``); None when nothing saturated or
                                             #: the step was infeasible


def apply_twists(local_T, twists, dt):
    """Local poses after moving each segment by its twist for dt: p + v dt, exp([w] dt) R.

    :param local_T: (N, 4, 4).  :param twists: (N, 6) linear-first.  :param dt: s.
    :return: (N, 4, 4) predicted local poses.
    """
    local_T = np.asarray(local_T, dtype=float)
    T = np.empty_like(local_T)
    np.matmul(exp_so3(twists[:, 3:] * dt), local_T[:, :3, :3], out=T[:, :3, :3])
    T[:, :3, 3] = local_T[:, :3, 3] + twists[:, :3] * dt
    T[:, 3] = (0.0, 0.0, 0.0, 1.0)
    return T


def chain_product(T):
    """The product T_1 T_2 ... T_N of a stack of transforms (a pairwise tree: 2N small products, log N passes).

    :param T: (N, 4, 4).  :return: (4, 4).
    """
    P = np.asarray(T, dtype=float)
    while len(P) > 1:
        head = P[0:len(P) - 1:2] @ P[1::2]
        P = np.concatenate([head, P[-1:]]) if len(P) % 2 else head
    return P[0]


def predicted_tip(G_T_0, local_T_next):
    """Tip position of the predicted poses, Eq. 8 from the base frame: (G_T_0 prod_i i-1_T_i)[:3, 3], m.

    :param G_T_0: (4, 4) base frame (as Eq. 15 recovers it).  :param local_T_next: (N, 4, 4) predicted poses.
    :return: (3,) tip position.
    """
    return (G_T_0 @ chain_product(local_T_next))[:3, 3]


def _limit_reason(limits, legs, legs_next, rates):
    """Empty string when a step respects the limits, else which limit it breaks first."""
    if limits is None:
        return ""
    speed = np.abs(rates)
    j = int(np.argmax(speed))
    if speed.flat[j] > limits.v_max * (1 + 1e-9):
        s, k = divmod(j, rates.shape[-1])
        return f"speed seg {s + 1} leg {k + 1}"
    lo, hi = limits.lo, limits.hi
    if not np.any((legs_next < lo) | (legs_next > hi)):
        return ""
    # a leg already outside may not move further out; one inside may not leave
    low = (legs_next < limits.lo) & (legs_next < legs)
    high = (legs_next > limits.hi) & (legs_next > legs)
    if np.any(low | high):
        s, k = np.argwhere(low | high)[0]
        return f"{'l_min' if low[s, k] else 'l_max'} seg {s + 1} leg {k + 1}"
    return ""


def _lock(A, locked, width):
    """A copy of the (3, width N) matrix A with the columns of the locked segments zeroed (A if none)."""
    if locked is None or not np.any(locked):
        return A
    keep = np.repeat(~np.asarray(locked, dtype=bool), width)
    return A * keep[None, :]


def resolve_twist(arm, local_T, G_T, legs, v_des, dt, limits=None, nullspace_gain=0.0, fold_gain=0.0,
                  fold_band=0.02, epsilon=1e-3, lambda_max=0.05, locked=None, second_order=False,
                  limit_mode="scale", warm=None):
    """The ``twist`` resolution (see module docstring).

    :param arm: :class:`~octo_ros.kinematics.ArmModel`.
    :param local_T: (N, 4, 4) measured local poses.  :param G_T: (N+1, 4, 4) global poses (Eq. 15).
    :param legs: (N, 6) current leg lengths, m.  :param v_des: (3,) desired tip velocity, m/s.
    :param dt: control period, s.
    :param limits: :class:`LegLimits` or None.
    :param nullspace_gain: gain (1/s) of the secondary task pushing legs back inside
        [l_min + margin, l_max - margin], projected into the null space of Lambda (0: off).
    :param fold_gain: gain (m/s) of the secondary task pushing segment heights away from the fold
        height h* when within ``fold_band`` (m) of it (0: off).
    :param epsilon: singular value where damping starts, m.  :param lambda_max: damping at 0, m.
    :param locked: (N,) bool, segments held still (their twists and leg rates are zero; the others share the
        tip task), or None.
    :param second_order: correct the twists once so that the predicted tip (the whole chain of predicted
        poses) moves by v_des dt to O(dt^3) (module docstring).
    :param limit_mode: "saturate": a step that would break a limit is redistributed over the other degrees of
        freedom (SNS, :func:`~octo_ros.control.saturation.saturate_in_null_space`) and the task scaled only
        when no combination fits; "scale": the whole step is scaled down at once.
    :param warm: (N, 6) int, the previous step's :attr:`Resolution.side` (SNS warm start,
        :func:`~octo_ros.control.saturation.saturate_in_null_space`), or None. With legs in it (the last step
        saturated) the step goes to the SNS at once: its first pass checks the free solution against the linear
        bounds, and the free solution's own second-order prediction and exact check are not made (a step that fits
        comes out as the free one, its second-order correction and exact check made once, after the SNS).
    :return: a :class:`Resolution`.
    """
    blocks = lever_arms(G_T)
    Lam = _lock(stack_blocks(blocks), locked, 6)
    sol = damped_solve(Lam, v_des, epsilon, lambda_max)
    xi = sol.x
    xi0 = None
    M = None
    if limits is not None and nullspace_gain > 0:
        q0 = limits.band_rates(legs, nullspace_gain)
        if np.any(q0):
            M = arm.segment_inverse_jacobian(local_T)
            xi0 = np.einsum("nki,nk->ni", M, q0)
    if fold_gain > 0:
        h = arm.heights(local_T)
        gap = h - arm.fold_height()
        w = np.clip(1.0 - np.abs(gap) / fold_band, 0.0, 1.0) * np.where(gap >= 0, 1.0, -1.0)
        if np.any(w):
            xi0 = np.zeros((arm.N, 6)) if xi0 is None else xi0
            xi0[:, :3] += fold_gain * w[:, None] * local_T[:, :3, 3] / h[:, None]
    constrained = limits is not None and limit_mode == "saturate"
    # legs saturated at the last step: straight to the SNS, whose first pass checks the free solution (linearised)
    direct = constrained and warm is not None and bool(np.any(warm))
    if xi0 is not None and locked is not None:
        xi0[np.asarray(locked, dtype=bool)] = 0.0
    if xi0 is not None and not direct:
        z = xi0.reshape(-1)
        xi = xi + (z - Lam.T @ (sol.AAt_inv @ (Lam @ z)))
    twists = xi.reshape(arm.N, 6)
    p_tip = G_T[-1, :3, 3]
    if second_order and not direct:
        miss = p_tip + v_des * dt - predicted_tip(G_T[0], apply_twists(local_T, twists, dt))
        twists = twists + (Lam.T @ (sol.AAt_inv @ (miss / dt))).reshape(arm.N, 6)
    scale = 1.0
    limited = ""
    feasible = True
    saturated = 0
    side = None
    damping = sol.damping
    if constrained:
        reason = "warm start"
        if not direct:
            pred = apply_twists(local_T, twists, dt)
            legs_next = arm.leg_lengths(pred)
            rates = (legs_next - legs) / dt
            reason = _limit_reason(limits, legs, legs_next, rates)
        if reason:
            M = arm.segment_inverse_jacobian(local_T) if M is None else M
            lo, hi = rate_bounds(limits, legs, dt)
            speed_bound = np.abs(hi) == limits.v_max * 0.99, np.abs(lo) == limits.v_max * 0.99
            lam_blocks = blocks
            if locked is not None and np.any(locked):
                lam_blocks = blocks * (~np.asarray(locked, dtype=bool))[:, None, None]
            for _ in range(3):
                sat = saturate_in_null_space(lam_blocks, M, v_des, lo, hi, xi0, locked, epsilon, lambda_max,
                                             warm=warm)
                twists = sat.twists
                if second_order:
                    miss = (p_tip + sat.task_scale * v_des * dt
                            - predicted_tip(G_T[0], apply_twists(local_T, twists, dt)))
                    twists = twists + project_correction(sat, miss, dt)
                # the bounds hold for M xi; the exact step (inverse kinematics of the predicted poses) differs by
                # O(dt^2): tighten the bounds of the legs it still pushes past a limit, and solve again
                pred = apply_twists(local_T, twists, dt)
                legs_next = arm.leg_lengths(pred)
                rates = exact = (legs_next - legs) / dt
                reason = _limit_reason(limits, legs, legs_next, exact)
                if not sat.feasible or not reason:
                    break
                lo_x, hi_x = rate_bounds(limits, legs, dt, shrink=1.0)
                with np.errstate(divide="ignore", invalid="ignore"):
                    hi = np.where(exact > hi_x, hi * np.clip(hi_x / exact, 0.0, 1.0) * 0.99, hi)
                    lo = np.where(exact < lo_x, lo * np.clip(lo_x / exact, 0.0, 1.0) * 0.99, lo)
            scale, feasible, saturated, damping = sat.task_scale, sat.feasible, int(sat.saturated.sum()), sat.damping
            # the warm start of the next step: the legs of a feasible solution (an infeasible step's best set is
            # partial, and its next step is most likely infeasible too: a warm start would only add a failed solve)
            side = sat.side if saturated and feasible else None
            if not feasible:
                i, k, upper = sat.critical
                kind = "speed" if speed_bound[0 if upper else 1][i, k] else ("l_max" if upper else "l_min")
                limited = f"{kind} seg {i + 1} leg {k + 1}"
    net = 1.0
    known = constrained     # pred, legs_next, rates, reason at net = 1
    for _ in range(12):
        if not known:
            pred = apply_twists(local_T, twists * net, dt)
            legs_next = arm.leg_lengths(pred)
            rates = (legs_next - legs) / dt
            reason = _limit_reason(limits, legs, legs_next, rates)
        known = False
        if not reason:
            break
        limited = limited or reason
        peak = np.max(np.abs(rates))
        net *= min(0.5, 0.98 * limits.v_max / peak) if reason.startswith("speed") and limit_mode == "scale" else (
            min(0.999, 0.999 * limits.v_max / peak) if reason.startswith("speed") else 0.5)
    else:
        twists = np.zeros_like(twists)
        rates = np.zeros_like(legs)
        net = 0.0
        pred, legs_next = local_T, legs
    scale *= net
    feasible = feasible and net == 1.0
    return Resolution(rates, twists * net, damping, sol.condition, scale, limited, legs_next, pred, feasible,
                      saturated, side)


def resolve_leg_pinv(arm, local_T, G_T, legs, v_des, dt, limits=None, frozen_radii=False, epsilon=1e-3,
                     lambda_max=0.05, check_reachable=True, locked=None):
    """The paper's ``leg_pinv`` resolution, Qdot = J_v^+ v with damped least squares.

    :param frozen_radii: use the paper's frozen-radius Eq. 11 for J_v instead of the exact one.
    :param check_reachable: verify by forward kinematics that the commanded legs are reachable after
        dt, and raise :class:`ResolutionError` naming the segment otherwise.
    :param locked: (N,) bool, segments held still (zero leg rates), or None.
    Other parameters as :func:`resolve_twist` (epsilon, lambda_max in m/m).
    :return: a :class:`Resolution`.
    :raises ResolutionError: the command would drive a segment's legs where no pose exists.
    """
    blocks = lever_arms(G_T)
    M = arm.segment_inverse_jacobian(local_T, frozen_radii)
    with np.errstate(all="raise"):
        try:
            Jb = leg_space_blocks(blocks, M)
        except (np.linalg.LinAlgError, FloatingPointError):
            seg = int(np.argmin(np.abs(np.linalg.det(M)))) + 1
            raise ResolutionError(f"segment {arm.index[seg - 1]} inverse Jacobian is singular (fold)",
                                  int(arm.index[seg - 1])) from None
    J = _lock(stack_blocks(Jb), locked, 6)
    sol = damped_solve(J, v_des, epsilon, lambda_max)
    rates = sol.x.reshape(arm.N, 6)
    if not np.all(np.isfinite(rates)):
        raise ResolutionError("leg-rate solution is not finite (singular J_v)")
    scale = 1.0
    limited = ""
    for _ in range(12):
        reason = _limit_reason(limits, legs, legs + rates * scale * dt, rates * scale)
        if not reason:
            break
        limited = reason
        peak = np.max(np.abs(rates * scale))
        scale *= min(0.5, 0.98 * limits.v_max / peak) if reason.startswith("speed") else 0.5
    rates = rates * scale
    setpoints = legs + rates * dt
    poses = None
    if check_reachable:
        try:
            poses = arm.forward_local(setpoints, guess=local_T)
        except UnreachableLegsError as exc:
            raise ResolutionError(
                f"commanded legs unreachable: {str(exc).split(': ', 1)[1]} (the leg_pinv law cannot pass "
                "the fold of the isovolumetric model; use the 'twist' resolution)", exc.segments[0]) from None
    twists = np.linalg.solve(M, rates[..., None])[..., 0]
    return Resolution(rates, twists, sol.damping, sol.condition, scale, limited, setpoints, poses, scale == 1.0)
