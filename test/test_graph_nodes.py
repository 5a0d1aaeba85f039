"""The nodes one by one over real DDS: graph shape by introspection, standalone mains, the camera's
effects, the real-time mode's held segments, the neighbour watch, a new reference on controller/path,
the wire codecs against rclpy's serializer."""
import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

rclpy = pytest.importorskip("rclpy")
from diagnostic_msgs.msg import DiagnosticArray  # noqa: E402
from geometry_msgs.msg import PoseArray, PoseStamped, TransformStamped  # noqa: E402
from nav_msgs.msg import Path  # noqa: E402
from rclpy.node import Node  # noqa: E402
from rclpy.parameter import Parameter  # noqa: E402
from rclpy.serialization import deserialize_message, serialize_message  # noqa: E402
from sensor_msgs.msg import JointState  # noqa: E402
from trajectory_msgs.msg import JointTrajectory  # noqa: E402

from octo_ros.cli.common import build_parser, settings_from_args  # noqa: E402
from octo_ros.kinematics import exp_so3  # noqa: E402
from octo_ros.kinematics.quaternion import (  # noqa: E402
    quaternion_xyzw,
    rotation_to_quaternion,  # noqa: E402
)
from octo_ros.launch import GraphOptions, run_graph  # noqa: E402
from octo_ros.launch.inprocess import build_nodes  # noqa: E402
from octo_ros.launch.parameters import node_parameters  # noqa: E402
from octo_ros.nodes.controller import ControllerNode  # noqa: E402
from octo_ros.nodes.segment import SegmentNode  # noqa: E402
from octo_ros.nodes.simulator import SimulatorNode  # noqa: E402
from octo_ros.nodes.tip_vision import TipVisionNode  # noqa: E402
from octo_ros.ros.conversions import matrices_to_path  # noqa: E402
from octo_ros.ros.executor import make_executor  # noqa: E402
from octo_ros.ros.path import trajectory_from_path  # noqa: E402
from octo_ros.ros.qos import state_qos  # noqa: E402
from octo_ros.ros.wire import (  # noqa: E402
    chain_append,
    decode_joint_state,
    decode_leg_values,
    decode_pose_array,
    decode_transform_stamped,
    encode_joint_state,
    encode_pose_array,
    encode_transform_stamped,
    joint_names_blob,
)

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
#: message packages of common_interfaces, plus rosgraph_msgs (/clock)
STANDARD = {"geometry_msgs", "sensor_msgs", "nav_msgs", "visualization_msgs", "diagnostic_msgs", "std_msgs",
            "rosgraph_msgs", "trajectory_msgs"}
#: what every rclpy node has
INFRASTRUCTURE = {"/rosout", "/parameter_events"}


def spin_until(executor, predicate, timeout=10.0):
    t_end = time.monotonic() + timeout
    while not predicate() and time.monotonic() < t_end:
        executor.spin_once(timeout_sec=0.02)
    return predicate()


def wait_for(predicate, timeout=10.0):
    t_end = time.monotonic() + timeout
    while not predicate() and time.monotonic() < t_end:
        time.sleep(0.05)
    return predicate()


def coarse(n=6, *extra):
    argv = ["--segments", str(n), "--dt", "0.005", "--no-output", "--trajectory", "ellipse"] + list(extra)
    return settings_from_args(build_parser("t", "").parse_args(argv))


# --------------------------------------------------------------------------- graph shape

