"""Position actuators: each leg follows its newest set-point, with the command's rates as feed-forward.

A command names, for every leg of a segment, the length it aims at and the time that length is for
(DESIGN.md section 7): a point (t*, L*, v) with the stamp t* (s), the set-point L* (N, 6) = IK of a pose,
so reachable, and the feed-forward rates v (N, 6) that reach L* at t* (v = (L* - Q) / dt in the twist
resolution). A command may carry several points (a short horizon t*_1 < t*_2 < ..., as a
trajectory_msgs/JointTrajectory does), so that a later point covers a lost command.

Semantics over one step [t, t + dt) (decided here; :func:`octo_ros.sim.run` and the delayed-loop model use
this model, the simulator node is meant to):

- **Point of the step.** The newest command of a segment replaces the older one (one stamped before the
  one held is ignored; the same command twice changes nothing) from the step it acts over on, t*_1 - dt: a
  command that comes before then waits while the one before it has a point for the step (a queued trajectory,
  as ros2_control's joint trajectory controller runs one stamped in the future from its stamp). Of the
  command's points, the step follows the first whose stamp is after t (on time: t* = t + dt; early: t* > t + dt,
  with nothing of the command before it left); if every stamp is at or before t (a late command) it follows
  the last point.
- **Toward the set-point, never past it** (``mode="servo"``, the default). The leg's target at t + dt is
  L* for a point on time or late, and L* - v (t* - t - dt) for an early one (where the feed-forward puts
  the leg on its way to L*), kept between the leg's length Q and L*. On time with the leg where the command
  expected it, that is Q + v dt: it is taken as it is when within :data:`SETPOINT_TOL` of L*, so lock-step
  is bit for bit the bare-rate integration. A leg that is behind (a lost or clamped step) catches up in one
  step: the arm is back on the set-points, which are reachable.
- **Feed-forward within max_command_age** (``mode="feedforward"``). While the age (t + dt) - t* of the
  point is at most ``max_command_age`` the leg moves by v dt, stopping at L* (and staying if v points away
  from L*); it catches up with L* only once the point is stale. A leg that is behind stays behind, and its
  six legs then mix lengths of two poses; measured in the delayed loop (README, ``scripts/rt_model.py``)
  that leaves the reachable set near the fold after lost commands, so it is not the default.
- **Stale.** Past ``max_command_age`` a segment is reported ``stale``; it goes to its set-point and holds it
  (a ros2_control position interface) in either mode: the feed-forward is never extrapolated past L*.
- **A late command runs late, within v_max.** A segment whose point of the step is out of one tick's reach at
  v_max (a command that came late asks for two ticks of motion in one) takes the latest earlier point of the
  command that is within it: a set-point, so a pose; the arm runs the command a tick late and stays reachable.
- **Within v_max, along the chord.** A segment whose step would still move a leg faster than v_max moves all six
  legs by the same fraction of their step (each leg on the straight line from Q to its target, the
  slowest-to-fastest ratio kept), so that its legs stay between two reachable leg sets instead of mixing
  them leg by leg.
- **No command ever:** the segment holds its legs (reported ``held``); so does a segment given in ``hold``.
- **Leg length limits** are obeyed as by :meth:`~octo_ros.sim.ArmSimulator.step`: a leg moving past l_min
  or l_max stops at the limit, a leg already beyond it stays where it is (:func:`clamp_lengths`).

Every leg therefore ends each step between where it was and a set-point that is the inverse kinematics
of a pose: late, early, repeated or lost commands never drive a leg past its set-point (bare rates applied
for the wrong interval drive near-fold segments to lengths no pose has, DESIGN.md section 7).
"""
from typing import NamedTuple

import numpy as np

#: m, round-off allowance: a feed-forward step Q + v dt within this of its set-point is taken as it is
SETPOINT_TOL = 1e-12

#: actuator modes (module docstring)
MODES = ("servo", "feedforward")


