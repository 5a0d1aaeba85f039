"""Tip controllers of Section III: the position regulator (Eq. 17), the switching tracker (Eq. 21) and
a time-parametrised tracker with velocity feed-forward.

Each control step takes the measured tip pose G_T_N (assumption 3) and the local poses i-1_T_i reported
by the segments (assumptions 1-2), rebuilds every global pose by Eq. 15, forms the desired tip velocity
and resolves it into leg rates (:mod:`octo_ros.control.resolution`):

- ``regulate``:  v = -K (p_tip - p_d)                          (Eq. 17, fixed p_d)
- ``switching``: v = -K (p_tip - p_d^(i)), i advancing when ||p_tip - p_d^(i)|| < gamma   (Eq. 21)
- ``tracking``:  first regulate to p_d(0) until within ``start_tolerance``, then
  v = (p_d(tau + dt) - p_d(tau)) / dt - K (p_tip - p_d(tau)) for tau in [0, T]. The feed-forward is the
  exact displacement of the reference over the coming step, pdot_d + (dt / 2) pddot_d + O(dt^2): the
  reference's velocity and acceleration together (the sampled derivative pdot_d alone would leave an O(dt) lag).

With ``second_order`` (default) the twist resolution then makes the tip move by exactly v dt to O(dt^3)
over the step (the predicted chain, :mod:`octo_ros.control.resolution`), so that the discrete tip error obeys
e_{k+1} = (1 - K dt) e_k + O(dt^3) in every mode: second order in dt while tracking.

A controller that cannot continue (unreachable legs, singular, diverging, non-finite input) returns a
``stopped`` output with zero rates, the reason, the segment and the step. No NaN leaves the controller.

Each output also carries the position command of DESIGN.md section 7: the leg set-points Q* for t + dt
(the inverse kinematics of the predicted poses pose (+) xi dt, so reachable), the twists xi and those poses;
the leg rates are the feed-forward (Q* - Q) / dt.
"""
from dataclasses import dataclass, field
from typing import NamedTuple, Optional

import numpy as np

from octo_ros.control.limits import LegLimits
from octo_ros.control.resolution import LIMIT_MODES, RESOLUTIONS, ResolutionError, resolve_leg_pinv, resolve_twist

MODES = ("switching", "tracking", "regulate")

#: s: a gap between two control steps longer than this pauses a timed reference (:meth:`ArmController.pause`)
PAUSE_GAP = 0.1
#: m: a tip that moved less than this between two steps stood still (held legs solved again: ~1e-13 m); a tracking
#: tip moves millimetres per step, and a noisy camera's more than this
HELD_TIP = 1e-9
#: the first steps of tracking, in ticks, at which a tip still at the start point (within ``start_tolerance``) while
#: the reference has left it starts tracking again (:meth:`ArmController._reference`)
START_WAIT = 3


