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

    def step_command(self, hold=None, extrapolate_guess=True, blocked="raise"):
        """Advance one step through the position actuators, then forward kinematics.

        :param hold: (N,) bool, segments to hold still this step (e.g. unreachable, lost), or None.
        :param extrapolate_guess: warm-start the forward kinematics from the extrapolated motion (default), or
            from the current poses (a retry after a jump: a held or caught-up segment is where it was).
        :param blocked: what legs with no pose do: "raise" (default: UnreachableLegsError, the state left
            unchanged; lock-step, where a run must equal the ROS-free one) or "shorten" (real time: the
            structure stops them, :meth:`_along_chord`; the report's ``blocked`` names those segments).
        :return: an :class:`~octo_ros.sim.actuator.ActuatorReport`.
        :raises UnreachableLegsError: with "raise", the legs have no pose; the state is left unchanged.
        """
        legs, rep = self.actuators.advance(self.t, self.legs, hold)
        guess = None if extrapolate_guess else self.local_T
        if blocked == "raise":
            self._move_to(legs, guess)
            return rep
        if blocked != "shorten":
            raise ValueError(f"blocked must be 'raise' or 'shorten', got {blocked!r}")
        guess = self.history.guess() if guess is None else guess
        try:
            local_T = self.arm.forward_local(legs, guess=guess, fallback=False)
        except UnreachableLegsError as exc:
            bad = np.zeros(self.arm.N, dtype=bool)
            bad[np.asarray(exc.segments) - 1] = True
            legs, T_bad, short = self._along_chord(self.legs, legs, bad)
            guess = guess.copy()
            guess[bad] = T_bad
            local_T = self.arm.forward_local(legs, guess=guess)
            rep = rep._replace(blocked=short)
        self._store(legs, local_T)
        return rep

    #: substeps of :meth:`_along_chord`
    CHORD_STEPS = 8

    def _along_chord(self, legs_from, legs_to, mask):
        """How far the legs of the segments in ``mask`` get from ``legs_from`` (a pose's) toward ``legs_to``
        (none, possibly) along the straight line between them: forward kinematics continued in
        :data:`CHORD_STEPS` substeps, each from the last pose found, so that it keeps the branch; a segment
        stops at its last substep with a pose (the structure stops its legs: at the fold the set of leg lengths
        with a pose has an edge). Substeps are quick Newton solves (10 iterations, no least squares), the last
        one (the goal itself) with the least-squares fallback, so a reachable goal near the fold is reached.

        :return: (legs (N, 6) with the rows of ``mask`` moved as far as they got, (n, 4, 4) their poses,
            (N,) bool segments stopped short of ``legs_to``).
        """
        idx = np.flatnonzero(mask)
        Q, G = legs_from[idx], legs_to[idx]
        T = self.local_T[idx].copy()
        frac = np.zeros(len(idx))
        active = np.ones(len(idx), dtype=bool)
        K = self.CHORD_STEPS
        for k in range(1, K + 1):
            f = k / K
            while np.any(active):
                a = np.flatnonzero(active)
                sub = self.arm.subset(idx[a])
                try:
                    T[a] = sub.forward_local(Q[a] + f * (G[a] - Q[a]), guess=T[a], max_iter=10,
                                             fallback=k == K)
                except UnreachableLegsError as exc:
                    active[np.searchsorted(idx + 1, exc.segments)] = False
                    continue
                frac[a] = f
                break
        legs = legs_to.copy()
        legs[idx] = Q + frac[:, None] * (G - Q)
        short = np.zeros(self.arm.N, dtype=bool)
        short[idx[frac < 1.0]] = True
        return legs, T, short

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
        self._store(legs, local_T)

    def _store(self, legs, local_T):
        """The new state: legs and their poses; the clock advances."""
        arm = self.arm
        self.history.push(local_T)
        self.legs = legs
        self.G_T = arm.chain(local_T)
        self.k += 1
        self.t = self.k * self.dt
