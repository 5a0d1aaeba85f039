"""Thin converters between ROS 2 messages and numpy arrays, and the one-line validators of a nav_msgs/Path.

What the nodes use: stamps (:func:`time_to_ns`, :func:`ns_to_time`), the joint names of a segment
(:func:`leg_joint_names`), poses out (:func:`matrix_to_pose`, :func:`matrices_to_path`) and a Path in
(:func:`check_path`, :func:`path_stamps_ns`). The per-step streams travel through the CDR codecs of
:mod:`octo_ros.ros.wire` instead.

Conventions (DESIGN.md sections 2-3):

- A pose is a homogeneous transform T = [[R, p], [0, 1]], shape (4, 4): the body frame expressed in the
  frame named ``frame_id`` (``T_frame_body``); p in m.
- Quaternions are in ROS order (x, y, z, w), w >= 0, see :mod:`octo_ros.kinematics.quaternion`.
- The legs of segment NN are the joints ``segNN_leg1`` .. ``segNN_leg6`` (NN two digits from 01), in that
  order, of a sensor_msgs/JointState (lengths in m in ``position``, rates in m/s in ``velocity``).
- Stamps: builtin_interfaces/Time <-> integer nanoseconds, exactly (the key to match messages of one
  lock-step cycle; never compare float seconds for that).

Validators ``check_*`` return None for a well-formed message, or a one-line reason otherwise; converters
raise ValueError (one line) on malformed input.
"""

from __future__ import annotations

from typing import Optional, Sequence, Union

import numpy as np
from builtin_interfaces.msg import Time
from geometry_msgs.msg import Point, Pose, PoseStamped, Quaternion
from nav_msgs.msg import Path
from rclpy.time import Time as RclpyTime
from std_msgs.msg import Header

from octo_ros.kinematics.quaternion import DEFAULT_UNIT_TOL, rotation_to_quaternion

__all__ = [
    "LEGS_PER_SEGMENT",
    "StampLike",
    "time_to_ns",
    "ns_to_time",
    "leg_joint_names",
    "matrix_to_pose",
    "matrices_to_path",
    "path_stamps_ns",
    "check_quaternion",
    "check_pose",
    "check_path",
]

#: Legs of one Gough-Stewart segment.
LEGS_PER_SEGMENT = 6

_NS_PER_S = 1_000_000_000
_INT32_MIN, _INT32_MAX = -(2**31), 2**31 - 1

#: A stamp given as builtin_interfaces/Time, rclpy.time.Time or integer nanoseconds.
StampLike = Union[Time, RclpyTime, int]


# --------------------------------------------------------------------------- stamps


def time_to_ns(stamp: Time) -> int:
    """builtin_interfaces/Time -> integer nanoseconds (exact)."""
    return int(stamp.sec) * _NS_PER_S + int(stamp.nanosec)


def ns_to_time(ns: int) -> Time:
    """Integer nanoseconds -> builtin_interfaces/Time (exact; nanosec in [0, 1e9)).

    :raises ValueError: if the seconds do not fit the message's int32.
    """
    sec, nanosec = divmod(int(ns), _NS_PER_S)
    if not _INT32_MIN <= sec <= _INT32_MAX:
        raise ValueError(f"stamp {int(ns)} ns does not fit builtin_interfaces/Time (int32 seconds)")
    return Time(sec=sec, nanosec=nanosec)


def _stamp_ns(stamp: StampLike) -> int:
    if isinstance(stamp, (int, np.integer)) and not isinstance(stamp, bool):
        return int(stamp)
    if isinstance(stamp, Time):
        return time_to_ns(stamp)
    if isinstance(stamp, RclpyTime):
        return int(stamp.nanoseconds)
    raise TypeError(f"not a stamp: {type(stamp).__name__}")


# --------------------------------------------------------------------------- names


def leg_joint_names(segment: int) -> list[str]:
    """Joint names of segment ``segment`` (1-based): ``['segNN_leg1', ..., 'segNN_leg6']``."""
    if isinstance(segment, bool) or not isinstance(segment, (int, np.integer)) or segment < 1:
        raise ValueError(f"segment index must be an integer >= 1, got {segment!r}")
    return [f"seg{int(segment):02d}_leg{k}" for k in range(1, LEGS_PER_SEGMENT + 1)]


# --------------------------------------------------------------------------- checks


def _nonfinite(values: Sequence[float]) -> bool:
    return not bool(np.all(np.isfinite(np.asarray(values, dtype=float))))


