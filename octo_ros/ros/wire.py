"""Wire codecs of the per-cycle streams: the standard message types written and read as plain CDR bytes.

The lock-step cycle moves about 6N messages per step (joint states, neighbour poses, chain hops, commands)
plus the tip pose, the controller's target and error and the reports on ``/diagnostics``; building and
parsing rclpy message objects costs tens of microseconds each (a DiagnosticArray with twenty key/values
about 250 us to parse), the chain relay O(N^2) Pose objects per cycle. These streams are therefore written
and read as serialized CDR (``publish(bytes)`` / ``create_subscription(..., raw=True)``) by the functions
``encode_*`` / ``decode_*`` / :func:`chain_append` here. The types on the wire stay the standard ones
(sensor_msgs/JointState, trajectory_msgs/JointTrajectory, geometry_msgs/TransformStamped, PoseArray,
PoseStamped, Vector3Stamped, diagnostic_msgs/DiagnosticArray), so every other subscriber (``ros2 topic echo``,
RViz, rosbag2) sees ordinary messages, and any standard publisher can talk to the nodes: a payload that is
not little-endian plain CDR is parsed by rclpy's deserializer instead.

Poses travel as rows (px, py, pz, qx, qy, qz, qw) in m, quaternions (x, y, z, w); stamps as int ns.
"""
from __future__ import annotations

import math
import struct
from typing import NamedTuple

import numpy as np

__all__ = [
    "encode_clock", "decode_clock", "pose_row_problem", "pose_stamped_problem",
    "joint_names_blob", "frame_id_blob", "header_frame_id", "encode_joint_state", "JointStateLayout",
    "decode_joint_state",
    "decode_leg_values",
    "encode_joint_trajectory", "JointTrajectoryLayout", "decode_joint_trajectory", "decode_trajectory_values",
    "encode_transform_stamped", "decode_transform_stamped", "TransformLayout",
    "encode_pose_array", "decode_pose_array", "chain_append", "chain_header",
    "encode_pose_stamped", "decode_pose_stamped", "encode_vector3_stamped", "decode_vector3_stamped",
    "Status", "encode_diagnostic_array", "decode_diagnostic_array",
]

_CDR_LE = b"\x00\x01\x00\x00"   # encapsulation: plain CDR, little endian, no options
_I32U32 = struct.Struct("<iI")
_U32 = struct.Struct("<I")
_SEVEN = struct.Struct("<7d")
_THREE = struct.Struct("<3d")


def _stamp_bytes(ns: int) -> bytes:
    sec, nanosec = divmod(int(ns), 1_000_000_000)
    return _I32U32.pack(sec, nanosec)


class _Out:
    """CDR writer; alignment is relative to the payload (after the 4-byte encapsulation)."""

    __slots__ = ("b",)

    def __init__(self, stamp_ns: int):
        self.b = bytearray(_CDR_LE + _stamp_bytes(stamp_ns))

    def align(self, a: int):
        self.b += b"\0" * ((4 - len(self.b)) % a)

    def u32(self, v: int):
        self.align(4)
        self.b += _U32.pack(v)

    def string(self, s: str):
        data = s.encode() + b"\0"
        self.u32(len(data))
        self.b += data

    def raw(self, data: bytes):
        self.b += data

    def doubles(self, values, seq=True):
        v = np.ascontiguousarray(values, dtype="<f8").reshape(-1)
        if seq:
            self.u32(len(v))
        if len(v):
            self.align(8)
            self.b += v.tobytes()


class _In:
    """CDR reader of a plain little-endian payload."""

    __slots__ = ("b", "o")

    def __init__(self, data: bytes):
        self.b = data
        self.o = 12                                     # after encapsulation + stamp

    def align(self, a: int):
        self.o += (4 - self.o) % a

    def u32(self) -> int:
        self.align(4)
        (v,) = _U32.unpack_from(self.b, self.o)
        self.o += 4
        return v

    def string(self) -> str:
        n = self.u32()
        s = self.b[self.o:self.o + n - 1].decode()
        self.o += n
        return s

    def doubles(self, n=None) -> np.ndarray:
        if n is None:
            n = self.u32()
        if n == 0:
            return np.empty(0)
        self.align(8)
        v = np.frombuffer(self.b, dtype="<f8", count=n, offset=self.o)
        self.o += 8 * n
        return v