@dataclass
class ControllerConfig:
    """Controller settings (paper values: K = 20, gamma = 0.05, m = 21).

    :ivar mode: "switching" | "tracking" | "regulate".
    :ivar resolution: "twist" | "leg_pinv".
    :ivar gain: K, 1/s.  :ivar gamma: switching radius, m.  :ivar waypoints: m, number of waypoints.
    :ivar duration: T of the tracking phase, s.  :ivar dt: control period, s.
    :ivar start_tolerance: tracking starts once the tip is this close to p_d(0), m.
    :ivar regulate_timeout: give up regulating to the start after this long, s.
    :ivar approach_speed: tracking mode: the largest tip speed of the approach to p_d(0) before the tracking phase,
        m/s (0: unlimited, Eq. 17 as it is). The approach is v = -K (p_tip - p_d(0)) with its length cut to this:
        from the paper home, reach and fetch start 4.5 and 7.1 m away, where K |E| asks 90-140 m/s of the tip (2.8
        m in one 20 ms tick), folds the lower segments flat and, in real time, left the graph's solves behind the
        arm; at 5 m/s they converge in real time as in lock-step. Within approach_speed / K (0.25 m) of p_d(0) the
        approach is Eq. 17 again, so the tracking phase starts as before (README "Real time" for what it changes in
        lock-step). Switching (Eq. 21) and regulate (Eq. 17) are not limited: their dwell times are Eq. 25's.
    :ivar limits: leg limits (None: unlimited).
    :ivar limit_mode: "saturate" (twist resolution: a step that would break a limit is redistributed over the
        other degrees of freedom, saturation in the null space, and the task scaled only when nothing fits) |
        "scale" (the whole step scaled down at once, keeping its direction).
    :ivar nullspace_gain: 1/s, secondary task keeping legs inside the limits (twist resolution).
    :ivar fold_gain: m/s, secondary task keeping segments off the fold (twist resolution; 0 = off).
    :ivar second_order: twist resolution: correct each step so that the whole chain of predicted poses moves the
        tip by v dt to O(dt^3) (:mod:`octo_ros.control.resolution`), making the tracking error O(dt^2).
    :ivar frozen_radii: leg_pinv with the paper's frozen-radius Jacobian.
    :ivar epsilon, lambda_max: damped least squares (see :mod:`octo_ros.control.dls`).
    :ivar error_limit: tip error beyond which the controller stops as diverging, m.
    :ivar error_bound: a run converges when it completes the trajectory with an rms tip error within this, m
        (to the curve when switching, to p_d(t) when tracking; :func:`octo_ros.sim.run.summarize`).
    :ivar target: fixed point of the ``regulate`` mode (default: the trajectory's end point), m.
    """

    mode: str = "switching"
    resolution: str = "twist"
    gain: float = 20.0
    gamma: float = 0.05
    waypoints: int = 21
    duration: float = 5.0
    dt: float = 1e-3
    start_tolerance: float = 1e-5
    regulate_timeout: float = 10.0
    approach_speed: float = 5.0
    limits: Optional[LegLimits] = field(default_factory=LegLimits)
    limit_mode: str = "saturate"
    nullspace_gain: float = 5.0
    fold_gain: float = 0.0
    second_order: bool = True
    frozen_radii: bool = False
    epsilon: float = 1e-3
    lambda_max: float = 0.05
    error_limit: float = 100.0
    error_bound: float = 0.05
    target: Optional[tuple] = None

    def __post_init__(self):
        if self.mode not in MODES:
            raise ValueError(f"controller mode {self.mode!r} unknown; valid: {', '.join(MODES)}")
        if self.limit_mode not in LIMIT_MODES:
            raise ValueError(f"limit mode {self.limit_mode!r} unknown; valid: {', '.join(LIMIT_MODES)}")
        if self.resolution not in RESOLUTIONS:
            raise ValueError(f"resolution {self.resolution!r} unknown; valid: {', '.join(RESOLUTIONS)}")
        for name in ("gain", "gamma", "duration", "dt", "start_tolerance", "regulate_timeout", "error_limit",
                     "error_bound"):
            v = getattr(self, name)
            if not isinstance(v, (int, float)) or not np.isfinite(v) or v <= 0:
                raise ValueError(f"controller {name} must be a finite number > 0, got {v!r}")
        a = self.approach_speed
        if isinstance(a, bool) or not isinstance(a, (int, float)) or not np.isfinite(a) or a < 0:
            raise ValueError(f"controller approach_speed must be a finite number >= 0 m/s (0: unlimited), got {a!r}")
        if isinstance(self.waypoints, bool) or int(self.waypoints) != self.waypoints or self.waypoints < 2:
            raise ValueError(f"controller waypoints must be a whole number >= 2, got {self.waypoints!r}")
        if self.gain * self.dt >= 1.0:
            raise ValueError(f"gain * dt = {self.gain * self.dt:g} must be < 1 for the discrete loop to be "
                             "stable; lower the gain or the time step")


class ControlOutput(NamedTuple):
    """One control step."""

    leg_rates: np.ndarray   #: (N, 6) commanded leg rates, m/s (zeros when stopped or done)
    target: np.ndarray      #: (3,) reference point this step (active waypoint or p_d(tau)), m
    tip_error: np.ndarray   #: (3,) p_tip - target, m
    status: str             #: "regulating" | "tracking" | "done" | "stopped"
    waypoint: int           #: active waypoint index (switching), 0-based; -1 otherwise
    condition: float        #: condition number of the resolved matrix
    damping: float          #: damped-least-squares lambda
    scale: float            #: step scale imposed by the leg limits (1: none)
    limited_by: str         #: which limit scaled the step ("" if none)
    reason: str             #: why the controller stopped ("" otherwise)
    segment: int            #: segment (1-based) named by the reason, 0 if none
    step: int               #: number of this control step, from 0
    leg_setpoints: Optional[np.ndarray] = None  #: (N, 6) set-points Q* for t + dt, m: the inverse kinematics of
                                                #: local_T_next (twist), legs + rates dt; the current legs when
                                                #: stopped or done; None if the input had no finite poses
    twists: Optional[np.ndarray] = None         #: (N, 6) local segment twists xi of the step (v, w), m/s, rad/s
    local_T_next: Optional[np.ndarray] = None   #: (N, 4, 4) predicted local poses at t + dt (pose (+) xi dt)
    feasible: bool = True                       #: the task was realised within the leg limits (no scaling)
    saturated: int = 0                          #: legs held at a limit while the others did the task (SNS)

    @property
    def done(self):
        return self.status == "done"

    @property
    def stopped(self):
        return self.status == "stopped"