class ActuatorReport(NamedTuple):
    """What the actuators did over one step (the fields of :class:`~octo_ros.sim.StepReport` first)."""

    speed_clamped: np.ndarray   #: (N, 6) bool, legs whose step was slowed to v_max (with their segment)
    length_clamped: np.ndarray  #: (N, 6) bool, legs stopped at l_min / l_max
    held: np.ndarray            #: (N,) bool, segments held still (no command ever, or asked to hold)
    stale: np.ndarray           #: (N,) bool, segments whose point is older than max_command_age (going to
                                #: or holding their set-point)
    at_setpoint: np.ndarray     #: (N, 6) bool, legs whose feed-forward would have passed the set-point
    age: np.ndarray             #: (N,) age (t + dt) - t* of the point each segment followed, s (inf: none)
    blocked: np.ndarray         #: (N,) bool, segments whose legs the structure stopped short of their goal (no
                                #: pose beyond; :meth:`~octo_ros.sim.ArmSimulator.step_command` "shorten")


def clamp_lengths(legs, legs_next, limits):
    """:meth:`LegLimits.clamp_lengths <octo_ros.control.LegLimits.clamp_lengths>`, or nothing when ``limits`` is
    None (no limit).

    :param legs: (N, 6) current leg lengths, m.  :param legs_next: (N, 6) lengths the step would give, m.
    :param limits: :class:`~octo_ros.control.LegLimits` or None.
    :return: (legs (N, 6) m, clamped (N, 6) bool).
    """
    if limits is None:
        return legs_next, np.zeros(legs_next.shape, dtype=bool)
    return limits.clamp_lengths(legs, legs_next)