def encode_clock(stamp_ns: int) -> bytes:
    """rosgraph_msgs/Clock as CDR (its one field, a builtin_interfaces/Time): 12 bytes."""
    return _CDR_LE + _stamp_bytes(stamp_ns)


def decode_clock(data: bytes) -> int:
    """Serialized rosgraph_msgs/Clock -> its time, integer ns."""
    if not _plain_cdr(data):
        from rosgraph_msgs.msg import Clock

        m = _deserialize(data, Clock)
        return int(m.clock.sec) * 1_000_000_000 + int(m.clock.nanosec)
    return _stamp_ns(data)


def _plain_cdr(data: bytes) -> bool:
    return len(data) >= 12 and data[:2] == _CDR_LE[:2]


def _stamp_ns(data: bytes) -> int:
    sec, nanosec = _I32U32.unpack_from(data, 4)
    return sec * 1_000_000_000 + nanosec


def _deserialize(data: bytes, msg_type):
    from rclpy.serialization import deserialize_message

    return deserialize_message(data, msg_type)


def encode_joint_state(stamp_ns: int, names_blob: bytes, position=None, velocity=None) -> bytes:
    """sensor_msgs/JointState as CDR: empty frame_id, the pre-encoded names (:func:`joint_names_blob`),
    position (m) and velocity (m/s) arrays (None: empty), no effort."""
    out = _Out(stamp_ns)
    out.raw(names_blob)
    out.doubles(() if position is None else position)
    out.doubles(() if velocity is None else velocity)
    out.u32(0)
    return bytes(out.b)


class JointStateLayout:
    """:func:`encode_joint_state` of one segment's joint states, with its names and ``k`` positions and
    velocities, in one ``struct.pack`` (the simulator writes N of them per state): the same bytes.

    :param names_blob: :func:`joint_names_blob` of the names.  :param k: values per field (6 legs).
    """

    __slots__ = ("_struct", "_pre", "_mid", "_post")

    def __init__(self, names_blob: bytes, k: int):
        blank = _Out(0)
        blank.raw(names_blob)
        blank.u32(k)
        blank.align(8)
        at_pos = len(blank.b)
        blank.b += bytes(8 * k)
        blank.u32(k)
        blank.align(8)
        at_vel = len(blank.b)
        blank.b += bytes(8 * k)
        blank.u32(0)
        b = bytes(blank.b)
        self._pre, self._mid, self._post = b[12:at_pos], b[at_pos + 8 * k:at_vel], b[at_vel + 8 * k:]
        self._struct = struct.Struct(f"<4siI{len(self._pre)}s{k}d{len(self._mid)}s{k}d{len(self._post)}s")

    def encode(self, stamp_ns: int, position, velocity) -> bytes:
        """The serialized JointState: ``position`` and ``velocity`` sequences of k floats (m, m/s)."""
        sec, nanosec = divmod(int(stamp_ns), 1_000_000_000)
        return self._struct.pack(_CDR_LE, sec, nanosec, self._pre, *position, self._mid, *velocity, self._post)


def joint_names_blob(names, frame_id: str = "") -> bytes:
    """The CDR bytes of the header's frame_id (default empty) and the name sequence of a JointState or a
    JointTrajectory (for encode_joint_state, encode_joint_trajectory)."""
    out = _Out(0)
    out.string(frame_id)
    out.u32(len(names))
    for n in names:
        out.string(n)
    return bytes(out.b[12:])


def frame_id_blob(frame_id: str) -> bytes:
    """The CDR bytes of a header's frame_id string as they follow the stamp (offset 12) in a plain
    little-endian payload: compare with ``data.startswith(blob, 12)`` (no decoding, no padding compared)."""
    data = frame_id.encode() + b"\0"
    return _U32.pack(len(data)) + data


def header_frame_id(data: bytes, msg_type=None) -> str:
    """The header.frame_id of a serialized message that starts with a std_msgs/Header (plain CDR read at
    offset 12; another encoding is deserialized as ``msg_type``).

    :raises Exception: on an undecodable payload.
    """
    if _plain_cdr(data):
        return _In(data).string()
    return _deserialize(data, msg_type).header.frame_id


