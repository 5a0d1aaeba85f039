"""The run record of a graph run, rebuilt from the messages an observer hears (live or from a bag).

:class:`RunRebuilder` is the one implementation of the rules; the launcher's collector node
(:func:`octo_ros.launch.graph.make_collector`) feeds it what it receives, :func:`octo_ros.recording.replay`
what a bag holds, so a replayed run equals the live one by construction.

It takes the serialized messages (CDR bytes, as a raw subscription and a bag give them) of:

- ``simulator/tip_pose`` (PoseStamped): the ground-truth tip of state k (stamp k dt, integer ns);
- ``segment_NN/chain`` of the distal segment (PoseArray): the N local poses of state k;
- ``controller/target`` (PoseStamped): the target of the step answering state k;
- ``/diagnostics``: the controller's report of that step (status, waypoint, step, dwell, limits, whether the
  step was feasible and how many legs it saturated, stop reason) and, in lock-step, the simulator's (clamped
  legs, the stop of an unreachable leg), plus the segments' neighbour reports (kept for the stall message);
- ``controller/path`` (nav_msgs/Path): a new reference given at run time.

A step is recorded once its tip, chain, target and controller report are in (and, in lock-step, the
simulator's report), in stamp order; in real time a state the controller never answered is skipped. Volume
drift, fold crossings and snapshots come from the chain (:class:`octo_ros.sim.RunLog`), and
:func:`octo_ros.sim.summarize` gives the section-4 metrics. A segment bridged by its neighbour travels as
an all-NaN pose: its last pose is kept.
"""
from __future__ import annotations

from types import SimpleNamespace
from typing import Callable, Optional

import numpy as np
from nav_msgs.msg import Path as PathMsg
from rclpy.serialization import deserialize_message

from octo_ros.kinematics.quaternion import pq_to_matrices
from octo_ros.ros.diagnostics import level_name
from octo_ros.ros.names import step_seconds
from octo_ros.ros.path import reference_from_path
from octo_ros.ros.report import ControllerReport
from octo_ros.ros.wire import (
    chain_header,
    decode_diagnostic_array,
    decode_pose_array,
    decode_pose_stamped,
)
from octo_ros.sim.run import RunLog, RunResult, summarize

__all__ = ["RunRebuilder"]


def _number(text: str):
    """A diagnostics value string back as an int, a float, None ("None", "nan") or the string itself."""
    for kind in (int, float):
        try:
            value = kind(text)
        except (TypeError, ValueError):
            continue
        return None if isinstance(value, float) and value != value else value
    return None if text == "None" else text


