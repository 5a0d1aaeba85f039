"""The ROS 2 node graph of the arm (DESIGN.md section 3): thin rclpy wrappers around the ROS-free library.

Nodes (namespace ``/octo`` by default; every topic name below is relative to it except ``/clock`` and
``/diagnostics``):

===================  =========================================  ============================================
node                 subscribes                                 publishes
===================  =========================================  ============================================
``simulator``        ``segment_NN/leg_velocity_cmd`` (all N),   ``/clock``, ``segment_NN/joint_states``,
                     ``controller/path``                        ``simulator/tip_pose``, ``simulator/reference``,
                                                                ``arm_markers``, ``/diagnostics``
``segment_NN``       ``segment_NN/joint_states``,               ``segment_NN/local_pose``, ``segment_NN/chain``,
                     ``segment_{NN-1}/local_pose``,             ``/diagnostics``
                     ``segment_{NN+1}/local_pose``,
                     ``segment_{NN-1}/chain``
``tip_vision``       ``simulator/tip_pose``                     ``tip_vision/tip_pose``
``controller``       ``segment_{N}/chain``,                     ``segment_NN/leg_velocity_cmd``,
                     ``tip_vision/tip_pose``, ``controller/path``  ``controller/target``, ``controller/tip_error``,
                                                                ``/diagnostics``
===================  =========================================  ============================================

This module holds what every node shares: the topic names, the QoS profiles, the stamp <-> step-time rule,
the SIGINT-safe ``main`` of a node run alone, and the wire codecs of the per-cycle streams.

Wire codecs: the lock-step cycle moves about 6N messages per step (joint states, neighbour poses, chain
hops, commands), and building and parsing rclpy message objects costs tens of microseconds each, the
chain relay O(N^2) Pose objects per cycle. The streams whose payload is a few float64 are therefore
written and read as serialized CDR (``publish(bytes)`` / ``create_subscription(..., raw=True)``) by the
functions ``encode_*`` / ``decode_*`` / :func:`chain_append` below. The types on the wire stay the
standard ones (sensor_msgs/JointState, geometry_msgs/TransformStamped, geometry_msgs/PoseArray), so every
other subscriber (``ros2 topic echo``, RViz) sees ordinary messages, and any standard publisher can talk to
the nodes: a payload that is not little-endian plain CDR is parsed by rclpy's deserializer instead.
"""
from __future__ import annotations

import argparse
import signal
import struct
import sys
import threading

import numpy as np

__all__ = [
    "DEFAULT_NAMESPACE", "EXECUTORS", "WORLD_FRAME", "BASE_FRAME", "segment_name", "segment_topic", "segment_frame",
    "state_qos", "latched_qos", "step_seconds", "make_executor", "default_use_sim_time", "StopFlag", "node_main",
    "quaternion_xyzw", "matrix_pq", "pose_stamped_msg", "joint_names_blob", "encode_joint_state",
    "decode_joint_state", "decode_leg_values", "encode_transform_stamped", "decode_transform_stamped",
    "encode_pose_array", "decode_pose_array", "chain_append", "chain_header", "pq_to_matrices",
]

#: Namespace of the graph when none is given.
DEFAULT_NAMESPACE = "/octo"
#: Executors the launcher and the standalone nodes can spin on.
EXECUTORS = ("events", "single")
#: Frame of the world (ground truth, tip measurement, targets, markers).
WORLD_FRAME = "world"
#: Frame of the arm's base F_0 (the parent of segment_01).
BASE_FRAME = "base"

SIMULATOR_TIP = "simulator/tip_pose"
SIMULATOR_REFERENCE = "simulator/reference"
MARKERS = "arm_markers"
VISION_TIP = "tip_vision/tip_pose"
CONTROLLER_TARGET = "controller/target"
CONTROLLER_ERROR = "controller/tip_error"
CONTROLLER_PATH = "controller/path"
DIAGNOSTICS = "/diagnostics"
CLOCK = "/clock"


def segment_name(i: int) -> str:
    """Node name of segment ``i`` (1-based): ``segment_05``."""
    return f"segment_{int(i):02d}"


def segment_topic(i: int, leaf: str) -> str:
    """Relative topic ``segment_NN/<leaf>`` of segment ``i`` (leaf: joint_states, local_pose, chain,
    leg_velocity_cmd)."""
    return f"{segment_name(i)}/{leaf}"


def segment_frame(i: int) -> str:
    """Frame of the end plate of segment ``i`` (``segment_NN``); ``base`` for i = 0."""
    return BASE_FRAME if i == 0 else segment_name(i)


def state_qos(depth: int = 100):
    """QoS of every stream of the graph: reliable, volatile, keep-last ``depth``.

    In lock-step at most one message per topic is in flight per cycle (plus the start-up resends), so any
    depth >= 2 never drops; the default leaves room for observers that lag (the recorder).
    """
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=int(depth), reliability=ReliabilityPolicy.RELIABLE,
                      durability=DurabilityPolicy.VOLATILE)


def latched_qos():
    """QoS of the reference path: reliable, transient-local, depth 1 (late subscribers get the last one)."""
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1, reliability=ReliabilityPolicy.RELIABLE,
                      durability=DurabilityPolicy.TRANSIENT_LOCAL)