def decode_joint_state(data: bytes):
    """CDR JointState -> (stamp ns, names list, position (k,) m, velocity (k,) m/s)."""
    if not _plain_cdr(data):
        from sensor_msgs.msg import JointState

        m = _deserialize(data, JointState)
        return (m.header.stamp.sec * 1_000_000_000 + m.header.stamp.nanosec, list(m.name),
                np.asarray(m.position, dtype=float), np.asarray(m.velocity, dtype=float))
    r = _In(data)
    r.string()
    names = [r.string() for _ in range(r.u32())]
    pos = r.doubles()
    vel = r.doubles()
    return _stamp_ns(data), names, pos, vel


def decode_leg_values(data: bytes, names_blob: bytes, names):
    """(stamp ns, position, velocity) of a serialized JointState whose names are ``names`` (the blob of
    :func:`joint_names_blob`), or None if they are not. The usual message (from :func:`encode_joint_state`)
    is recognised by its bytes; any other is decoded in full.
    """
    n = len(names_blob)
    if _plain_cdr(data) and data[12:12 + n] == names_blob:
        r = _In(data)
        r.o = 12 + n
        pos = r.doubles()
        return _stamp_ns(data), pos, r.doubles()
    ns, got, pos, vel = decode_joint_state(data)
    return (ns, pos, vel) if got == list(names) else None


# --------------------------------------------------------------------------- leg command trajectories
#
# trajectory_msgs/JointTrajectory: std_msgs/Header, string[] joint_names (the same bytes as a JointState's
# header + name, so :func:`joint_names_blob` serves both), JointTrajectoryPoint[] points; a point is
# float64[] positions, velocities, accelerations, effort and a builtin_interfaces/Duration time_from_start
# (int32 sec, uint32 nanosec; the ns count is sec * 1e9 + nanosec, nanosec < 1e9 when written here).

_POINT_MIN = 24                                         # four empty sequences + a Duration
_LAYOUTS = {}


def _points_layout(o: int, count: int, kp: int, kv: int) -> struct.Struct:
    """The struct of a points sequence whose count (u32) is at data offset ``o`` (4-aligned, counted as
    :class:`_In` does) and whose ``count`` points all hold ``kp`` positions, ``kv`` velocities and no
    accelerations or effort: fields count, then per point kp, positions, kv, velocities, 0, 0, sec, nanosec;
    alignment padding as bytes (cached: the usual message has one layout)."""
    key = (o % 8, count, kp, kv)
    st = _LAYOUTS.get(key)
    if st is not None:
        return st
    fmt = ["<I"]
    at = o + 4
    for _ in range(count):
        for n in (kp, kv, 0, 0):
            fmt.append("I")
            at += 4
            if n:
                pad = (4 - at) % 8
                fmt.append(f"{pad}x{n}d" if pad else f"{n}d")
                at += pad + 8 * n
        fmt.append("iI")
        at += 8
    st = struct.Struct("".join(fmt))
    if count <= 32 and len(_LAYOUTS) < 256:
        _LAYOUTS[key] = st
    return st


def encode_joint_trajectory(stamp_ns: int, names_blob: bytes, positions, velocities, step_ns: int) -> bytes:
    """trajectory_msgs/JointTrajectory as CDR: header.stamp ``stamp_ns``, empty frame_id, the pre-encoded joint
    names (:func:`joint_names_blob`) and H points, point i (0-based) with positions[i] (m), velocities[i] (m/s;
    ``velocities`` None: every point's empty), no accelerations or effort and time_from_start (i + 1) * step_ns.

    :param positions: (H, k) set-points.  :param velocities: (H, k) feed-forward rates, or None.
    """
    pos = np.asarray(positions, dtype=float)
    if pos.ndim != 2:
        raise ValueError(f"positions must be (H, k), not of shape {pos.shape}")
    count, kp = pos.shape
    vel = None if velocities is None else np.asarray(velocities, dtype=float).reshape(count, -1)
    layout = JointTrajectoryLayout(names_blob, count, kp, step_ns, kv=0 if vel is None else vel.shape[1])
    return layout.encode(stamp_ns, pos.tolist(), None if vel is None else vel.tolist())