def check_quaternion(q: Quaternion, tol: float = DEFAULT_UNIT_TOL) -> Optional[str]:
    """None, or a one-line reason if q holds NaN/inf or | ||q|| - 1 | > tol."""
    values = (q.x, q.y, q.z, q.w)
    if _nonfinite(values):
        return f"quaternion {values} holds NaN or inf"
    norm = float(np.linalg.norm(values))
    if abs(norm - 1.0) > tol:
        return f"non-unit quaternion, |q| = {norm:.9g} (tolerance {tol:g})"
    return None


def check_pose(msg: Pose, tol: float = DEFAULT_UNIT_TOL) -> Optional[str]:
    """None, or a one-line reason if a geometry_msgs/Pose is malformed."""
    p = msg.position
    if _nonfinite((p.x, p.y, p.z)):
        return f"position ({p.x}, {p.y}, {p.z}) holds NaN or inf"
    return check_quaternion(msg.orientation, tol)


def check_path(msg: Path, frame_id: Optional[str] = None, tol: float = DEFAULT_UNIT_TOL) -> Optional[str]:
    """None, or a one-line reason if a nav_msgs/Path is empty, not in ``frame_id`` (when given) or holds a
    malformed pose (the reason names it: ``pose i: ...``)."""
    if len(msg.poses) == 0:
        return "empty Path"
    if frame_id is not None and msg.header.frame_id != frame_id:
        return f"frame_id {msg.header.frame_id!r}, expected {frame_id!r}"
    for i, pose_stamped in enumerate(msg.poses):
        reason = check_pose(pose_stamped.pose, tol)
        if reason:
            return f"pose {i}: {reason}"
    return None


# --------------------------------------------------------------------------- poses


def _check_matrix(T: np.ndarray) -> np.ndarray:
    T = np.asarray(T, dtype=float)
    if T.shape != (4, 4):
        raise ValueError(f"expected a (4, 4) homogeneous transform, got shape {T.shape}")
    if _nonfinite(T):
        raise ValueError("transform holds NaN or inf")
    return T


def matrix_to_pose(T: np.ndarray) -> Pose:
    """T (4, 4) -> geometry_msgs/Pose (position in m, orientation as a unit quaternion)."""
    T = _check_matrix(T)
    x, y, z, w = rotation_to_quaternion(T[:3, :3]).tolist()
    px, py, pz = T[:3, 3].tolist()
    return Pose(position=Point(x=px, y=py, z=pz), orientation=Quaternion(x=x, y=y, z=z, w=w))


def _poses(Ts: np.ndarray) -> list[Pose]:
    Ts = np.asarray(Ts, dtype=float)
    if Ts.ndim != 3 or Ts.shape[1:] != (4, 4):
        raise ValueError(f"expected (N, 4, 4) homogeneous transforms, got shape {Ts.shape}")
    if _nonfinite(Ts):
        raise ValueError("transforms hold NaN or inf")
    if len(Ts) == 0:
        return []
    q = rotation_to_quaternion(Ts[:, :3, :3]).tolist()
    p = Ts[:, :3, 3].tolist()
    return [
        Pose(position=Point(x=pi[0], y=pi[1], z=pi[2]), orientation=Quaternion(x=qi[0], y=qi[1], z=qi[2], w=qi[3]))
        for pi, qi in zip(p, q)
    ]


def matrices_to_path(
    Ts: np.ndarray,
    stamp: StampLike,
    frame_id: str,
    stamps: Optional[Sequence[StampLike]] = None,
) -> Path:
    """Transforms (M, 4, 4) -> nav_msgs/Path in ``frame_id``.

    :param stamp: the Path's stamp (builtin Time, rclpy Time or int ns).
    :param stamps: optional per-pose stamps (M,) (e.g. the times of a time-parametrised
        trajectory); by default every pose carries ``stamp``.
    :raises ValueError: (one line) Ts not (M, 4, 4) or not finite, or len(stamps) != M.
    """
    poses = _poses(Ts)
    if stamps is not None and len(stamps) != len(poses):
        raise ValueError(f"{len(stamps)} stamps for {len(poses)} poses")
    ns = _stamp_ns(stamp)
    per_pose = [_stamp_ns(s) for s in stamps] if stamps is not None else [ns] * len(poses)
    # A Time per message: rclpy messages hold references, so one shared Time would alias every stamp.
    return Path(
        header=Header(stamp=ns_to_time(ns), frame_id=frame_id),
        poses=[PoseStamped(header=Header(stamp=ns_to_time(t), frame_id=frame_id), pose=p)
               for t, p in zip(per_pose, poses)],
    )


def path_stamps_ns(msg: Path) -> np.ndarray:
    """Per-pose stamps of a nav_msgs/Path, integer nanoseconds, shape (M,), dtype int64."""
    return np.array([time_to_ns(ps.header.stamp) for ps in msg.poses], dtype=np.int64)
