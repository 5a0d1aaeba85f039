"""What every node does with a bad message: check it, reject it, count it, say so on ``/diagnostics``.

A node never lets a malformed message change the arm: it checks every message before using it and drops
the ones that fail with one line saying why. :class:`InputGuard` counts them (in total and per topic) and
publishes a ``<node>/inputs`` DiagnosticStatus (WARN) with the count and the last reason, at once for the
first one and then at most every ``period`` wall s while more come; after ``quiet_after`` wall s without a
rejection it publishes one OK status with the total.

Stamp rule (:class:`StampGate`), per stream (every stream of the graph has one writer, which publishes its
stamps in order; a repeat of the newest stamp is the normal answer to a resend):

- older than the newest stamp accepted on the stream: rejected as *from the past*, unless the node's ROS
  clock went back below that newest stamp by more than the tolerance (the simulator restarted; with the
  wall clock instead of /clock: a stamp 0), which restarts the stream;
- more than ``stamp_tolerance`` sim s ahead of the node's ROS clock (simulated time from /clock): rejected
  as *from the future*. The check starts once the clock has ticked past 0, so a node started into a
  running graph accepts its first state before its first /clock.
"""
from __future__ import annotations

from collections import deque

import numpy as np
from rclpy.clock import Clock, ClockType

from octo_ros.kinematics.quaternion import DEFAULT_UNIT_TOL
from octo_ros.ros import diagnostics as diag
from octo_ros.ros.names import BASE_FRAME
from octo_ros.ros.wire import (
    decode_joint_state,
    decode_joint_trajectory,
    decode_leg_values,
    decode_pose_array,
    decode_pose_stamped,
    decode_trajectory_values,
    pose_stamped_problem,
)

__all__ = ["NEW", "SAME", "RESTART", "StampGate", "InputGuard", "leg_values", "trajectory_values",
           "pose_stamped_values", "chain_rows_problem", "GAP_ROW"]

NEW, SAME, RESTART = "new", "same", "restart"

#: The pose a segment relays for a neighbour it cannot hear: every field NaN ("unknown"), never a pose.
GAP_ROW = np.full(7, np.nan)
#: most points a leg command may carry (the upper end of the controller's command_horizon)
MAX_COMMAND_POINTS = 20


class StampGate:
    """The stamp rule of the module docstring for the streams of one node.

    :param node: the rclpy node (its ROS clock is the reference).
    :param tolerance_s: how far ahead of the clock a stamp may be, sim s.
    :param now_ns: callable() -> the reference time in ns, or None (default: the node's ROS clock when it runs
        on /clock and has ticked past 0, else None: no future check).
    """

    def __init__(self, node, tolerance_s: float, now_ns=None):
        self.node = node
        self.tol_ns = int(round(float(tolerance_s) * 1e9))
        self.newest = {}
        self._now = now_ns
        self._read_ns = None             # the clock when last read (it only goes forward between restarts)

    def now(self):
        """Reference time, ns, or None when the clock cannot judge (wall clock, or /clock not started)."""
        if self._now is not None:
            return self._now()
        # the node's clock read through its rcl handle: what Clock.ros_time_is_active and Clock.now() give,
        # without building a Time object and taking the lock twice (~1 us instead of ~5 us; a node checks
        # about 100 stamps per lock-step cycle at N = 20)
        handle = self.node.get_clock().handle
        with handle:
            if not handle.get_ros_time_override_is_enabled():
                return None
            ns = handle.get_now().nanoseconds
        return ns if ns > 0 else None

    def check(self, key, ns: int):
        """NEW, SAME or RESTART (accepted; NEW and RESTART make ``ns`` the newest), or a one-line reason."""
        last = self.newest.get(key)
        if ns == last:
            return SAME
        if last is None or ns > last:
            # a stamp within the tolerance of the clock as last read is within it of the clock now: the clock
            # is read only for a stamp beyond that (about once per state instead of once per message)
            if self._read_ns is None or ns > self._read_ns + self.tol_ns:
                now = self._read_ns = self.now()
                if now is not None and ns > now + self.tol_ns:
                    return (f"stamp {ns * 1e-9:.9g} s is {(ns - now) * 1e-9:.6g} s in the future of the clock "
                            f"({now * 1e-9:.9g} s; stamp_tolerance {self.tol_ns * 1e-9:g} s)")
            self.newest[key] = ns
            return NEW
        clock_active = self._now is not None or self.node.get_clock().ros_time_is_active
        if clock_active:
            now = self._now() if self._now is not None else self.node.get_clock().now().nanoseconds
            restarted = now < last - self.tol_ns
        else:
            restarted = ns == 0
        if restarted:
            self.newest[key] = ns
            self._read_ns = None         # the clock went back
            return RESTART
        return f"stamp {ns * 1e-9:.9g} s is from the past (older than {last * 1e-9:.9g} s already received)"

    def forget(self, key=None):
        """Forget the newest stamp of ``key`` (every stream if None)."""
        if key is None:
            self.newest.clear()
            self._read_ns = None
        else:
            self.newest.pop(key, None)


