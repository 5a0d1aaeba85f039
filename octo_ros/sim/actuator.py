"""Position actuators: each leg follows its newest set-point with the command's feed-forward rate.

A command names, for every leg of a segment, the length it aims at and the time that length is for
(DESIGN.md section 7): a point (t*, L*, v) with the stamp t* (s), the set-point L* (N, 6) = IK of a pose,
so reachable, and the feed-forward rates v (N, 6) that reach L* at t* (v = (L* - Q) / dt in the twist
resolution). A command may carry several points (a short horizon t*_1 < t*_2 < ..., as a
trajectory_msgs/JointTrajectory does), so that a later point covers a lost command.

Semantics over one step [t, t + dt) (decided here; the simulator node and :func:`octo_ros.sim.run`
use the same model):

- **Point of the step.** The newest command of a segment replaces the older one (an older stamp than the
  one held is ignored, so a command applied twice changes nothing). Of its points, the step follows the
  first whose stamp is after t (on time: t* = t + dt; early: t* > t + dt); if every stamp is at or before t
  (a late command) it follows the last point.
- **Feed-forward, never past the set-point.** While the age a = (t + dt) - t* of that point is at most
  ``max_command_age``, each leg moves by its feed-forward displacement clip(v, -v_max, v_max) dt, clipped
  into the interval between its length Q and its set-point L*: it stops at L* (never passes it by more
  than the round-off :data:`SETPOINT_TOL`), and a leg whose feed-forward points away from L* stays where it
  is. On time and within v_max that is Q + v dt, which is L* to round-off: lock-step is bit for bit the
  bare-rate integration.
- **Stale: go to the set-point and hold it.** Past ``max_command_age`` the leg moves straight to L*
  within v_max, and once there holds it (a ros2_control position interface). The segment is reported
  ``stale``.
- **No command ever:** the segment holds its legs (reported ``held``); so does a segment given in ``hold``.
- **Leg length limits** are obeyed as by :meth:`~octo_ros.sim.ArmSimulator.step`: a leg moving past l_min
  or l_max stops at the limit, a leg already beyond it stays where it is (:func:`clamp_lengths`).

Every leg therefore ends each step between where it was and a set-point that is the inverse kinematics
of a pose: late, early, repeated or lost commands never drive a near-fold segment into leg lengths that
no pose has (bare rates applied for the wrong interval do, DESIGN.md section 7).
"""
from typing import NamedTuple

import numpy as np


#: m, round-off allowance: a feed-forward step that passes its set-point by at most this is taken as it is
SETPOINT_TOL = 1e-12


class ActuatorReport(NamedTuple):
    """What the actuators did over one step (the fields of :class:`~octo_ros.sim.StepReport` first)."""

    speed_clamped: np.ndarray   #: (N, 6) bool, feed-forward or catch-up rates clamped to v_max
    length_clamped: np.ndarray  #: (N, 6) bool, legs stopped at l_min / l_max
    held: np.ndarray            #: (N,) bool, segments held still (no command ever, or asked to hold)
    stale: np.ndarray           #: (N,) bool, segments whose point is older than max_command_age (going to
                                #: or holding their set-point)
    at_setpoint: np.ndarray     #: (N, 6) bool, legs stopped at their set-point this step
    age: np.ndarray             #: (N,) age (t + dt) - t* of the point each segment followed, s (inf: none)


def clamp_lengths(legs, legs_next, limits):
    """Stop legs at the length limits: a leg moving past l_min / l_max stops there, one already beyond stays.

    :param legs: (N, 6) current leg lengths, m.  :param legs_next: (N, 6) lengths the step would give, m.
    :param limits: :class:`~octo_ros.control.LegLimits` or None (no limit).
    :return: (legs (N, 6) m, clamped (N, 6) bool).
    """
    if limits is None:
        return legs_next, np.zeros(legs_next.shape, dtype=bool)
    lo, hi = limits.l_min, limits.l_max
    length = ((legs_next < lo) & (legs_next < legs)) | ((legs_next > hi) & (legs_next > legs))
    if np.any(length):
        # stop at the limit; a leg already beyond it (e.g. at home) stays where it is, never jumps
        legs_next = np.where(length & (legs_next < lo), np.maximum(np.minimum(lo, legs), legs_next), legs_next)
        legs_next = np.where(length & (legs_next > hi), np.minimum(np.maximum(hi, legs), legs_next), legs_next)
    return legs_next, length


