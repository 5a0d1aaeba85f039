"""A new reference as nav_msgs/Path: its curve, and the checks a Path must pass before it replaces the reference."""
from __future__ import annotations

import numpy as np
from nav_msgs.msg import Path

from octo_ros.ros.conversions import check_path, path_stamps_ns
from octo_ros.ros.names import WORLD_FRAME
from octo_ros.trajectories import Trajectory, TrajectoryError

__all__ = ["trajectory_from_path", "reference_from_path"]


def trajectory_from_path(msg: Path, name: str = "path") -> Trajectory:
    """The reference of a nav_msgs/Path: positions over the header stamps when they strictly increase,
    else over uniform spacing (s = 0..1).

    :raises ValueError: (one line) an empty or malformed Path, fewer than 2 poses.
    """
    reason = check_path(msg, WORLD_FRAME if msg.header.frame_id else None)
    if reason:
        raise ValueError(f"controller/path: {reason}")
    if len(msg.poses) < 2:
        raise ValueError("controller/path: need at least 2 poses")
    xyz = np.array([[p.pose.position.x, p.pose.position.y, p.pose.position.z] for p in msg.poses])
    ns = path_stamps_ns(msg)
    t = (ns - ns[0]) * 1e-9 if np.all(np.diff(ns) > 0) else np.linspace(0.0, 1.0, len(xyz))
    try:
        return Trajectory.from_points(name, t, xyz)
    except TrajectoryError as exc:
        raise ValueError(f"controller/path: {exc}") from None


def reference_from_path(msg: Path, arm, l_max: float, name: str = "path") -> Trajectory:
    """:func:`trajectory_from_path`, and every pose and point of the curve within the arm's reach.

    :param arm: :class:`~octo_ros.kinematics.ArmModel`.  :param l_max: longest leg, m (the reach is the
        straight arm with every leg at l_max, :meth:`~octo_ros.kinematics.ArmModel.max_length`).
    :raises ValueError: (one line) as trajectory_from_path, or naming the first pose out of reach.
    """
    traj = trajectory_from_path(msg, name)
    reach = float(arm.max_length(l_max))
    base = np.asarray(arm.G_T_0, dtype=float)[:3, 3]
    for what, pts in (("pose", np.array([[p.pose.position.x, p.pose.position.y, p.pose.position.z]
                                         for p in msg.poses])), ("curve point", traj.dense(2001))):
        d = np.linalg.norm(pts - base, axis=1)
        if np.any(d > reach):
            i = int(np.argmax(d > reach))
            x, y, z = pts[i]
            raise ValueError(f"controller/path: {what} {i} at ({x:.4g}, {y:.4g}, {z:.4g}) m is {d[i]:.4g} m from "
                             f"the base, beyond the arm's reach of {reach:.4g} m (every leg at limits.l_max = "
                             f"{l_max:g} m)")
    return traj