class RunRebuilder:
    """The run record of a graph run from its serialized messages (ROS-free: bytes in, RunResult out).

    Feed messages in the order they were received with :meth:`feed` (or the ``on_*`` methods), then
    :meth:`result`.

    :param settings: RunSettings of the run (arm, trajectory, controller_config, dt, time_limit, info).
    :param namespace: the run's namespace (``/octo``).
    :param realtime: the run was in real-time mode (steps may be missing; no simulator report needed).
    :param progress: callable(sim_time_s, text) called every 0.25 s of recorded sim time, or None.
    """

    def __init__(self, settings, namespace: str = "/octo", realtime: bool = False,
                 progress: Optional[Callable[[float, str], None]] = None) -> None:
        self.settings = settings
        self.arm = settings.arm
        self.N = settings.arm.N
        self.cfg = settings.controller_config
        self.trajectory = settings.trajectory
        self.dt = float(settings.dt)
        self.time_limit = float(settings.time_limit)
        self.info = dict(settings.info)
        self.realtime = bool(realtime)
        self.progress = progress
        ns = "/" + namespace.strip("/")
        base = "" if ns == "/" else ns
        self.topics = {
            f"{base}/simulator/tip_pose": self.on_tip,
            f"{base}/segment_{self.N:02d}/chain": self.on_chain,
            f"{base}/controller/target": self.on_target,
            "/diagnostics": self.on_diag,
            f"{base}/controller/path": self.on_path,
        }
        self.pending: dict = {}           # stamp ns -> {"tip", "chain", "target", "ctrl", "sim"}
        self.unrecorded = 0               # lock-step: states passed over, some part of them never published
        self.sim_fail: dict = {}          # stamp ns -> (reason, segment)
        self.sim_clamped: dict = {}       # stamp ns -> cumulative clamped leg-steps
        self.sim_realtime: dict = {}      # the simulator's newest real-time figures (rt_* of its report)
        self.sim_realtime_ns = -1
        self.latency_p50 = None           # the controller's measured command latency, ticks (its reports)
        self.delayed_steps = 0            # control steps whose command acts a tick or more after their state
        self.other_pose = (0, 0)          # the controller's reports_corrected, followed_other_pose so far
        self._delay_ns = -1               # the newest state counted in delayed_steps
        self.neighbour_reports: dict = {}  # segment name -> last (level, message)
        self.log = RunLog()
        self.last_pq = None               # the chain last recorded (for the gaps of a bridged segment)
        self.dwell: list = []
        self._dwell_seen: set = set()     # (index, t_reached) of the waypoints in dwell
        self.last_ns = -1
        self.newest_tip_ns = -1           # the simulator's newest state (its tip pose), recorded or not
        self.last_step = None
        self.next_progress = 0.0
        self.stop_reason = ""
        self.stop_segment = 0
        self.converged = False
        self.finished = False
        self.wall0: Optional[int] = None  # receive time (ns, any clock) of the first recorded step
        self.wall1: Optional[int] = None  # ... and of the last
        self._now: Optional[int] = None

    # ------------------------------------------------------------------ inputs

    def feed(self, topic: str, data: bytes, receive_ns: Optional[int] = None) -> None:
        """One serialized message; topics the record does not use are ignored.

        :param receive_ns: when it was received, ns (any one clock; for the wall time of the run).
        """
        handler = self.topics.get(topic)
        if handler is not None and not self.finished:
            self._now = receive_ns
            handler(data)

    def _entry(self, ns: int) -> dict:
        return self.pending.setdefault(ns, {})

    def _on_point(self, key: str, data: bytes) -> None:
        """A PoseStamped whose position is the step's ``key`` ("tip" or "target")."""
        ns, _, pq = decode_pose_stamped(data)
        if key == "tip" and ns > self.newest_tip_ns:
            self.newest_tip_ns = ns
        if ns > self.last_ns:
            self._entry(ns)[key] = np.array(pq[:3])
            self._advance()

    def on_tip(self, data: bytes) -> None:
        self._on_point("tip", data)

    def on_chain(self, data: bytes) -> None:
        ns, count = chain_header(data)
        if ns > self.last_ns and count == self.N:
            self._entry(ns)["chain"] = data
            self._advance()

    def on_target(self, data: bytes) -> None:
        self._on_point("target", data)

    def on_diag(self, data: bytes) -> None:
        ns, statuses = decode_diagnostic_array(data)
        for st in statuses:
            if st.name == "controller":
                rep = ControllerReport.parse(dict(st.values))
                if not self.finished:
                    self._add_dwell(rep.dwell_new)
                if ns > self.last_ns:
                    self._entry(ns)["ctrl"] = rep
                    if rep.latency_ticks >= 0:
                        self.latency_p50 = rep.latency_ticks
                    if ns > self._delay_ns:       # once per state (a report sent again is not a step)
                        self._delay_ns = ns
                        self.delayed_steps += int(rep.delay_ticks > 0)
                        self.other_pose = (rep.reports_corrected, rep.followed_other_pose)   # counts so far
            elif st.name == "simulator":
                v = dict(st.values)
                if "clamped_leg_steps" in v:
                    self.sim_clamped[ns] = int(v["clamped_leg_steps"])
                if "rt_ticks" in v and ns >= self.sim_realtime_ns:
                    self.sim_realtime_ns = ns
                    self.sim_realtime = {k[3:]: _number(x) for k, x in v.items() if k.startswith("rt_")}
                if level_name(st.level) == "ERROR":
                    self.sim_fail[ns] = (st.message, int(v.get("stop_segment", 0)))
                elif ns > self.last_ns:
                    self._entry(ns)["sim"] = True
            elif st.name.startswith("segment_"):
                self.neighbour_reports[st.name] = (level_name(st.level), st.message)
        self._advance()

    def on_path(self, data: bytes) -> None:
        """A new reference: the record's curve from then on, if the controller takes it (the same checks,
        :func:`~octo_ros.ros.path.reference_from_path`, reach within the leg limits included)."""
        lim = self.cfg.limits
        try:
            self.trajectory = reference_from_path(deserialize_message(data, PathMsg), self.arm,
                                                  lim.l_max if lim is not None else float("inf"))
        except Exception:  # noqa: BLE001 - a Path the controller refused changes nothing here either
            pass

    # ------------------------------------------------------------------ recording

    def _complete(self, e: dict) -> bool:
        keys = ("tip", "chain", "target", "ctrl") + (() if self.realtime else ("sim",))
        return all(k in e for k in keys)

    def _advance(self) -> None:
        while not self.finished and self.pending:
            ready = [ns for ns, e in self.pending.items() if self._complete(e)]
            if not ready:
                break
            first = min(self.pending)
            # every part of a state comes from one writer each, in order: once a later state is complete, an
            # earlier incomplete one never will be (real time: a state the controller did not answer; lock-step:
            # a state whose distal chain was never published, as when segment N was bridged by the controller)
            ns = first if self._complete(self.pending[first]) else min(ready)
            for old in [s for s in self.pending if s < ns]:
                del self.pending[old]
                if not self.realtime:
                    self.unrecorded += 1
            self._record(ns, self.pending.pop(ns))
        if not self.finished and self.last_ns in self.sim_fail and self.last_step is not None:
            reason, seg = self.sim_fail[self.last_ns]
            self.finish(f"step {self.last_step}: {reason}", seg)

    def _add_dwell(self, new) -> None:
        """The waypoints a controller report says were reached since its last (``dwell_new``), each once.

        Taken from every report as it comes, not from the states recorded: in real time two states can be
        answered for the same tick (the second report replaces the first in the record) and a state can go
        unrecorded, and the waypoints their reports named were lost from the count (a switching run said 19 of
        21 with the controller's own list complete). A report sent again adds nothing."""
        for d in new:
            key = (d.get("index"), d.get("t_reached"))
            if key not in self._dwell_seen:
                self._dwell_seen.add(key)
                self.dwell.append(d)

    def _record(self, ns: int, e: dict) -> None:
        arm, log = self.arm, self.log
        if self.wall0 is None:
            self.wall0 = self._now
        self.wall1 = self._now
        c = e["ctrl"]
        t = step_seconds(ns, self.dt)
        pq = np.array(decode_pose_array(e["chain"])[2], dtype=float)
        gaps = np.all(np.isnan(pq), axis=1)
        if gaps.any():
            pq[gaps] = self.last_pq[gaps] if self.last_pq is not None else (0, 0, 0, 0, 0, 0, 1)
        self.last_pq = pq
        local_T = pq_to_matrices(pq)
        status = c.status
        log.add_state(arm, t, e["tip"], e["target"], status, c.waypoint, local_T)
        if self.progress is not None and t >= self.next_progress - 1e-12:
            wp = f" waypoint {c.waypoint + 1}" if c.waypoint >= 0 else ""
            self.progress(t, f"{status}{wp} |e| = {1e3 * c.tip_error_m:.3f} mm")
            self.next_progress += 0.25
        self.last_ns = ns
        self.last_step = c.step
        if any(s <= ns for s in self.sim_clamped):
            log.clamped = self.sim_clamped[max(s for s in self.sim_clamped if s <= ns)]
        for s in [s for s in self.sim_clamped if s < ns]:
            del self.sim_clamped[s]
        if status == "stopped":
            self.finish(c.reason, c.segment)
        elif status == "done":
            self.converged = True
            self.finish("", 0)
        elif t >= self.time_limit - 1e-12:
            self.finish(f"time limit {self.time_limit:g} s reached at step {c.step}", 0)
        else:
            # as the ROS-free loop (octo_ros.sim.run) counts the steps it goes on from
            log.limited += int(bool(c.limited_by))
            log.saturated += int(c.saturated > 0)
            log.feasible.append(bool(c.feasible))

    def at_limit(self) -> bool:
        """Real time: the simulator's last state (at the time limit) is in, but the record has not reached it.

        The simulator steps no further than ``time_limit``, and each recorded state pairs its tip with the
        controller report stamped for it, the tick its command acts at (the state answered, plus the measured
        latency). The answers to the last states act past the limit, where no tip comes, and the state at the
        limit is complete only if some answer was stamped for exactly that tick: with a latency estimate that
        changes between the last states, none is (5 of 12 six-segment runs at dt = 5 ms on a loaded machine).
        Such a record can take no more states; :meth:`end_at_limit` ends it.
        """
        limit_ns = round(self.time_limit * 1e9)
        return (self.realtime and not self.finished and self.time_limit > 0 and self.newest_tip_ns >= limit_ns
                and self.last_ns < limit_ns)

    def end_at_limit(self) -> bool:
        """End a record that :meth:`at_limit` says can take no more states, as the time limit (its last recorded
        step named); True if it did. The launcher's collector calls it once the states still on their way have had
        time to come (:data:`~octo_ros.launch.collector.LIMIT_GRACE`), :meth:`result` for a bag."""
        if not self.at_limit():
            return False
        reason = f"time limit {self.time_limit:g} s reached"
        if self.last_ns < 0:
            self.finish(f"{reason} with no state answered", 0)
        else:
            self.finish(f"{reason} at step {self.last_step} (the last state answered before it: t = "
                        f"{step_seconds(self.last_ns, self.dt):g} s)", 0)
        return True

    def finish(self, reason: str, segment: int = 0) -> None:
        """End the record now with ``reason`` (a no-op once finished)."""
        if not self.finished:
            self.finished = True
            self.stop_reason, self.stop_segment = reason, segment

    def result(self, wall: Optional[float] = None):
        """The :class:`octo_ros.sim.RunResult` with its summary (section 4 metrics).

        A record that did not finish (a bag cut short) ends at its last step, not converged, with the
        stop reason ``recording ends at t = ... s (step k): bag cut short``; a real-time one whose simulator
        reached the time limit (:meth:`at_limit`) with the time limit, as the live run.

        :param wall: wall time of the run, s (default: between the receive times of the first and the
            last recorded step).
        """
        if not self.finished and not self.end_at_limit():
            t_end = self.log.t[-1] if self.log.t else 0.0
            self.finish(f"recording ends at t = {t_end:g} s (step {self.last_step}): bag cut short", 0)
        log = self.log
        if wall is None:
            wall = 0.0 if self.wall0 is None or self.wall1 is None else max(0.0, (self.wall1 - self.wall0) * 1e-9)
        dwell = sorted(self.dwell, key=lambda d: d.get("t_reached", 0.0))    # reports may come out of order
        res = RunResult(np.asarray(log.t), np.asarray(log.tip), np.asarray(log.target), log.status,
                        np.asarray(log.waypoint), log.snapshots, {}, dwell, self.converged, self.stop_reason)
        ctrl = SimpleNamespace(config=self.cfg, trajectory=self.trajectory, dwell=list(dwell))
        res.summary = summarize(self.arm, ctrl, res, wall, log.vol_drift, log.fold_crossings, log,
                                self.stop_segment, self.info, dt=self.dt)
        if self.sim_realtime:
            # the simulator's own figures (octo_ros.sim.realtime.RealTimeStats) as of its last report, and the
            # controller's measured latency
            rt = dict(self.sim_realtime)      # sim_per_wall as the simulator measured it on its own wall clock
            rt["latency_ticks_p50"] = self.latency_p50
            rt["delayed_steps"] = self.delayed_steps
            rt["reports_corrected"], rt["followed_other_pose"] = self.other_pose
            res.summary["realtime"] = rt
        return res
