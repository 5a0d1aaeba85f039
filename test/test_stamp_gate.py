"""The stamp rule of octo_ros.ros.guard.StampGate on a clock the test moves (no node needed)."""
from octo_ros.ros.guard import NEW, RESTART, SAME, StampGate

MS = 1_000_000


class _Clock:
    def __init__(self, ns):
        self.ns = ns
        self.reads = 0

    def __call__(self):
        self.reads += 1
        return self.ns


def test_new_same_past_future_and_restart():
    clock = _Clock(100 * MS)
    gate = StampGate(None, 0.05, now_ns=clock)
    assert gate.check("a", 100 * MS) == NEW
    assert gate.check("a", 100 * MS) == SAME
    assert "from the past" in gate.check("a", 90 * MS)
    assert gate.check("a", 149 * MS) == NEW                 # within stamp_tolerance ahead of the clock
    reason = gate.check("a", 151 * MS)
    assert "in the future of the clock" in reason and "0.051 s" in reason
    clock.ns = 10 * MS                                       # the simulator restarted: the clock went back
    assert gate.check("a", 10 * MS) == RESTART
    assert gate.check("a", 20 * MS) == NEW
    assert "in the future" in gate.check("a", 61 * MS)     # judged against the clock after the restart


def test_the_clock_is_read_once_per_state_not_per_message():
    """Stamps within the tolerance of the clock as last read need no new read (it only moves forward);
    one beyond it is judged against the clock now, so a stamp is never rejected for a stale read."""
    clock = _Clock(100 * MS)
    gate = StampGate(None, 0.05, now_ns=clock)
    assert gate.check("joint", 100 * MS) == NEW
    reads = clock.reads
    for key in ("pose_below", "pose_above", "chain"):
        assert gate.check(key, 100 * MS) == NEW
    assert clock.reads == reads
    clock.ns = 200 * MS                                      # the clock moved on, unread
    assert gate.check("joint", 200 * MS) == NEW              # beyond the last read + tolerance: read, accepted
    assert clock.reads == reads + 1
    gate.forget()
    assert gate.check("joint", 210 * MS) == NEW and clock.reads == reads + 2


def test_a_flood_of_rejections_logs_one_line_a_second_with_the_count(ros_context):
    """InputGuard throttles its own log line (rclpy's throttle inspects the caller's frame before it decides,
    ~0.1 ms a call): 200 rejections in a burst give one line, the next line a second later names the rest."""
    import time

    from diagnostic_msgs.msg import DiagnosticArray
    from rclpy.node import Node

    from octo_ros.ros.guard import LOG_PERIOD_NS, InputGuard

    node = Node("guard_test", context=ros_context)
    lines = []

    class Logger:
        def warning(self, text, **kw):
            lines.append(text)

    node.get_logger = lambda: Logger()
    try:
        guard = InputGuard(node, node.create_publisher(DiagnosticArray, "/diagnostics", 10), lambda: 0)
        for k in range(200):
            guard.reject("segment_03/joint_states", f"stamp {k} is from the past")
        assert lines == ["segment_03/joint_states: message rejected: stamp 0 is from the past"]
        assert guard.count == 200
        time.sleep(LOG_PERIOD_NS * 1e-9 + 0.05)
        guard.reject("segment_03/joint_states", "stamp 200 is from the past")
        assert lines[1] == ("segment_03/joint_states: message rejected: stamp 200 is from the past (199 more "
                            "rejected since the last line)")
    finally:
        node.destroy_node()