def test_graph_shape_by_introspection(ros_context):
    """N segment nodes + tip_vision + controller + simulator; each local_pose has exactly its neighbours as
    subscribers; the controller subscribes to no local_pose; every topic type is standard."""
    N = 6
    s = coarse(N)
    opts = GraphOptions()
    graph_ctx = rclpy.Context()
    rclpy.init(context=graph_ctx)
    nodes = build_nodes(node_parameters(s, opts), opts, graph_ctx)
    observer = Node("observer", context=ros_context)
    try:
        expected = {"simulator", "tip_vision", "controller"} | {f"segment_{i:02d}" for i in range(1, N + 1)}

        def names():
            return {n for n, ns in observer.get_node_names_and_namespaces() if ns == "/octo"}

        assert wait_for(lambda: expected <= names()), names()
        assert names() == expected

        def subs(topic):
            return sorted(i.node_name for i in observer.get_subscriptions_info_by_topic(topic))

        def pubs(topic):
            return sorted(i.node_name for i in observer.get_publishers_info_by_topic(topic))

        for i in range(1, N + 1):
            neighbours = sorted(f"segment_{j:02d}" for j in (i - 1, i + 1) if 1 <= j <= N)
            topic = f"/octo/segment_{i:02d}/local_pose"
            assert wait_for(lambda t=topic, n=neighbours: subs(t) == n), (topic, subs(topic))
            assert pubs(topic) == [f"segment_{i:02d}"]
            assert subs(f"/octo/segment_{i:02d}/joint_states") == [f"segment_{i:02d}"]
            assert pubs(f"/octo/segment_{i:02d}/joint_states") == ["simulator"]
            assert pubs(f"/octo/segment_{i:02d}/leg_velocity_cmd") == ["controller"]
            assert subs(f"/octo/segment_{i:02d}/leg_velocity_cmd") == ["simulator"]
            up = ["controller"] if i == N else [f"segment_{i + 1:02d}"]
            assert subs(f"/octo/segment_{i:02d}/chain") == up
        assert subs("/octo/tip_vision/tip_pose") == ["controller"]
        assert subs("/octo/simulator/tip_pose") == ["tip_vision"]
        ctrl_subs = {t for t, _ in observer.get_subscriber_names_and_types_by_node("controller", "/octo")}
        assert not [t for t in ctrl_subs if t.endswith("/local_pose")], ctrl_subs
        assert {"/octo/segment_06/chain", "/octo/tip_vision/tip_pose", "/octo/controller/path"} <= ctrl_subs
        topics = dict(observer.get_topic_names_and_types())
        for t in ["/clock", "/diagnostics", "/octo/arm_markers", "/octo/simulator/reference", "/octo/controller/target",
                  "/octo/controller/tip_error"]:
            assert t in topics, t
        for topic, types in topics.items():
            if topic in INFRASTRUCTURE:
                continue
            for ty in types:
                assert ty.split("/")[0] in STANDARD, (topic, ty)
    finally:
        observer.destroy_node()
        for n in nodes:
            n.destroy_node()
        rclpy.try_shutdown(context=graph_ctx)


# --------------------------------------------------------------------------- standalone nodes

