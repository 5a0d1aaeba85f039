"""The simulated arm: moves the legs (the true state) by commanded leg rates or through the position
actuators (:mod:`octo_ros.sim.actuator`), and recovers every pose by forward kinematics each step.

Forward kinematics is warm-started from the pose extrapolated from the last three steps (constant
acceleration, :func:`extrapolate`), so a segment moving through the fold keeps going to the branch it was
heading for instead of snapping back to the nearest one, and one Newton iteration usually suffices.
"""
import math
from typing import NamedTuple

import numpy as np

from octo_ros.sim.actuator import PositionActuators, clamp_lengths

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
    """:func:`extrapolate` of one segment on (4, 4) arrays (a segment node's own guess; half the numpy calls)."""
    R, Rp = T[:3, :3], T_prev[:3, :3]
    D = R @ Rp.T
    D_prev = Rp @ T_prev2[:3, :3].T
    p = T[:3, 3]
    v = p - T_prev[:3, 3]
    dv = v - (T_prev[:3, 3] - T_prev2[:3, 3])
    E, F = D - _I3, D - D_prev
    step = math.sqrt(float(v @ v)) + math.sqrt(0.5 * float(np.vdot(E, E)))
    change = math.sqrt(float(dv @ dv)) + math.sqrt(0.5 * float(np.vdot(F, F)))
    if change <= SMOOTH_RATIO * step:
        X, p_next = D @ D_prev.T @ D @ R, p + v + dv
    else:
        X, p_next = D @ R, p + v
    out = np.empty((4, 4))
    out[:3, :3] = 1.5 * X - 0.5 * (X @ (X.T @ X))
    out[:3, 3] = p_next
    out[3] = (0.0, 0.0, 0.0, 1.0)
    return out


_I3 = np.eye(3)


class StepReport(NamedTuple):
    """What the simulator did with a command."""

    speed_clamped: np.ndarray   #: (N, 6) bool, leg rates clamped to v_max
    length_clamped: np.ndarray  #: (N, 6) bool, legs stopped at l_min / l_max
    held: np.ndarray            #: (N,) bool, segments held still (no valid command)


class ArmSimulator:
    """The arm's true state, stepped with leg-rate commands (:meth:`step`) or with set-point commands
    through its position actuators (:meth:`command`, :meth:`step_command`).

    :param arm: :class:`~octo_ros.kinematics.ArmModel`.
    :param dt: time step, s.
    :param legs: (N, 6) initial leg lengths, m (default: home).
    :param limits: :class:`~octo_ros.control.LegLimits` the actuators obey (None: unlimited). The
        simulator never goes past them: it clamps and reports.
    :param max_command_age: s, how long the actuators follow a set-point's feed-forward after its stamp
        (default 2 dt; see :class:`~octo_ros.sim.actuator.PositionActuators`).
    :param actuator_mode: "servo" (default) | "feedforward", how the actuators follow a set-point.
    :ivar actuators: the :class:`~octo_ros.sim.actuator.PositionActuators` that :meth:`step_command` uses.
    """

    def __init__(self, arm, dt, legs=None, limits=None, max_command_age=None, actuator_mode="servo"):
        if not np.isfinite(dt) or dt <= 0:
            raise ValueError(f"simulator dt must be a finite number > 0 s, got {dt!r}")
        self.arm = arm
        self.dt = float(dt)
        self.limits = limits
        self.actuators = PositionActuators(arm.N, self.dt, limits, max_command_age, actuator_mode)
        self.reset(legs)

    def reset(self, legs=None):
        """Back to t = 0 with the given (default home) legs."""
        arm = self.arm
        self.legs = arm.home_legs() if legs is None else arm.check_legs(legs).copy()
        self.local_T = arm.forward_local(self.legs, guess=arm.home_local_T())
        self.local_T_prev = self.local_T.copy()     # no motion before t = 0
        self.local_T_prev2 = self.local_T.copy()
        self.G_T = arm.chain(self.local_T)
        self.k = 0
        self.t = 0.0
        self.actuators.clear()

    def step(self, leg_rates, hold=None):
        """Advance one step: legs += rates dt (clamped to the limits), then forward kinematics.

        :param leg_rates: (N, 6) commanded leg rates, m/s. Non-finite rows hold their segment.
        :param hold: (N,) bool, segments to hold still (e.g. no fresh command).
        :return: a :class:`StepReport`.
        :raises UnreachableLegsError: the commanded legs have no pose; the state is left unchanged.
        """
        arm = self.arm
        rates = np.array(leg_rates, dtype=float, copy=True)
        if rates.shape != (arm.N, 6):
            raise ValueError(f"leg_rates must have shape ({arm.N}, 6), got {rates.shape}")
        held = ~np.all(np.isfinite(rates), axis=1)
        if hold is not None:
            held |= np.asarray(hold, dtype=bool)
        rates[held] = 0.0
        speed = np.zeros_like(rates, dtype=bool)
        length = np.zeros_like(rates, dtype=bool)
        legs = self.legs + rates * self.dt
        if self.limits is not None:
            v = self.limits.v_max
            speed = np.abs(rates) > v
            if np.any(speed):
                legs = self.legs + np.clip(rates, -v, v) * self.dt
            legs, length = clamp_lengths(self.legs, legs, self.limits)
        self._move_to(legs)
        return StepReport(speed, length, held)

    def command(self, stamps, setpoints, rates, segments=None):
        """Give the actuators a set-point command (see :meth:`PositionActuators.command`).

        :param stamps: scalar or (H,) times the set-points are for, s.
        :param setpoints: (N, 6) or (H, N, 6) leg set-points L*, m.  :param rates: same shape, feed-forward, m/s.
        :param segments: (N,) bool or indices of the segments commanded (default all).
        :return: (N,) bool, segments whose command was taken.
        """
        return self.actuators.command(stamps, setpoints, rates, segments)

    def step_command(self, hold=None, extrapolate_guess=True):
        """Advance one step through the position actuators, then forward kinematics.

        :param hold: (N,) bool, segments to hold still this step (e.g. unreachable, lost), or None.
        :param extrapolate_guess: warm-start the forward kinematics from the extrapolated motion (default), or
            from the current poses (a retry after a jump: a held or caught-up segment is where it was).
        :return: an :class:`~octo_ros.sim.actuator.ActuatorReport`.
        :raises UnreachableLegsError: the legs have no pose; the state is left unchanged.
        """
        legs, rep = self.actuators.advance(self.t, self.legs, hold)
        self._move_to(legs, None if extrapolate_guess else self.local_T)
        return rep

    def _move_to(self, legs, guess=None):
        """Forward kinematics of the new legs (warm start ``guess``, default :func:`extrapolate`), then advance
        the clock."""
        arm = self.arm
        if guess is None:
            guess = extrapolate(self.local_T_prev2, self.local_T_prev, self.local_T)
        local_T = arm.forward_local(legs, guess=guess)
        self.local_T_prev2 = self.local_T_prev
        self.local_T_prev = self.local_T
        self.local_T = local_T
        self.legs = legs
        self.G_T = arm.chain(local_T)
        self.k += 1
        self.t = self.k * self.dt
