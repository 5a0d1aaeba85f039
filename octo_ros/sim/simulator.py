"""The simulated arm: moves the legs (the true state) by commanded leg rates or through the position
actuators (:mod:`octo_ros.sim.actuator`), and recovers every pose by forward kinematics each step.

Forward kinematics is warm-started from the pose extrapolated from the last three steps (constant
acceleration, :mod:`octo_ros.sim.warm_start`), so a segment moving through the fold keeps going to the branch it
was heading for instead of snapping back to the nearest one, and one Newton iteration usually suffices.
"""
from typing import NamedTuple

import numpy as np

from octo_ros.kinematics.forward import UnreachableLegsError
from octo_ros.sim.actuator import PositionActuators, clamp_lengths
from octo_ros.sim.warm_start import SMOOTH_RATIO, PoseHistory, extrapolate  # noqa: F401 - part of this module's API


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

    @property
    def local_T(self):
        """(N, 4, 4) the current local poses i-1_T_i."""
        return self.history.T

    def reset(self, legs=None):
        """Back to t = 0 with the given (default home) legs."""
        arm = self.arm
        self.legs = arm.home_legs() if legs is None else arm.check_legs(legs).copy()
        self.history = PoseHistory(arm.forward_local(self.legs, guess=arm.home_local_T()))   # no motion before t = 0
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
            try:
                local_T = arm.forward_local(legs, guess=self.history.guess())
            except UnreachableLegsError:
                # a tiny segment turning about the fold within one step (N = 100 from the paper preset: segments
                # 19 um tall) can leave the constant-acceleration guess outside Newton's basin; its last pose is
                # the other guess the solve has
                local_T = arm.forward_local(legs, guess=self.local_T)
        else:
            local_T = arm.forward_local(legs, guess=guess)
        self.history.push(local_T)
        self.legs = legs
        self.G_T = arm.chain(local_T)
        self.k += 1
        self.t = self.k * self.dt
