"""The simulated arm: integrates commanded leg rates (the true state) and recovers every pose by
forward kinematics each step.

Forward kinematics is warm-started from the pose extrapolated from the last two steps
(p + (p - p_prev), R R_prev^T R), so a segment moving through the fold keeps going to the branch it was
heading for instead of snapping back to the nearest one.
"""
from typing import NamedTuple

import numpy as np

from ..kinematics.se3 import make_T


def extrapolate(local_T_prev, local_T):
    """Constant-velocity prediction of the next local poses (the FK warm start).

    :param local_T_prev: (N, 4, 4) poses one step ago.  :param local_T: (N, 4, 4) current poses.
    :return: (N, 4, 4) predicted poses.
    """
    R, Rp = local_T[:, :3, :3], local_T_prev[:, :3, :3]
    R_next = R @ np.swapaxes(Rp, 1, 2) @ R
    # re-orthonormalise (the product of rotations drifts off SO(3) only at round-off, but keep it exact)
    U, _, Vt = np.linalg.svd(R_next)
    return make_T(U @ Vt, 2.0 * local_T[:, :3, 3] - local_T_prev[:, :3, 3])


class StepReport(NamedTuple):
    """What the simulator did with a command."""

    speed_clamped: np.ndarray   #: (N, 6) bool, leg rates clamped to v_max
    length_clamped: np.ndarray  #: (N, 6) bool, legs stopped at l_min / l_max
    held: np.ndarray            #: (N,) bool, segments held still (no valid command)


class ArmSimulator:
    """The arm's true state, stepped with leg-rate commands.

    :param arm: :class:`~octo_ros.kinematics.ArmModel`.
    :param dt: time step, s.
    :param legs: (N, 6) initial leg lengths, m (default: home).
    :param limits: :class:`~octo_ros.control.LegLimits` the actuators obey (None: unlimited). The
        simulator never goes past them: it clamps and reports.
    """

    def __init__(self, arm, dt, legs=None, limits=None):
        if not np.isfinite(dt) or dt <= 0:
            raise ValueError(f"simulator dt must be a finite number > 0 s, got {dt!r}")
        self.arm = arm
        self.dt = float(dt)
        self.limits = limits
        self.reset(legs)

    def reset(self, legs=None):
        """Back to t = 0 with the given (default home) legs."""
        arm = self.arm
        self.legs = arm.home_legs() if legs is None else arm.check_legs(legs).copy()
        self.local_T = arm.forward_local(self.legs, guess=arm.home_local_T())
        self.local_T_prev = self.local_T.copy()
        self.G_T = arm.chain(self.local_T)
        self.k = 0
        self.t = 0.0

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
            lo, hi = self.limits.l_min, self.limits.l_max
            length = ((legs < lo) & (legs < self.legs)) | ((legs > hi) & (legs > self.legs))
            if np.any(length):
                # stop at the limit; a leg already beyond it (e.g. at home) stays where it is, never jumps
                legs = np.where(length & (legs < lo), np.maximum(np.minimum(lo, self.legs), legs), legs)
                legs = np.where(length & (legs > hi), np.minimum(np.maximum(hi, self.legs), legs), legs)
        guess = extrapolate(self.local_T_prev, self.local_T)
        local_T = arm.forward_local(legs, guess=guess)
        self.local_T_prev = self.local_T
        self.local_T = local_T
        self.legs = legs
        self.G_T = arm.chain(local_T)
        self.k += 1
        self.t = self.k * self.dt
        return StepReport(speed, length, held)