#: least steady time between two logged rejections of one node, ns
LOG_PERIOD_NS = 1_000_000_000


class InputGuard:
    """Rejected-message bookkeeping of one node (see the module docstring).

    :param node: the rclpy node.  :param publisher: its /diagnostics publisher.
    :param stamp_ns: callable() -> stamp of the reports, ns (the node's current state).
    :param period: least wall time between two WARN reports, s.
    :param quiet_after: wall seconds without a rejection before the OK report, s.
    """

    def __init__(self, node, publisher, stamp_ns, period: float = 0.25, quiet_after: float = 5.0):
        self.node = node
        self.name = f"{node.get_name()}/inputs"
        self._pub = publisher
        self._stamp = stamp_ns
        self.count = 0
        self.per_topic = {}
        self.last_topic = ""
        self.last_reason = ""
        self.recent = deque(maxlen=100)  # (topic, reason) of the newest rejections
        self._steady = Clock(clock_type=ClockType.STEADY_TIME)
        self._period_ns = int(period * 1e9)
        self._quiet_ns = int(quiet_after * 1e9)
        self._last_pub = None            # steady ns of the last WARN report
        self._last_reject = None         # steady ns of the last rejection
        self._pending = False
        self._last_log = None            # steady ns of the last logged rejection
        self._unlogged = 0               # rejections since then
        self._timer = node.create_timer(period, self._tick, clock=self._steady)

    def reject(self, topic: str, reason: str) -> None:
        """Count one rejected message of ``topic`` (relative or absolute name) and report it."""
        self.count += 1
        self.per_topic[topic] = self.per_topic.get(topic, 0) + 1
        self.last_topic, self.last_reason = topic, " ".join(str(reason).split())
        self.recent.append((topic, self.last_reason))
        now = self._steady.now().nanoseconds
        # at most one line a second, throttled here: rclpy's own throttle inspects the caller's frame first
        # (~0.1 ms a call), which a flood of bad messages (another run on the domain) turned into most of a
        # segment's time
        if self._last_log is None or now - self._last_log >= LOG_PERIOD_NS:
            more = f" ({self._unlogged} more rejected since the last line)" if self._unlogged else ""
            self.node.get_logger().warning(f"{topic}: message rejected: {self.last_reason}{more}")
            self._last_log, self._unlogged = now, 0
        else:
            self._unlogged += 1
        self._last_reject = now
        if self._last_pub is None or now - self._last_pub >= self._period_ns:
            self.publish()
        else:
            self._pending = True

    def status(self, level=diag.WARN):
        """The ``<node>/inputs`` DiagnosticStatus (rejected, last_topic, last_reason, per_topic)."""
        if level == diag.OK:
            message = f"inputs OK; {self.count} message(s) rejected in total"
        else:
            message = f"{self.count} message(s) rejected; last on {self.last_topic}: {self.last_reason}"
        return diag.status(self.name, self.node.get_name(), level, message, {
            "rejected": int(self.count), "last_topic": self.last_topic, "last_reason": self.last_reason,
            "per_topic": dict(self.per_topic)})

    def publish(self, level=diag.WARN) -> None:
        """Publish the status now."""
        self._pending = False
        if level != diag.OK:
            self._last_pub = self._steady.now().nanoseconds
        self._pub.publish(diag.array(max(int(self._stamp()), 0), self.status(level)))

    def _tick(self):
        if self._pending:
            self.publish()
        elif self._last_reject is not None and self._steady.now().nanoseconds - self._last_reject >= self._quiet_ns:
            self._last_reject = None
            self.publish(diag.OK)