def test_standalone_segment_node_runs_alone_and_stops_on_sigint(ros_context, ros_subprocess_env):
    p = subprocess.Popen([sys.executable, "-m", "octo_ros.nodes.segment", "--ros-args", "-p", "index:=5"],
                         cwd=REPO, env=ros_subprocess_env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    observer = Node("observer", context=ros_context)
    try:
        assert wait_for(lambda: ("segment_05", "/") in observer.get_node_names_and_namespaces(), 20.0)
        subs = {t for t, _ in observer.get_subscriber_names_and_types_by_node("segment_05", "/")}
        assert {"/segment_05/joint_states", "/segment_04/local_pose", "/segment_06/local_pose",
                "/segment_04/chain"} <= subs
    finally:
        observer.destroy_node()
        p.send_signal(signal.SIGINT)
        out, err = p.communicate(timeout=20)
    assert p.returncode == 0, err
    assert "Traceback" not in err and "FATAL" not in err


def test_standalone_node_with_a_bad_parameter_exits_2(ros_subprocess_env):
    p = subprocess.run([sys.executable, "-m", "octo_ros.nodes.segment", "--ros-args", "-p", "index:=30"],
                       cwd=REPO, env=ros_subprocess_env, capture_output=True, text=True, timeout=30)
    assert p.returncode == 2
    assert "index = 30 is outside 1..20" in p.stderr and "Traceback" not in p.stderr


def test_simulator_and_controller_refuse_an_arm_that_starts_outside_its_leg_limits(ros_context):
    """The paper preset at N = 50 has home legs of 0.0792 m, under an absolute l_min = 0.08 m: it could never move
    (the default limits scale with the arm and let it start)."""
    from octo_ros.nodes.controller import ControllerNode
    from octo_ros.nodes.simulator import SimulatorNode

    params = [Parameter("arm.segments", value=50), Parameter("arm.preset", value="paper"),
              Parameter("arm.alpha", value=0.95), Parameter("limits.l_min", value=0.08)]
    for make, name in ((SimulatorNode, "/simulator"), (ControllerNode, "/controller")):
        with pytest.raises(ValueError, match=f"^{name}: limits.l_min = 0.08 m excludes the home pose: segments "
                                             r"26..28 \(3\) of the 'paper' arm \(N = 50\)"):
            make(context=ros_context, parameter_overrides=params)
    ok = SimulatorNode(context=ros_context, parameter_overrides=params + [Parameter("limits.l_min", value=0.07)])
    ok.destroy_node()


def test_every_node_builds_the_arm_of_the_followed_alpha(ros_context):
    """arm.alpha = 0 (the default) follows N in every node, so a segment node started alone with the simulator's
    parameters builds the simulator's segment: at N = 100 both use 0.95^(19/99); a given alpha holds in both."""
    from octo_ros.kinematics import default_alpha

    for extra, alpha in (([], default_alpha(100)), ([Parameter("arm.alpha", value=0.95)], 0.95)):
        params = [Parameter("arm.segments", value=100)] + extra
        sim = SimulatorNode(context=ros_context, parameter_overrides=params)
        seg = SegmentNode(42, context=ros_context, parameter_overrides=params)
        try:
            assert sim.arm.alpha == seg.model.alpha == alpha
            assert np.array_equal(seg.model.c, sim.arm.c[41:42])
            assert np.array_equal(seg.model.home_legs(), sim.arm.home_legs()[41:42])
        finally:
            seg.destroy_node()
            sim.destroy_node()


@pytest.mark.parametrize("sim_dt_factor", [1, 2])
def test_controller_reports_a_simulator_step_other_than_its_dt(ros_context, sim_dt_factor):
    """Nodes set up with the simulator's dt twice controller.dt (as by hand): the controller says so on
    /diagnostics once it has answered DT_CHECK_STATES states; with equal steps it says nothing."""
    from octo_ros.launch.collector import make_collector
    from octo_ros.nodes.controller import DT_CHECK_STATES

    s = coarse(4, "--time-limit", "0.3")
    opts = GraphOptions(quiet=True, extra={"simulator": {"dt": sim_dt_factor * s.dt}})
    params = node_parameters(s, opts)
    collector = make_collector(s, opts, ros_context)
    nodes = build_nodes(params, opts, ros_context)
    sim, ctrl = nodes[0], nodes[-1]
    io = Node("io", context=ros_context)
    reports = []
    _diag_listener(io, reports)
    ex = make_executor("events", ros_context)
    for n in [collector, io] + nodes:
        ex.add_node(n)
    try:
        assert spin_until(ex, lambda: not collector.missing_endpoints(), timeout=30)
        sim.start()
        assert spin_until(ex, lambda: ctrl.controller.k >= DT_CHECK_STATES + 5, timeout=60)
        spin_until(ex, lambda: False, timeout=0.3)
        ctrl_reports = [r for r in reports if r[0] == "controller"]
        if sim_dt_factor == 1:
            assert ctrl.dt_problem == "" and all(r[3]["dt_problem"] == "" for r in ctrl_reports)
        else:
            assert ctrl.dt_problem.startswith("the states answered are at least 0.01 s apart but the controller's dt = "
                                              "0.005 s")
            late = [r for r in ctrl_reports if r[3]["dt_problem"]]
            assert late and late[-1][1] in (b"\x01", 1) and "the controller's dt = 0.005 s" in late[-1][2]
    finally:
        ex.shutdown()                 # an EventsExecutor left running keeps its nodes in the graph
        for n in [collector, io] + nodes:
            n.destroy_node()


# --------------------------------------------------------------------------- tip_vision

def _camera_run(ros_context, params, stamps_ns):
    """Feed ground-truth poses stamped ``stamps_ns`` to a tip_vision node; return what it published."""
    cam = TipVisionNode(context=ros_context, parameter_overrides=[Parameter(k, value=v) for k, v in params.items()])
    io = Node("io", context=ros_context)
    got = []
    pub = io.create_publisher(PoseStamped, "simulator/tip_pose", state_qos())
    io.create_subscription(PoseStamped, "tip_vision/tip_pose", got.append, state_qos())
    ex = make_executor("events", ros_context)
    ex.add_node(cam)
    ex.add_node(io)
    try:
        assert spin_until(ex, lambda: pub.get_subscription_count() and cam._pub.get_subscription_count())
        for ns in stamps_ns:
            m = PoseStamped()
            m.header.frame_id = "world"
            m.header.stamp.sec, m.header.stamp.nanosec = divmod(int(ns), 10**9)
            m.pose.position.x, m.pose.orientation.w = 1.0, 1.0
            pub.publish(m)
            assert spin_until(ex, lambda n=int(ns): cam._last_ns == n)
        spin_until(ex, lambda: False, 0.2)
    finally:
        ex.shutdown()                 # an EventsExecutor left running keeps its nodes in the graph
        cam.destroy_node()
        io.destroy_node()
    return got


def _ns(m):
    return m.header.stamp.sec * 10**9 + m.header.stamp.nanosec


def test_tip_vision_passes_the_ground_truth_by_default(ros_context):
    got = _camera_run(ros_context, {}, [k * 10**6 for k in range(20)])
    assert [_ns(m) for m in got] == [k * 10**6 for k in range(20)]
    assert all(m.pose.position.x == 1.0 and m.pose.orientation.w == 1.0 for m in got)


def test_tip_vision_noise_is_seeded_rate_latency_and_dropout(ros_context):
    stamps = [k * 10**6 for k in range(200)]
    a = _camera_run(ros_context, {"noise_position": 0.01, "noise_orientation": 0.01, "seed": 7}, stamps)
    b = _camera_run(ros_context, {"noise_position": 0.01, "noise_orientation": 0.01, "seed": 7}, stamps)
    xa = np.array([m.pose.position.x for m in a])
    assert len(a) == 200 and np.array_equal(xa, [m.pose.position.x for m in b])
    assert 0.005 < np.std(xa - 1.0) < 0.02
    assert all(abs(np.linalg.norm([m.pose.orientation.x, m.pose.orientation.y, m.pose.orientation.z,
                                   m.pose.orientation.w]) - 1.0) < 1e-12 for m in a)
    r = _camera_run(ros_context, {"rate": 100.0, "latency": 0.02}, stamps)
    # one measurement per 10 ms, the last two still in flight (latency 20 ms)
    assert [_ns(m) for m in r] == [k * 10**7 for k in range(18)]
    d = _camera_run(ros_context, {"dropout": 0.5, "seed": 1}, stamps)
    assert 60 < len(d) < 140


# --------------------------------------------------------------------------- simulator, segments

def _diag_listener(node, reports):
    def cb(msg):
        for st in msg.status:
            reports.append((st.name, st.level, st.message, {kv.key: kv.value for kv in st.values}))

    return node.create_subscription(DiagnosticArray, "/diagnostics", cb, state_qos())


def test_realtime_simulator_holds_segments_without_commands(ros_context):
    """Real time: no controller, so every segment's command is missing: the clock waits at state 0 for the
    first commands (realtime_start_wait), then runs without them; the segments are held still and reported."""
    # N = 3 of the 5 m arm: home legs of 1.85 m, so l_max is raised above them
    params = {"arm.segments": 3, "limits.l_max": 2.0, "realtime": True, "dt": 0.01, "autostart": False,
              "trajectory": "reach", "realtime_start_wait": 0.5}
    sim = SimulatorNode(context=ros_context, namespace="/octo",
                        parameter_overrides=[Parameter(k, value=v) for k, v in params.items()])
    io = Node("io", context=ros_context)
    reports = []
    _diag_listener(io, reports)
    ex = make_executor("events", ros_context)
    ex.add_node(sim)
    ex.add_node(io)
    try:
        legs0 = sim.sim.legs.copy()
        t0 = time.monotonic()
        sim.start()
        assert spin_until(ex, lambda: sim.sim.k >= 1)
        assert time.monotonic() - t0 >= 0.5              # no clock before the first commands, for the wait
        assert spin_until(ex, lambda: sim.sim.k >= 10)
        assert spin_until(ex, lambda: any(lvl == b"\x01" or lvl == 1 for _, lvl, _, _ in reports))
        warn = [r for r in reports if r[1] in (b"\x01", 1)][0]
        assert warn[0] == "simulator" and "holding 3 segment(s)" in warn[2]
        assert "segment_01" in warn[3]["held"] and "segment_03" in warn[3]["held"]
        assert np.array_equal(sim.sim.legs, legs0)      # held still
    finally:
        ex.shutdown()                 # an EventsExecutor left running keeps its nodes in the graph
        sim.destroy_node()
        io.destroy_node()


@pytest.mark.parametrize("release", [False, True])
def test_realtime_simulator_publishes_a_state_once_the_last_one_is_answered(ros_context, release):
    """Real time, one state in flight (``states_in_flight`` 1, ``answer_wait`` 3): a commander that answers each
    state 2.3 ticks after it came (N = 3, dt = 50 ms). The ticks in between are stepped but their states are held:
    the next tick after the answer publishes (3 ticks apart), or with ``publish_on_answer`` the newest goes out when
    the answer comes (deferred, within a tick after its own tick: one state per 2.3 ticks); never two ticks in a
    row. When the answers stop, a state is still published after ``answer_wait`` ticks, and after three such
    timeouts every tick is (nobody commands)."""
    from octo_ros.ros.conversions import leg_joint_names
    from octo_ros.ros.wire import encode_joint_trajectory, joint_names_blob

    N, dt, dt_ns = 3, 0.05, 50_000_000
    sim = SimulatorNode(context=ros_context, namespace="/octo", parameter_overrides=[
        Parameter(k, value=v) for k, v in {"arm.segments": N, "limits.l_max": 2.0, "realtime": True, "dt": dt,
                                           "autostart": False, "realtime_start_wait": 0.0,
                                           "states_in_flight": 1, "answer_wait": 3,
                                           "publish_on_answer": release}.items()])
    cmdr = Node("controller", namespace="/octo", context=ros_context)     # the simulator's commander by name
    pubs = [cmdr.create_publisher(JointTrajectory, f"segment_{i:02d}/leg_velocity_cmd", state_qos())
            for i in range(1, N + 1)]
    blobs = [joint_names_blob(leg_joint_names(i), "/octo/controller") for i in range(1, N + 1)]
    seen, due = [], []                      # stamps of segment_01's joint states; (wall due, stamp)
    answering = [True]

    def on_state(m):
        ns = m.header.stamp.sec * 10**9 + m.header.stamp.nanosec
        seen.append(ns)
        if answering[0]:
            due.append((time.monotonic() + 2.3 * dt, ns))

    def answer():
        now = time.monotonic()
        while due and due[0][0] <= now:
            _, ns = due.pop(0)
            for i, (pub, blob) in enumerate(zip(pubs, blobs)):      # hold the legs where they are
                pub.publish(encode_joint_trajectory(ns + dt_ns, blob, [sim.sim.legs[i].tolist()], [[0.0] * 6],
                                                    dt_ns))

    cmdr.create_subscription(JointState, "/octo/segment_01/joint_states", on_state, state_qos(1000))
    cmdr.create_timer(0.005, answer)
    ex = make_executor("events", ros_context)
    for n in (sim, cmdr):
        ex.add_node(n)
    try:
        assert spin_until(ex, lambda: all(p.get_subscription_count() >= 1 for p in pubs)
                          and sim._pub_joint[0].get_subscription_count() >= 1)
        sim.start()
        assert spin_until(ex, lambda: len(seen) >= 12, timeout=20.0)
        gaps = np.diff(sorted(set(seen[2:]))) // dt_ns           # after the start
        gate = sim.rt.answers
        assert np.all(gaps >= 2), gaps                            # a state never follows an unanswered one at once
        if release:
            assert 2.0 <= gaps.mean() <= 2.8, gaps                # the newest at each answer, 2.3 ticks on
            assert gate.deferred >= 0.6 * len(gaps) and gate.waited >= 0.6 * len(gaps), (gate.deferred, gate.waited)
        else:
            assert np.all(gaps >= 3) and gaps.mean() <= 3.5, gaps  # the tick after each answer
            assert gate.deferred == 0 and gate.waited >= 2 * len(gaps), gate.waited
        assert gate.timeouts <= 2, gate.timeouts
        answering[0] = False
        n0, k0 = len(seen), sim.sim.k
        assert spin_until(ex, lambda: sim.sim.k >= k0 + 24, timeout=20.0)
        quiet = np.diff(sorted(set(seen[n0:]))) // dt_ns
        assert gate.free and gate.timeouts >= 3, (gate.timeouts, quiet)
        assert np.all(quiet <= 4), quiet                          # at most answer_wait ticks waited in a row
        assert np.all(quiet[-5:] == 1), quiet                     # nobody answers: every tick
        rt = sim.rt.summary(sim.sim.t, 1.0)
        assert rt["waiting_ticks"] == gate.waited and rt["answer_timeouts"] == gate.timeouts
        assert rt["deferred_ticks"] == gate.deferred
        assert rt["published_ticks"] + rt["skipped_ticks"] + rt["waiting_ticks"] == rt["ticks"]
    finally:
        ex.shutdown()                 # an EventsExecutor left running keeps its nodes in the graph
        sim.destroy_node()
        cmdr.destroy_node()


def test_a_silent_neighbour_is_reported_by_name(ros_context):
    """Segments 1 and 2 of a 3-segment arm run, segment 3 never comes: segment 2 reports it."""
    base = {"arm.segments": 3, "silence_timeout": 0.3, "watch_period": 0.1}
    sim = SimulatorNode(context=ros_context, namespace="/octo", parameter_overrides=[
        Parameter(k, value=v) for k, v in {"arm.segments": 3, "limits.l_max": 2.0, "realtime": True, "dt": 0.01,
                                           "autostart": False, "trajectory": "reach"}.items()])
    segs = [SegmentNode(i, context=ros_context, namespace="/octo",
                        parameter_overrides=[Parameter(k, value=v) for k, v in base.items()]) for i in (1, 2)]
    io = Node("io", context=ros_context)
    reports = []
    _diag_listener(io, reports)
    ex = make_executor("events", ros_context)
    for n in [sim, io] + segs:
        ex.add_node(n)
    try:
        assert spin_until(ex, lambda: all(sim.count_subscribers(f"/octo/segment_0{i}/joint_states") for i in (1, 2)))
        sim.start()
        assert spin_until(ex, lambda: any(n == "segment_02" and "segment_03" in m for n, _, m, _ in reports), 10)
        r = [x for x in reports if x[0] == "segment_02"][-1]
        assert "segment_03 never heard" in r[2] and "segment_03" in r[3]["silent"]
        assert segs[0].neighbour_report() == [] and segs[1].neighbour_report()[0][:2] == (3, "silent")
        assert not [x for x in reports if x[0] == "segment_01" and x[1] != b"\x00"]
    finally:
        ex.shutdown()                 # an EventsExecutor left running keeps its nodes in the graph
        for n in [sim, io] + segs:
            n.destroy_node()


def test_realtime_graph_runs(ros_context):
    s = coarse(6, "--time-limit", "0.3")
    res = run_graph(s, GraphOptions(realtime=True))
    assert res.summary["graph"]["timing"] == "realtime"
    # real time: the simulator steps every 5 ms of wall time whether or not the graph keeps up, so on a
    # loaded machine only some of the 60 states are answered in full and recorded (7 seen at load 8)
    # the last states may be answered for a later tick (a delayed step: the report is stamped with the tick the
    # command acts at, past the time limit, and no tip of that tick comes), so they are not recorded: the record
    # ends within the last few ticks of the limit (one run in six of session 7 ended at 0.265 s)
    assert len(res.t) >= 3 and np.all(np.diff(res.t) > 0) and res.t[-1] >= 0.3 - 10 * 0.005 - 1e-9
    # ... and when no answer was stamped for the tick at the limit, the record ends there after LIMIT_GRACE (before,
    # in about one CI run in five, the stall watch ended it after 30 s: test_recording.py, "ends at the time limit")
    assert res.stop_reason.startswith("time limit 0.3 s reached")
    assert res.summary["dt_s"] == 0.005        # the step, not the spacing of the recorded (answered) states
    rt = res.summary["realtime"]    # the simulator's figures: every tick of the 0.3 s is counted, published or not,
    # and none after the limit (its last callback may step a few ticks at once)
    assert round(0.3 / 0.005) - 2 <= rt["ticks"] <= round(0.3 / 0.005) + 10 and 0 <= rt["late_ticks"] <= rt["ticks"]
    assert rt["published_ticks"] + rt["skipped_ticks"] + rt["waiting_ticks"] == rt["ticks"]
    assert rt["sim_per_wall"] is not None and rt["command_age_max_ms"] is not None


# --------------------------------------------------------------------------- controller/path

def test_trajectory_from_path_uses_stamps_or_uniform_spacing():
    pts = np.array([[0.0, 0.0, 4.0], [0.5, 0.0, 4.0], [1.0, 0.5, 4.0], [1.0, 1.0, 4.5]])
    T = np.broadcast_to(np.eye(4), (4, 4, 4)).copy()
    T[:, :3, 3] = pts
    timed = trajectory_from_path(matrices_to_path(T, 0, "world", stamps=[0, 10**9, 3 * 10**9, 4 * 10**9]))
    assert np.allclose(timed.position(1.0 / 4.0), pts[1]) and np.allclose(timed.position(0.75), pts[2])
    uniform = trajectory_from_path(matrices_to_path(T, 0, "world"))
    assert np.allclose(uniform.position(1.0 / 3.0), pts[1])
    with pytest.raises(ValueError, match="at least 2 poses"):
        trajectory_from_path(matrices_to_path(T[:1], 0, "world"))


def test_controller_takes_a_new_reference_from_controller_path(ros_context):
    s = coarse()
    params = node_parameters(s, GraphOptions())["controller"]
    ctrl = ControllerNode(context=ros_context, namespace="/octo",
                          parameter_overrides=[Parameter(k, value=v) for k, v in params.items()])
    io = Node("io", context=ros_context, namespace="/octo")
    pub = io.create_publisher(Path, "controller/path", state_qos(10))
    ex = make_executor("events", ros_context)
    ex.add_node(ctrl)
    ex.add_node(io)
    try:
        assert spin_until(ex, lambda: pub.get_subscription_count() > 0)
        T = np.broadcast_to(np.eye(4), (3, 4, 4)).copy()
        T[:, :3, 3] = [[0.5, 0.0, 3.0], [1.0, 0.0, 3.0], [1.0, 1.0, 3.0]]
        pub.publish(matrices_to_path(T, 0, "world"))
        assert spin_until(ex, lambda: ctrl.controller.trajectory.name == "path")
        assert np.allclose(ctrl.controller.P[-1], [1.0, 1.0, 3.0]) and ctrl.controller.k == 0
    finally:
        ex.shutdown()                 # an EventsExecutor left running keeps its nodes in the graph
        ctrl.destroy_node()
        io.destroy_node()


# --------------------------------------------------------------------------- wire codecs

def test_wire_codecs_match_rclpy_serialization():
    rng = np.random.default_rng(3)
    names = [f"seg07_leg{k}" for k in range(1, 7)]
    blob = joint_names_blob(names)
    for pos, vel in [(rng.random(6), rng.random(6)), (None, rng.random(6)), (rng.random(6), None)]:
        data = encode_joint_state(12 * 10**9 + 345, blob, pos, vel)
        m = deserialize_message(data, JointState)
        assert list(m.name) == names and (m.header.stamp.sec, m.header.stamp.nanosec) == (12, 345)
        assert np.array_equal(m.position, [] if pos is None else pos)
        assert np.array_equal(m.velocity, [] if vel is None else vel)
        ref = serialize_message(m)                      # rclpy's bytes (padding may differ)
        ns, got_names, p, v = decode_joint_state(ref)
        assert ns == 12 * 10**9 + 345 and got_names == names and np.array_equal(p, m.position)
        assert decode_leg_values(ref, blob, names)[0] == ns
    assert decode_leg_values(encode_joint_state(0, joint_names_blob(["a"] * 6), None, np.ones(6)), blob, names) is None
    pq = rng.random(7)
    m = deserialize_message(encode_transform_stamped(5, "segment_06", "segment_07", pq), TransformStamped)
    assert (m.header.frame_id, m.child_frame_id) == ("segment_06", "segment_07")
    assert m.transform.translation.z == pq[2] and m.transform.rotation.w == pq[6]
    assert np.array_equal(decode_transform_stamped(serialize_message(m))[3], pq)
    for frame in ("base", "", "a_longer_frame"):
        for n in (0, 1, 4):
            P = rng.random((n, 7))
            m = deserialize_message(encode_pose_array(9, frame, P), PoseArray)
            assert m.header.frame_id == frame and len(m.poses) == n
            grown = chain_append(serialize_message(m), pq)
            m2 = deserialize_message(grown, PoseArray)
            assert len(m2.poses) == n + 1 and m2.poses[-1].orientation.z == pq[5]
            assert np.array_equal(decode_pose_array(grown)[2], np.vstack([P, pq[None]]))
    for _ in range(300):
        R = exp_so3(rng.normal(size=3) * rng.choice([1e-3, 1.0, 3.1]))
        assert np.abs(np.array(quaternion_xyzw(R)) - rotation_to_quaternion(R)).max() <= 1e-15


def test_a_late_slow_camera_does_not_stall_the_lockstep_graph():
    """latency 10 ms, 100 Hz: the controller uses the newest tip pose within tip_max_age (set by the
    launcher) and holds the arm until the first one arrives."""
    s = coarse(10)
    res = run_graph(s, GraphOptions(extra={"tip_vision": {"latency": 0.01, "rate": 100.0}}, quiet=True))
    assert res.converged, res.stop_reason
    assert res.summary["waypoints_reached"] == 21
    held = [k for k, st in enumerate(res.status) if st == "holding"]
    assert held and held == list(range(len(held)))        # only at the start, before the first image


def test_a_late_slow_noisy_camera_is_used_as_stamped():
    """A 30 Hz camera 20 ms late with 0.5 mm noise (config/examples/camera_30hz.yaml's): tracked to within a
    millimetre in lock-step, because its tip poses are carried through the chain to each state's stamp
    (octo_ros.control.tip_fusion). Used as if they were of the state, they put the tip where it was 20-53 ms
    before (about 71 mm rms at N = 20, T = 5 s; far more on this 2 s ellipse)."""
    s = settings_from_args(build_parser("t", "").parse_args(
        ["--segments", "4", "--dt", "0.01", "--controller", "tracking", "--duration", "2", "--no-output"]))
    cam = {"latency": 0.02, "rate": 30.0, "noise_position": 0.0005, "seed": 0}
    res = run_graph(s, GraphOptions(extra={"tip_vision": cam, "controller": {"tip_filter_tau": 0.3}}, quiet=True))
    assert res.converged, res.stop_reason
    assert res.summary["rmse_time_m"] <= 1e-3
    held = [k for k, st in enumerate(res.status) if st == "holding"]
    assert held == list(range(len(held)))                  # only before the first image


@pytest.mark.parametrize("publish_skipped", [True, False])
def test_ticks_a_late_simulator_callback_stepped_reach_the_segments_which_publish_the_newest_only(ros_context,
                                                                                                   publish_skipped):
    """Real time, on simulated time: a simulator callback 60 ms late steps 6 ticks of 10 ms. With
    ``publish_skipped`` the joint states of the ticks before the newest go out too (after the newest /clock), each
    segment solves every one in order (its last three poses are a tick apart; its reader holds them though the
    real-time streams keep the last 2) and publishes its local pose for the newest only; without it the segments
    see a gap."""
    from octo_ros.launch.parameters import REALTIME_CLOCK_PERIOD, REALTIME_QOS_DEPTH

    N, dt_ns = 3, 10_000_000
    sim = SimulatorNode(context=ros_context, namespace="/octo", parameter_overrides=[
        Parameter(k, value=v) for k, v in {"arm.segments": N, "realtime": True, "dt": 0.01, "autostart": False,
                                           "realtime_start_wait": 0.0, "use_sim_time": True,
                                           "publish_skipped": publish_skipped,
                                           # no commander here: every tick published (the late callback alone)
                                           "answer_wait": 0,
                                           # as the launcher sets them in real time (launch.parameters)
                                           "qos_depth": REALTIME_QOS_DEPTH, "clock_period": REALTIME_CLOCK_PERIOD,
                                           }.items()])
    segs = [SegmentNode(i, context=ros_context, namespace="/octo", parameter_overrides=[
        Parameter(k, value=v) for k, v in {"arm.segments": N, "realtime": True, "use_sim_time": True,
                                           "qos_depth": REALTIME_QOS_DEPTH,
                                           "publish_skipped": publish_skipped}.items()])
        for i in range(1, N + 1)]
    io = Node("io", context=ros_context)
    joints, poses = [], []
    io.create_subscription(JointState, "/octo/segment_02/joint_states",
                           lambda m: joints.append(m.header.stamp.sec * 10**9 + m.header.stamp.nanosec),
                           state_qos(1000))
    io.create_subscription(TransformStamped, "/octo/segment_02/local_pose",
                           lambda m: poses.append(m.header.stamp.sec * 10**9 + m.header.stamp.nanosec),
                           state_qos(1000))
    ex = make_executor("events", ros_context)
    for n in [sim, io] + segs:
        ex.add_node(n)
    try:
        assert spin_until(ex, lambda: all(p.get_subscription_count() >= 2 for p in sim._pub_joint[1:2]) and all(
            p.get_subscription_count() >= 1 for p in sim._pub_joint) and io.count_publishers(
            "/octo/segment_02/local_pose"))
        sim.start()
        assert spin_until(ex, lambda: len(poses) >= 3)
        before = len(joints)
        time.sleep(0.06)                                  # the executor stalls: the next callback is late
        k_late = sim.sim.k
        assert spin_until(ex, lambda: sim.sim.k >= k_late + 5 and poses and poses[-1] >= sim.state_ns - dt_ns)
        after = sorted(set(joints[before - 1:]))      # from the last state before the stall
        late = [ns for ns in after if ns <= sim.state_ns]
        steps = np.diff(late) // dt_ns
        seg = segs[1].proprioception
        if publish_skipped:
            assert np.all(steps == 1), late                  # every tick's joint state, none skipped
            stamps_of_poses = set(poses)
            skipped = [ns for ns in late if ns not in stamps_of_poses]
            assert skipped, (late, poses[-10:])              # ticks solved but not published
            assert np.all(np.diff(seg.stamps) == dt_ns), seg.stamps
        else:
            assert np.any(steps > 1), late                   # a gap: the ticks in between were not published
    finally:
        ex.shutdown()                 # an EventsExecutor left running keeps its nodes in the graph
        for n in [sim, io] + segs:
            n.destroy_node()