class PositionActuators:
    """The 6N leg actuators as position interfaces with feed-forward (see the module docstring).

    :param N: number of segments.
    :param dt: step, s.
    :param limits: :class:`~octo_ros.control.LegLimits` (v_max, l_min, l_max) or None (unlimited).
    :param max_command_age: s, how long after its stamp a point's feed-forward is used (default 2 dt).
    """

    def __init__(self, N, dt, limits=None, max_command_age=None):
        if not np.isfinite(dt) or dt <= 0:
            raise ValueError(f"actuator dt must be a finite number > 0 s, got {dt!r}")
        self.N = int(N)
        self.dt = float(dt)
        self.limits = limits
        self.max_command_age = 2.0 * self.dt if max_command_age is None else float(max_command_age)
        if not self.max_command_age >= 0:
            raise ValueError(f"max_command_age must be >= 0 s, got {max_command_age!r}")
        self.clear()

    def clear(self):
        """Forget every command (every segment holds until commanded)."""
        self.stamps = np.full((1, self.N), -np.inf)        # (H, N) point stamps t*, s
        self.setpoints = np.full((1, self.N, 6), np.nan)   # (H, N, 6) L*, m
        self.rates = np.zeros((1, self.N, 6))              # (H, N, 6) v, m/s
        self.commanded = np.zeros(self.N, dtype=bool)      # (N,) segments with a command

    def command(self, stamps, setpoints, rates, segments=None):
        """Take a command: H points (t*_h, L*_h, v_h) for the given segments.

        A segment keeps its newest command: one whose first stamp is older than the first stamp it holds is
        ignored (a repeated or out-of-order message changes nothing).

        :param stamps: scalar or (H,) increasing stamps t*, s (the times the set-points are for).
        :param setpoints: (N, 6) or (H, N, 6) set-points L*, m (rows of segments not named are ignored).
        :param rates: (N, 6) or (H, N, 6) feed-forward rates v, m/s.
        :param segments: (N,) bool mask or indices (0-based) of the segments this command is for (default all).
        :return: (N,) bool, the segments whose command was taken.
        """
        stamps = np.atleast_1d(np.asarray(stamps, dtype=float))
        H = len(stamps)
        L = np.asarray(setpoints, dtype=float).reshape(H, self.N, 6)
        v = np.asarray(rates, dtype=float).reshape(H, self.N, 6)
        if H > 1 and not np.all(np.diff(stamps) > 0):
            raise ValueError(f"command stamps must increase, got {stamps}")
        mask = np.ones(self.N, dtype=bool)
        if segments is not None:
            seg = np.asarray(segments)
            mask = seg.astype(bool) if seg.dtype == bool else np.isin(np.arange(self.N), seg)
        # a row that is not finite cannot be followed: the segment keeps its old command
        mask &= np.all(np.isfinite(L), axis=(0, 2)) & np.all(np.isfinite(v), axis=(0, 2)) & np.isfinite(stamps[0])
        mask &= stamps[0] >= self.stamps[0]
        if not np.any(mask):
            return mask
        # one store of max(H, H_held) points: the shorter side repeats its last point, which changes nothing
        # (the step follows the first point after t, else the last)
        Hs = self.stamps.shape[0]
        if H < Hs:
            stamps, L, v = (np.concatenate([a, np.repeat(a[-1:], Hs - H, axis=0)]) for a in (stamps, L, v))
        elif H > Hs:
            self.stamps, self.setpoints, self.rates = (np.concatenate([a, np.repeat(a[-1:], H - Hs, axis=0)])
                                                       for a in (self.stamps, self.setpoints, self.rates))
        self.stamps[:, mask] = stamps[:, None]
        self.setpoints[:, mask] = L[:, mask]
        self.rates[:, mask] = v[:, mask]
        self.commanded |= mask
        return mask

    def advance(self, t, legs, hold=None):
        """The leg lengths at t + dt from the lengths at t (pure: the commands are kept).

        :param t: start of the step, s.  :param legs: (N, 6) leg lengths at t, m.
        :param hold: (N,) bool, segments to hold still this step, or None.
        :return: (legs at t + dt (N, 6) m, :class:`ActuatorReport`).
        """
        N, dt = self.N, self.dt
        legs = np.asarray(legs, dtype=float)
        eps = 1e-9 * dt
        # the point of the step: first with t* > t, else the last
        after = self.stamps > t + eps                                   # (H, N)
        h = np.where(after.any(axis=0), after.argmax(axis=0), self.stamps.shape[0] - 1)
        cols = np.arange(N)
        t_star = self.stamps[h, cols]
        L = self.setpoints[h, cols]
        v = self.rates[h, cols]
        age = np.where(self.commanded, t + dt - t_star, np.inf)
        held = ~self.commanded.copy()
        if hold is not None:
            held |= np.asarray(hold, dtype=bool)
        stale = ~held & (age > self.max_command_age + eps)
        u = np.where(stale[:, None], (L - legs) / dt, v)                # catch up when stale
        speed = np.zeros((N, 6), dtype=bool)
        if self.limits is not None:
            vmax = self.limits.v_max
            speed = np.abs(u) > vmax
            if np.any(speed):
                u = np.clip(u, -vmax, vmax)
        u[held] = 0.0
        speed[held] = False
        step = legs + u * dt
        # between Q and L*: a leg that would pass L* (by more than the round-off of (L* - Q) / dt * dt, so that
        # on time the step is exactly Q + v dt, lock-step bit for bit as with bare rates) stops at L*; one
        # whose feed-forward points away from L* (or that is at L*) stays
        ahead = L - legs
        passed = ~held[:, None] & ((step - L) * np.sign(ahead) > SETPOINT_TOL)
        away = ~held[:, None] & (((step - legs) * ahead < 0) | (ahead == 0))
        nxt = np.where(passed | (stale[:, None] & ~speed), L, np.where(away | held[:, None], legs, step))
        at_set = passed
        nxt, length = clamp_lengths(legs, nxt, self.limits)
        return nxt, ActuatorReport(speed, length, held, stale, at_set, age)
