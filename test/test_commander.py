"""One arm, one commander (issue #15): the simulator obeys the node named by its ``commander`` parameter only.

- the policy (octo_ros.policy.commander) without rclpy: names, refusals said when they start and when they end,
  hand-over;
- through real nodes over DDS (lock-step, in-process graph; the intruders in a second rclpy context, i.e. a
  second DDS participant): a second controller ``controller_b`` started into a running run and a plain rclpy
  publisher of valid leg commands are refused, reported by name on /diagnostics within 0.5 s, and the run
  equals the ROS-free one to 1e-9 m and converges; the controller says that another node publishes on its
  command topics;
- ``commander`` set at run time hands over within one step (the old commander refused from then on); a name
  that is not a node, or a node that publishes no commands, is refused.
"""
import threading
import time

import numpy as np
import pytest

from octo_ros.policy import CommandOwnership, resolve_node_name

# --------------------------------------------------------------------------- the policy, no rclpy


def test_node_names_resolve_in_the_namespace():
    assert resolve_node_name("controller", "/octo") == "/octo/controller"
    assert resolve_node_name("controller_b", "/octo/") == "/octo/controller_b"
    assert resolve_node_name("/arm2/controller", "/octo") == "/arm2/controller"
    assert resolve_node_name("controller", "/") == "/controller"
    assert resolve_node_name("ns2/ctrl", "/octo") == "/octo/ns2/ctrl"
    for bad in ("", "9controller", "con troller", "a//b", "/", "ctrl/"):
        with pytest.raises(ValueError, match="not a node name"):
            resolve_node_name(bad, "/octo")


def test_refusals_start_once_and_end_once_per_sender_with_their_count():
    own = CommandOwnership("controller", "/octo", quiet_after=1.0)
    assert own.commander == "/octo/controller" and own.is_commander("/octo/controller")
    assert not own.is_commander("/octo/controller_b") and not own.is_commander("controller")
    ev = own.refuse("/octo/controller_b", "/octo/segment_01/leg_velocity_cmd", 10.0)
    assert ev.kind == "started" and ev.sender == "/octo/controller_b" and ev.count == 1
    assert "refusing leg commands from /octo/controller_b" in ev.text(own.commander)
    assert "/octo/controller" in ev.text(own.commander)
    for k in range(1, 50):                               # one episode: no second "started"
        assert own.refuse("/octo/controller_b", "/octo/segment_02/leg_velocity_cmd", 10.0 + 0.01 * k) is None
    other = own.refuse("/octo/intruder", "/octo/segment_03/leg_velocity_cmd", 10.2)
    assert other.kind == "started" and own.refusing == ["/octo/controller_b", "/octo/intruder"]
    assert own.expire(11.1) == []                        # the last refusals at 10.2 and 10.49: not quiet 1 s yet
    assert [x.sender for x in own.expire(11.3)] == ["/octo/intruder"] and own.refusing == ["/octo/controller_b"]
    ended = own.expire(11.5)
    assert [e.sender for e in ended] == ["/octo/controller_b"]
    e = ended[0]
    assert e.kind == "ended" and e.count == 50 and e.total == 50 and e.duration == pytest.approx(0.49)
    assert e.topic == "/octo/segment_02/leg_velocity_cmd" and "50 refused" in e.text(own.commander)
    assert own.refusing == [] and own.expire(100.0) == []
    again = own.refuse("/octo/controller_b", "/octo/segment_01/leg_velocity_cmd", 20.0)
    assert again.kind == "started" and again.count == 1 and again.total == 51     # a new episode, total kept
    assert own.total == 52


def test_hand_over_makes_the_old_commander_a_refused_sender():
    own = CommandOwnership("controller", "/octo")
    own.refuse("/octo/controller_b", "t", 0.0)
    assert own.hand_over("controller_b") == ("/octo/controller", "/octo/controller_b")
    assert own.is_commander("/octo/controller_b") and not own.is_commander("/octo/controller")
    assert own.refusing == []                       # the new commander's refusal episode ends with the hand-over
    assert own.refuse("/octo/controller", "t", 1.0).kind == "started"
    assert own.others(["/octo/controller_b", "/octo/controller", "/octo/x", "/octo/x"]) == ["/octo/controller",
                                                                                             "/octo/x"]
    with pytest.raises(ValueError):
        own.hand_over("9bad")
    assert own.commander == "/octo/controller_b"
    with pytest.raises(ValueError, match="not a node name"):
        CommandOwnership("bad name", "/octo")


