"""A recorder node: every topic of a run into a rosbag2 bag with MCAP storage, flushed often.

:class:`Recorder` polls the ROS graph (``get_topic_names_and_types``) and subscribes, with
``raw=True``, to each topic of the run's namespace, ``/clock``, ``/diagnostics`` and any extra topic
given; it writes the CDR bytes as they arrive, stamped with its receive time on the ROS clock (sim
time by default: the simulator's ``/clock``) as MCAP log time, and with the system-clock receive time
(ns since the epoch) as MCAP publish time. The subscription QoS follows the publishers found
(reliable unless one is best effort; transient_local if all are, so that latched topics such as
``run_info`` arrive), with a deep keep-last history. The bag is flushed on a steady-clock timer,
so a killed recorder loses at most the last ``flush_period`` s (or one chunk, 256 KiB); ``close()``
writes the index and ``metadata.yaml``.

Run-time settings travel in the bag too: :func:`publish_run_info` latches a std_msgs/String with the
run's settings as JSON on ``<namespace>/run_info``; :mod:`octo_ros.recording.replay` reads it back.

Segment frames for Foxglove and RViz (:class:`TfWriter`): the PyPI ROS wheels carry no tf2_msgs, so the
live graph publishes no ``/tf``; the recorder writes it into the bag instead, from the distal segment's
``segment_NN/chain`` (the N local poses of state k): one tf2_msgs/msg/TFMessage per state on ``/tf``, stamped
with the state's stamp, holding all N + 1 transforms ``world -> base`` (G_T_0, Eq. 8's base) and
``segment_{i-1} -> segment_i`` (i-1_T_i; segment_00 is ``base``), so that composing them gives Eq. 8's
chain. ``/tf_static`` holds once, latched, the frames fixed for the whole run: ``segment_NN -> tip``
(identity; the point ``simulator/tip_pose``, the tip marker and the controller's target refer to). The
number of segments comes from the run_info's ``arm.segments`` (or the ``tf_segments`` argument); without
it no /tf is written. A segment bridged by its neighbour (an all-NaN pose in the chain) keeps its last
pose, as the run record does. The message types come from rosbags' Jazzy typestore.

In-process use (the launcher)::

    rec = add_recorder(executor, "runs/ellipse", namespace="/octo", context=context)
    rec.wait_until_ready()           # all topics seen so far are subscribed and matched
    ...                              # spin the run
    rec.drain(executor)              # the last messages still queued
    rec.close()                      # at the end, on Ctrl-C too

As its own process (multi-process runs; SIGINT/SIGTERM close the bag once nothing new has come for
``STOP_QUIET`` s, within ``STOP_TIMEOUT`` s; a second signal closes it at once)::

    python -m octo_ros.recording.recorder runs/ellipse --namespace /octo
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Iterable, Mapping, Optional

import numpy as np
from rclpy.clock import Clock, ClockType
from rclpy.duration import Duration
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from std_msgs.msg import String

from octo_ros.kinematics.quaternion import matrix_pq
from octo_ros.recording.bag import (
    DEFAULT_CHUNK_SIZE,
    BagError,
    BagWriter,
    jazzy_typestore,
    message_class,
    qos_from_rclpy,
)
from octo_ros.ros.names import WORLD_FRAME, segment_frame, segment_topic
from octo_ros.ros.wire import decode_pose_array

__all__ = [
    "DEFAULT_EXCLUDE",
    "RUN_INFO_FORMAT",
    "RUN_INFO_QOS",
    "RUN_INFO_TYPE",
    "TF_STATIC_TOPIC",
    "TF_TOPIC",
    "TF_TYPE",
    "TIP_FRAME",
    "Recorder",
    "TfWriter",
    "add_recorder",
    "publish_run_info",
    "run_info_dict",
    "run_info_topic",
]

#: Topics never recorded unless named in ``extra_topics``.
DEFAULT_EXCLUDE = ("/rosout", "/parameter_events")

#: Type of the run_info topic.
RUN_INFO_TYPE = "std_msgs/msg/String"

#: QoS of run_info: one latched sample, delivered to late subscribers (recorders, replays).
RUN_INFO_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST,
    depth=1,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.TRANSIENT_LOCAL,
)


#: Topics and type of the segment frames the recorder writes (tf2's names).
TF_TOPIC = "/tf"
TF_STATIC_TOPIC = "/tf_static"
TF_TYPE = "tf2_msgs/msg/TFMessage"
#: The frame of the tip, fixed to the distal segment's end plate (on /tf_static).
TIP_FRAME = "tip"
#: QoS offered on /tf and /tf_static, as tf2_ros's broadcasters offer them (ros2 bag play uses these).
TF_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=100, reliability=ReliabilityPolicy.RELIABLE,
                    durability=DurabilityPolicy.VOLATILE)
TF_STATIC_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1, reliability=ReliabilityPolicy.RELIABLE,
                           durability=DurabilityPolicy.TRANSIENT_LOCAL)


def _base_pose(values: Mapping) -> np.ndarray:
    """G_T_0 of the arm the parameter values describe (identity when they describe none)."""
    from octo_ros.spec.settings import arm_from

    try:
        return arm_from(values).G_T_0
    except (ValueError, TypeError, KeyError):
        return np.eye(4)


def _norm_ns(namespace: str) -> str:
    ns = "/" + namespace.strip("/")
    return ns


def run_info_topic(namespace: str = "/octo") -> str:
    """The run_info topic of a namespace: ``/octo`` -> ``/octo/run_info``."""
    ns = _norm_ns(namespace)
    return ("" if ns == "/" else ns) + "/run_info"


def _jsonable(value):
    if isinstance(value, dict):
        return {str(k): _jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_jsonable(v) for v in value]
    if isinstance(value, np.ndarray):
        return _jsonable(value.tolist())
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, Path):
        return str(value)
    if isinstance(value, (str, int, float, bool)) or value is None:
        return value
    if hasattr(value, "__dataclass_fields__"):
        return _jsonable({k: getattr(value, k) for k in value.__dataclass_fields__})
    return str(value)


#: Format tag of the run_info JSON.
RUN_INFO_FORMAT = "octo_ros.run_info/1"


def run_info_dict(settings, **extra) -> dict:
    """The run_info JSON of a run: from RunSettings (``values``, ``info``, ``dt``, ``time_limit``) or a mapping.

    :param settings: :class:`octo_ros.cli.common.RunSettings` (or any object with ``values``, ``info``,
        ``dt``, ``time_limit``), or a mapping used as it is.
    :param extra: more top-level entries, e.g. ``graph={"realtime": False, "namespace": "/octo", ...}``.
    :return: a JSON-ready dict with ``format`` = :data:`RUN_INFO_FORMAT`.
    """
    if isinstance(settings, Mapping):
        out = dict(settings)
    else:
        out = {
            "values": dict(settings.values),
            "info": dict(settings.info),
            "dt": float(settings.dt),
            "time_limit": float(settings.time_limit),
        }
    out.setdefault("format", RUN_INFO_FORMAT)
    out.update(extra)
    return _jsonable(out)


def publish_run_info(node: Node, settings, namespace: Optional[str] = None, **extra):
    """Latch the run's settings (JSON) on ``<namespace>/run_info`` for recorders and replays.

    One call before the run starts; keep the node alive for the run (the publisher holds the sample
    for late subscribers: transient_local, depth 1).

    :param node: any node of the run (its publisher carries the sample).
    :param settings: RunSettings or a JSON-ready mapping (see :func:`run_info_dict`; numpy values,
        tuples, Paths and dataclasses are converted); :mod:`octo_ros.recording.replay` rebuilds the arm,
        controller and reference from it.
    :param namespace: the run's namespace (default: the node's).
    :param extra: more entries (``graph={...}``: realtime, namespace, executor, processes).
    :return: the publisher.
    """
    topic = run_info_topic(node.get_namespace() if namespace is None else namespace)
    pub = node.create_publisher(String, topic, RUN_INFO_QOS)
    pub.publish(String(data=json.dumps(run_info_dict(settings, **extra), sort_keys=True)))
    return pub


class TfWriter:
    """Writes the segment frames of a run into a bag: ``/tf`` per state, ``/tf_static`` once (module docstring).

    :param writer: the open :class:`~octo_ros.recording.bag.BagWriter`.
    :param N: number of segments.
    :param G_T_0: (4, 4) pose of the base in the world (the arm's ``G_T_0``), m.
    :param typestore: rosbags' Jazzy typestore.
    """

    def __init__(self, writer, N: int, G_T_0=None, typestore=None) -> None:
        self.N = int(N)
        self.store = typestore or jazzy_typestore()
        types = self.store.types
        self._Time = types["builtin_interfaces/msg/Time"]
        self._Header = types["std_msgs/msg/Header"]
        self._TS = types["geometry_msgs/msg/TransformStamped"]
        self._Transform = types["geometry_msgs/msg/Transform"]
        self._Vector3 = types["geometry_msgs/msg/Vector3"]
        self._Quaternion = types["geometry_msgs/msg/Quaternion"]
        self._TF = types[TF_TYPE]
        #: parent and child of the N + 1 transforms of a state: world -> base, base -> segment_01, ...
        self.frames = [(WORLD_FRAME, segment_frame(0))] + [(segment_frame(i - 1), segment_frame(i))
                                                           for i in range(1, self.N + 1)]
        self.base_pq = matrix_pq(np.eye(4) if G_T_0 is None else np.asarray(G_T_0, dtype=float))
        self._writer = writer
        self._tf = writer.add_connection(TF_TOPIC, TF_TYPE, typestore=self.store,
                                         offered_qos_profiles=[qos_from_rclpy(TF_QOS)])
        self._static = writer.add_connection(TF_STATIC_TOPIC, TF_TYPE, typestore=self.store,
                                             offered_qos_profiles=[qos_from_rclpy(TF_STATIC_QOS)])
        self._static_written = False
        self._last_pq: Optional[np.ndarray] = None
        self._last_stamp = -1
        self.count = 0  #: /tf messages written

    def message(self, stamp_ns: int, rows, frames) -> object:
        """A TFMessage (rosbags dataclass) of transforms ``frames[i] = (parent, child)`` with ``rows[i]`` =
        (px, py, pz, qx, qy, qz, qw), all stamped ``stamp_ns``."""
        sec, nsec = divmod(int(stamp_ns), 1_000_000_000)
        stamp = self._Time(sec=sec, nanosec=nsec)
        V, Q, TS, Tr, H = self._Vector3, self._Quaternion, self._TS, self._Transform, self._Header
        return self._TF(transforms=[
            TS(header=H(stamp=stamp, frame_id=parent), child_frame_id=child,
               transform=Tr(translation=V(x=r[0], y=r[1], z=r[2]), rotation=Q(x=r[3], y=r[4], z=r[5], w=r[6])))
            for (parent, child), r in zip(frames, rows)])

    def write_chain(self, data: bytes, log_time: int, publish_time: Optional[int] = None) -> bool:
        """The /tf of one state from the distal segment's serialized chain (PoseArray of the N local poses).

        :return: True if written (False: not N poses, a state already written (a lock-step resend), or a gap
            before any pose of that segment was known).
        """
        stamp, _, pq = decode_pose_array(data)
        pq = np.array(pq, dtype=float)  # a copy: the decoded rows may be a read-only view of the message
        if pq.shape != (self.N, 7) or stamp <= self._last_stamp:
            return False
        gaps = np.all(np.isnan(pq), axis=1)
        if gaps.any():
            if self._last_pq is None:
                return False
            pq[gaps] = self._last_pq[gaps]
        self._last_pq, self._last_stamp = pq, stamp
        if not self._static_written:
            self.write_static(stamp, log_time, publish_time)
        rows = [self.base_pq.tolist()] + pq.tolist()
        cdr = self.store.serialize_cdr(self.message(stamp, rows, self.frames), TF_TYPE)
        self._writer.write(self._tf, log_time, cdr, publish_time)
        self.count += 1
        return True

    def write_static(self, stamp_ns: int, log_time: int, publish_time: Optional[int] = None) -> None:
        """The fixed frames, once: ``segment_NN -> tip`` (identity)."""
        rows = [[0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0]]
        msg = self.message(stamp_ns, rows, [(segment_frame(self.N), TIP_FRAME)])
        self._writer.write(self._static, log_time, self.store.serialize_cdr(msg, TF_TYPE), publish_time)
        self._static_written = True


class Recorder(Node):
    """Records the topics of a run into a rosbag2 bag (MCAP storage) at ``path``.

    :param namespace: the run's namespace; every topic under it is recorded ("/" records everything).
    :param path: the bag directory to create (it must not exist, or be an empty directory).
    :param extra_topics: more topics to record (absolute names), besides the namespace,
        ``/clock`` and ``/diagnostics``.
    :param exclude: topics never recorded (unless listed in ``extra_topics``).
    :param topics: {topic: type ``pkg/msg/Type``} to subscribe right away, before discovery sees them.
    :param use_sim_time: receive times from ``/clock`` (True) or the system clock.
    :param poll_period: s (steady clock) between polls of the graph for new topics.
    :param flush_period: s (steady clock) between flushes of the bag to the OS.
    :param chunk_size: bytes (uncompressed) after which an MCAP chunk is closed without waiting.
    :param depth: keep-last history of each subscription (messages queued between executor runs).
    :param node_name: the node's name (in ``namespace``).
    :param context: the rclpy Context (default: the global one).
    :param tf_segments: number of segments N of the run, for ``/tf`` (:class:`TfWriter`); default: learnt
        from the recorded run_info (``values["arm.segments"]``); no /tf without either.
    :param tf_base: (4, 4) G_T_0, the base in the world, for /tf's ``world -> base`` (default: the run_info's
        arm's, else identity).
    :raises BagError: if ``path`` exists and is not an empty directory.
    """

    def __init__(
        self,
        namespace: str,
        path,
        *,
        extra_topics: Iterable[str] = (),
        exclude: Iterable[str] = DEFAULT_EXCLUDE,
        topics: Optional[Mapping[str, str]] = None,
        use_sim_time: bool = True,
        poll_period: float = 0.2,
        flush_period: float = 0.2,
        chunk_size: int = DEFAULT_CHUNK_SIZE,
        depth: int = 200,
        node_name: str = "bag_recorder",
        context=None,
        tf_segments: Optional[int] = None,
        tf_base=None,
    ) -> None:
        path = Path(os.fspath(path))
        if path.is_dir() and not any(path.iterdir()):
            path.rmdir()
        elif path.exists():
            raise BagError(f"{path}: exists already, not overwriting (give a new directory)")
        ns = _norm_ns(namespace)
        super().__init__(
            node_name,
            namespace=ns,
            context=context,
            parameter_overrides=[Parameter("use_sim_time", Parameter.Type.BOOL, bool(use_sim_time))],
        )
        self.path = path
        self._prefix = "/" if ns == "/" else ns + "/"
        self._extra = {"/clock", "/diagnostics", *extra_topics}
        self._exclude = set(exclude) - set(extra_topics)
        self._depth = int(depth)
        self._store = jazzy_typestore()
        self._writer = BagWriter(path, chunk_size=chunk_size)
        self._writer.open()
        self._subs: dict = {}  # topic -> Subscription
        self._types: dict = {}  # topic -> type
        self._counts: dict = {}  # topic -> messages written
        self._skipped: set = set()  # topics that cannot be recorded (warned once)
        self._closed = False
        self._steady = Clock(clock_type=ClockType.STEADY_TIME)
        self._system = Clock(clock_type=ClockType.SYSTEM_TIME)  # wall receive time, as MCAP publish_time
        self._run_info = run_info_topic(ns)
        self.tf: Optional[TfWriter] = None
        self._tf_failed = 0  # chain messages that gave no /tf (unreadable)
        self._tf_chain: Optional[str] = None  # the distal segment's chain topic, once N is known
        if tf_segments is not None:
            self._start_tf(int(tf_segments), tf_base)
        for topic, msgtype in (topics or {}).items():
            self._subscribe(topic, msgtype, [])
        self.poll()
        self._poll_timer = self.create_timer(poll_period, self.poll, clock=self._steady)
        self._flush_timer = self.create_timer(flush_period, self._flush, clock=self._steady)
        self.get_logger().info(f"recording {ns} to {path} ({len(self._subs)} topics so far)")

    # ------------------------------------------------------------------ state

    @property
    def topics(self) -> dict:
        """{topic: type} of the topics being recorded."""
        return dict(self._types)

    @property
    def message_counts(self) -> dict:
        """{topic: messages written so far}."""
        return dict(self._counts)

    @property
    def closed(self) -> bool:
        return self._closed

    def _start_tf(self, N: int, G_T_0=None) -> None:
        """Write /tf from the chain of segment N from now on (a no-op if started, or if /tf is recorded)."""
        if self.tf is not None or N < 1 or TF_TOPIC in self._types or TF_STATIC_TOPIC in self._types:
            return
        self.tf = TfWriter(self._writer, N, G_T_0, self._store)
        self._tf_chain = self._prefix + segment_topic(N, "chain")

    def _write_tf(self, data: bytes, log_time: int, publish_time: int) -> None:
        """/tf of one state; a chain that cannot be read is recorded as it came, without frames (counted)."""
        try:
            self.tf.write_chain(data, log_time, publish_time)
        except Exception as exc:  # noqa: BLE001 - the bag must go on whatever a publisher sends
            self._tf_failed += 1
            if self._tf_failed == 1:
                self.get_logger().warning(f"{TF_TOPIC}: a {self._tf_chain} message gave no frames "
                                          f"({type(exc).__name__}: {exc}); the count is given at close")

    def _on_run_info(self, data: bytes) -> None:
        """Learn N (``arm.segments``) from the recorded run_info, for /tf."""
        from rclpy.serialization import deserialize_message

        try:
            values = json.loads(deserialize_message(data, String).data).get("values", {})
            N = int(values["arm.segments"])
        except (ValueError, TypeError, KeyError, AttributeError):
            return  # run_info of another kind: no /tf
        self._start_tf(N, _base_pose(values))

    def wanted(self, topic: str) -> bool:
        """Whether a topic of the graph is to be recorded."""
        if topic in self._extra:
            return True
        if topic in self._exclude:
            return False
        return topic.startswith(self._prefix)

    def ready(self, topics: Optional[Iterable[str]] = None) -> bool:
        """True once each topic (default: all found so far) is subscribed and matched to its publishers.

        Matching runs in the middleware's threads: no spinning is needed to get there.
        """
        self.poll()
        names = self._subs.keys() if topics is None else list(topics)
        for topic in names:
            sub = self._subs.get(topic)
            if sub is None:
                return False
            want = len(self.get_publishers_info_by_topic(topic))
            if want == 0 or sub.get_publisher_count() < want:
                return False
        return True

    def wait_until_ready(self, topics: Optional[Iterable[str]] = None, timeout: float = 5.0) -> bool:
        """Block (steady clock, no spinning) until :meth:`ready`, or ``timeout`` s; return it.

        Call it after the run's nodes exist and before the run starts, so that no first message is lost.
        """
        deadline = self._steady.now() + Duration(seconds=timeout)
        while not self.ready(topics):
            if self._steady.now() >= deadline:
                missing = [t for t in (topics or self._subs) if not self.ready([t])]
                self.get_logger().warning(f"recorder not matched after {timeout:g} s: {missing[:5]}")
                return False
            self._steady.sleep_for(Duration(seconds=0.01))
        return True

    def drain(self, executor, quiet: float = 0.25, timeout: float = 3.0) -> int:
        """Spin ``executor`` until no message has arrived for ``quiet`` s, or for ``timeout`` s (steady clock).

        Call it when the run has ended and before :meth:`close`: the messages of the last steps may
        still wait in the recorder's queues (the run's own nodes are served first).

        :return: the messages recorded while draining.
        """
        start = total = sum(self._counts.values())
        now = self._steady.now()
        deadline, last_new = now + Duration(seconds=timeout), now
        while not self._closed:
            executor.spin_once(timeout_sec=0.02)
            now, count = self._steady.now(), sum(self._counts.values())
            if count != total:
                total, last_new = count, now
            elif now - last_new >= Duration(seconds=quiet) or now >= deadline:
                break
        return total - start

    # ------------------------------------------------------------------ discovery

    def poll(self) -> None:
        """Look at the graph now and subscribe to every new topic to record (the timer does it periodically)."""
        if self._closed:
            return
        for topic, types in self.get_topic_names_and_types():
            if topic in self._subs or topic in self._skipped or not self.wanted(topic):
                continue
            pubs = self.get_publishers_info_by_topic(topic)
            if not pubs:
                continue  # only subscribers so far: wait for a publisher to learn its QoS
            if len(types) > 1:
                self.get_logger().warning(f"{topic} has several types {types}: recording {types[0]}")
            self._subscribe(topic, types[0], pubs)

    def _qos(self, pubs) -> QoSProfile:
        reliable = all(p.qos_profile.reliability == ReliabilityPolicy.RELIABLE for p in pubs)
        latched = bool(pubs) and all(p.qos_profile.durability == DurabilityPolicy.TRANSIENT_LOCAL for p in pubs)
        return QoSProfile(
            history=HistoryPolicy.KEEP_LAST,
            depth=self._depth,
            reliability=ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT,
            durability=DurabilityPolicy.TRANSIENT_LOCAL if latched else DurabilityPolicy.VOLATILE,
        )

    def _subscribe(self, topic: str, msgtype: str, pubs) -> None:
        cls = message_class(msgtype)
        if cls is None or msgtype not in self._store.fielddefs:
            self._skipped.add(topic)
            self.get_logger().warning(f"not recording {topic}: type {msgtype} unknown here")
            return
        digest = self._store.hash_rihs01(msgtype)
        live = {str(p.topic_type_hash) for p in pubs} - {"", "None"}
        if live and live != {digest}:
            self.get_logger().warning(f"{topic}: publishers' type hash {live} differs from Jazzy's {digest}")
        conn = self._writer.add_connection(
            topic,
            msgtype,
            typestore=self._store,
            offered_qos_profiles=[qos_from_rclpy(p.qos_profile) for p in pubs],
        )
        self._types[topic] = msgtype
        self._counts[topic] = 0

        def callback(data: bytes, conn=conn, topic=topic) -> None:
            if self._closed:
                return
            log_time, publish_time = self.get_clock().now().nanoseconds, self._system.now().nanoseconds
            self._writer.write(conn, log_time, data, publish_time)
            self._counts[topic] += 1
            if topic == self._tf_chain:
                self._write_tf(data, log_time, publish_time)
            elif topic == self._run_info and self.tf is None:
                self._on_run_info(data)

        self._subs[topic] = self.create_subscription(cls, topic, callback, self._qos(pubs), raw=True)

    # ------------------------------------------------------------------ output

    def _flush(self) -> None:
        if not self._closed and self._writer.unflushed:
            self._writer.flush()

    def close(self) -> Path:
        """Stop recording and finalise the bag (index, footer, metadata.yaml); idempotent.

        :return: the bag directory.
        """
        if self._closed:
            return self.path
        self._closed = True
        self._writer.close()
        try:
            for timer in (self._poll_timer, self._flush_timer):
                self.destroy_timer(timer)
            for sub in self._subs.values():
                self.destroy_subscription(sub)
        except Exception as exc:  # after the context's shutdown: nothing left to release
            self.get_logger().debug(f"recorder entities not destroyed: {exc}")
        if self.context.ok():  # after a shutdown the logger's rosout publisher is gone
            total = sum(self._counts.values())
            tf = f", and {self.tf.count} states on {TF_TOPIC}" if self.tf is not None else ""
            self.get_logger().info(f"bag {self.path}: {total} messages on {len(self._counts)} topics{tf}")
            if self._tf_failed:
                self.get_logger().warning(f"{TF_TOPIC}: {self._tf_failed} {self._tf_chain} message(s) gave no frames")
        return self.path

    def destroy_node(self):
        """Close the bag, then destroy the node."""
        try:
            self.close()
        finally:
            super().destroy_node()


def add_recorder(executor, path, namespace: str = "/octo", context=None, run_info=None, **kwargs) -> Recorder:
    """Create a :class:`Recorder` for ``--record DIR`` and add it to an executor.

    Create it after the run's nodes (their topics are subscribed at once), call
    ``wait_until_ready()`` before the run starts, ``drain(executor)`` when it has ended, and
    ``close()`` (or ``destroy_node()``) at the end, on Ctrl-C too.

    :param executor: the rclpy executor that spins the run.
    :param path: the bag directory to create.
    :param namespace: the run's namespace.
    :param context: the rclpy Context of the run (default: the executor's).
    :param run_info: RunSettings or a mapping: published (latched) by the recorder node on
        ``<namespace>/run_info`` and so recorded, for :mod:`octo_ros.recording.replay`; may carry
        ``graph`` details as a mapping entry (see :func:`run_info_dict`). Its ``arm.segments`` value turns
        on ``/tf`` (:class:`TfWriter`) from the first state on.
    :param kwargs: more :class:`Recorder` options.
    :return: the recorder.
    """
    if run_info is not None and "tf_segments" not in kwargs:
        values = run_info.get("values", {}) if isinstance(run_info, Mapping) else getattr(run_info, "values", {})
        if "arm.segments" in values:
            kwargs["tf_segments"] = int(values["arm.segments"])
            kwargs.setdefault("tf_base", _base_pose(values))
    rec = Recorder(namespace, path, context=context or executor.context, **kwargs)
    executor.add_node(rec)
    if run_info is not None:
        rec.run_info_publisher = publish_run_info(rec, run_info, namespace)
        rec.poll()
    return rec


STOP_QUIET = 0.1
"""s without a new message after which a stopped recorder process closes its bag."""
STOP_TIMEOUT = 1.0
"""s at most that a stopped recorder process records before it closes its bag."""


def main(argv=None) -> int:
    """``python -m octo_ros.recording.recorder DIR [--namespace NS] [--topic T ...] [--wall-time]``."""
    import argparse
    import signal
    import sys

    import rclpy
    from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
    from rclpy.signals import SignalHandlerOptions

    ap = argparse.ArgumentParser(prog="python -m octo_ros.recording.recorder", description="Record a run to a bag.")
    ap.add_argument("output", help="bag directory to create")
    ap.add_argument("--namespace", default="/octo", help="namespace of the run (default /octo)")
    ap.add_argument("--topic", action="append", default=[], help="extra topic to record (repeatable)")
    ap.add_argument("--wall-time", action="store_true", help="stamp with the system clock, not /clock")
    ap.add_argument("--flush-period", type=float, default=0.2, help="s between flushes (default 0.2)")
    args, ros_args = ap.parse_known_args(argv)
    # SIGINT and SIGTERM end the spin with KeyboardInterrupt while the context is still valid, so the
    # bag is closed (and logged) before the shutdown
    rclpy.init(args=[sys.argv[0], *ros_args], signal_handler_options=SignalHandlerOptions.NO)
    signal.signal(signal.SIGTERM, signal.default_int_handler)
    signal.signal(signal.SIGINT, signal.default_int_handler)
    rec = executor = None
    try:
        rec = Recorder(
            args.namespace,
            args.output,
            extra_topics=args.topic,
            use_sim_time=not args.wall_time,
            flush_period=args.flush_period,
        )
        executor = SingleThreadedExecutor()
        executor.add_node(rec)
        executor.spin()
    except BagError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    except (KeyboardInterrupt, ExternalShutdownException):
        # a stop records what has already reached the process: the publishers' last messages may wait in
        # its queues when it runs behind. A second SIGINT/SIGTERM closes at once.
        if executor is not None and rclpy.ok():
            try:
                rec.drain(executor, quiet=STOP_QUIET, timeout=STOP_TIMEOUT)
            except (KeyboardInterrupt, ExternalShutdownException):
                pass
    finally:
        if rec is not None:
            rec.close()
            rec.destroy_node()
        rclpy.try_shutdown()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
