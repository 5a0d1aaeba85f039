"""Thin converters between ROS 2 messages and numpy arrays, and one-line message validators.

Conventions (DESIGN.md sections 2-3):

- A pose is a homogeneous transform T = [[R, p], [0, 1]], shape (4, 4): the frame named
  ``child_frame_id`` expressed in the frame named ``frame_id`` (``T_frame_child``); p in m.
- Quaternions are in ROS order (x, y, z, w), see :mod:`octo_ros.kinematics.quaternion`.
- Leg lengths (m) and leg rates (m/s) of segment NN travel as sensor_msgs/JointState with the
  joint names ``segNN_leg1`` .. ``segNN_leg6`` (NN two digits from 01) in that order: lengths in
  ``position``, rates in ``velocity``; ``effort`` is left empty.
- Stamps: builtin_interfaces/Time <-> float seconds (for arithmetic) and <-> integer nanoseconds
  (the exact key to match messages of one lock-step cycle; never compare float seconds for that).

Validators ``check_*`` return None for a well-formed message, or a one-line reason otherwise; the
``*_to_*`` converters raise ValueError with that same reason.
"""

from __future__ import annotations

from array import array
from typing import Optional, Sequence, Union

import numpy as np
from builtin_interfaces.msg import Time
from geometry_msgs.msg import (
    Point,
    Pose,
    PoseArray,
    PoseStamped,
    Quaternion,
    Transform,
    TransformStamped,
    Vector3,
    Vector3Stamped,
)
from nav_msgs.msg import Path
from rclpy.time import Time as RclpyTime
from sensor_msgs.msg import JointState
from std_msgs.msg import Header

from octo_ros.kinematics.quaternion import DEFAULT_UNIT_TOL, quaternion_to_rotation, rotation_to_quaternion