def test_the_sender_name_travels_in_the_header_and_is_read_without_decoding():
    """A command's header.frame_id carries its sender: written by the controller's pre-encoded blob, read back by
    rclpy, recognised by its bytes (frame_id_blob at offset 12) and read by header_frame_id, for rclpy's own
    serialization too."""
    pytest.importorskip("rclpy")
    from rclpy.serialization import deserialize_message, serialize_message
    from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

    from octo_ros.ros.conversions import leg_joint_names
    from octo_ros.ros.wire import (
        decode_trajectory_values,
        encode_joint_trajectory,
        frame_id_blob,
        header_frame_id,
        joint_names_blob,
    )

    names = leg_joint_names(3)
    for who in ("/octo/controller", "/octo/controller_b", "/a/much_longer/namespace/ctrl7", ""):
        blob = joint_names_blob(names, who)
        pos, vel = np.arange(18.0).reshape(3, 6) * 0.01 + 0.3, np.ones((3, 6)) * 0.02
        data = encode_joint_trajectory(1_230_000_000, blob, pos, vel, 10_000_000)
        m = deserialize_message(data, JointTrajectory)
        assert m.header.frame_id == who and list(m.joint_names) == names
        assert np.allclose([p.positions for p in m.points], pos) and np.allclose([p.velocities for p in m.points], vel)
        assert data.startswith(frame_id_blob(who), 12) and header_frame_id(data) == who
        ns, times, p2, v2 = decode_trajectory_values(data, blob, names)
        assert ns == 1_230_000_000 and np.array_equal(p2, pos) and np.array_equal(v2, vel)
        ref = JointTrajectory(joint_names=names)
        ref.header.frame_id = who
        ref.points = [JointTrajectoryPoint(positions=[0.3] * 6)]
        raw = serialize_message(ref)
        assert header_frame_id(raw) == who and raw.startswith(frame_id_blob(who), 12)
        assert not raw.startswith(frame_id_blob(who + "x"), 12)


# --------------------------------------------------------------------------- through real nodes over DDS

def _settings(*extra):
    from octo_ros.cli.common import build_parser, settings_from_args

    argv = ["--segments", "6", "--dt", "0.01", "--trajectory", "ellipse", "--controller", "tracking",
            "--duration", "2.0", "--no-output"] + list(extra)
    return settings_from_args(build_parser("test_commander", "").parse_args(argv))


class _Side:
    """Nodes in a second rclpy context (a second DDS participant), spun in a thread."""

    def __init__(self, rclpy, domain_id):
        from octo_ros.ros.executor import make_executor

        self.ctx = rclpy.Context()
        rclpy.init(context=self.ctx, domain_id=domain_id)
        self.ex = make_executor("single", self.ctx)
        self.nodes = []
        self._stop = False
        self._thread = threading.Thread(target=self._spin, daemon=True)
        self._thread.start()

    def add(self, node):
        self.nodes.append(node)
        self.ex.add_node(node)
        return node

    def add_controller_b(self, params):
        """A second controller node, ``/octo/controller_b``, with the run controller's parameters."""
        from rclpy.parameter import Parameter

        from octo_ros.nodes.controller import ControllerNode

        return self.add(ControllerNode(context=self.ctx, namespace="/octo",
                                       cli_args=["--ros-args", "-r", "__node:=controller_b"],
                                       parameter_overrides=[Parameter(k, value=v) for k, v in params.items()]))

    def _spin(self):
        while not self._stop:
            try:
                self.ex.spin_once(timeout_sec=0.02)
            except Exception:  # noqa: BLE001 - the context went down under the thread
                return

    def remove(self, node):
        self.ex.remove_node(node)
        self.nodes.remove(node)
        node.destroy_node()

    def close(self):
        import rclpy

        self._stop = True
        self._thread.join(timeout=5)
        for n in list(self.nodes):
            self.ex.remove_node(n)
            n.destroy_node()
        self.ex.shutdown()
        rclpy.try_shutdown(context=self.ctx)


