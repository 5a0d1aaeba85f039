"""The ROS-free closed loop: controller and simulated arm, step by step, and the run's metrics.

Each step the controller sees the true tip pose and the local poses the segments would report (the
simulator's forward kinematics), exactly what the node graph delivers in lock-step mode, so a lock-step
run of the graph reproduces this loop. Its command (set-points for t + dt, leg rates as feed-forward) moves
the legs through the simulator's position actuators (:mod:`octo_ros.sim.actuator`); on time, that is
legs + rates dt to round-off.
"""
import math
import time
from dataclasses import dataclass, field

import numpy as np

from octo_ros import metrics
from octo_ros.kinematics.forward import UnreachableLegsError
from octo_ros.sim.simulator import ArmSimulator


@dataclass
class RunLog:
    """Per-step records of a run (K control steps)."""

    t: list = field(default_factory=list)          #: times, s
    tip: list = field(default_factory=list)        #: (3,) tip positions, m
    target: list = field(default_factory=list)     #: (3,) reference point of the step, m
    status: list = field(default_factory=list)     #: controller status per step
    waypoint: list = field(default_factory=list)   #: active waypoint per step
    snapshots: list = field(default_factory=list)  #: (t, G_T (N+1, 4, 4), radii (N+1,)) a few instants
    clamped: int = 0                               #: leg-steps clamped by the simulator's limits
    limited: int = 0                               #: control steps scaled by the controller's limits (infeasible)
    saturated: int = 0                             #: control steps with legs held at a limit (task done)
    feasible: list = field(default_factory=list)   #: per step: its command realised the task
    vol_drift: float = 0.0                         #: largest relative change of any segment volume so far
    fold_crossings: int = 0                        #: segment-steps that changed branch about the fold
    snapshot_every: float = 0.05                   #: simulated seconds between snapshots
    _vol0: object = None
    _branch: object = None
    _next_snap: float = 0.0

    def add_state(self, arm, t, tip, target, status, waypoint, local_T, G_T=None):
        """Record one control step: the tip and target, the controller's status and waypoint, and from the
        local poses the volume drift, the fold crossings and (every ``snapshot_every`` s, and at the end)
        a snapshot of the arm. The ROS-free loop, the node graph's collector and the bag replay all record
        through here, so their summaries agree by construction.

        :param t: s.  :param tip: (3,) m.  :param target: (3,) m.  :param local_T: (N, 4, 4).
        :param G_T: (N+1, 4, 4) global poses if already known (default: ``arm.chain(local_T)``).
        """
        self.t.append(t)
        self.tip.append(np.array(tip, dtype=float))
        self.target.append(np.array(target, dtype=float))
        self.status.append(status)
        self.waypoint.append(int(waypoint))
        if self._vol0 is None:
            self._vol0 = arm.volumes(local_T)
            self._branch = arm.branch(local_T)
        else:
            self.vol_drift = max(self.vol_drift, float(np.max(np.abs(arm.volumes(local_T) / self._vol0 - 1.0))))
            b = arm.branch(local_T)
            self.fold_crossings += int(np.count_nonzero(b != self._branch))
            self._branch = b
        if t >= self._next_snap - 1e-12 or status in ("done", "stopped"):
            G_T = arm.chain(local_T) if G_T is None else np.array(G_T, copy=True)
            self.snapshots.append((t, G_T, plate_radii(arm, local_T)))
            self._next_snap += self.snapshot_every


@dataclass
class RunResult:
    """Outcome of :func:`run`: arrays, the summary of DESIGN.md section 4, the controller's records."""

    t: np.ndarray
    tip: np.ndarray
    target: np.ndarray
    status: list
    waypoint: np.ndarray
    snapshots: list
    summary: dict
    dwell: list
    converged: bool
    stop_reason: str


def plate_radii(arm, local_T):
    """Radii of the N+1 plates for drawing: base plate of segment 1, then each end plate, m."""
    r_a = arm.radii(local_T)
    return np.concatenate([[r_a[0]], arm.alpha * r_a])


