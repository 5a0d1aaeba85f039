"""One ``/clock`` subscription for every node of a process that keeps simulated time.

rclpy gives every node its own :class:`rclpy.time_source.TimeSource`, and every node with ``use_sim_time``
its own ``/clock`` subscription. In a process that hosts many nodes (the in-process graph: 20 segments, the
camera, the controller and the recorder; the ``--processes split`` container of the segments) every state's
``/clock`` is then delivered to each of them: at N = 20 in one process the simulator's ``/clock`` publish cost
~0.15 ms a cycle (23 readers) and each node took and deserialized it in its own callback
(``scripts/bench.py``, "Where a lock-step cycle goes"). :class:`SharedSimTime` subscribes once per process and
sets the time of every node's ROS clock it has adopted, as each node's own time source did.

What stays as it was: each node's ``use_sim_time`` parameter still switches its clock between simulated and
system time (its own time source keeps that job and only loses its subscription), every clock gets every
``/clock`` message in order, and a node adopted after the first ``/clock`` starts at the last time received,
as rclpy's time source gives a clock attached late.
"""
from __future__ import annotations

from rclpy.clock_type import ClockType
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rclpy.time import Time
from rosgraph_msgs.msg import Clock as ClockMsg

from octo_ros.ros.wire import decode_clock

__all__ = ["SharedSimTime"]

CLOCK_TOPIC = "/clock"


class SharedSimTime:
    """The ``/clock`` of a process, received once and given to the ROS clocks of the nodes adopted.

    :param host: the node that holds the one subscription (one that lives as long as the process: the
        launcher's collector, a container's first node); its own clock is not adopted unless passed to
        :meth:`adopt`.
    """

    def __init__(self, host):
        self._clocks = []
        self._last = None
        self.host = host
        # rclpy's TimeSource subscribes with depth 1, best effort: the newest time is the only one that counts
        self._sub = host.create_subscription(ClockMsg, CLOCK_TOPIC, self._on_clock,
                                             QoSProfile(depth=1, reliability=ReliabilityPolicy.BEST_EFFORT), raw=True)

    def adopt(self, node) -> None:
        """Feed ``node``'s ROS clock from the shared subscription and drop the node's own ``/clock``
        subscription (its time source keeps ``use_sim_time``'s switch between simulated and system time)."""
        source = getattr(node, "_time_source", None)     # rclpy keeps it private; no public accessor
        clock = node.get_clock()
        if source is None or clock.clock_type != ClockType.ROS_TIME:
            return
        if source._clock_sub is not None:
            source.detach_node()
        if self._last is not None:
            clock.set_ros_time_override(self._last)
        self._clocks = [c for c in self._clocks if c is not clock] + [clock]

    def forget(self, node) -> None:
        """Stop feeding ``node``'s clock (a node destroyed)."""
        clock = node.get_clock()
        self._clocks = [c for c in self._clocks if c is not clock]

    def _on_clock(self, data: bytes) -> None:
        t = Time(nanoseconds=decode_clock(data), clock_type=ClockType.ROS_TIME)
        self._last = t
        for clock in self._clocks:
            clock.set_ros_time_override(t)