class _Graph:
    """The in-process lock-step graph (simulator, segments, tip_vision, controller) and an observer of
    simulator/tip_pose, /diagnostics and the command topics (who sent what, when)."""

    def __init__(self, s, ctx):
        from diagnostic_msgs.msg import DiagnosticArray
        from geometry_msgs.msg import PoseStamped
        from rclpy.node import Node
        from trajectory_msgs.msg import JointTrajectory

        from octo_ros.launch.inprocess import build_nodes
        from octo_ros.launch.options import GraphOptions
        from octo_ros.launch.parameters import node_parameters
        from octo_ros.ros.diagnostics import level_name, values_of
        from octo_ros.ros.executor import make_executor
        from octo_ros.ros.names import segment_topic
        from octo_ros.ros.qos import state_qos
        from octo_ros.ros.wire import decode_pose_stamped, header_frame_id

        opts = GraphOptions()
        self.params = node_parameters(s, opts)
        self.params["simulator"]["autostart"] = False
        self.nodes = build_nodes(self.params, opts, ctx)
        self.sim, self.ctrl = self.nodes[0], self.nodes[-1]
        self.obs = Node("commander_observer", namespace="/octo", context=ctx)
        self.tips = {}          # stamp ns -> tip position (3,)
        self.diag = []          # (wall s, name, level, message, values)
        self.first_cmd = {}     # sender (frame_id) -> wall s its first command reached the observer
        qos = state_qos(100000)

        def on_tip(data):
            ns, _, pq = decode_pose_stamped(data)
            self.tips[ns] = np.array(pq[:3])

        def on_diag(msg):
            now = time.monotonic()
            for st in msg.status:
                self.diag.append((now, st.name, level_name(st.level), st.message, values_of(st)))

        def on_cmd(data):
            self.first_cmd.setdefault(header_frame_id(data, JointTrajectory) or "(unnamed)", time.monotonic())

        self.obs.create_subscription(PoseStamped, "simulator/tip_pose", on_tip, qos, raw=True)
        self.obs.create_subscription(DiagnosticArray, "/diagnostics", on_diag, qos)
        self.obs.create_subscription(JointTrajectory, segment_topic(2, "leg_velocity_cmd"), on_cmd, qos, raw=True)
        self.ex = make_executor("events", ctx)
        for n in self.nodes + [self.obs]:
            self.ex.add_node(n)

    def spin_until(self, predicate, timeout, what):
        t_end = time.monotonic() + timeout
        while not predicate():
            assert time.monotonic() < t_end, f"timed out waiting for {what}"
            self.ex.spin_once(timeout_sec=0.02)

    def start(self):
        self.spin_until(lambda: self.sim.graph_ready() and self.obs.count_publishers("/octo/simulator/tip_pose"),
                        30, "the graph")
        self.sim.start()

    def reports(self, name, level=None, text=""):
        return [d for d in self.diag if d[1] == name and (level is None or d[2] == level) and text in d[3]]

    def close(self):
        self.ex.shutdown()
        for n in self.nodes + [self.obs]:
            n.destroy_node()