class JointTrajectoryLayout:
    """:func:`encode_joint_trajectory` of one message shape, in one ``struct.pack``: the names, ``count`` points of
    ``k`` positions and ``kv`` velocities each, the points ``step_ns`` apart (the controller keeps one per segment
    and writes N commands per state with them).

    :param names_blob: :func:`joint_names_blob` of the names (and the sender's frame_id).
    :param count: points H.  :param k: positions per point (6 legs).  :param step_ns: time between the points, ns.
    :param kv: velocities per point (default ``k``; 0: none).
    """

    __slots__ = ("_struct", "_head", "_times", "count", "k", "kv")

    def __init__(self, names_blob: bytes, count: int, k: int, step_ns: int, kv=None):
        self.count, self.k = int(count), int(k)
        self.kv = self.k if kv is None else int(kv)
        self._head = names_blob + b"\0" * ((4 - 12 - len(names_blob)) % 4)   # 12: encapsulation and stamp
        st = _points_layout(12 + len(self._head), self.count, self.k, self.kv)
        self._times = [divmod((i + 1) * int(step_ns), 1_000_000_000) for i in range(self.count)]
        self._struct = struct.Struct(f"<4siI{len(self._head)}s" + st.format[1:])

    def encode(self, stamp_ns: int, positions, velocities=None) -> bytes:
        """The serialized JointTrajectory stamped ``stamp_ns``: ``positions`` and ``velocities`` nested sequences
        (count, k) and (count, kv) of floats (m, m/s; ``velocities`` unused when kv = 0)."""
        sec, nanosec = divmod(int(stamp_ns), 1_000_000_000)
        values = [_CDR_LE, sec, nanosec, self._head, self.count]
        k, kv = self.k, self.kv
        for i, (s, n) in enumerate(self._times):
            values.append(k)
            values += positions[i]
            values.append(kv)
            if kv:
                values += velocities[i]
            values += (0, 0, s, n)
        return self._struct.pack(*values)


_DOUBLES = {}


def _doubles_struct(n: int) -> struct.Struct:
    s = _DOUBLES.get(n)
    if s is None:
        s = struct.Struct(f"<{n}d")
        if len(_DOUBLES) < 64:
            _DOUBLES[n] = s
    return s


def _read_points(data: bytes, o: int):
    """(times ns list, positions, velocities: lists of float tuples) of the points sequence of a plain-CDR
    JointTrajectory whose count is at offset ``o`` (4-aligned, counted as :class:`_In` does).

    :raises ValueError, struct.error: on a truncated or inconsistent payload.
    """
    (count,) = _U32.unpack_from(data, o)
    o += 4
    if count * _POINT_MIN > len(data) - o:
        raise ValueError(f"{count} points do not fit in {len(data)} bytes")
    times, pos, vel = [], [], []
    size = len(data)
    for _ in range(count):
        seqs = []
        for _ in range(4):                              # positions, velocities, accelerations, effort
            o += (4 - o) % 4
            (n,) = _U32.unpack_from(data, o)
            o += 4
            if n:
                o += (4 - o) % 8
                if o + 8 * n > size:
                    raise ValueError("sequence runs past the payload")
                seqs.append(_doubles_struct(n).unpack_from(data, o))
                o += 8 * n
            else:
                seqs.append(())
        o += (4 - o) % 4
        sec, nanosec = _I32U32.unpack_from(data, o)
        o += 8
        times.append(sec * 1_000_000_000 + nanosec)
        pos.append(seqs[0])
        vel.append(seqs[1])
    return times, pos, vel


