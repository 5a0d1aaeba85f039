"""Rebuild a run from its bag alone: the run record, summary.json, tip.csv and the plots.

The bag holds everything needed (see :mod:`octo_ros.recording.recorder`):

- ``<ns>/run_info`` (std_msgs/String, JSON written by :func:`~octo_ros.recording.publish_run_info`): the
  parameter values of the run (arm, controller, limits), the trajectory source, dt, time limit and how
  the graph ran; from them the arm model, controller configuration and reference are rebuilt;
- per control step k (stamp k dt, integer ns): ``simulator/tip_pose`` (ground-truth tip),
  ``segment_NN/chain`` of the distal segment (the N local poses), ``controller/target`` and the
  controller's and simulator's ``/diagnostics`` (status, waypoint, step, waypoints reached, limits hit,
  clamped legs, stop reason);
- ``controller/path`` (the reference the controller was given), when published.

:class:`RunRebuilder` turns those messages, in the order they were recorded, into the run record of
:func:`octo_ros.sim.run` with the rules of the launcher's live observer (``octo_ros.nodes.graph``): a step
is recorded once its tip, chain, target and controller report (and, in lock-step, the simulator's
report) are in; volume drift, fold crossings and snapshots (every 0.05 s) come from the chain;
:func:`octo_ros.sim.summarize` then gives the section-4 metrics. For a lock-step run the result equals
the live one (wall time aside: it is estimated from the recorder's system-clock receive times). A bag
cut short gives the run up to its last complete step, with a stop reason saying so.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass, field
from pathlib import Path
from types import SimpleNamespace
from typing import Optional

import numpy as np

from .bag import BagError, BagInfo, read_messages

__all__ = ["ReplayError", "Replay", "RunRebuilder", "load_replay", "replay_bag", "settings_from_run_info"]


class ReplayError(BagError):
    """A bag that cannot be replayed (no run_info, nothing recorded); the message is one line."""


# --------------------------------------------------------------------------- settings


def settings_from_run_info(run_info: dict, path_msg=None):
    """The :class:`octo_ros.cli.common.RunSettings` of a recorded run.

    :param run_info: the JSON of ``run_info`` (``values``, ``info``, ``time_limit``, ``dt``).
    :param path_msg: the recorded ``controller/path`` (nav_msgs/Path), used as the reference when the
        trajectory source (a CSV file) cannot be loaded here.
    :raises ReplayError: if the settings cannot be rebuilt.
    """
    from octo_ros import settings as S
    from octo_ros.cli.common import RunSettings
    from octo_ros.trajectories import TrajectoryError, get_trajectory

    try:
        values = dict(run_info["values"])
        info = dict(run_info.get("info", {}))
        limits = S.leg_limits_from(values)
        config = S.controller_config_from(values, limits)
        arm = S.arm_from(values)
    except (KeyError, TypeError, ValueError) as exc:
        raise ReplayError(f"run_info does not describe a run: {type(exc).__name__}: {exc}") from None
    source = str(info.get("trajectory_source", info.get("trajectory", "")))
    try:
        trajectory = get_trajectory(source)
    except TrajectoryError as exc:
        if path_msg is None:
            msg = f"trajectory '{source}' cannot be loaded and the bag has no controller/path: {exc}"
            raise ReplayError(msg) from None
        from octo_ros.nodes.controller import trajectory_from_path

        trajectory = trajectory_from_path(path_msg, name=str(info.get("trajectory", "path")))
    time_limit = float(run_info.get("time_limit", 60.0))
    return RunSettings(
        arm=arm,
        trajectory=trajectory,
        controller_config=config,
        limits=limits,
        dt=float(run_info.get("dt", config.dt)),
        time_limit=time_limit,
        output=None,
        info=info,
        values=values,
        sources={},
        quiet=True,
    )


# --------------------------------------------------------------------------- the run record


class RunRebuilder:
    """The run record of a graph run from its messages (ROS-free; rclpy messages in, RunResult out).

    Feed messages in the order they were received with :meth:`feed` (or the ``on_*`` methods), then
    :meth:`result`. The rules are the launcher's live observer's (``octo_ros.nodes.graph``).

    :param settings: RunSettings of the run (arm, trajectory, controller_config, dt, time_limit, info).
    :param namespace: the run's namespace (``/octo``).
    :param realtime: the run was in real-time mode (steps may be missing; no simulator report needed).
    """

    def __init__(self, settings, namespace: str = "/octo", realtime: bool = False) -> None:
        from octo_ros.sim.run import RunLog

        self.settings = settings
        self.arm = settings.arm
        self.N = settings.arm.N
        self.cfg = settings.controller_config
        self.trajectory = settings.trajectory
        self.dt = float(settings.dt)
        self.time_limit = float(settings.time_limit)
        self.info = dict(settings.info)
        self.realtime = bool(realtime)
        ns = "/" + namespace.strip("/")
        base = "" if ns == "/" else ns
        self.topics = {
            f"{base}/simulator/tip_pose": self.on_tip,
            f"{base}/segment_{self.N:02d}/chain": self.on_chain,
            f"{base}/controller/target": self.on_target,
            "/diagnostics": self.on_diag,
            f"{base}/controller/path": self.on_path,
        }
        self.pending: dict = {}  # stamp ns -> {"tip", "chain", "target", "ctrl", "sim"}
        self.sim_fail: dict = {}  # stamp ns -> (reason, segment)
        self.sim_clamped: dict = {}  # stamp ns -> cumulative clamped leg-steps
        self.log = RunLog()
        self._last_pq = None
        self.dwell: list = []
        self.last_ns = -1
        self.last_step = None
        self.stop_reason = ""
        self.stop_segment = 0
        self.converged = False
        self.finished = False
        self.wall0: Optional[int] = None  # system-clock ns of the first recorded step
        self.wall1: Optional[int] = None  # ... and of the last
        self._now: Optional[int] = None

    # ------------------------------------------------------------------ inputs

    def feed(self, topic: str, msg, publish_ns: Optional[int] = None) -> None:
        """One recorded message; topics the record does not use are ignored.

        :param publish_ns: the recorder's system-clock receive time, ns (for the wall-time estimate).
        """
        handler = self.topics.get(topic)
        if handler is not None and not self.finished:
            self._now = publish_ns
            handler(msg)

    def _entry(self, ns: int) -> dict:
        return self.pending.setdefault(ns, {})

    def on_tip(self, msg) -> None:
        from octo_ros.nodes.conversions import time_to_ns

        ns = time_to_ns(msg.header.stamp)
        if ns > self.last_ns:
            p = msg.pose.position
            self._entry(ns)["tip"] = np.array([p.x, p.y, p.z])
            self._advance()

    def on_chain(self, msg) -> None:
        from octo_ros.nodes.conversions import time_to_ns

        ns = time_to_ns(msg.header.stamp)
        if ns > self.last_ns and len(msg.poses) == self.N:
            self._entry(ns)["chain"] = msg
            self._advance()

    def on_target(self, msg) -> None:
        from octo_ros.nodes.conversions import time_to_ns

        ns = time_to_ns(msg.header.stamp)
        if ns > self.last_ns:
            p = msg.pose.position
            self._entry(ns)["target"] = np.array([p.x, p.y, p.z])
            self._advance()

    def on_diag(self, msg) -> None:
        from octo_ros.nodes.controller import parse_report
        from octo_ros.nodes.conversions import time_to_ns
        from octo_ros.nodes.diagnostics import level_name, values_of

        ns = time_to_ns(msg.header.stamp)
        for st in msg.status:
            if st.name == "controller":
                if ns > self.last_ns:
                    self._entry(ns)["ctrl"] = parse_report(values_of(st))
            elif st.name == "simulator":
                v = values_of(st)
                if "clamped_leg_steps" in v:
                    self.sim_clamped[ns] = int(v["clamped_leg_steps"])
                if level_name(st.level) == "ERROR":
                    self.sim_fail[ns] = (st.message, int(v.get("stop_segment", 0)))
                elif ns > self.last_ns:
                    self._entry(ns)["sim"] = True
        self._advance()

    def on_path(self, msg) -> None:
        from octo_ros.nodes.controller import trajectory_from_path

        try:
            self.trajectory = trajectory_from_path(msg)
        except ValueError:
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
            ns = first if self._complete(self.pending[first]) else (min(ready) if self.realtime else None)
            if ns is None:
                break
            for old in [s for s in self.pending if s < ns]:
                del self.pending[old]  # real-time: states the controller did not answer
            self._record(ns, self.pending.pop(ns))
        if not self.finished and self.last_ns in self.sim_fail and self.last_step is not None:
            reason, seg = self.sim_fail[self.last_ns]
            self._finish(f"step {self.last_step}: {reason}", seg)

    def _record(self, ns: int, e: dict) -> None:
        from octo_ros.nodes import pq_to_matrices, step_seconds

        arm, log = self.arm, self.log
        if self.wall0 is None:
            self.wall0 = self._now
        self.wall1 = self._now
        c = e["ctrl"]
        t = step_seconds(ns, self.dt)
        # a segment bridged by its neighbour (lost) travels as an all-NaN pose: keep its last pose, as the
        # graph's collector does
        pq = np.array([[p.position.x, p.position.y, p.position.z, p.orientation.x, p.orientation.y,
                        p.orientation.z, p.orientation.w] for p in e["chain"].poses], dtype=float)
        gaps = np.all(np.isnan(pq), axis=1)
        if gaps.any():
            pq[gaps] = self._last_pq[gaps] if self._last_pq is not None else (0, 0, 0, 0, 0, 0, 1)
        self._last_pq = pq
        local_T = pq_to_matrices(pq)
        status = c["status"]
        self.dwell.extend(c.get("dwell_new", []))
        log.add_state(arm, t, e["tip"], e["target"], status, int(c["waypoint"]), local_T)
        done, stopped = status == "done", status == "stopped"
        self.last_ns = ns
        self.last_step = int(c["step"])
        if any(s <= ns for s in self.sim_clamped):
            log.clamped = self.sim_clamped[max(s for s in self.sim_clamped if s <= ns)]
        for s in [s for s in self.sim_clamped if s < ns]:
            del self.sim_clamped[s]
        if stopped:
            self._finish(c["reason"], int(c["segment"]))
        elif done:
            self.converged = True
            self._finish("", 0)
        elif t >= self.time_limit - 1e-12:
            self._finish(f"time limit {self.time_limit:g} s reached at step {c['step']}", 0)
        elif c.get("limited_by"):
            log.limited += 1

    def _finish(self, reason: str, segment: int) -> None:
        if not self.finished:
            self.finished = True
            self.stop_reason, self.stop_segment = reason, segment

    def result(self):
        """The :class:`octo_ros.sim.RunResult` with its summary (section 4 metrics).

        A record that did not finish (a bag cut short) ends at its last step, not converged, with the
        stop reason ``recording ends at t = ... s (step k): bag cut short``.
        """
        from octo_ros.sim.run import RunResult, summarize

        if not self.finished:
            t_end = self.log.t[-1] if self.log.t else 0.0
            self._finish(f"recording ends at t = {t_end:g} s (step {self.last_step}): bag cut short", 0)
        log = self.log
        wall = 0.0 if self.wall0 is None or self.wall1 is None else max(0.0, (self.wall1 - self.wall0) * 1e-9)
        res = RunResult(
            np.asarray(log.t),
            np.asarray(log.tip),
            np.asarray(log.target),
            log.status,
            np.asarray(log.waypoint),
            log.snapshots,
            {},
            list(self.dwell),
            self.converged,
            self.stop_reason,
        )
        ctrl = SimpleNamespace(config=self.cfg, trajectory=self.trajectory, dwell=list(self.dwell))
        res.summary = summarize(
            self.arm, ctrl, res, wall, log.vol_drift, log.fold_crossings, log, self.stop_segment, self.info
        )
        return res


# --------------------------------------------------------------------------- from a bag


@dataclass
class Replay:
    """A run rebuilt from a bag.

    :ivar settings: the RunSettings rebuilt from run_info.
    :ivar result: the RunResult (t (K,), tip (K, 3), target (K, 3), status, waypoint, snapshots, dwell,
        summary).
    :ivar run_info: the recorded run_info JSON.
    :ivar bag: what the reading of the bag found (complete / truncated, counts).
    :ivar outputs: paths written by :func:`replay_bag` (summary, tip, snapshots, tip_xyz).
    """

    settings: object
    result: object
    run_info: dict
    bag: BagInfo
    outputs: dict = field(default_factory=dict)


def _find_run_info(path) -> tuple[dict, Optional[str], object, BagInfo]:
    """(run_info JSON, namespace, controller/path message or None, BagInfo) of a bag (one pass)."""
    info = BagInfo(path=Path(os.fspath(path)), mcap_path=Path(os.fspath(path)))
    found, ns, path_msg = None, None, None
    for m in read_messages(path, decode=False, info=info):
        if m.topic.endswith("/run_info") and m.type == "std_msgs/msg/String" and found is None:
            from rclpy.serialization import deserialize_message
            from std_msgs.msg import String

            text = deserialize_message(m.msg, String).data
            try:
                found = json.loads(text)
            except json.JSONDecodeError as exc:
                raise ReplayError(f"{m.topic} is not JSON: {exc}") from None
            ns = m.topic[: -len("/run_info")] or "/"
        elif m.topic.endswith("/controller/path") and m.type == "nav_msgs/msg/Path" and path_msg is None:
            from nav_msgs.msg import Path as PathMsg
            from rclpy.serialization import deserialize_message

            path_msg = deserialize_message(m.msg, PathMsg)
    if found is None:
        raise ReplayError(
            f"{info.path}: no run_info topic in the bag (record with launch_arm.py --record, which publishes it)"
        )
    return found, ns, path_msg, info


def load_replay(path) -> Replay:
    """Rebuild the run recorded in a bag (complete or cut short), without writing anything.

    :param path: the bag directory (``launch_arm.py --record DIR``) or its .mcap file.
    :raises BagError: the path is not a bag. :raises ReplayError: the bag holds no replayable run.
    """
    run_info, ns, path_msg, _ = _find_run_info(path)
    graph = dict(run_info.get("graph", {}))
    settings = settings_from_run_info(run_info, path_msg)
    realtime = bool(graph.get("realtime", graph.get("timing") == "realtime"))
    rebuilder = RunRebuilder(settings, namespace=graph.get("namespace", ns or "/octo"), realtime=realtime)
    info = BagInfo(path=Path(os.fspath(path)), mcap_path=Path(os.fspath(path)))
    for m in read_messages(path, topics=set(rebuilder.topics), info=info):
        rebuilder.feed(m.topic, m.msg, m.publish_time)
    if not rebuilder.log.t:
        raise ReplayError(f"{info.path}: no complete control step in the bag ({info.message_count} messages)")
    result = rebuilder.result()
    if graph:
        result.summary["graph"] = graph
    return Replay(settings=settings, result=result, run_info=run_info, bag=info)


def replay_bag(path, output=None) -> Replay:
    """Rebuild a run from its bag and write what ``scripts/simulate.py`` writes.

    :param path: the bag (directory or .mcap file).
    :param output: directory for summary.json, tip.csv, snapshots.png, tip_xyz.png (default:
        ``<bag>_replay`` beside the bag).
    :return: the :class:`Replay`, with ``outputs`` the paths written.
    """
    from octo_ros.cli.common import write_outputs

    rep = load_replay(path)
    if output is None:
        bag = rep.bag.path if rep.bag.path.is_dir() else rep.bag.path.parent
        output = bag.with_name(bag.name + "_replay")
    out = Path(output)
    rep.outputs = write_outputs(rep.settings, rep.result, out)
    return rep