def run(arm, controller, sim=None, dt=None, time_limit=60.0, snapshot_every=0.05, progress=None,
        progress_every=0.25, info=None):
    """Run the closed loop until the trajectory is done, the controller stops, or ``time_limit``.

    :param arm: :class:`~octo_ros.kinematics.ArmModel`.
    :param controller: :class:`~octo_ros.control.ArmController`.
    :param sim: an :class:`ArmSimulator` (default: a new one at home with the controller's limits).
    :param dt: step, s (default: the controller's dt).
    :param time_limit: simulated seconds before giving up.
    :param snapshot_every: simulated seconds between stored arm snapshots (for the plots).
    :param progress: callable(sim_time_s, status_text) called about every ``progress_every`` s of sim time.
    :param info: dict of extra summary fields (trajectory, preset, ...).
    :return: a :class:`RunResult`.
    """
    dt = controller.config.dt if dt is None else dt
    sim = ArmSimulator(arm, dt, limits=controller.config.limits) if sim is None else sim
    log = RunLog(snapshot_every=snapshot_every)
    next_progress = 0.0
    stop_reason = ""
    stop_segment = 0
    out = None
    wall0 = time.perf_counter()
    while True:
        out = controller.step(sim.t, sim.G_T[-1], sim.local_T)
        log.add_state(arm, sim.t, sim.G_T[-1, :3, 3], out.target, out.status, out.waypoint, sim.local_T, sim.G_T)
        if progress is not None and sim.t >= next_progress - 1e-12:
            progress(sim.t, _progress_text(out))
            next_progress += progress_every
        if out.stopped:
            stop_reason, stop_segment = out.reason, out.segment
            break
        if out.done:
            break
        if sim.t >= time_limit - 1e-12:
            stop_reason = f"time limit {time_limit:g} s reached at step {out.step}"
            break
        if out.limited_by:
            log.limited += 1
        log.saturated += int(out.saturated > 0)
        log.feasible.append(bool(out.feasible))
        try:
            if out.leg_setpoints is None:
                rep = sim.step(out.leg_rates)
            else:
                sim.command(sim.t + sim.dt, out.leg_setpoints, out.leg_rates)
                rep = sim.step_command()
        except UnreachableLegsError as exc:
            stop_reason = f"step {out.step}: simulator: {exc}"
            stop_segment = exc.segments[0]
            break
        log.clamped += int(rep.speed_clamped.sum() + rep.length_clamped.sum())
    wall = time.perf_counter() - wall0
    res = RunResult(np.asarray(log.t), np.asarray(log.tip), np.asarray(log.target), log.status,
                    np.asarray(log.waypoint), log.snapshots, {}, list(controller.dwell),
                    bool(out is not None and out.done), stop_reason)
    res.summary = summarize(arm, controller, res, wall, log.vol_drift, log.fold_crossings, log, stop_segment, info,
                            dt=dt)
    return res


def _progress_text(out):
    e = float(np.linalg.norm(out.tip_error))
    wp = f" waypoint {out.waypoint + 1}" if out.waypoint >= 0 else ""
    return f"{out.status}{wp} |e| = {1e3 * e:.3f} mm"