def _read_uniform_points(data: bytes, o: int):
    """(times_ns (H,) int64, positions (H, kp), velocities (H, kv)) of a points sequence at offset ``o`` whose
    points all have the first point's numbers of positions and velocities and no accelerations or effort
    (one struct unpack of the cached layout), or None for any other (or a truncated) payload."""
    size = len(data)
    if o + 12 > size:
        return None
    count, kp = struct.unpack_from("<II", data, o)
    at = o + 8
    if kp:
        at += (4 - at) % 8 + 8 * kp
    if count == 0 or count > 1024 or count * _POINT_MIN > size - o or at + 4 > size:
        return None
    (kv,) = _U32.unpack_from(data, at)
    if 8 * (kp + kv) > size:
        return None
    st = _points_layout(o, count, kp, kv)
    if o + st.size > size:
        return None
    t = st.unpack_from(data, o)
    w = kp + kv + 6                                     # fields per point
    if (t[1::w] != (kp,) * count or t[kp + 2::w] != (kv,) * count or any(t[kp + kv + 3::w])
            or any(t[kp + kv + 4::w])):
        return None
    times = np.array([s * 1_000_000_000 + n for s, n in zip(t[w - 1::w], t[w::w])], dtype=np.int64)
    a = np.array(t[1:], dtype=float).reshape(count, w)
    return times, a[:, 1:kp + 1], a[:, kp + 2:kp + kv + 2]


def decode_joint_trajectory(data: bytes):
    """CDR JointTrajectory -> (stamp ns, joint names list, times_ns (H,) int64 time_from_start, positions: list
    of H (k_i,) arrays, velocities: list of H (k_i,) arrays); accelerations and effort are not read.

    :raises Exception: on an undecodable payload.
    """
    if not _plain_cdr(data):
        from trajectory_msgs.msg import JointTrajectory

        m = _deserialize(data, JointTrajectory)
        return (m.header.stamp.sec * 1_000_000_000 + m.header.stamp.nanosec, list(m.joint_names),
                np.array([p.time_from_start.sec * 1_000_000_000 + p.time_from_start.nanosec for p in m.points],
                         dtype=np.int64),
                [np.asarray(p.positions, dtype=float) for p in m.points],
                [np.asarray(p.velocities, dtype=float) for p in m.points])
    r = _In(data)
    r.string()
    names = [r.string() for _ in range(r.u32())]
    r.align(4)
    times, pos, vel = _read_points(data, r.o)
    return (_stamp_ns(data), names, np.array(times, dtype=np.int64),
            [np.array(p, dtype=float) for p in pos], [np.array(v, dtype=float) for v in vel])


def _rows(seqs):
    """An (H, k) float array of H equally long sequences, else the list of H 1-D arrays (ragged)."""
    if len({len(s) for s in seqs}) <= 1:
        return np.array(seqs, dtype=float).reshape(len(seqs), len(seqs[0]) if seqs else 0)
    return [np.asarray(s, dtype=float) for s in seqs]


def decode_trajectory_values(data: bytes, names_blob: bytes, names):
    """(stamp ns, times_ns (H,) int64 time_from_start, positions, velocities) of a serialized JointTrajectory
    whose joint names are ``names`` (the blob of :func:`joint_names_blob`), or None if they are not.

    ``positions`` / ``velocities`` are (H, k) float arrays when every point has the same number k of them
    (velocities all empty: (H, 0)), else (ragged) a list of H 1-D arrays; never views of ``data``. The usual
    message (from :func:`encode_joint_trajectory`) is recognised by its bytes and read with one struct
    unpack; any other plain-CDR payload (rclpy's own leaves its alignment padding uninitialised, so its bytes
    differ) has its names read and compared first; any other encoding is decoded by rclpy.

    :raises Exception: on an undecodable payload.
    """
    n = len(names_blob)
    if _plain_cdr(data):
        if data[12:12 + n] == names_blob:
            o = 12 + n
        else:
            r = _In(data)
            r.string()
            if [r.string() for _ in range(r.u32())] != list(names):
                return None
            o = r.o
        o += (4 - o) % 4
        got = _read_uniform_points(data, o)
        if got is not None:
            return (_stamp_ns(data),) + got
        times, pos, vel = _read_points(data, o)
        return _stamp_ns(data), np.array(times, dtype=np.int64), _rows(pos), _rows(vel)
    ns, got, times, pos, vel = decode_joint_trajectory(data)
    if got != list(names):
        return None
    return ns, times, _rows(pos), _rows(vel)


def encode_transform_stamped(stamp_ns: int, frame_id: str, child_frame_id: str, pq) -> bytes:
    """geometry_msgs/TransformStamped as CDR from (px, py, pz, qx, qy, qz, qw)."""
    out = _Out(stamp_ns)
    out.string(frame_id)
    out.string(child_frame_id)
    out.doubles(pq, seq=False)
    return bytes(out.b)