def _intruder(side, legs_of, names, period=0.02, sent=None):
    """A plain rclpy node publishing valid leg commands for segment 2 (set-points 5 cm longer, stamped with the
    simulator's newest state) with no sender name, every ``period`` s."""
    from rclpy.node import Node
    from sensor_msgs.msg import JointState
    from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

    from octo_ros.ros.qos import state_qos

    node = Node("intruder", namespace="/octo", context=side.ctx)
    pub = node.create_publisher(JointTrajectory, "segment_02/leg_velocity_cmd", state_qos())
    newest = {}
    node.create_subscription(JointState, "segment_02/joint_states", lambda m: newest.update(msg=m), state_qos())

    def tick():
        m = newest.get("msg")
        if m is None:
            return
        cmd = JointTrajectory(joint_names=list(names))
        cmd.header.stamp = m.header.stamp
        pt = JointTrajectoryPoint(positions=[float(x) + 0.05 for x in m.position], velocities=[5.0] * 6)
        pt.time_from_start.nanosec = 10_000_000
        cmd.points = [pt]
        pub.publish(cmd)
        node.sent += 1
        if sent is not None:
            sent.setdefault("(unnamed)", time.monotonic())

    node.sent = 0
    node.create_timer(period, tick)
    return side.add(node)


def test_a_second_controller_and_a_foreign_publisher_are_refused_and_change_nothing(ros_context, ros_domain_id):
    """controller_b (the controller's code and parameters, another name) started into a running lock-step run,
    and a plain rclpy publisher of valid commands: both refused from their first command, reported by name on
    /diagnostics within 0.5 s, and again when they stop; the controller says another node publishes on its
    command topics; the run equals the ROS-free one at every step (1e-9 m) and converges."""
    rclpy = pytest.importorskip("rclpy")

    from octo_ros.control import ArmController
    from octo_ros.ros.conversions import leg_joint_names
    from octo_ros.sim import run

    s = _settings("--duration", "20.0")     # long enough for the intruders to join the running run
    ref = run(s.arm, ArmController(s.arm, s.trajectory, s.controller_config), dt=s.dt, time_limit=s.time_limit,
              info=s.info)
    assert ref.converged
    g = _Graph(s, ros_context)
    side = _Side(rclpy, ros_domain_id)
    try:
        g.start()
        g.spin_until(lambda: g.sim.sim.k >= 20, 60, "step 20")
        b = side.add_controller_b(g.params["controller"])
        sent = {}                               # sender -> wall time of its first command (monotonic, this process)
        publish = b._publish_cmds

        def publish_and_note(*args):
            sent.setdefault("/octo/controller_b", time.monotonic())
            return publish(*args)

        b._publish_cmds = publish_and_note
        intruder = _intruder(side, g.sim.sim.legs, leg_joint_names(2), sent=sent)
        g.spin_until(lambda: {"/octo/controller_b", "(unnamed)"} <= set(g.first_cmd), 30, "the intruders' commands")
        assert g.sim.sim.t < ref.t[-1] - 1.0, "the intruders came after the run's end"
        g.spin_until(lambda: len(g.reports("simulator/commands", "WARN")) >= 2
                     and g.reports("controller/commands", "WARN", "/octo/controller_b"), 10, "the reports")
        for sender, text in (("/octo/controller_b", "/octo/controller_b"), ("(unnamed)", "/octo/intruder")):
            rep = [d for d in g.reports("simulator/commands", "WARN", "refusing leg commands from ")
                   if text in d[3] and (sender[0] == "(" or f"from {sender}" in d[3])]
            assert rep, (sender, g.reports("simulator/commands"))
            delay = rep[0][0] - sent[sender]
            assert delay <= 0.5, (sender, delay)
            print(f"\n{sender}: reported {1e3 * delay:.0f} ms after it published its first command: {rep[0][3]}")
        g.spin_until(lambda: any("/octo/intruder" in d[3] for d in g.reports("controller/commands", "WARN")), 5,
                     "the controller naming the intruder")
        # the run goes on to its end with both still publishing, then they stop
        g.spin_until(lambda: g.ctrl.last_output is not None and g.ctrl.last_output.done
                     and g.sim.sim.k >= len(ref.t), 300, "the end of the run")
        done_k = g.sim.sim.k
        assert g.sim.ownership.refused.get("/octo/controller_b", 0) >= 40   # refused to the end
        side.remove(intruder)
        for n in list(side.nodes):
            side.remove(n)
        g.spin_until(lambda: len(g.reports("simulator/commands", "OK", "no more leg commands")) >= 2
                     and g.reports("controller/commands", "OK"), 10, "the end of the refusals")
    finally:
        side.close()
        g.close()
    own = g.sim.ownership
    assert own.commander == "/octo/controller"
    assert own.refused["/octo/controller_b"] >= 4 * 10 and any("/octo/intruder" in k for k in own.refused)
    ended = g.reports("simulator/commands", "OK", "no more leg commands from /octo/controller_b")
    assert ended and int(ended[0][4]["refused"]) >= 40
    # lock-step: the refused commands changed nothing
    steps = len(ref.t)
    assert done_k >= steps
    stamps = np.round(np.asarray(ref.t[:steps]) / s.dt).astype(int) * int(round(s.dt * 1e9))
    tips = np.array([g.tips[int(ns)] for ns in stamps])
    err = np.abs(tips - ref.tip[:steps]).max()
    assert err <= 1e-9, err
    print(f"refused: {dict(own.refused)}; {steps} steps, max |tip - ROS-free tip| = {err:.3g} m, converged")


