"""The forward kinematics warm start: the next poses of segments predicted from their last three
(:func:`extrapolate`), and the history that feeds it (:class:`PoseHistory`).

The simulator and every segment node warm-start their forward kinematics the same way, so that a segment
moving through the fold keeps going to the branch it was heading for (DESIGN.md section 2) and one Newton
iteration usually suffices.
"""
import math

import numpy as np

from octo_ros.kinematics.forward_single import _I9, _exp, exp_times, join_pose, mul3, split_pose, transpose3
from octo_ros.kinematics.legs import leg_geometry_pR
from octo_ros.kinematics.so3 import exp_so3, log_so3

__all__ = ["SMOOTH_RATIO", "extrapolate", "extrapolate_timed", "gap_ratio", "along_motion", "PoseHistory"]

#: largest change of the step, relative to the step, for which :func:`extrapolate` predicts with constant
#: acceleration (above it, constant velocity)
SMOOTH_RATIO = 0.25


def extrapolate(local_T_prev2, local_T_prev, local_T):
    """Prediction of the next local poses from the last three (the FK warm start).

    Forward kinematics converges to the pose whose basin holds the guess, so the guess decides the branch
    at the fold (DESIGN.md): it must follow the motion, never leap ahead of it.

    - Constant velocity: p + (p - p_prev), D R with the step rotation D = R R_prev^T.
    - Constant acceleration, where the motion is smooth: p + 2 (p - p_prev) - (p_prev - p_prev2), and
      D D_prev^T D R with D_prev = R_prev R_prev2^T. Along the ellipse at dt = 1 ms this guess is ~50x
      closer (median leg residual 3e-8 m against 1e-6 m), and one Newton iteration instead of two
      reaches 1e-12 m.

    A segment counts as smooth when the change of its step, |dp - dp_prev| + ||D - D_prev||_F / sqrt(2),
    is at most :data:`SMOOTH_RATIO` times the step, |dp| + ||D - I||_F / sqrt(2) (about the rotation angle).
    At a start from rest, a halt, a switch of the controller or a clamp the step jumps and the constant-
    acceleration guess would leap (twice the new step at a start from rest, enough to land on the other
    branch near the fold); there the constant-velocity guess is kept. Give the same pose twice
    (local_T_prev2 = local_T_prev) for the constant-velocity guess, three times for none.

    :param local_T_prev2: (N, 4, 4) poses two steps ago.  :param local_T_prev: (N, 4, 4) one step ago.
    :param local_T: (N, 4, 4) current poses.
    :return: (N, 4, 4) predicted poses.
    """
    if len(local_T) == 1:
        return _extrapolate_one(local_T_prev2[0], local_T_prev[0], local_T[0])[None]
    R, Rp, Rpp = local_T[:, :3, :3], local_T_prev[:, :3, :3], local_T_prev2[:, :3, :3]
    p, pp, ppp = local_T[:, :3, 3], local_T_prev[:, :3, 3], local_T_prev2[:, :3, 3]
    D = R @ np.swapaxes(Rp, 1, 2)
    D_prev = Rp @ np.swapaxes(Rpp, 1, 2)
    v, v_prev = p - pp, pp - ppp
    step = np.sqrt(np.einsum("ni,ni->n", v, v)) + np.sqrt(0.5 * np.einsum("nij,nij->n", D - _I3, D - _I3))
    dv, dD = v - v_prev, D - D_prev
    change = np.sqrt(np.einsum("ni,ni->n", dv, dv)) + np.sqrt(0.5 * np.einsum("nij,nij->n", dD, dD))
    smooth = change <= SMOOTH_RATIO * step
    D_next = np.where(smooth[:, None, None], D @ np.swapaxes(D_prev, 1, 2) @ D, D)
    X = D_next @ R
    # The product of rotations is off SO(3) by round-off only; one Newton step of the polar decomposition,
    # X (3 I - X^T X) / 2, maps it back to the nearest rotation to second order in that error (the SVD's
    # U V^T to the last bit, at a third of its cost).
    out = np.empty_like(local_T)
    out[:, :3, :3] = 1.5 * X - 0.5 * (X @ (np.swapaxes(X, 1, 2) @ X))
    out[:, :3, 3] = p + v + np.where(smooth[:, None], dv, 0.0)
    out[:, 3] = (0.0, 0.0, 0.0, 1.0)
    return out