class PositionActuators:
    """The 6N leg actuators as position interfaces with feed-forward (see the module docstring).

    :param N: number of segments.
    :param dt: step, s.
    :param limits: :class:`~octo_ros.control.LegLimits` (v_max, l_min, l_max) or None (unlimited).
    :param max_command_age: s, age after which a segment's point is stale (default 2 dt).
    :param mode: "servo" | "feedforward" (module docstring).
    """

    def __init__(self, N, dt, limits=None, max_command_age=None, mode="servo"):
        if mode not in MODES:
            raise ValueError(f"actuator mode {mode!r} unknown; valid: {', '.join(MODES)}")
        self.mode = mode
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
        # the command each segment held before its newest (the same H): it runs until the newest acts
        self.prev_stamps, self.prev_setpoints, self.prev_rates = self.stamps.copy(), self.setpoints.copy(), \
            self.rates.copy()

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
            (self.stamps, self.setpoints, self.rates, self.prev_stamps, self.prev_setpoints, self.prev_rates) = (
                np.concatenate([a, np.repeat(a[-1:], H - Hs, axis=0)]) for a in (
                    self.stamps, self.setpoints, self.rates, self.prev_stamps, self.prev_setpoints, self.prev_rates))
        # the held command becomes the previous one where the new one acts later (a repeat leaves it be)
        newer = mask & (stamps[0] > self.stamps[0])
        self.prev_stamps[:, newer] = self.stamps[:, newer]
        self.prev_setpoints[:, newer] = self.setpoints[:, newer]
        self.prev_rates[:, newer] = self.rates[:, newer]
        self.stamps[:, mask] = stamps[:, None]
        self.setpoints[:, mask] = L[:, mask]
        self.rates[:, mask] = v[:, mask]
        self.commanded |= mask
        return mask

    def _latest_within_reach(self, setpoints, legs, goal, slow, h, reach):
        """For the segments in ``slow`` ((N,) bool) whose point ``h`` ((N,) int) of the command ``setpoints``
        ((H, N, 6), m) is out of one tick's ``reach`` (m): the latest earlier point of that command within it (its
        set-point as the goal), if any.

        :return: (goal (N, 6), (N,) bool the segments still out of reach).
        """
        H = setpoints.shape[0]
        within = np.max(np.abs(setpoints - legs), axis=2) <= reach * (1.0 + 1e-12)    # (H, N)
        within &= (np.arange(H)[:, None] < h) & slow                                # earlier points only
        found = within.any(axis=0)
        latest = H - 1 - np.argmax(within[::-1], axis=0)
        goal = np.where(found[:, None], setpoints[latest, np.arange(self.N)], goal)
        return goal, slow & ~found

    def advance(self, t, legs, hold=None):
        """The leg lengths at t + dt from the lengths at t (pure: the commands are kept).

        :param t: start of the step, s.  :param legs: (N, 6) leg lengths at t, m.
        :param hold: (N,) bool, segments to hold still this step, or None.
        :return: (legs at t + dt (N, 6) m, :class:`ActuatorReport`).
        """
        N, dt = self.N, self.dt
        legs = np.asarray(legs, dtype=float)
        eps = 1e-9 * dt
        stamps, setpoints, rates = self.stamps, self.setpoints, self.rates
        # a newest command that acts after this step (its first point is early) waits while the one before it
        # still has a point for the step: a queued trajectory, as ros2_control's joint trajectory controller
        # runs one stamped in the future from its stamp on (never commanded, or no command before: stamps -inf)
        waits = (stamps[0] > t + dt + eps) & np.any(self.prev_stamps > t + eps, axis=0)
        if waits.any():
            stamps = np.where(waits, self.prev_stamps, stamps)
            setpoints = np.where(waits[:, None], self.prev_setpoints, setpoints)
            rates = np.where(waits[:, None], self.prev_rates, rates)
        # the point of the step: first with t* > t, else the last
        after = stamps > t + eps                                        # (H, N)
        h = np.where(after.any(axis=0), after.argmax(axis=0), stamps.shape[0] - 1)
        cols = np.arange(N)
        t_star = stamps[h, cols]
        L = setpoints[h, cols]
        v = rates[h, cols]
        age = np.where(self.commanded, t + dt - t_star, np.inf)
        held = ~self.commanded.copy()
        if hold is not None:
            held |= np.asarray(hold, dtype=bool)
        stale = ~held & (age > self.max_command_age + eps)
        ff = legs + v * dt                                              # the feed-forward step
        ahead = L - legs
        passed = (ff - L) * np.sign(ahead) > SETPOINT_TOL             # would pass L*
        away = ((ff - legs) * ahead < 0) | (ahead == 0)                 # points away from L* (or at it)
        if self.mode == "servo":
            lead = np.where(self.commanded, t_star - t - dt, 0.0)      # how early the point is, s
            early = (lead > eps)[:, None]
            on_track = np.abs(ff - L) <= SETPOINT_TOL
            goal = np.where(early, L - v * lead[:, None], np.where(on_track, ff, L))
            goal = np.where(early & (away | passed), np.where(passed, L, legs), goal)
            goal = np.where(early & ((goal - legs) * ahead < 0), legs, goal)   # between Q and L*
        else:
            goal = np.where(passed, L, np.where(away, legs, ff))
        goal = np.where(stale[:, None], L, goal)
        goal = np.where(held[:, None], legs, goal)
        step = goal - legs
        speed = np.zeros((N, 6), dtype=bool)
        if self.limits is not None:
            reach = self.limits.v_max * dt
            peak = np.max(np.abs(step), axis=1)
            slow = peak > reach * (1.0 + 1e-12)
            late = slow & ~held & (h > 0)
            if np.any(late):
                # a late command asks a segment for more than a tick of motion: it takes the latest earlier point
                # of the command within v_max instead (a set-point, so a pose: the arm runs the command late and
                # stays reachable, where the chord to the later point leaves the reachable set near the fold)
                goal, still = self._latest_within_reach(setpoints, legs, goal, late, h, reach)
                slow &= ~late | still
                step = goal - legs
                peak = np.max(np.abs(step), axis=1)
            if np.any(slow):
                speed = slow[:, None] & (np.abs(step) > 0)
                goal = np.where(slow[:, None], legs + step * (reach / np.where(slow, peak, 1.0))[:, None], goal)
        nxt, length = clamp_lengths(legs, goal, self.limits)
        return nxt, ActuatorReport(speed, length, held, stale, passed & ~held[:, None], age, np.zeros(N, dtype=bool))
