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

from nav_msgs.msg import Path as PathMsg
from rclpy.serialization import deserialize_message
from std_msgs.msg import String

from octo_ros.outputs import write_outputs
from octo_ros.recording.bag import BagError, BagInfo, read_messages
from octo_ros.ros.path import trajectory_from_path
from octo_ros.ros.run_record import RunRebuilder
from octo_ros.spec import settings as S
from octo_ros.spec.run import RunSettings
from octo_ros.trajectories import TrajectoryError, get_trajectory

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
    info = BagInfo(path=Path(os.fspath(path)), mcap_path=Path(os.fspath(path)))
    for m in read_messages(path, topics=set(rebuilder.topics), decode=False, info=info):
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
    rep = load_replay(path)
    if output is None:
        bag = rep.bag.path if rep.bag.path.is_dir() else rep.bag.path.parent
        output = bag.with_name(bag.name + "_replay")
    out = Path(output)
    rep.outputs = write_outputs(rep.settings, rep.result, out)
    return rep
