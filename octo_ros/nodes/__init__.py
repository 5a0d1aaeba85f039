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
and the SIGINT-safe ``main`` of a node run alone; the wire codecs of the per-cycle streams are in
:mod:`octo_ros.nodes.wire` (re-exported here).
"""
from __future__ import annotations

import argparse
import signal
import sys
import threading

from . import wire as _wire
from .wire import (  # noqa: F401 - the codecs are part of this package's interface
    Status,
    TransformLayout,
    chain_append,
    chain_header,
    decode_diagnostic_array,
    decode_joint_state,
    decode_leg_values,
    decode_pose_array,
    decode_pose_stamped,
    decode_transform_stamped,
    decode_vector3_stamped,
    encode_diagnostic_array,
    encode_joint_state,
    encode_pose_array,
    encode_pose_stamped,
    encode_transform_stamped,
    encode_vector3_stamped,
    joint_names_blob,
    matrix_pq,
    pose_row_problem,
    pose_stamped_problem,
    pq_matrix,
    pq_to_matrices,
    quaternion_xyzw,
)

__all__ = [
    "DEFAULT_NAMESPACE", "EXECUTORS", "WORLD_FRAME", "BASE_FRAME", "segment_name", "segment_topic", "segment_frame",
    "state_qos", "record_qos", "latched_qos", "step_seconds", "make_executor", "default_use_sim_time", "StopFlag",
    "node_main",
] + list(_wire.__all__)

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


def record_qos(depth: int = 100):
    """QoS of the streams the run record is made of (``simulator/tip_pose``, ``segment_NN/chain``,
    ``controller/target``, ``/diagnostics``): as :func:`state_qos` but transient-local.

    Their writers keep the last ``depth`` messages for readers that match late, and the launcher's
    collector reads them transient-local: across processes a reader can count a writer as matched before
    the writer has matched it, and a reliable volatile writer never delivers what it published before
    that, which lost the first chain of a ``--processes`` run in 4 of about 20 starts and stalled the lock-step
    record for ever. Every other reader keeps volatile durability (compatible with these writers), so a
    node that joins or restarts late does not replay old states.
    """
    from rclpy.qos import DurabilityPolicy

    qos = state_qos(depth)
    qos.durability = DurabilityPolicy.TRANSIENT_LOCAL
    return qos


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