def _extrapolate_one(T_prev2, T_prev, T):
    """:func:`extrapolate` of one segment on (4, 4) arrays (a segment node's own guess), in scalar arithmetic: on
    3 x 3 matrices numpy's per-call cost is nearly all of the time (twice this one's).

    :return: (4, 4) the predicted pose.
    """
    (p, R), (pp, Rp), (ppp, Rpp) = split_pose(T), split_pose(T_prev), split_pose(T_prev2)
    D = _mul_t(R, Rp)                                  # R R_prev^T
    D_prev = _mul_t(Rp, Rpp)
    v = (p[0] - pp[0], p[1] - pp[1], p[2] - pp[2])
    dv = (v[0] - (pp[0] - ppp[0]), v[1] - (pp[1] - ppp[1]), v[2] - (pp[2] - ppp[2]))
    E = sum((x - y) * (x - y) for x, y in zip(D, _I9))
    F = sum((x - y) * (x - y) for x, y in zip(D, D_prev))
    step = math.sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2]) + math.sqrt(0.5 * E)
    change = math.sqrt(dv[0] * dv[0] + dv[1] * dv[1] + dv[2] * dv[2]) + math.sqrt(0.5 * F)
    if change <= SMOOTH_RATIO * step:
        X = mul3(mul3(_mul_t(D, D_prev), D), R)
        p_next = [p[k] + v[k] + dv[k] for k in range(3)]
    else:
        X = mul3(D, R)
        p_next = [p[k] + v[k] for k in range(3)]
    # back onto SO(3): one Newton step of the polar decomposition, 1.5 X - 0.5 X X^T X (see :func:`extrapolate`)
    Y = mul3(X, mul3(transpose3(X), X))
    return join_pose(p_next, [1.5 * x - 0.5 * y for x, y in zip(X, Y)])


def _mul_t(A, B):
    """A B^T of two 3 x 3 matrices (9 floats each, row-major)."""
    return mul3(A, transpose3(B))


#: the longest gap, in gaps of the last two states, that :func:`extrapolate_timed` extrapolates over (the ticks a late
#: real-time callback skips); beyond it the guess is one step on, as for equal gaps
MAX_GAP_RATIO = 4.0


def gap_ratio(stamps, t_next):
    """r = (t_next - t) / (t - t_prev), the gap of the next state in gaps of the last two, where
    :func:`extrapolate_timed` extrapolates over it; None where it takes the predictor of equal steps
    (:func:`_extrapolate_one`): equal gaps, the first states (counted as unmoved), a gap of more than
    :data:`MAX_GAP_RATIO`.

    :param stamps: (t_prev2, t_prev, t) stamps of the last three states.  :param t_next: the next state's stamp.
    """
    t_prev2, t_prev, t = stamps
    g0, g1, g2 = t_next - t, t - t_prev, t_prev - t_prev2
    if g1 <= 0 or g0 <= 0 or (g0 == g1 and g2 in (g1, 0)) or g0 > MAX_GAP_RATIO * g1:
        return None
    return g0 / g1