def summarize(arm, controller, res, wall_time, vol_drift, fold_crossings, log=None, stop_segment=0, info=None,
              dt=None):
    """The metrics of DESIGN.md section 4 for a finished run, as a JSON-ready dict.

    ``dt_s`` is the simulation step ``dt`` (default: the controller's dt), never read off the recorded
    times: a real-time graph run records only the states the controller answered.

    - rmse_curve_m: rms distance from the tip to the reference curve (densely sampled), from the moment
      the first waypoint is reached (switching) or the tracking phase starts (tracking).
    - rmse_time_m: rms of ||p_tip(t) - p_d(t)|| over the tracking phase (tracking mode only).
    - max_error_m: largest of those distances (curve for switching, time for tracking).
    - paper_metric_m: mean over control steps of ||p_tip - p_d^(i)|| to the active waypoint / target.
    - infeasible_steps: control steps whose task did not fit within the leg limits, scaled and reported (the
      controller scales a step only then, so it equals limited_steps; steps whose legs were saturated while the
      others did the task are feasible); saturated_steps: those feasible steps with legs held at a limit (SNS;
      the graph's record reads both from the controller's reports, ``feasible`` and ``saturated``).
    - rmse_feasible_m / max_error_feasible_m: the rms / largest tip error (in time when tracking, to the curve
      otherwise) over the steps of the phase whose command was feasible: every step when none was infeasible,
      else from the log's per-step record ``feasible`` (None for a log without one).

    ``converged`` means the trajectory was completed (the controller reached ``done``) with the rms tip error
    above (rmse_time_m when tracking, rmse_curve_m when switching) within ``controller.error_bound``; a run that
    completed outside the bound is marked not converged here (``res.converged`` and ``res.stop_reason`` too),
    its stop reason saying by how much the bound was missed.
    """
    cfg = controller.config
    curve = controller.trajectory.dense()
    status = np.asarray(res.status)
    if cfg.mode == "switching":
        first = controller.dwell[0]["t_reached"] if controller.dwell else None
        phase = res.t >= first - 1e-12 if first is not None else np.zeros(len(res.t), bool)
    elif cfg.mode == "tracking":
        phase = (status == "tracking") | (status == "done")
    else:
        phase = np.ones(len(res.t), bool)
    tip = res.tip[phase]
    rmse_curve = metrics.rmse_curve(tip, curve) if len(tip) else None
    rmse_time = metrics.rmse_time(tip, res.target[phase]) if (cfg.mode == "tracking" and len(tip)) else None
    if cfg.mode == "tracking":
        max_err = metrics.max_error_time(tip, res.target[phase]) if len(tip) else None
    else:
        max_err = metrics.max_error(tip, curve) if len(tip) else None
    paper = metrics.paper_metric(res.tip, res.target) if len(res.t) else None
    steps = max(len(res.t) - 1, 0)
    L0 = arm.length0
    s = {
        **(info or {}),
        "segments": arm.N,
        "preset": arm.preset,
        "alpha": float(arm.alpha),
        "controller": cfg.mode,
        "resolution": cfg.resolution,
        "gain": cfg.gain,
        "gamma": cfg.gamma,
        "waypoints": int(cfg.waypoints),
        "duration_s": cfg.duration,
        "dt_s": float(cfg.dt if dt is None else dt),
        "converged": res.converged,
        "stop_reason": res.stop_reason,
        "stop_segment": int(stop_segment),
        "rmse_curve_m": rmse_curve,
        "rmse_time_m": rmse_time,
        "max_error_m": max_err,
        "paper_metric_m": paper,
        "rmse_curve_pct_L0": None if rmse_curve is None else 100.0 * rmse_curve / L0,
        "rmse_time_pct_L0": None if rmse_time is None else 100.0 * rmse_time / L0,
        "waypoints_reached": len(controller.dwell) if cfg.mode == "switching" else None,
        "steps": steps,
        "sim_time_s": float(res.t[-1]) if len(res.t) else 0.0,
        "wall_time_s": wall_time,
        "cycles_per_s": steps / wall_time if wall_time > 0 else None,
        "volume_drift_max": vol_drift,
        "fold_crossings": fold_crossings,
        "length0_m": L0,
        "clamped_leg_steps": log.clamped if log else 0,
        "limited_steps": log.limited if log else 0,
        "infeasible_steps": log.limited if log else 0,
        "saturated_steps": log.saturated if log else 0,
        "rmse_feasible_m": None,
        "max_error_feasible_m": None,
    }
    ok = None
    if log is not None and len(tip):
        if log.limited == 0:
            ok = np.ones(len(tip), dtype=bool)
        elif log.feasible:
            ok = np.zeros(len(res.t), dtype=bool)
            ok[:len(log.feasible)] = log.feasible
            ok = ok[phase]
    if ok is not None:
        if np.any(ok):
            if cfg.mode == "tracking":
                s["rmse_feasible_m"] = metrics.rmse_time(tip[ok], res.target[phase][ok])
                s["max_error_feasible_m"] = metrics.max_error_time(tip[ok], res.target[phase][ok])
            else:
                s["rmse_feasible_m"] = metrics.rmse_curve(tip[ok], curve)
                s["max_error_feasible_m"] = metrics.max_error(tip[ok], curve)
    bound = float(getattr(cfg, "error_bound", math.inf))
    s["error_bound_m"] = bound if math.isfinite(bound) else None
    err = {"tracking": rmse_time, "switching": rmse_curve}.get(cfg.mode)   # regulate: the end point is the task
    if res.converged and err is not None and err > bound:
        which = "rmse_time" if cfg.mode == "tracking" else "rmse_curve"
        res.converged = False
        res.stop_reason = (f"trajectory completed, but the rms tip error ({which}) {1e3 * err:.4g} mm misses the error "
                           f"bound of {1e3 * bound:.4g} mm (controller.error_bound) by {1e3 * (err - bound):.4g} mm")
        s["converged"], s["stop_reason"] = False, res.stop_reason
    if cfg.mode == "switching":
        s["dwell"] = controller.dwell
    return s