def step_seconds(ns: int, dt: float) -> float:
    """Simulated time of a stamp, s: ``k * dt`` when the stamp is step k of period ``dt`` (to 1 ns), the
    nanoseconds as seconds otherwise.

    The simulator's time is ``k * dt`` (ArmSimulator.t) and travels as integer nanoseconds; recovering
    ``k * dt`` exactly (not ``ns * 1e-9``) keeps a lock-step run bit-equal to the ROS-free loop.
    """
    k = round(ns * 1e-9 / dt)
    t = k * dt
    return t if abs(t * 1e9 - ns) <= 1.0 else ns * 1e-9


def make_executor(kind: str = "events", context=None):
    """An rclpy executor: ``events`` (rclpy.experimental.EventsExecutor) or ``single``
    (SingleThreadedExecutor)."""
    if kind == "events":
        from rclpy.experimental import EventsExecutor

        # EventsExecutor() calls faulthandler.enable(), which needs sys.stderr to have a file descriptor;
        # under a captured stderr (pytest's capsys, a notebook) lend it the process's real one
        try:
            sys.stderr.fileno()
        except (AttributeError, ValueError, OSError):
            saved, sys.stderr = sys.stderr, sys.__stderr__
            try:
                return EventsExecutor(context=context)
            finally:
                sys.stderr = saved
        return EventsExecutor(context=context)
    if kind == "single":
        from rclpy.executors import SingleThreadedExecutor

        return SingleThreadedExecutor(context=context)
    raise ValueError(f"unknown executor {kind!r}; valid: {', '.join(EXECUTORS)}")


def default_use_sim_time(node) -> None:
    """Switch ``use_sim_time`` on unless it was given at start-up (``-p use_sim_time:=false``).

    rclpy keeps the start-up overrides in ``node._parameter_overrides`` (no public accessor, as in
    :mod:`octo_ros.nodes.params`).
    """
    from rclpy.parameter import Parameter

    if "use_sim_time" not in getattr(node, "_parameter_overrides", {}):
        node.set_parameters([Parameter("use_sim_time", Parameter.Type.BOOL, True)])


class StopFlag:
    """SIGINT / SIGTERM as a flag instead of an exception.

    A KeyboardInterrupt raised inside a callback is caught and logged as FATAL with a stack by the
    EventsExecutor; with this handler installed the spin loops check ``flag`` between callbacks and end
    cleanly. A second signal raises KeyboardInterrupt at once. Use as a context manager (the previous
    handlers come back on exit); outside the main thread it installs nothing.
    """

    def __init__(self):
        self.flag = False
        self.signum = None
        self._old = {}

    def _handler(self, signum, frame):
        if self.flag:
            raise KeyboardInterrupt
        self.flag, self.signum = True, signum

    def __enter__(self):
        if threading.current_thread() is threading.main_thread():
            for sig in (signal.SIGINT, signal.SIGTERM):
                self._old[sig] = signal.signal(sig, self._handler)
        return self

    def __exit__(self, *exc):
        for sig, old in self._old.items():
            signal.signal(sig, old if old is not None else signal.SIG_DFL)
        self._old.clear()
        return False


def node_main(factory, args=None, prog="node", description=""):
    """Run one node alone: ``python -m octo_ros.nodes.X [--executor events|single] --ros-args ...``.

    :param factory: callable(context) -> Node (raises ValueError, one line, for bad parameters).
    :param args: the command line (default ``sys.argv``).
    :return: exit code: 0 after Ctrl-C / shutdown, 2 for bad parameters.

    Ctrl-C (KeyboardInterrupt) and an external shutdown (ExternalShutdownException) end the spin without a
    traceback; the node is destroyed and the context shut down.
    """
    import rclpy
    from rclpy.executors import ExternalShutdownException
    from rclpy.utilities import remove_ros_args

    args = list(sys.argv if args is None else args)
    parser = argparse.ArgumentParser(prog=prog, description=description)
    parser.add_argument("--executor", choices=EXECUTORS, default="events", help="rclpy executor (default events)")
    opts = parser.parse_args(remove_ros_args(args)[1:])
    from rclpy.signals import SignalHandlerOptions

    context = rclpy.Context()
    node = None
    executor = None
    with StopFlag() as stop:
        try:
            rclpy.init(args=args, context=context, signal_handler_options=SignalHandlerOptions.NO)
            try:
                node = factory(context)
            except ValueError as exc:
                sys.stderr.write(f"{prog}: error: {' '.join(str(exc).split())}\n")
                return 2
            executor = make_executor(opts.executor, context)
            executor.add_node(node)
            # EventsExecutor.spin() of rclpy 7.1.6 busy-loops without running callbacks and ignores
            # signals (measured); spin_once in a loop works with both executors
            while context.ok() and not stop.flag:
                executor.spin_once(timeout_sec=0.1)
        except (KeyboardInterrupt, ExternalShutdownException):
            pass
        finally:
            if executor is not None:
                try:
                    executor.shutdown()
                except Exception:  # noqa: BLE001 - teardown after Ctrl-C must not raise
                    pass
            if node is not None:
                node.destroy_node()
            rclpy.try_shutdown(context=context)
    return 0


