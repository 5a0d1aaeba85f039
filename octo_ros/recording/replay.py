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

:class:`~octo_ros.ros.run_record.RunRebuilder`, the very code the launcher's live collector runs,
turns those messages (their CDR bytes), in the order they were recorded, into the run record of
:func:`octo_ros.sim.run`: a step is recorded once its tip, chain, target and controller report (and, in
lock-step, the simulator's report) are in; volume drift, fold crossings and snapshots (every 0.05 s) come
from the chain; :func:`octo_ros.sim.summarize` then gives the section-4 metrics. For a lock-step run the
result equals the live one (wall time aside: it is estimated from the recorder's system-clock receive
times). A bag cut short gives the run up to its last complete step, with a stop reason saying so.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Optional

import numpy as np
from nav_msgs.msg import Path as PathMsg
from rclpy.serialization import deserialize_message
from std_msgs.msg import String

from octo_ros.outputs import write_animation_of, write_outputs
from octo_ros.recording.bag import BagError, BagInfo, read_messages
from octo_ros.ros.names import DIAGNOSTICS, step_seconds
from octo_ros.ros.path import trajectory_from_path
from octo_ros.ros.run_record import RunRebuilder
from octo_ros.ros.wire import decode_diagnostic_array
from octo_ros.spec import settings as S
from octo_ros.spec.run import RunSettings
from octo_ros.trajectories import TrajectoryError, get_trajectory

__all__ = ["ReplayError", "Replay", "RunRebuilder", "SegmentMarks", "load_replay", "replay_bag", "segment_marks",
           "settings_from_run_info"]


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


# --------------------------------------------------------------------------- held and lost segments


class SegmentMarks:
    """Which segments were held or lost over a run, from the /diagnostics reports a bag holds.

    - held: the simulator's ``held`` list (segments stepped without a command: stale in real time, lost in
      lock-step);
    - lost: the controller's ``lost`` list (segments missing from the chain).

    Feed the serialized DiagnosticArrays in order with :meth:`feed`; :meth:`arrays` gives the step function
    :func:`octo_ros.animation.arm_frames` takes: each report holds from its stamp until the next one.

    :param N: number of segments.  :param dt: the run's step, s (stamps -> step times).
    """

    def __init__(self, N: int, dt: float) -> None:
        self.N = int(N)
        self.dt = float(dt)
        self.held: dict = {}  # stamp ns -> (N,) bool
        self.lost: dict = {}

    def _mask(self, text: str) -> Optional[np.ndarray]:
        try:
            names = json.loads(text)
        except json.JSONDecodeError:
            return None
        mask = np.zeros(self.N, dtype=bool)
        for name in names if isinstance(names, list) else []:
            i = str(name).rpartition("_")[2]
            if i.isdigit() and 1 <= int(i) <= self.N:
                mask[int(i) - 1] = True
        return mask

    def feed(self, data: bytes) -> None:
        """One serialized /diagnostics message; statuses other than the simulator's and the controller's are ignored."""
        ns, statuses = decode_diagnostic_array(data)
        for st in statuses:
            key = {"simulator": "held", "controller": "lost"}.get(st.name)
            if key is None:
                continue
            text = dict(st.values).get(key)
            mask = None if text is None else self._mask(text)
            if mask is not None:
                getattr(self, key)[ns] = mask

    def arrays(self):
        """``(times (M,) s, held (M, N) bool, lost (M, N) bool)`` on the union of the report stamps (each kind
        carried forward from its last report), or None when no report names either."""
        stamps = sorted(set(self.held) | set(self.lost))
        if not stamps:
            return None
        held = np.zeros((len(stamps), self.N), dtype=bool)
        lost = np.zeros_like(held)
        h = lo = np.zeros(self.N, dtype=bool)
        for k, ns in enumerate(stamps):
            h = self.held.get(ns, h)
            lo = self.lost.get(ns, lo)
            held[k], lost[k] = h, lo
        return np.array([step_seconds(ns, self.dt) for ns in stamps]), held, lost


def segment_marks(path, N: int, dt: float):
    """The held and lost segments of a recorded run (see :class:`SegmentMarks`), e.g. of the bag a launcher
    run with ``--record`` just wrote: ``(times, held, lost)`` or None."""
    marks = SegmentMarks(N, dt)
    for m in read_messages(path, topics={DIAGNOSTICS}, decode=False):
        marks.feed(m.msg)
    return marks.arrays()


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
    :ivar marks: the held and lost segments, ``(times, held, lost)`` (:class:`SegmentMarks`), or None.
    :ivar animation: what :func:`replay_bag` with ``animate`` wrote (gif, mp4, frames, seconds), or None.
    """

    settings: object
    result: object
    run_info: dict
    bag: BagInfo
    outputs: dict = field(default_factory=dict)
    marks: object = None
    animation: Optional[dict] = None


def _find_run_info(path) -> tuple[dict, Optional[str], object, BagInfo]:
    """(run_info JSON, namespace, controller/path message or None, BagInfo) of a bag (one pass)."""
    info = BagInfo(path=Path(os.fspath(path)), mcap_path=Path(os.fspath(path)))
    found, ns, path_msg = None, None, None
    for m in read_messages(path, decode=False, info=info):
        if m.topic.endswith("/run_info") and m.type == "std_msgs/msg/String" and found is None:
            text = deserialize_message(m.msg, String).data
            try:
                found = json.loads(text)
            except json.JSONDecodeError as exc:
                raise ReplayError(f"{m.topic} is not JSON: {exc}") from None
            ns = m.topic[: -len("/run_info")] or "/"
        elif m.topic.endswith("/controller/path") and m.type == "nav_msgs/msg/Path" and path_msg is None:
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
    marks = SegmentMarks(settings.arm.N, settings.dt)
    info = BagInfo(path=Path(os.fspath(path)), mcap_path=Path(os.fspath(path)))
    for m in read_messages(path, topics=set(rebuilder.topics), decode=False, info=info):
        rebuilder.feed(m.topic, m.msg, m.publish_time)
        if m.topic == DIAGNOSTICS:
            marks.feed(m.msg)
    if not rebuilder.log.t:
        raise ReplayError(f"{info.path}: no complete control step in the bag ({info.message_count} messages)")
    result = rebuilder.result()
    if graph:
        graph["unrecorded_states"] = int(rebuilder.unrecorded)     # as the live collector counts them
        result.summary["graph"] = graph
    return Replay(settings=settings, result=result, run_info=run_info, bag=info, marks=marks.arrays())


def replay_bag(path, output=None, animate: bool = False) -> Replay:
    """Rebuild a run from its bag and write what ``scripts/simulate.py`` writes.

    :param path: the bag (directory or .mcap file).
    :param output: directory for summary.json, tip.csv, snapshots.png, tip_xyz.png (default:
        ``<bag>_replay`` beside the bag).
    :param animate: also write arm.gif (and arm.mp4 with ffmpeg), held and lost segments marked from the
        bag's /diagnostics; its frames are the live run's (the same snapshots).
    :return: the :class:`Replay`, with ``outputs`` the paths written and ``animation`` what the animation wrote.
    """
    rep = load_replay(path)
    if output is None:
        bag = rep.bag.path if rep.bag.path.is_dir() else rep.bag.path.parent
        output = bag.with_name(bag.name + "_replay")
    out = Path(output)
    rep.outputs = write_outputs(rep.settings, rep.result, out)
    if animate:
        rep.animation = write_animation_of(rep.settings, rep.result, out / "arm.gif", marks=rep.marks)
    return rep