def decode_transform_stamped(data: bytes):
    """CDR TransformStamped -> (stamp ns, frame_id, child_frame_id, (7,) translation + quaternion)."""
    if not _plain_cdr(data):
        from geometry_msgs.msg import TransformStamped

        m = _deserialize(data, TransformStamped)
        t, q = m.transform.translation, m.transform.rotation
        return (m.header.stamp.sec * 1_000_000_000 + m.header.stamp.nanosec, m.header.frame_id, m.child_frame_id,
                np.array([t.x, t.y, t.z, q.x, q.y, q.z, q.w]))
    r = _In(data)
    frame = r.string()
    child = r.string()
    return _stamp_ns(data), frame, child, r.doubles(7)


class TransformLayout:
    """The bytes of a TransformStamped with given frames, for reading the usual message without decoding it.

    A segment's local_pose always comes with the same two frames, so everything but the stamp and the
    seven numbers is known: :meth:`read` compares the two frame strings (not the alignment padding, which
    writers fill as they like) and unpacks the numbers (~1 us); any other payload gives None and is decoded
    in full by the caller.

    :param frame_id: expected header frame.  :param child_frame_id: expected child frame.
    """

    __slots__ = ("_frame", "_child", "_child_at", "_size", "_at", "_frames", "_struct")

    def __init__(self, frame_id: str, child_frame_id: str):
        blank = encode_transform_stamped(0, frame_id, child_frame_id, np.zeros(7))
        self._frame = blank[12:16 + len(frame_id.encode()) + 1]
        self._child_at = 12 + len(self._frame)
        self._child_at += (4 - self._child_at) % 4
        self._child = blank[self._child_at:self._child_at + 4 + len(child_frame_id.encode()) + 1]
        self._size = len(blank)
        self._at = self._size - 56
        self._frames = blank[12:self._at]               # both frames and the padding, as written
        self._struct = struct.Struct(f"<4siI{len(self._frames)}s7d")

    def encode(self, stamp_ns: int, pq) -> bytes:
        """:func:`encode_transform_stamped` with these frames (the same bytes, one ``struct.pack``): ``pq`` the 7
        numbers (px, py, pz, qx, qy, qz, qw)."""
        sec, nanosec = divmod(int(stamp_ns), 1_000_000_000)
        return self._struct.pack(_CDR_LE, sec, nanosec, self._frames, *pq)

    def read(self, data: bytes):
        """(stamp ns, (px, py, pz, qx, qy, qz, qw) floats) of a payload with the expected frames, or None."""
        if (len(data) != self._size or data[:2] != _CDR_LE[:2] or not data.startswith(self._frame, 12)
                or not data.startswith(self._child, self._child_at)):
            return None
        return _stamp_ns(data), _SEVEN.unpack_from(data, self._at)


def encode_pose_array(stamp_ns: int, frame_id: str, pq) -> bytes:
    """geometry_msgs/PoseArray as CDR from (n, 7) rows (px, py, pz, qx, qy, qz, qw)."""
    pq = np.asarray(pq, dtype="<f8").reshape(-1, 7)
    out = _Out(stamp_ns)
    out.string(frame_id)
    out.u32(len(pq))
    if len(pq):
        out.align(8)
        out.raw(pq.tobytes())
    return bytes(out.b)


def _pose_block(data: bytes):
    """(offset of the pose count, offset of the first pose, count) of a plain-CDR PoseArray."""
    (n,) = _U32.unpack_from(data, 12)
    o = 16 + n
    o += (4 - o) % 4
    (count,) = _U32.unpack_from(data, o)
    first = o + 4
    first += (4 - first) % 8
    return o, first, count


def chain_header(data: bytes):
    """(stamp ns, number of poses) of a serialized PoseArray, without decoding the poses."""
    if not _plain_cdr(data):
        stamp, _, pq = decode_pose_array(data)
        return stamp, len(pq)
    return _stamp_ns(data), _pose_block(data)[2]