def extrapolate_timed(T_prev2, T_prev, T, stamps, t_next):
    """The next pose of one segment from its last three, for states not equally spaced in time.

    A segment node's states come a tick apart in lock-step, but in real time the simulator publishes only the
    newest of the ticks a late callback steps, and a node that falls behind takes the newest state: the next
    state may be two or three ticks on. :func:`_extrapolate_one` would guess one step ahead there, where the
    segment moved three (on a real-time `reach` at 10 ms the solves after such gaps left Newton's fast path far
    more often than the others, and their slow solves fed the overrun). Where the gaps differ, the guess
    is the constant-velocity one over the new gap: p + r (p - p_prev), exp(r log D) R with D = R R_prev^T and
    r = (t_next - t) / (t - t_prev). Equal gaps (and the first states, counted as unmoved) give
    :func:`_extrapolate_one` exactly, so lock-step is unchanged. So does a gap longer than :data:`MAX_GAP_RATIO`
    times the last (a segment frozen or cut off for a while, whose last motion says nothing of the time since: 100
    steps of it at a 1 s freeze put the guess on another pose with the same legs, and the chain 77 mm off).

    :param T_prev2: (4, 4) pose two states ago.  :param T_prev: (4, 4) one state ago.  :param T: (4, 4) current.
    :param stamps: (t_prev2, t_prev, t) their stamps (any unit, e.g. ns).  :param t_next: the next state's stamp.
    :return: (4, 4) the predicted pose.
    """
    r = gap_ratio(stamps, t_next)
    if r is None:
        return _extrapolate_one(T_prev2, T_prev, T)
    (p, R), (pp, Rp) = split_pose(T), split_pose(T_prev)
    D = _mul_t(R, Rp)                                  # R R_prev^T
    w = _power_vector(D, r)
    if w is None:                                      # a turn near pi: through the batched so3 maps
        Dm = np.array(D).reshape(3, 3)
        Q = (exp_so3(r * log_so3(Dm)) @ np.array(R).reshape(3, 3)).ravel().tolist()
    else:
        Q = exp_times(w, R)
    return join_pose([p[k] + r * (p[k] - pp[k]) for k in range(3)], Q)


def _power_vector(D, r):
    """The rotation vector r log D of one rotation D (9 floats, row-major), in scalar arithmetic; None for a turn
    within 1e-4 of pi (where the axis from the skew part is ill-conditioned)."""
    x, y, z = D[7] - D[5], D[2] - D[6], D[3] - D[1]
    c = 0.5 * (D[0] + D[4] + D[8] - 1.0)
    s = 0.5 * math.sqrt(x * x + y * y + z * z)                # sin of the angle
    th = math.atan2(s, c)
    if th > math.pi - 1e-4:
        return None
    f = r * (0.5 + th * th / 12.0 if th < 1e-6 else th / (2.0 * s))
    return f * x, f * y, f * z


def _power(D, r):
    """D^r = exp(r log D) of one rotation D (3, 3), in scalar arithmetic (a segment node's guess, where the batched
    :func:`~octo_ros.kinematics.so3.log_so3` and :func:`~octo_ros.kinematics.so3.exp_so3` are mostly call overhead
    on one rotation); turns within 1e-4 of pi go through those."""
    w = _power_vector(np.asarray(D, dtype=float).ravel().tolist(), r)
    if w is None:
        return exp_so3(r * log_so3(D))
    return _exp(np.array(w))


_I3 = np.eye(3)

#: largest multiple of a step that :func:`along_motion` tries, and how many multiples in [0, ALONG_REACH]
ALONG_REACH = 8.0
ALONG_SAMPLES = 160