# --------------------------------------------------------------------------- wire codecs (plain CDR, LE)

_CDR_LE = b"\x00\x01\x00\x00"   # encapsulation: plain CDR, little endian, no options
_I32U32 = struct.Struct("<iI")
_U32 = struct.Struct("<I")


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


def _plain_cdr(data: bytes) -> bool:
    return len(data) >= 12 and data[:2] == _CDR_LE[:2]


def _stamp_ns(data: bytes) -> int:
    sec, nanosec = _I32U32.unpack_from(data, 4)
    return sec * 1_000_000_000 + nanosec


def _deserialize(data: bytes, msg_type):
    from rclpy.serialization import deserialize_message

    return deserialize_message(data, msg_type)


def quaternion_xyzw(R) -> tuple:
    """Unit quaternion (x, y, z, w), w >= 0, of one rotation matrix (3, 3): Shepperd's method on Python
    floats, the same branch rule as :func:`octo_ros.kinematics.quaternion.rotation_to_quaternion` (which
    costs ~50 us per call through numpy for a single matrix; this ~3 us)."""
    (r00, r01, r02), (r10, r11, r12), (r20, r21, r22) = R[0, :3].tolist(), R[1, :3].tolist(), R[2, :3].tolist()
    tr = r00 + r11 + r22
    m = max(tr, r00, r11, r22)
    if m == tr:
        q = (r21 - r12, r02 - r20, r10 - r01, 1.0 + tr)
    elif m == r00:
        q = (1.0 + r00 - r11 - r22, r01 + r10, r02 + r20, r21 - r12)
    elif m == r11:
        q = (r01 + r10, 1.0 - r00 + r11 - r22, r12 + r21, r02 - r20)
    else:
        q = (r02 + r20, r12 + r21, 1.0 - r00 - r11 + r22, r10 - r01)
    n = (q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3]) ** 0.5
    if q[3] < 0.0:
        n = -n
    return (q[0] / n, q[1] / n, q[2] / n, q[3] / n)


def matrix_pq(T) -> np.ndarray:
    """(4, 4) transform -> (7,) row (px, py, pz, qx, qy, qz, qw) as it travels in a Pose/Transform."""
    return np.array(T[:3, 3].tolist() + list(quaternion_xyzw(T)))


def pose_stamped_msg(T, stamp_ns: int, frame_id: str):
    """(4, 4) transform -> geometry_msgs/PoseStamped (via :func:`quaternion_xyzw`)."""
    from geometry_msgs.msg import Point, Pose, PoseStamped, Quaternion
    from std_msgs.msg import Header

    from .conversions import ns_to_time

    x, y, z, w = quaternion_xyzw(T)
    px, py, pz = T[:3, 3].tolist()
    return PoseStamped(header=Header(stamp=ns_to_time(stamp_ns), frame_id=frame_id),
                       pose=Pose(position=Point(x=px, y=py, z=pz), orientation=Quaternion(x=x, y=y, z=z, w=w)))


def pq_to_matrices(pq: np.ndarray) -> np.ndarray:
    """(n, 7) rows (px, py, pz, qx, qy, qz, qw) -> (n, 4, 4) transforms (checked: finite, unit quaternions).

    :raises ValueError: (one line) naming the first bad row.
    """
    from ..kinematics.quaternion import DEFAULT_UNIT_TOL, quaternion_to_rotation

    pq = np.asarray(pq, dtype=float).reshape(-1, 7)
    ok = np.all(np.isfinite(pq), axis=1)
    if not ok.all():
        raise ValueError(f"pose {int(np.argmin(ok))} holds NaN or inf")
    norm = np.linalg.norm(pq[:, 3:], axis=1)
    if len(pq) and np.any(np.abs(norm - 1.0) > DEFAULT_UNIT_TOL):
        bad = int(np.argmax(np.abs(norm - 1.0)))
        raise ValueError(f"pose {bad}: non-unit quaternion, |q| = {norm[bad]:.9g}")
    T = np.zeros((len(pq), 4, 4))
    T[:, :3, :3] = quaternion_to_rotation(pq[:, 3:])
    T[:, :3, 3] = pq[:, :3]
    T[:, 3, 3] = 1.0
    return T


def encode_joint_state(stamp_ns: int, names_blob: bytes, position=None, velocity=None) -> bytes:
    """sensor_msgs/JointState as CDR: empty frame_id, the pre-encoded names (:func:`joint_names_blob`),
    position (m) and velocity (m/s) arrays (None: empty), no effort."""
    out = _Out(stamp_ns)
    out.raw(names_blob)
    out.doubles(() if position is None else position)
    out.doubles(() if velocity is None else velocity)
    out.u32(0)
    return bytes(out.b)


def joint_names_blob(names) -> bytes:
    """The CDR bytes of an empty frame_id and the name sequence of a JointState (for encode_joint_state)."""
    out = _Out(0)
    out.string("")
    out.u32(len(names))
    for n in names:
        out.string(n)
    return bytes(out.b[12:])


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