__all__ = [
    "LEGS_PER_SEGMENT",
    "StampLike",
    "time_to_ns",
    "ns_to_time",
    "time_to_seconds",
    "seconds_to_time",
    "stamp_to_ns",
    "leg_joint_names",
    "matrix_to_transform",
    "transform_to_matrix",
    "matrix_to_transform_stamped",
    "transform_stamped_to_matrix",
    "matrix_to_pose",
    "pose_to_matrix",
    "matrix_to_pose_stamped",
    "pose_stamped_to_matrix",
    "matrices_to_pose_array",
    "pose_array_to_matrices",
    "matrices_to_path",
    "path_to_matrices",
    "path_stamps_ns",
    "vector_to_vector3_stamped",
    "vector3_stamped_to_vector",
    "legs_to_joint_state",
    "joint_state_to_legs",
    "check_stamp",
    "check_quaternion",
    "check_transform",
    "check_transform_stamped",
    "check_pose",
    "check_pose_stamped",
    "check_pose_array",
    "check_path",
    "check_joint_state",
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


def time_to_seconds(stamp: Time) -> float:
    """builtin_interfaces/Time -> float seconds (rounding to float64; use ns for exact keys)."""
    return float(stamp.sec) + 1e-9 * float(stamp.nanosec)


def seconds_to_time(seconds: float) -> Time:
    """Float seconds -> builtin_interfaces/Time, rounded to the nearest nanosecond.

    :raises ValueError: if seconds is NaN/inf or out of the int32 range of the message.
    """
    if not np.isfinite(seconds):
        raise ValueError(f"stamp {seconds} s is not finite")
    return ns_to_time(int(round(float(seconds) * _NS_PER_S)))


def stamp_to_ns(stamp: StampLike) -> int:
    """Integer nanoseconds of a builtin_interfaces/Time, an rclpy.time.Time or an int (returned as is)."""
    if isinstance(stamp, (int, np.integer)) and not isinstance(stamp, bool):
        return int(stamp)
    if isinstance(stamp, Time):
        return time_to_ns(stamp)
    if isinstance(stamp, RclpyTime):
        return int(stamp.nanoseconds)
    raise TypeError(f"not a stamp: {type(stamp).__name__}")


def _time_msg(stamp: StampLike) -> Time:
    if isinstance(stamp, Time):
        return stamp
    return ns_to_time(stamp_to_ns(stamp))


def _header(stamp: StampLike, frame_id: str) -> Header:
    return Header(stamp=_time_msg(stamp), frame_id=frame_id)


# --------------------------------------------------------------------------- names


def leg_joint_names(segment: int) -> list[str]:
    """Joint names of segment ``segment`` (1-based): ``['segNN_leg1', ..., 'segNN_leg6']``."""
    if isinstance(segment, bool) or not isinstance(segment, (int, np.integer)) or segment < 1:
        raise ValueError(f"segment index must be an integer >= 1, got {segment!r}")
    return [f"seg{int(segment):02d}_leg{k}" for k in range(1, LEGS_PER_SEGMENT + 1)]


# --------------------------------------------------------------------------- checks


def _nonfinite(values: Sequence[float]) -> bool:
    return not bool(np.all(np.isfinite(np.asarray(values, dtype=float))))


def check_stamp(
    stamp: Time,
    now: StampLike,
    max_age_s: float = float("inf"),
    max_future_s: float = 0.0,
) -> Optional[str]:
    """Whether ``stamp`` lies in [now - max_age_s, now + max_future_s] (s) of the clock time ``now``.

    :param stamp: the message stamp.
    :param now: the receiving clock's time (rclpy Time, builtin Time or int ns; use the node's
        ROS clock so that simulated time works).
    :return: None, or a one-line reason giving the offset in seconds.
    """
    if not 0 <= int(stamp.nanosec) < _NS_PER_S:
        return f"stamp nanosec {stamp.nanosec} is not in [0, 1e9)"
    offset_s = (time_to_ns(stamp) - stamp_to_ns(now)) * 1e-9
    if offset_s < -max_age_s:
        return f"stamp is {-offset_s:.6f} s in the past (max age {max_age_s:g} s)"
    if offset_s > max_future_s:
        return f"stamp is {offset_s:.6f} s in the future (max {max_future_s:g} s)"
    return None


def check_quaternion(q: Quaternion, tol: float = DEFAULT_UNIT_TOL) -> Optional[str]:
    """None, or a one-line reason if q holds NaN/inf or | ||q|| - 1 | > tol."""
    values = (q.x, q.y, q.z, q.w)
    if _nonfinite(values):
        return f"quaternion {values} holds NaN or inf"
    norm = float(np.linalg.norm(values))
    if abs(norm - 1.0) > tol:
        return f"non-unit quaternion, |q| = {norm:.9g} (tolerance {tol:g})"
    return None


def _check_point(p: Union[Point, Vector3], what: str) -> Optional[str]:
    if _nonfinite((p.x, p.y, p.z)):
        return f"{what} ({p.x}, {p.y}, {p.z}) holds NaN or inf"
    return None


def check_transform(msg: Transform, tol: float = DEFAULT_UNIT_TOL) -> Optional[str]:
    """None, or a one-line reason if a geometry_msgs/Transform is malformed."""
    return _check_point(msg.translation, "translation") or check_quaternion(msg.rotation, tol)


def _check_frames(
    header: Header,
    child: Optional[str],
    frame_id: Optional[str],
    child_frame_id: Optional[str],
) -> Optional[str]:
    if frame_id is not None and header.frame_id != frame_id:
        return f"frame_id {header.frame_id!r}, expected {frame_id!r}"
    if child_frame_id is not None and child != child_frame_id:
        return f"child_frame_id {child!r}, expected {child_frame_id!r}"
    return None


def check_transform_stamped(
    msg: TransformStamped,
    frame_id: Optional[str] = None,
    child_frame_id: Optional[str] = None,
    tol: float = DEFAULT_UNIT_TOL,
) -> Optional[str]:
    """None, or a one-line reason if a TransformStamped is malformed or has unexpected frames."""
    return _check_frames(msg.header, msg.child_frame_id, frame_id, child_frame_id) or check_transform(
        msg.transform, tol
    )


def check_pose(msg: Pose, tol: float = DEFAULT_UNIT_TOL) -> Optional[str]:
    """None, or a one-line reason if a geometry_msgs/Pose is malformed."""
    return _check_point(msg.position, "position") or check_quaternion(msg.orientation, tol)


def check_pose_stamped(
    msg: PoseStamped, frame_id: Optional[str] = None, tol: float = DEFAULT_UNIT_TOL
) -> Optional[str]:
    """None, or a one-line reason if a PoseStamped is malformed or in an unexpected frame."""
    return _check_frames(msg.header, None, frame_id, None) or check_pose(msg.pose, tol)


def check_pose_array(
    msg: PoseArray,
    expected_len: Optional[int] = None,
    frame_id: Optional[str] = None,
    tol: float = DEFAULT_UNIT_TOL,
) -> Optional[str]:
    """None, or a one-line reason if a PoseArray is malformed, of the wrong length or frame."""
    if expected_len is not None and len(msg.poses) != expected_len:
        return f"{len(msg.poses)} poses, expected {expected_len}"
    reason = _check_frames(msg.header, None, frame_id, None)
    if reason:
        return reason
    for i, pose in enumerate(msg.poses):
        reason = check_pose(pose, tol)
        if reason:
            return f"pose {i}: {reason}"
    return None


def check_path(msg: Path, frame_id: Optional[str] = None, tol: float = DEFAULT_UNIT_TOL) -> Optional[str]:
    """None, or a one-line reason if a nav_msgs/Path is empty or holds a malformed pose."""
    if len(msg.poses) == 0:
        return "empty Path"
    reason = _check_frames(msg.header, None, frame_id, None)
    if reason:
        return reason
    for i, pose_stamped in enumerate(msg.poses):
        reason = check_pose(pose_stamped.pose, tol)
        if reason:
            return f"pose {i}: {reason}"
    return None


def check_joint_state(
    msg: JointState,
    segment: int,
    require_position: bool = True,
    require_velocity: bool = False,
) -> Optional[str]:
    """None, or a one-line reason if a segment's JointState is malformed.

    :param segment: 1-based segment index NN; the names must be ``segNN_leg1..6`` in order.
    :param require_position: leg lengths (m) must be present (6 values); else position may be empty.
    :param require_velocity: leg rates (m/s) must be present (6 values); else velocity may be empty.
    """
    expected = leg_joint_names(segment)
    names = list(msg.name)
    if len(names) != LEGS_PER_SEGMENT:
        return f"{len(names)} joint names, expected {LEGS_PER_SEGMENT} legs ({expected[0]}..{expected[-1]})"
    if names != expected:
        wrong = next(i for i, (a, b) in enumerate(zip(names, expected)) if a != b)
        return f"joint name {wrong + 1} is {names[wrong]!r}, expected {expected[wrong]!r}"
    for field, required in (("position", require_position), ("velocity", require_velocity)):
        values = getattr(msg, field)
        if len(values) == 0 and not required:
            continue
        if len(values) != LEGS_PER_SEGMENT:
            return f"{len(values)} {field} values, expected {LEGS_PER_SEGMENT} legs"
        if _nonfinite(values):
            return f"{field} holds NaN or inf"
    if len(msg.effort) not in (0, LEGS_PER_SEGMENT):
        return f"{len(msg.effort)} effort values, expected 0 or {LEGS_PER_SEGMENT}"
    return None


# --------------------------------------------------------------------------- transforms and poses


def _check_matrix(T: np.ndarray) -> np.ndarray:
    T = np.asarray(T, dtype=float)
    if T.shape != (4, 4):
        raise ValueError(f"expected a (4, 4) homogeneous transform, got shape {T.shape}")
    if _nonfinite(T):
        raise ValueError("transform holds NaN or inf")
    return T


def _matrix(p: Union[Point, Vector3], q: Quaternion, tol: float) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = quaternion_to_rotation((q.x, q.y, q.z, q.w), tol)
    T[:3, 3] = (p.x, p.y, p.z)
    return T


def matrix_to_transform(T: np.ndarray) -> Transform:
    """T (4, 4) -> geometry_msgs/Transform (translation in m, rotation as a unit quaternion)."""
    T = _check_matrix(T)
    x, y, z, w = rotation_to_quaternion(T[:3, :3]).tolist()
    px, py, pz = T[:3, 3].tolist()
    return Transform(translation=Vector3(x=px, y=py, z=pz), rotation=Quaternion(x=x, y=y, z=z, w=w))


def transform_to_matrix(msg: Transform, tol: float = DEFAULT_UNIT_TOL) -> np.ndarray:
    """geometry_msgs/Transform -> T (4, 4). :raises ValueError: (one line) if malformed."""
    reason = check_transform(msg, tol)
    if reason:
        raise ValueError(reason)
    return _matrix(msg.translation, msg.rotation, tol)


def matrix_to_transform_stamped(
    T: np.ndarray, stamp: StampLike, frame_id: str, child_frame_id: str
) -> TransformStamped:
    """T_frame_child (4, 4) -> TransformStamped with the given stamp and frames."""
    return TransformStamped(
        header=_header(stamp, frame_id), child_frame_id=child_frame_id, transform=matrix_to_transform(T)
    )


def transform_stamped_to_matrix(msg: TransformStamped, tol: float = DEFAULT_UNIT_TOL) -> np.ndarray:
    """TransformStamped -> T_frame_child (4, 4) (frames and stamp stay in the message)."""
    return transform_to_matrix(msg.transform, tol)


def matrix_to_pose(T: np.ndarray) -> Pose:
    """T (4, 4) -> geometry_msgs/Pose (position in m, orientation as a unit quaternion)."""
    T = _check_matrix(T)
    x, y, z, w = rotation_to_quaternion(T[:3, :3]).tolist()
    px, py, pz = T[:3, 3].tolist()
    return Pose(position=Point(x=px, y=py, z=pz), orientation=Quaternion(x=x, y=y, z=z, w=w))


def pose_to_matrix(msg: Pose, tol: float = DEFAULT_UNIT_TOL) -> np.ndarray:
    """geometry_msgs/Pose -> T (4, 4). :raises ValueError: (one line) if malformed."""
    reason = check_pose(msg, tol)
    if reason:
        raise ValueError(reason)
    return _matrix(msg.position, msg.orientation, tol)


def matrix_to_pose_stamped(T: np.ndarray, stamp: StampLike, frame_id: str) -> PoseStamped:
    """T_frame_body (4, 4) -> PoseStamped in ``frame_id``."""
    return PoseStamped(header=_header(stamp, frame_id), pose=matrix_to_pose(T))


def pose_stamped_to_matrix(msg: PoseStamped, tol: float = DEFAULT_UNIT_TOL) -> np.ndarray:
    """PoseStamped -> T (4, 4) (frame and stamp stay in the message)."""
    return pose_to_matrix(msg.pose, tol)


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


def _matrices(poses: Sequence[Pose], tol: float) -> np.ndarray:
    n = len(poses)
    pq = np.empty((n, 7))
    for i, pose in enumerate(poses):
        p, q = pose.position, pose.orientation
        pq[i] = (p.x, p.y, p.z, q.x, q.y, q.z, q.w)
    if _nonfinite(pq):
        bad = int(np.argmax(~np.all(np.isfinite(pq), axis=1)))
        raise ValueError(f"pose {bad} holds NaN or inf")
    norm = np.linalg.norm(pq[:, 3:], axis=1)
    if n and np.any(np.abs(norm - 1.0) > tol):
        bad = int(np.argmax(np.abs(norm - 1.0)))
        raise ValueError(f"pose {bad}: non-unit quaternion, |q| = {norm[bad]:.9g} (tolerance {tol:g})")
    T = np.zeros((n, 4, 4))
    T[:, :3, :3] = quaternion_to_rotation(pq[:, 3:], tol)
    T[:, :3, 3] = pq[:, :3]
    T[:, 3, 3] = 1.0
    return T


def matrices_to_pose_array(Ts: np.ndarray, stamp: StampLike, frame_id: str) -> PoseArray:
    """Transforms (N, 4, 4) -> PoseArray in ``frame_id`` (N may be 0)."""
    return PoseArray(header=_header(stamp, frame_id), poses=_poses(Ts))


def pose_array_to_matrices(msg: PoseArray, tol: float = DEFAULT_UNIT_TOL) -> np.ndarray:
    """PoseArray -> transforms (N, 4, 4). :raises ValueError: (one line) naming the bad pose."""
    return _matrices(msg.poses, tol)


def matrices_to_path(
    Ts: np.ndarray,
    stamp: StampLike,
    frame_id: str,
    stamps: Optional[Sequence[StampLike]] = None,
) -> Path:
    """Transforms (M, 4, 4) -> nav_msgs/Path in ``frame_id``.

    :param stamps: optional per-pose stamps (M,) (e.g. the times of a time-parametrised
        trajectory); by default every pose carries ``stamp``.
    """
    poses = _poses(Ts)
    if stamps is not None and len(stamps) != len(poses):
        raise ValueError(f"{len(stamps)} stamps for {len(poses)} poses")
    per_pose = [_time_msg(s) for s in stamps] if stamps is not None else [_time_msg(stamp)] * len(poses)
    return Path(
        header=_header(stamp, frame_id),
        poses=[PoseStamped(header=Header(stamp=t, frame_id=frame_id), pose=p) for t, p in zip(per_pose, poses)],
    )


def path_to_matrices(msg: Path, tol: float = DEFAULT_UNIT_TOL) -> np.ndarray:
    """nav_msgs/Path -> transforms (M, 4, 4), M >= 1. :raises ValueError: (one line) if empty or malformed."""
    if len(msg.poses) == 0:
        raise ValueError("empty Path")
    return _matrices([ps.pose for ps in msg.poses], tol)


def path_stamps_ns(msg: Path) -> np.ndarray:
    """Per-pose stamps of a nav_msgs/Path, integer nanoseconds, shape (M,), dtype int64."""
    return np.array([time_to_ns(ps.header.stamp) for ps in msg.poses], dtype=np.int64)


def vector_to_vector3_stamped(v: np.ndarray, stamp: StampLike, frame_id: str) -> Vector3Stamped:
    """Vector (3,) (e.g. a tip position error in m) -> Vector3Stamped in ``frame_id``."""
    v = np.asarray(v, dtype=float)
    if v.shape != (3,):
        raise ValueError(f"expected a (3,) vector, got shape {v.shape}")
    x, y, z = v.tolist()
    return Vector3Stamped(header=_header(stamp, frame_id), vector=Vector3(x=x, y=y, z=z))


def vector3_stamped_to_vector(msg: Vector3Stamped) -> np.ndarray:
    """Vector3Stamped -> vector (3,). :raises ValueError: if it holds NaN/inf."""
    reason = _check_point(msg.vector, "vector")
    if reason:
        raise ValueError(reason)
    return np.array([msg.vector.x, msg.vector.y, msg.vector.z])


# --------------------------------------------------------------------------- leg lengths and rates


def _leg_values(values: Optional[np.ndarray], what: str) -> array:
    if values is None:
        return array("d")
    v = np.ascontiguousarray(values, dtype=np.float64)
    if v.shape != (LEGS_PER_SEGMENT,):
        raise ValueError(f"{what}: expected shape ({LEGS_PER_SEGMENT},), got {v.shape}")
    if _nonfinite(v):
        raise ValueError(f"{what} hold NaN or inf")
    return array("d", v.tobytes())


def legs_to_joint_state(
    segment: int,
    stamp: StampLike,
    lengths: Optional[np.ndarray] = None,
    rates: Optional[np.ndarray] = None,
) -> JointState:
    """Leg lengths (6,) in m and/or leg rates (6,) in m/s of segment ``segment`` -> JointState.

    The joint names are ``segNN_leg1..6``; a quantity that is None is sent as an empty array
    (a leg velocity command carries rates only). ``header.frame_id`` is left empty.
    """
    return JointState(
        header=Header(stamp=_time_msg(stamp)),
        name=leg_joint_names(segment),
        position=_leg_values(lengths, "leg lengths"),
        velocity=_leg_values(rates, "leg rates"),
    )


def joint_state_to_legs(
    msg: JointState,
    segment: int,
    require_position: bool = True,
    require_velocity: bool = False,
) -> tuple[Optional[np.ndarray], Optional[np.ndarray]]:
    """JointState of segment ``segment`` -> (lengths (6,) m or None, rates (6,) m/s or None).

    A quantity is None when its array is empty and not required.
    :raises ValueError: (one line, from :func:`check_joint_state`) if the message is malformed.
    """
    reason = check_joint_state(msg, segment, require_position, require_velocity)
    if reason:
        raise ValueError(reason)
    lengths = np.array(msg.position, dtype=float) if len(msg.position) else None
    rates = np.array(msg.velocity, dtype=float) if len(msg.velocity) else None
    return lengths, rates