def test_commander_parameter_hands_over_within_one_step(ros_context, ros_domain_id):
    """``commander`` set at run time: from the current state on the simulator steps on controller_b's commands
    (no state waits for a resend) and refuses the old controller's; the hand-over is reported; controller_b stops
    standing by and the old controller stands by. A name that is not a node, or a node that publishes no commands,
    is refused and changes nothing."""
    rclpy = pytest.importorskip("rclpy")
    from rclpy.parameter import Parameter


    s = _settings("--duration", "20.0")     # long enough for controller_b to join the running run
    g = _Graph(s, ros_context)
    side = _Side(rclpy, ros_domain_id)
    try:
        g.start()
        g.spin_until(lambda: g.sim.sim.k >= 10, 60, "step 10")
        b = side.add_controller_b(g.params["controller"])
        g.spin_until(lambda: b._answered_ns >= 0, 30, "controller_b's first commands")
        g.spin_until(lambda: "/octo/controller_b" in g.first_cmd and g.sim.ownership.refused.get("/octo/controller_b"),
                     30, "controller_b's commands")
        # as `ros2 param set /octo/simulator commander ...` does: the simulator's set_parameters service, from
        # another participant
        from rclpy.node import Node
        from rclpy.parameter_client import AsyncParameterClient

        operator = side.add(Node("operator", namespace="/octo", context=side.ctx))
        params = AsyncParameterClient(operator, "/octo/simulator")
        g.spin_until(lambda: params.services_are_ready(), 10, "the simulator's parameter services")

        def param_set(value):
            future = params.set_parameters([Parameter("commander", value=value)])
            g.spin_until(future.done, 10, "the parameter set")
            return future.result().results[0]

        bad = param_set("9b")
        assert not bad.successful and "not a node name" in bad.reason
        absent = param_set("controller_c")
        assert not absent.successful and "/octo/controller_c does not publish" in absent.reason
        assert g.sim.ownership.commander == "/octo/controller"
        assert g.sim.get_parameter("commander").value == "controller"
        mark = {}       # the step and the wall time of the hand-over, and the refusals of controller_b until then
        g.sim.add_post_set_parameters_callback(lambda ps: mark.update(
            k=g.sim.sim.k, w=time.monotonic(), resends=g.sim._resends,
            b=g.sim.ownership.refused.get("/octo/controller_b", 0)))
        ok = param_set("controller_b")
        assert ok.successful, ok.reason
        assert g.sim.ownership.commander == "/octo/controller_b"
        k_h, w_h, resends, b_refused = mark["k"], mark["w"], mark["resends"], mark["b"]
        g.spin_until(lambda: g.sim.sim.k >= k_h + 2, 5, "the steps after the hand-over")
        w_2 = time.monotonic()
        assert g.sim._resends == resends        # no state had to be published again: no step waited for commands
        g.spin_until(lambda: g.sim.sim.k >= k_h + 30, 60, "30 steps on controller_b")
        # each controller learns who commands (the simulator's parameter) and stands by, or stops standing by
        g.spin_until(lambda: not b.standby and g.ctrl.standby, 5, "the controllers following the hand-over")
        # give the old controller's refusal report time to arrive
        g.spin_until(lambda: g.reports("simulator/commands", "WARN", "from /octo/controller:"), 5, "the report")
    finally:
        side.close()
        g.close()
    own = g.sim.ownership
    assert own.refused["/octo/controller_b"] == b_refused          # accepted from the hand-over on
    assert own.refused["/octo/controller"] >= 4 * 29               # every later command of the old one refused
    handed = g.reports("simulator/commands", "OK", "commander handed over from /octo/controller to /octo/controller_b")
    assert handed and int(handed[0][4]["step"]) == k_h
    started = g.reports("simulator/commands", "WARN", "refusing leg commands from /octo/controller:")[0]
    assert int(started[4]["step"]) <= k_h + 1, (started, k_h)
    assert not g.sim.barrier.lost.any()                              # no segment waited out command_timeout
    assert w_2 - w_h < float(g.params["simulator"].get("resend_period", 1.0))
    print(f"\nhanded over at step {k_h}; two steps later after {1e3 * (w_2 - w_h):.0f} ms; {started[3]}")


