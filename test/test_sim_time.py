"""One /clock subscription per process (octo_ros.ros.sim_time.SharedSimTime), over real DDS."""
import time

import pytest

rclpy = pytest.importorskip("rclpy")
from rclpy.node import Node  # noqa: E402
from rclpy.parameter import Parameter  # noqa: E402
from rosgraph_msgs.msg import Clock  # noqa: E402

from octo_ros.ros.executor import make_executor  # noqa: E402
from octo_ros.ros.sim_time import SharedSimTime  # noqa: E402


def _sim_node(name, context):
    return Node(name, context=context, parameter_overrides=[Parameter("use_sim_time", Parameter.Type.BOOL, True)])


def _spin_until(executor, predicate, timeout=10.0):
    t_end = time.monotonic() + timeout
    while not predicate():
        assert time.monotonic() < t_end, "condition not met in time"
        executor.spin_once(timeout_sec=0.02)


def test_every_adopted_node_keeps_simulated_time_from_one_subscription(ros_context):
    """Three nodes with use_sim_time follow /clock through one subscription (their own are gone); a node adopted
    after the first /clock starts at the last time; use_sim_time still switches a node to system time and back."""
    host = Node("host", context=ros_context)
    pub_node = Node("clock_source", context=ros_context)
    pub = pub_node.create_publisher(Clock, "/clock", 10)
    nodes = [_sim_node(f"n{k}", ros_context) for k in range(3)]
    executor = make_executor("events", ros_context)
    for n in [host, pub_node] + nodes:
        executor.add_node(n)
    try:
        assert host.count_subscribers("/clock") == 3           # rclpy's: one per node with use_sim_time
        shared = SharedSimTime(host)
        for n in nodes[:2]:
            shared.adopt(n)
        _spin_until(executor, lambda: host.count_subscribers("/clock") == 2)   # the shared one and n2's own
        _spin_until(executor, lambda: pub.get_subscription_count() == 2)

        def send(sec):
            msg = Clock()
            msg.clock.sec = sec
            pub.publish(msg)

        send(5)
        _spin_until(executor, lambda: all(n.get_clock().now().nanoseconds == 5_000_000_000 for n in nodes))
        shared.adopt(nodes[2])
        _spin_until(executor, lambda: host.count_subscribers("/clock") == 1)
        late = _sim_node("late", ros_context)
        executor.add_node(late)
        shared.adopt(late)
        assert late.get_clock().now().nanoseconds == 5_000_000_000     # the last time received, before any new one
        _spin_until(executor, lambda: host.count_subscribers("/clock") == 1)
        send(7)
        _spin_until(executor, lambda: all(n.get_clock().now().nanoseconds == 7_000_000_000 for n in nodes + [late]))
        nodes[0].set_parameters([Parameter("use_sim_time", Parameter.Type.BOOL, False)])
        assert nodes[0].get_clock().now().nanoseconds > 1_000_000_000_000_000_000   # system time (after 2001)
        nodes[0].set_parameters([Parameter("use_sim_time", Parameter.Type.BOOL, True)])
        send(9)
        _spin_until(executor, lambda: nodes[0].get_clock().now().nanoseconds == 9_000_000_000)
        assert host.count_subscribers("/clock") == 1                 # switching back made no subscription of its own
        shared.forget(late)
        send(11)
        _spin_until(executor, lambda: nodes[1].get_clock().now().nanoseconds == 11_000_000_000)
        assert late.get_clock().now().nanoseconds == 9_000_000_000     # forgotten: 11 s never reached it
    finally:
        executor.shutdown()
        for n in [host, pub_node] + nodes:
            n.destroy_node()


def test_a_node_on_system_time_is_left_alone(ros_context):
    """A node started with use_sim_time false keeps its clock on system time once adopted."""
    host = Node("host2", context=ros_context)
    wall = Node("wall", context=ros_context)
    try:
        SharedSimTime(host).adopt(wall)
        assert wall.get_clock().now().nanoseconds > 1_000_000_000_000_000_000
    finally:
        host.destroy_node()
        wall.destroy_node()
