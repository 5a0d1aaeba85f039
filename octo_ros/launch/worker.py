"""A launcher that serves some nodes of a run hosted elsewhere (``--nodes`` without the simulator).

A run can be split over several launchers (several hosts, or one host): the launcher that runs the simulator
hosts the collector, starts the run once every endpoint of the graph is matched, and records it as one; every
other launcher runs its nodes (in its process or one process per node) and serves them until the run has
ended: once it has heard the simulator, a silence of ``linger`` s means the simulator stopped.
"""
from __future__ import annotations

import time

from geometry_msgs.msg import PoseStamped
from rclpy.clock import Clock, ClockType
from rclpy.logging import LoggingSeverity
from rclpy.node import Node

from octo_ros.launch.inprocess import build_nodes
from octo_ros.launch.options import GraphError
from octo_ros.launch.processes import dead as dead_child
from octo_ros.launch.processes import spawn, stop_children
from octo_ros.ros.names import SIMULATOR_TIP
from octo_ros.ros.qos import state_qos

__all__ = ["WorkerResult", "serve"]

#: wall seconds of silence from the simulator, once heard, after which its run has ended
LINGER = 5.0


class WorkerResult:
    """What a serving launcher did: the nodes it ran, and how it ended (``reason``)."""

    def __init__(self, nodes, reason):
        self.nodes = list(nodes)
        self.reason = reason


class _SimulatorWatch(Node):
    """Hears the simulator's tip pose (published at every state) and says when it went silent."""

    def __init__(self, namespace, context):
        super().__init__("launcher_watch", namespace=namespace, context=context, start_parameter_services=False)
        self.steady = Clock(clock_type=ClockType.STEADY_TIME)
        self.last = None
        self.create_subscription(PoseStamped, SIMULATOR_TIP, self._heard, state_qos(10), raw=True)

    def _heard(self, _data):
        self.last = self.steady.now().nanoseconds * 1e-9

    def quiet_for(self):
        return None if self.last is None else self.steady.now().nanoseconds * 1e-9 - self.last


def serve(params, names, options, context, executor, stop, linger=LINGER):
    """Run ``names`` (nodes without the simulator) until the run they joined has ended.

    :return: a :class:`WorkerResult`.
    :raises GraphError: no simulator was heard within ``options.discovery_timeout`` s, or a node process died
        before it was.
    :raises KeyboardInterrupt: on Ctrl-C.
    """
    nodes, procs = [], []
    watch = _SimulatorWatch(options.namespace, context)
    executor.add_node(watch)
    try:
        if options.processes:
            procs = spawn(params, options, names=names)
        else:
            for n in build_nodes(params, options, context, names=names):
                nodes.append(n)
                executor.add_node(n)
                if options.quiet:
                    n.get_logger().set_level(LoggingSeverity.WARN)
        t_end = time.monotonic() + options.discovery_timeout
        while True:
            if stop.flag or not context.ok():
                raise KeyboardInterrupt
            executor.spin_once(timeout_sec=0.05)
            quiet = watch.quiet_for()
            if quiet is None:
                if dead_child(procs):
                    raise GraphError(f"node process {dead_child(procs)} exited")
                if time.monotonic() > t_end:
                    raise GraphError(f"no simulator heard on {options.namespace}/{SIMULATOR_TIP} within "
                                     f"{options.discovery_timeout:g} s: start the launcher that runs it (--nodes "
                                     "with simulator) on the same ROS_DOMAIN_ID and network")
            elif quiet > linger:
                return WorkerResult(names, f"the simulator has been silent for {linger:g} s: its run has ended")
    finally:
        for n in nodes + [watch]:
            try:
                executor.remove_node(n)
                n.destroy_node()
            except Exception:  # noqa: BLE001 - teardown goes on
                pass
        stop_children(procs)