def leg_values(data: bytes, blob: bytes, names, field: str):
    """The leg values of one segment's serialized JointState, checked.

    :param data: serialized sensor_msgs/JointState.  :param blob: :func:`~octo_ros.nodes.joint_names_blob`
        of ``names``.  :param names: the six joint names ``segNN_leg1..6``.
    :param field: ``"position"`` (leg lengths, m) or ``"velocity"`` (leg rates, m/s).
    :return: (stamp ns, values (6,), None), or (None, None, one-line reason).
    """
    try:
        got = decode_leg_values(data, blob, names)
        if got is None:
            return None, None, _names_reason(decode_joint_state(data)[1], names)
        ns, pos, vel = got
    except Exception:  # noqa: BLE001 - any undecodable payload is a rejected message, never a crash
        return None, None, "undecodable JointState payload"
    values = pos if field == "position" else vel
    if len(values) != len(names):
        return None, None, f"{len(values)} {field} values, expected {len(names)} ({names[0]}..{names[-1]})"
    total = sum(values.tolist())           # finite unless a value is NaN or inf (or they overflow): then look
    if not total - total == 0.0 and not np.all(np.isfinite(values)):
        return None, None, f"{field} holds NaN or inf"
    return ns, values, None


def _names_reason(other, names) -> str:
    """The one-line reason for a message whose joint names ``other`` are not ``names``."""
    shown = ", ".join(other[:7]) + (" ..." if len(other) > 7 else "")
    what = f"{len(other)} joint names" if len(other) != len(names) else "joint names"
    return f"{what} [{shown}], expected {names[0]}..{names[-1]}"


def trajectory_values(data: bytes, blob: bytes, names, max_points: int = MAX_COMMAND_POINTS):
    """The leg command of one segment's serialized JointTrajectory, checked.

    Point h holds the six leg set-points (m) for the absolute time stamp + time_from_start and, optionally,
    their feed-forward rates (m/s). A point with empty velocities is a set-point-only command: its rates are
    returned as zeros. Accelerations and effort are not read.

    :param data: serialized trajectory_msgs/JointTrajectory.  :param blob: :func:`~octo_ros.ros.wire.joint_names_blob`
        of ``names``.  :param names: the six joint names ``segNN_leg1..6``.
    :param max_points: most points accepted (the horizon H, 1 <= H <= max_points).
    :return: (stamp ns, times_ns (H,) int64 absolute = stamp + time_from_start, positions (H, 6) m,
        velocities (H, 6) m/s, None), or (None, None, None, None, one-line reason).
    """
    k = len(names)
    try:
        got = decode_trajectory_values(data, blob, names)
        if got is None:
            return None, None, None, None, _names_reason(decode_joint_trajectory(data)[1], names)
        ns, rel, pos, vel = got
    except Exception:  # noqa: BLE001 - any undecodable payload is a rejected message, never a crash
        return None, None, None, None, "undecodable JointTrajectory payload"
    h = len(rel)
    if h == 0:
        return None, None, None, None, "no points"
    if h > max_points:
        return None, None, None, None, f"{h} points, more than {max_points}"
    if rel[0] <= 0 or (rel[1:] <= rel[:-1]).any():
        shown = ", ".join(f"{t * 1e-9:.9g}" for t in rel)
        return None, None, None, None, f"time_from_start must increase from > 0: {shown} s"
    if (isinstance(pos, np.ndarray) and pos.shape == (h, k) and isinstance(vel, np.ndarray)
            and vel.shape in ((h, k), (h, 0)) and np.isfinite(pos).all() and np.isfinite(vel).all()):
        # the usual command, accepted in a few vector operations
        return ns, rel + ns, pos, (vel if vel.shape == (h, k) else np.zeros((h, k))), None
    span = f"({names[0]}..{names[-1]})"
    for i in range(h):
        p, v = pos[i], vel[i]
        if len(p) != k:
            return None, None, None, None, f"point {i}: {len(p)} positions, expected {k} {span}"
        if not np.all(np.isfinite(p)):
            return None, None, None, None, f"point {i}: positions hold NaN or inf"
        if len(v) not in (0, k):
            return None, None, None, None, f"point {i}: {len(v)} velocities, expected 0 or {k} {span}"
        if not np.all(np.isfinite(v)):
            return None, None, None, None, f"point {i}: velocities hold NaN or inf"
    pos = np.asarray(pos, dtype=float).reshape(h, k)          # fresh arrays, not views of ``data``
    if not (isinstance(vel, np.ndarray) and vel.shape == (h, k)):
        vel = np.array([v if len(v) else np.zeros(k) for v in vel], dtype=float).reshape(h, k)
    return ns, rel + ns, pos, vel, None