def decode_pose_array(data: bytes):
    """CDR PoseArray -> (stamp ns, frame_id, (n, 7) rows px, py, pz, qx, qy, qz, qw)."""
    if not _plain_cdr(data):
        from geometry_msgs.msg import PoseArray

        m = _deserialize(data, PoseArray)
        pq = np.array([[p.position.x, p.position.y, p.position.z, p.orientation.x, p.orientation.y,
                        p.orientation.z, p.orientation.w] for p in m.poses]).reshape(-1, 7)
        return m.header.stamp.sec * 1_000_000_000 + m.header.stamp.nanosec, m.header.frame_id, pq
    r = _In(data)
    frame = r.string()
    _, first, count = _pose_block(data)
    if count == 0:
        return _stamp_ns(data), frame, np.empty((0, 7))
    pq = np.frombuffer(data, dtype="<f8", count=7 * count, offset=first).reshape(count, 7)
    return _stamp_ns(data), frame, pq


def chain_append(data: bytes, pq) -> bytes:
    """The PoseArray ``data`` (CDR) with one more pose (7,) appended, same header: one hop of the chain.

    The poses already in it are copied as bytes, never decoded.
    """
    if not _plain_cdr(data):
        stamp, frame, poses = decode_pose_array(data)
        return encode_pose_array(stamp, frame, np.vstack([poses, np.reshape(pq, (1, 7))]))
    o, first, count = _pose_block(data)
    end = first + 56 * count
    mid = data[o + 4:end]
    mid += b"\0" * (end - o - 4 - len(mid))            # an empty array may end before the alignment
    return b"".join((data[:o], _U32.pack(count + 1), mid, np.asarray(pq, dtype="<f8").tobytes()))


# --------------------------------------------------------------------------- single poses and vectors

def _encode_stamped(stamp_ns: int, frame_id: str, values) -> bytes:
    """CDR of a std_msgs/Header followed by fixed float64 fields (PoseStamped, Vector3Stamped)."""
    out = _Out(stamp_ns)
    out.string(frame_id)
    out.doubles(values, seq=False)
    return bytes(out.b)


def _decode_stamped(data: bytes, fields: struct.Struct):
    """(stamp ns, frame_id, the float64 fields as a tuple) of a plain-CDR header + fixed doubles."""
    frame, o = _header_end(data)
    o += (4 - o) % 8
    return _stamp_ns(data), frame, fields.unpack_from(data, o)


def _header_end(data: bytes):
    """(frame_id, offset after it) of a plain-CDR message that starts with a std_msgs/Header."""
    (n,) = _U32.unpack_from(data, 12)
    return data[16:16 + n - 1].decode(), 16 + n


def encode_pose_stamped(stamp_ns: int, frame_id: str, pq) -> bytes:
    """geometry_msgs/PoseStamped as CDR from (px, py, pz, qx, qy, qz, qw)."""
    return _encode_stamped(stamp_ns, frame_id, pq)


def decode_pose_stamped(data: bytes):
    """CDR PoseStamped -> (stamp ns, frame_id, (px, py, pz, qx, qy, qz, qw) tuple of floats).

    :raises Exception: on an undecodable payload (the callers reject it).
    """
    if not _plain_cdr(data):
        from geometry_msgs.msg import PoseStamped

        m = _deserialize(data, PoseStamped)
        p, q = m.pose.position, m.pose.orientation
        return (m.header.stamp.sec * 1_000_000_000 + m.header.stamp.nanosec, m.header.frame_id,
                (p.x, p.y, p.z, q.x, q.y, q.z, q.w))
    return _decode_stamped(data, _SEVEN)


def encode_vector3_stamped(stamp_ns: int, frame_id: str, v) -> bytes:
    """geometry_msgs/Vector3Stamped as CDR from (x, y, z)."""
    return _encode_stamped(stamp_ns, frame_id, v)


def decode_vector3_stamped(data: bytes):
    """CDR Vector3Stamped -> (stamp ns, frame_id, (x, y, z) tuple of floats)."""
    if not _plain_cdr(data):
        from geometry_msgs.msg import Vector3Stamped

        m = _deserialize(data, Vector3Stamped)
        v = m.vector
        return m.header.stamp.sec * 1_000_000_000 + m.header.stamp.nanosec, m.header.frame_id, (v.x, v.y, v.z)
    return _decode_stamped(data, _THREE)