def test_a_second_controller_process_into_a_processes_run_changes_nothing(tmp_path, ros_subprocess_env):
    """The issue's scenario: a --processes run going, a second controller started by hand into its namespace
    under another name with the run's parameter file. The simulator refuses it (its log names it), the controller
    says so, and the run's record equals the ROS-free run at every step (tip and target to 1e-9 m, statuses)
    and converges."""
    pytest.importorskip("rclpy")
    import subprocess
    import sys

    from octo_ros.control import ArmController
    from octo_ros.launch import GraphOptions, run_graph
    from octo_ros.sim import run

    s = _settings("--duration", "8.0")
    ref = run(s.arm, ArmController(s.arm, s.trajectory, s.controller_config), dt=s.dt, time_limit=s.time_limit,
              info=s.info)
    assert ref.converged
    import yaml

    pfile, sim_log = tmp_path / "graph_params.yaml", tmp_path / "simulator.log"
    bfile = tmp_path / "controller_b_params.yaml"
    second = {}

    def start_second(sim_t, text):
        """The run's progress callback: at 1 s of simulated time, start controller_b (once)."""
        if sim_t < 1.0 or "p" in second:
            return
        # the run's parameter file, its controller section for controller_b (sections go by node name)
        doc = yaml.safe_load(pfile.read_text())
        bfile.write_text(yaml.safe_dump({"/octo/controller_b": doc["/octo/controller"]}))
        with open(tmp_path / "controller_b.log", "w") as log:
            second["p"] = subprocess.Popen(
                [sys.executable, "-m", "octo_ros.nodes.controller", "--ros-args", "-r", "__ns:=/octo", "-r",
                 "__node:=controller_b", "--params-file", str(bfile)], stdout=log, stderr=subprocess.STDOUT,
                env=ros_subprocess_env)

    try:
        res = run_graph(s, GraphOptions(processes=True, log_dir=str(tmp_path), progress=start_second))
    finally:
        p = second.get("p")
        if p is not None:
            p.terminate()
            p.wait(timeout=10)
    assert p is not None, "the second controller was never started"
    sim_text = sim_log.read_text()
    assert "refusing leg commands from /octo/controller_b" in sim_text, sim_text[-2000:]
    ctrl_text = (tmp_path / "controller.log").read_text()
    assert "another node publishes on 6 of my 6 command topics (segment_NN/leg_velocity_cmd): /octo/controller_b" \
        in ctrl_text, ctrl_text[-2000:]
    assert len(res.t) == len(ref.t) and np.array_equal(res.t, ref.t)
    assert np.abs(res.tip - ref.tip).max() <= 1e-9
    assert np.abs(res.target - ref.target).max() <= 1e-9
    assert list(res.status) == list(ref.status) and res.converged
    print(f"\n{len(res.t)} steps, max |tip - ROS-free| = {np.abs(res.tip - ref.tip).max():.3g} m, converged; "
          f"{[ln for ln in sim_text.splitlines() if 'controller_b' in ln][0]}")