def pose_stamped_values(data: bytes, frame_id: str, tol: float = DEFAULT_UNIT_TOL):
    """The pose of a serialized PoseStamped in ``frame_id``, checked.

    :return: (stamp ns, (px, py, pz, qx, qy, qz, qw), None), or (stamp ns or None, None, one-line reason).
    """
    try:
        ns, frame, pq = decode_pose_stamped(data)
    except Exception:  # noqa: BLE001 - any undecodable payload is a rejected message, never a crash
        return None, None, "undecodable PoseStamped payload"
    reason = pose_stamped_problem(frame, pq, frame_id, tol)
    return ns, (pq if reason is None else None), reason


def chain_rows_problem(pq: np.ndarray, tol: float = DEFAULT_UNIT_TOL):
    """None if every row (px, py, pz, qx, qy, qz, qw) of a chain is a pose with a unit quaternion or a gap
    (:data:`GAP_ROW`, every field NaN); else a one-line reason naming the first bad row (1-based segment)."""
    pq = np.asarray(pq, dtype=float).reshape(-1, 7)
    if len(pq):
        # the usual chain, accepted in a few vector operations: every field finite and |q|^2 within tol of 1
        # (so |q| within tol / 2); anything else is looked at row by row
        q = pq[:, 3:]
        if np.isfinite(pq).all() and float(np.abs(np.einsum("ij,ij->i", q, q) - 1.0).max()) <= tol:
            return None
    gap = np.all(np.isnan(pq), axis=1)
    bad = ~np.all(np.isfinite(pq), axis=1) & ~gap
    if bad.any():
        i = int(np.argmax(bad))
        return f"pose of segment {i + 1} holds NaN or inf"
    norm = np.where(gap, 1.0, np.linalg.norm(np.where(gap[:, None], 0.0, pq[:, 3:]), axis=1))
    off = np.abs(norm - 1.0) > tol
    if off.any():
        i = int(np.argmax(off))
        return f"pose of segment {i + 1}: non-unit quaternion, |q| = {norm[i]:.9g}"
    return None


def check_chain_payload(data, count, stamps, key):
    """Validate a serialized chain (PoseArray of ``count`` local poses in ``base``; a gap is a NaN row).

    :param data: serialized PoseArray bytes.  :param count: expected number of poses.
    :param stamps: the node's :class:`StampGate`.  :param key: its stream key.
    :return: (ns, verdict, pq (count, 7) float array, read-only: a view of ``data``, reason): ``reason`` is
        None for an accepted chain, else the one-line reason to reject it with.
    """
    pq = None
    try:
        ns, frame, pq = decode_pose_array(data)
        reason = None
        if len(pq) != count:
            reason = f"{len(pq)} poses, expected {count}"
        elif frame != BASE_FRAME:
            reason = f"frame_id {frame!r}, expected {BASE_FRAME!r}"
        else:
            reason = chain_rows_problem(pq)
    except Exception:  # noqa: BLE001 - an undecodable payload is a rejected message, never a crash
        ns, reason = None, "undecodable PoseArray payload"
    verdict = None
    if reason is None:
        verdict = stamps.check(key, ns)
        if verdict not in (NEW, SAME, RESTART):
            reason = verdict
    return ns, verdict, pq, reason