def pose_row_problem(pq, tol: float) -> str | None:
    """None if (px, py, pz, qx, qy, qz, qw) is a pose (finite, | ||q|| - 1 | <= tol), else a one-line reason
    (worded as :func:`octo_ros.ros.conversions.check_pose`)."""
    x = [float(v) for v in pq]
    if not all(map(math.isfinite, x[:3])):
        return f"position ({x[0]}, {x[1]}, {x[2]}) holds NaN or inf"
    if not all(map(math.isfinite, x[3:])):
        return f"quaternion {tuple(x[3:])} holds NaN or inf"
    norm = math.sqrt(x[3] * x[3] + x[4] * x[4] + x[5] * x[5] + x[6] * x[6])
    if abs(norm - 1.0) > tol:
        return f"non-unit quaternion, |q| = {norm:.9g} (tolerance {tol:g})"
    return None


def pose_stamped_problem(frame: str, pq, frame_id: str, tol: float) -> str | None:
    """None if a decoded PoseStamped (frame, pq) is a pose in ``frame_id``, else a one-line reason (the frame,
    or the pose's reason as :func:`pose_row_problem` words it)."""
    if frame != frame_id:
        return f"frame_id {frame!r}, expected {frame_id!r}"
    return pose_row_problem(pq, tol)


# --------------------------------------------------------------------------- diagnostics


class Status(NamedTuple):
    """One diagnostic_msgs/DiagnosticStatus as plain values (what :func:`decode_diagnostic_array` gives and
    :func:`encode_diagnostic_array` takes)."""

    level: int          #: 0 OK, 1 WARN, 2 ERROR, 3 STALE
    name: str
    message: str
    hardware_id: str
    values: tuple       #: ((key, value), ...) strings, in order


def encode_diagnostic_array(stamp_ns: int, statuses) -> bytes:
    """diagnostic_msgs/DiagnosticArray as CDR (empty frame_id) from :class:`Status` tuples.

    The strings go in a group at a time (:func:`_put_strings`; the controller's report of every state has some
    sixty): :class:`_Out`'s three calls per string cost twice the encoding.
    """
    b = bytearray(_CDR_LE + _stamp_bytes(stamp_ns))
    b += b"\x01\x00\x00\x00\x00\x00\x00\x00" + _U32.pack(len(statuses))   # frame_id "", padding, count
    for st in statuses:
        b.append(int(st.level) & 0xFF)
        _put_strings(b, (st.name, st.message, st.hardware_id))
        b += _PADS[-len(b) % 4]
        b += _U32.pack(len(st.values))
        _put_strings(b, [text for kv in st.values for text in kv])
    return bytes(b)


def _put_strings(b: bytearray, texts):
    """Append CDR strings (each 4-aligned: length with its NUL, the UTF-8 bytes, NUL) to ``b``."""
    for text in texts:
        d = text.encode()
        b += _PADS[-len(b) % 4]
        b += _U32.pack(len(d) + 1)
        b += d
        b.append(0)


_PADS = (b"", b"\0", b"\0\0", b"\0\0\0")


def decode_diagnostic_array(data: bytes):
    """CDR DiagnosticArray -> (stamp ns, [:class:`Status`, ...]).

    :raises Exception: on an undecodable payload.
    """
    if not _plain_cdr(data):
        from diagnostic_msgs.msg import DiagnosticArray

        m = _deserialize(data, DiagnosticArray)
        sts = [Status(st.level[0] if isinstance(st.level, (bytes, bytearray)) else int(st.level), st.name,
                      st.message, st.hardware_id, tuple((kv.key, kv.value) for kv in st.values)) for st in m.status]
        return m.header.stamp.sec * 1_000_000_000 + m.header.stamp.nanosec, sts
    r = _In(data)
    r.string()
    sts = []
    for _ in range(r.u32()):
        level = r.b[r.o]
        r.o += 1
        name, message, hw = r.string(), r.string(), r.string()
        values = tuple((r.string(), r.string()) for _ in range(r.u32()))
        sts.append(Status(level, name, message, hw, values))
    return _stamp_ns(data), sts