def along_motion(model, legs, local_T_prev2, local_T_prev, local_T):
    """A warm start across a singular configuration: each segment moved on along the direction of one of its
    last two steps, by the multiple of that step whose legs are nearest to the new ones.

    A very squat segment (N = 100 from the paper preset: 19-90 um tall, plates 0.1-0.15 m wide) is nearly a flat
    platform: its tilts change its legs only to second order (M_i has singular values ~1e-5 against ~1e3), and a
    step of a fair fraction of its height can cross a configuration where det M_i = 0. Its new legs are then the
    inverse kinematics of a pose on the far side (the controller's predicted pose, reachable by construction),
    while Newton or least squares from the last or the extrapolated pose stop at the edge between (the fold of
    the leg map, a residual of 1e-8 m), and so does continuation along the legs' chord. The segment moves on in
    the direction it was moving: when its speed jumps (a step scaled at the leg limits just before or after), the
    constant-acceleration guess is off by the jump, but the direction is the same to 1e-7 and the 1-D fit of
    how far finds the far pose to 1e-5 of its height. Both of the last two steps are tried (the last one may be a
    scaled, nearly zero step), multiples k in [0, :data:`ALONG_REACH`] on a grid of :data:`ALONG_SAMPLES`.

    :param model: the segments' :class:`~octo_ros.kinematics.ArmModel` (n segments).
    :param legs: (n, 6) the new leg lengths, m.
    :param local_T_prev2: (n, 4, 4) poses two steps ago.  :param local_T_prev: (n, 4, 4) one step ago.
    :param local_T: (n, 4, 4) current poses.
    :return: (n, 4, 4) the guesses: local_T moved by k (dp, log D) of the step that fits best (p + k dp,
        exp(k log D) R), whose legs are nearest to ``legs`` in the largest leg error.
    """
    n = len(local_T)
    p, R = local_T[:, :3, 3], local_T[:, :3, :3]
    # the last two steps as twists (dp, log D), D = R_next R^T: (n, 2, 6)
    steps = np.empty((n, 2, 6))
    steps[:, 0, :3] = p - local_T_prev[:, :3, 3]
    steps[:, 1, :3] = local_T_prev[:, :3, 3] - local_T_prev2[:, :3, 3]
    steps[:, 0, 3:] = log_so3(R @ np.swapaxes(local_T_prev[:, :3, :3], 1, 2))
    steps[:, 1, 3:] = log_so3(local_T_prev[:, :3, :3] @ np.swapaxes(local_T_prev2[:, :3, :3], 1, 2))
    k = np.linspace(0.0, ALONG_REACH, ALONG_SAMPLES + 1)
    xi = steps[:, :, None, :] * k[None, None, :, None]             # (n, 2, K, 6)
    m = xi.shape[1] * xi.shape[2]
    p_c = (p[:, None, :] + xi[..., :3].reshape(n, m, 3)).reshape(-1, 3)
    R_c = (exp_so3(xi[..., 3:].reshape(n, m, 3)) @ R[:, None]).reshape(-1, 3, 3)
    c = np.repeat(model.c, m)
    err = np.abs(leg_geometry_pR(p_c, R_c, c, model.alpha, model.A_hat, model.B_hat).l
                 - np.repeat(legs, m, axis=0)).max(axis=1).reshape(n, m)
    best = np.argmin(err, axis=1) + m * np.arange(n)
    out = np.empty((n, 4, 4))
    out[:, :3, :3] = R_c[best]
    out[:, :3, 3] = p_c[best]
    out[:, 3] = (0.0, 0.0, 0.0, 1.0)
    return out


class PoseHistory:
    """The last three poses of some segments, and the warm start they predict.

    :param local_T: (n, 4, 4) poses at the start, or None (empty: :meth:`guess` gives its default).
    """

    def __init__(self, local_T=None):
        self.reset(local_T)

    def reset(self, local_T=None):
        """Forget the motion: ``local_T`` (or nothing) three times, as if it had not moved before."""
        self.T = self.T_prev = self.T_prev2 = None
        if local_T is not None:
            self.push(local_T)

    def guess(self, default=None):
        """(n, 4, 4) the poses predicted for the next step (:func:`extrapolate`), or ``default`` when empty."""
        if self.T is None:
            return default
        return extrapolate(self.T_prev2, self.T_prev, self.T)

    def push(self, local_T):
        """The poses of a new step ((n, 4, 4)); the first one counts as the two before it too (no motion
        before it, as at t = 0)."""
        local_T = np.asarray(local_T, dtype=float)
        if self.T is None:
            self.T = self.T_prev = self.T_prev2 = local_T
        else:
            self.T_prev2, self.T_prev, self.T = self.T_prev, self.T, local_T