class ArmController:
    """The paper's tip controller with a choice of reference mode and redundancy resolution.

    :param arm: :class:`~octo_ros.kinematics.ArmModel`.
    :param trajectory: :class:`~octo_ros.trajectories.Trajectory` (positions over s in [0, 1]).
    :param config: :class:`ControllerConfig`.
    """

    def __init__(self, arm, trajectory, config=None):
        self.arm = arm
        self.config = config or ControllerConfig()
        self.pause_gap = PAUSE_GAP   # s; inf: only pause() pauses (real time: the actuators move on meanwhile)
        self.set_trajectory(trajectory)

    def set_trajectory(self, trajectory):
        """Start over on a new reference (e.g. a nav_msgs/Path received at run time)."""
        self.trajectory = trajectory
        self.P = np.asarray(trajectory.waypoints(int(self.config.waypoints)), dtype=float)
        self.reset()

    def reset(self):
        """Forget progress: back to the first waypoint / the start of the trajectory."""
        self.k = 0
        self.waypoint = 0
        self.phase = "regulating" if self.config.mode == "tracking" else "tracking"
        self.t_track0 = None
        self.t_first = None
        self.t_switch = None
        self.dwell = []          # per waypoint: dict(index, t_reached, predicted_s, observed_s)
        self._pending_prediction = None
        self.finished = False
        self.stop_reason = ""
        self.t0 = None
        self.G_T = None          # (N+1, 4, 4) the poses Eq. 15 recovered in the last step (None if it stopped first)
        self.t_last = None       # reference time of the last step, s
        self._p_last = None      # (3,) the tip at that step, m
        self._paused = False
        self._warm = None        # (N, 6) int8 the last step's saturated legs and sides: the SNS warm start

    def pause(self):
        """The arm was held instead of stepped (the node answered a state with zero rates: tip_vision silent, a
        segment lost under ``hold``): the time-parametrised reference waits with it, so that the next step goes
        on from the tracking time of the last one instead of jumping ahead by the hold. So it does after any
        gap of more than ``pause_gap`` (:data:`PAUSE_GAP`) between two steps (lock-step: states nobody answered,
        the arm held by the simulator); a shorter gap keeps the reference on time; and so it does for a step whose
        tip is the last step's to :data:`HELD_TIP` (the arm stood: a tracking tip never does). In real time the node
        sets ``pause_gap`` to infinity: between late steps the actuators carry the arm along the command's set-points,
        and the reference keeps time with it. Switching and regulating are not timed and are unchanged."""
        self._paused = True

    def _wait_while_held(self, t, p_tip):
        """Move the tracking phase's start t_track0 on by the time the arm was held since the last step (see
        :meth:`pause`), so that the reference waited with it; while regulating to the start point, move the start
        of the regulation's timeout (``regulate_timeout``) on instead: a segment lost for longer than the timeout
        under ``on_segment_loss: hold`` (the arm held, nothing approaching) stopped the controller when it came
        back."""
        prev, p_prev = self.t_last, self._p_last
        paused, self._paused = self._paused, False
        self.t_last, self._p_last = t, p_tip.copy()
        if prev is None or self.finished or not (self.phase == "tracking" and self.t_track0 is not None
                                                 or self.phase == "regulating" and self.t0 is not None):
            return
        held = 0.0
        if float(np.abs(p_tip - p_prev).max()) < HELD_TIP:
            # the tip is where it was at the last step: the arm stood (the simulator holds segments without a
            # command: a controller started again answers states that went by while it started)
            held = t - prev
        else:
            gap = t - prev - self.config.dt
            if gap > 0 and (paused or gap > self.pause_gap):
                held = gap            # the arm was held (or nothing was stepped that long)
        if self.phase == "tracking":
            self.t_track0 += held
        else:
            self.t0 += held

    # ------------------------------------------------------------------ reference
    def _reference(self, t, p_tip):
        """Target point and desired tip velocity for this step; advances waypoints / phases."""
        cfg = self.config
        K = cfg.gain
        if cfg.mode == "regulate":
            p_d = self.P[-1] if cfg.target is None else np.asarray(cfg.target, dtype=float)
            if np.linalg.norm(p_tip - p_d) < cfg.start_tolerance:
                self.finished = True
            return p_d, -K * (p_tip - p_d)
        if cfg.mode == "switching":
            if self.t_switch is None:
                self.t_switch = t
                self._pending_prediction = self._predicted_dwell(p_tip, 0)
            # once done, the last waypoint stays reached: a step after done (a real-time node answers every state)
            # counted it again at each step its tip was within gamma (a run said 22-25 of 21 waypoints)
            while not self.finished and self.waypoint < len(self.P) and \
                    np.linalg.norm(p_tip - self.P[self.waypoint]) < cfg.gamma:
                i = self.waypoint
                self.dwell.append({"index": i, "t_reached": float(t), "predicted_s": self._pending_prediction,
                                   "observed_s": float(t - self.t_switch)})
                if self.t_first is None:
                    self.t_first = t
                self.waypoint += 1
                self.t_switch = t
                if self.waypoint == len(self.P):
                    self.finished = True
                    self.waypoint = len(self.P) - 1
                    break
                self._pending_prediction = self._predicted_dwell(p_tip, self.waypoint)
            p_d = self.P[self.waypoint]
            return p_d, -K * (p_tip - p_d)
        # tracking
        if self.phase == "regulating":
            p0 = self.trajectory.position(0.0)
            if self._at_start(p_tip):
                self.phase = "tracking"
                self.t_track0 = t
            else:
                if self.t0 is not None and t - self.t0 > cfg.regulate_timeout:
                    raise ResolutionError(f"tip did not reach the start point within {cfg.regulate_timeout:g} s "
                                          f"(still {np.linalg.norm(p_tip - p0):.3g} m away; start_tolerance = "
                                          f"{cfg.start_tolerance:g} m must exceed the tip measurement noise)")
                return p0, self._approach(-K * (p_tip - p0))
        tau = t - self.t_track0
        if 0.0 < tau <= START_WAIT * cfg.dt + 1e-12:
            if self._at_start(p_tip) and not self._at_start(self.trajectory.position(min(tau / cfg.duration, 1.0))):
                # the arm has not left the start point while the reference has: the first tracking command acted
                # late (real time: its tick ran on the regulation's last point, at rest), and the tip would be a tick
                # of the reference behind (35.5 mm on the ellipse at 20 ms). Tracking starts now instead.
                self.t_track0 = t
                tau = 0.0
        if tau >= cfg.duration - 1e-12:
            self.finished = True
        s = np.clip(np.array([tau, tau + cfg.dt]) / cfg.duration, 0.0, 1.0)
        p_d, p_next = self.trajectory.position(s)
        return p_d, (p_next - p_d) / cfg.dt - K * (p_tip - p_d)

    def starts_tracking(self, p_tip):
        """Whether a step with the tip at ``p_tip`` (3,), m, would start the tracking phase: still regulating to
        p_d(0) (a phase of the tracking mode only), and the tip within ``start_tolerance`` of it (the test of
        :meth:`_reference`)."""
        return self.phase == "regulating" and self._at_start(p_tip)

    def _at_start(self, p_tip):
        """Whether the tip (3,), m, is within ``start_tolerance`` of the tracking reference's start point p_d(0)."""
        return bool(np.linalg.norm(np.asarray(p_tip, dtype=float) - self.trajectory.position(0.0))
                    < self.config.start_tolerance)

    def reference_left(self, t):
        """Seconds of the timed tracking reference left after the reference time ``t`` (<= 0 once it has ended), or
        None where the reference is not timed (switching, regulating, the approach to the start)."""
        if self.config.mode != "tracking" or self.phase != "tracking" or self.t_track0 is None:
            return None
        return self.t_track0 + self.config.duration - t

    def _approach(self, v):
        """The approach velocity v (3,), m/s, with its length cut to ``approach_speed`` (direction kept)."""
        cap = self.config.approach_speed
        speed = float(np.linalg.norm(v))
        return v * (cap / speed) if 0.0 < cap < speed else v

    def _predicted_dwell(self, p_tip, i):
        """Eq. 25: T_i = -(1/K) log(gamma / ||E_ti||), s (0 when already inside the ball)."""
        e = float(np.linalg.norm(p_tip - self.P[i]))
        return float(-np.log(self.config.gamma / e) / self.config.gain) if e > self.config.gamma else 0.0

    # ------------------------------------------------------------------ step
    def step(self, t, G_T_tip, local_T, locked=None):
        """One control step.

        :param t: reference time of the step, s: the time of the measurement in lock-step, or the time t_a
            the command will act from when the poses are predicted for it
            (:class:`~octo_ros.control.latency.LatencyCompensator`).
        :param G_T_tip: (4, 4) measured (or predicted) tip pose in the world.
        :param local_T: (N, 4, 4) local poses reported by the segments (or predicted for t).
        :param locked: (N,) bool, segments held still (e.g. lost: their legs do not move, their rates are
            zero and the others share the tip task), or None.
        :return: a :class:`ControlOutput`.
        """
        arm = self.arm
        cfg = self.config
        k = self.k
        self.k += 1
        self.G_T = None
        if self.t0 is None:
            self.t0 = t
        zero = np.zeros((arm.N, 6))
        G_T_tip = np.asarray(G_T_tip, dtype=float)
        local_T = np.asarray(local_T, dtype=float)
        nan3 = np.zeros(3)
        hold = self._hold_values(local_T)
        if self.stop_reason:
            return ControlOutput(zero, nan3, nan3, "stopped", self.waypoint, 0.0, 0.0, 0.0, "", self.stop_reason,
                                 0, k, *hold)
        if G_T_tip.shape != (4, 4) or not np.all(np.isfinite(G_T_tip)):
            return self._stop("tip pose is not a finite 4x4 transform", 0, k, zero, hold=hold)
        if hold[0] is None:
            return self._stop(f"local poses must be finite with shape ({arm.N}, 4, 4)", 0, k, zero)
        p_tip = G_T_tip[:3, 3]
        self._wait_while_held(t, p_tip)
        try:
            target, v_des = self._reference(t, p_tip)
        except ResolutionError as exc:
            return self._stop(f"step {k}: {exc.reason}", exc.segment or 0, k, zero, hold=hold)
        err = p_tip - target
        mode_wp = self.waypoint if cfg.mode == "switching" else -1
        if self.finished:
            self.finished_output = ControlOutput(zero, target, err, "done", mode_wp, 0.0, 0.0, 1.0, "", "", 0, k,
                                                 *hold)
            return self.finished_output
        if np.linalg.norm(err) > cfg.error_limit:
            return self._stop(f"step {k}: tip error {np.linalg.norm(err):.3g} m exceeds error_limit "
                              f"{cfg.error_limit:g} m (diverging)", 0, k, zero, target, err, hold)
        G_T = self.G_T = arm.back_propagate(G_T_tip, local_T)
        legs = hold[0]
        try:
            if cfg.resolution == "twist":
                res = resolve_twist(arm, local_T, G_T, legs, v_des, cfg.dt, cfg.limits, cfg.nullspace_gain,
                                    cfg.fold_gain, epsilon=cfg.epsilon, lambda_max=cfg.lambda_max, locked=locked,
                                    second_order=cfg.second_order, limit_mode=cfg.limit_mode, warm=self._warm)
                self._warm = res.side
            else:
                res = resolve_leg_pinv(arm, local_T, G_T, legs, v_des, cfg.dt, cfg.limits, cfg.frozen_radii,
                                       epsilon=cfg.epsilon, lambda_max=cfg.lambda_max, locked=locked)
        except ResolutionError as exc:
            return self._stop(f"step {k}: {exc.reason}", exc.segment or 0, k, zero, target, err, hold)
        if not np.all(np.isfinite(res.leg_rates)):
            return self._stop(f"step {k}: leg-rate command is not finite", 0, k, zero, target, err, hold)
        status = self.phase if cfg.mode == "tracking" else "tracking"
        return ControlOutput(res.leg_rates, target, err, status, mode_wp, res.condition, res.damping, res.scale,
                             res.limited_by, "", 0, k, res.setpoints, res.twists, res.poses, res.feasible,
                             res.saturated)

    def _hold_values(self, local_T):
        """(leg_setpoints, twists, local_T_next) of a command that holds the arm at ``local_T``: its legs, zero
        twists, the same poses; (None, None, None) when ``local_T`` is not (N, 4, 4) finite."""
        N = self.arm.N
        if local_T.shape != (N, 4, 4) or not np.all(np.isfinite(local_T)):
            return None, None, None
        return self.arm.leg_lengths(local_T), np.zeros((N, 6)), local_T.copy()

    def _stop(self, reason, segment, k, zero, target=None, err=None, hold=(None, None, None)):
        self.stop_reason = reason
        z = np.zeros(3)
        return ControlOutput(zero, z if target is None else target, z if err is None else err, "stopped",
                             self.waypoint, 0.0, 0.0, 0.0, "", reason, int(segment), k, *hold)
