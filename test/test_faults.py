"""Faults, bad input and limits (issue #5): a run never ends in a traceback, a NaN or a silent wrong answer,
and a node that dies does not take the arm with it.

- bad command-line input to launch_arm (subprocess): exit code 2, one line naming the argument, no traceback;
- malformed messages published into a live lock-step graph, on every subscription of every node: each is
  rejected and counted on /diagnostics (``<node>/inputs``) and the run equals the ROS-free run to 1e-9 m
  (the arm was not moved by any of them);
- one process per node: a segment killed (SIGKILL) and started again, with ``on_segment_loss`` hold and
  continue; the controller killed; tip_vision killed and started again;
- tip_vision noise of 1 mm: tracking stays stable.

Small arms and coarse steps keep it short on 2 cores (N = 4-6, dt = 5-10 ms): the behaviour under test
does not depend on N.
"""
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

rclpy = pytest.importorskip("rclpy")
from diagnostic_msgs.msg import DiagnosticArray  # noqa: E402
from rclpy.node import Node  # noqa: E402
from sensor_msgs.msg import JointState  # noqa: E402
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint  # noqa: E402

from octo_ros.cli.common import build_parser, settings_from_args  # noqa: E402
from octo_ros.launch import processes  # noqa: E402
from octo_ros.launch.collector import make_collector  # noqa: E402
from octo_ros.launch.options import GraphOptions  # noqa: E402
from octo_ros.launch.parameters import node_parameters  # noqa: E402
from octo_ros.launch.startup import wait_for_graph  # noqa: E402
from octo_ros.ros.diagnostics import level_name, values_of  # noqa: E402
from octo_ros.ros.executor import StopFlag, make_executor  # noqa: E402
from octo_ros.ros.names import segment_topic  # noqa: E402
from octo_ros.ros.qos import state_qos  # noqa: E402
from octo_ros.ros.wire import decode_joint_state  # noqa: E402

REPO = Path(__file__).resolve().parents[1]


def settings(*argv):
    return settings_from_args(build_parser("test_faults", "").parse_args(list(argv) + ["--no-output"]))


# --------------------------------------------------------------------------- bad command-line input

_CSV = {
    "nan.csv": "t,x,y,z\n0,0,0,5\n1,nan,0,5\n",
    "empty.csv": "",
    "descending.csv": "t,x,y,z\n0,0,0,5\n1,0,0,5.1\n1,0.1,0,5.1\n",
    "nocolumn.csv": "t,x,y\n0,0,0\n1,1,1\n",
    "far.csv": "t,x,y,z\n0,0,0,5\n1,0,0,12\n2,0,0,40\n",
}
#: (arguments, substrings of the one stderr line): launch_arm shares simulate's parser and checks
#: (test_simulate_cli.py covers them all for simulate); a representative set, and launch_arm's own options
BAD_LAUNCH = [
    (["--trajectory", "spiral"], ["argument --trajectory", "unknown trajectory 'spiral'", "ellipse"]),
    (["--segments", "0"], ["argument --segments", "0 is out of range [1, 2000]"]),
    (["--dt", "-0.001"], ["argument --dt", "out of range"]),
    (["--gain", "0"], ["argument --gain", "out of range"]),
    (["--duration", "0"], ["argument --duration", "out of range"]),
    (["--trajectory", "{tmp}/missing.csv"], ["argument --trajectory", "missing.csv", "not found"]),
    (["--trajectory", "{tmp}/empty.csv"], ["argument --trajectory", "empty.csv", "empty"]),
    (["--trajectory", "{tmp}/nocolumn.csv"], ["nocolumn.csv:1", "lacks column(s) z"]),
    (["--trajectory", "{tmp}/nan.csv"], ["nan.csv:3", "column 'x'", "finite"]),
    (["--trajectory", "{tmp}/descending.csv"], ["descending.csv:4", "strictly ascending"]),
    (["--trajectory", "{tmp}/far.csv"], ["argument --trajectory", "waypoint ", "beyond the arm's reach",
                                         "limits.l_max"]),
    (["--executor", "threads"], ["argument --executor", "invalid choice", "events"]),
    (["--namespace", "9bad"], ["argument --namespace", "not a ROS namespace"]),
]


@pytest.mark.parametrize("args,expected", BAD_LAUNCH, ids=[" ".join(a).replace("{tmp}/", "") for a, _ in BAD_LAUNCH])
def test_launch_arm_bad_input_exits_2_with_one_line(tmp_path, args, expected, ros_subprocess_env):
    for name, text in _CSV.items():
        (tmp_path / name).write_text(text)
    argv = [a.replace("{tmp}", str(tmp_path)) for a in args]
    p = subprocess.run([sys.executable, str(REPO / "scripts" / "launch_arm.py"), *argv, "--no-output", "--quiet"],
                       capture_output=True, text=True, timeout=120, env=ros_subprocess_env)
    assert p.returncode == 2, (p.stdout, p.stderr)
    assert "Traceback" not in p.stderr and p.stdout == ""
    lines = p.stderr.splitlines()
    assert len(lines) == 1, p.stderr
    assert lines[0].startswith("launch_arm: error: ")
    for text in expected:
        assert text in lines[0], (text, lines[0])


# --------------------------------------------------------------------------- one process per node

class Observer(Node):
    """Listens to a running graph: /diagnostics (every status, with the wall time it came) and the joint
    states of every segment (stamp, leg lengths)."""

    def __init__(self, context, N, namespace="/octo"):
        super().__init__("fault_observer", namespace=namespace, context=context)
        self.N = N
        self.t0 = time.monotonic()
        self.diag = []       # (wall s, name, level, message, values)
        self.legs = {i: [] for i in range(1, N + 1)}     # i -> [(wall s, stamp ns, legs (6,))]
        qos = state_qos(100000)
        self.create_subscription(DiagnosticArray, "/diagnostics", self._on_diag, qos)
        for i in range(1, N + 1):
            self.create_subscription(JointState, segment_topic(i, "joint_states"),
                                     lambda data, i=i: self._on_joint(i, data), qos, raw=True)

    def _on_diag(self, msg):
        now = time.monotonic()
        for st in msg.status:
            self.diag.append((now, st.name, level_name(st.level), st.message, values_of(st)))

    def _on_joint(self, i, data):
        ns, _, pos, _ = decode_joint_state(data)
        self.legs[i].append((time.monotonic(), ns, np.array(pos)))

    @property
    def sim_t(self):
        """Newest simulated time seen, s."""
        last = self.legs[1]
        return last[-1][1] * 1e-9 if last else -1.0

    def first(self, since, pred):
        """The first diagnostics entry after wall time ``since`` for which pred(entry) holds, or None."""
        return next((d for d in self.diag if d[0] >= since and pred(d)), None)

    def legs_between(self, i, w0, w1):
        """(stamps ns, legs (k, 6)) of segment i received between wall times w0 and w1."""
        rows = [(ns, legs) for w, ns, legs in self.legs[i] if w0 <= w <= w1]
        return np.array([r[0] for r in rows]), np.array([r[1] for r in rows]).reshape(-1, 6)


class ProcessGraph:
    """The node graph, one OS process per node, the test process observing (see graph.run_graph)."""

    def __init__(self, s, log_dir, extra=None):
        self.s = s
        self.opts = GraphOptions(processes=True, extra=extra or {}, log_dir=str(log_dir))
        self.params = node_parameters(s, self.opts)
        self.context = rclpy.Context()
        rclpy.init(context=self.context)
        self.ex = make_executor("events", self.context)
        self.obs = Observer(self.context, s.arm.N)
        self.ex.add_node(self.obs)
        self.procs = {}
        self.stop = StopFlag()

    def __enter__(self):
        collector = make_collector(self.s, self.opts, self.context)
        self.ex.add_node(collector)
        procs = []
        try:
            procs = processes.spawn(self.params, self.opts)
            wait_for_graph(self.ex, collector, procs, self.params, self.opts, self.stop, timeout=90.0)
            processes.start_remote(self.ex, collector, self.opts, self.stop)
        except BaseException:
            self.procs = {name: (p, log) for name, p, log in procs}
            self.__exit__()
            raise
        finally:
            self.procs = {name: (p, log) for name, p, log in procs}
            self.ex.remove_node(collector)
            collector.destroy_node()
        return self

    def __exit__(self, *exc):
        processes.stop_children([(n, p, log) for n, (p, log) in self.procs.items()], quick=True)
        try:
            self.ex.shutdown()
        except Exception:  # noqa: BLE001
            pass
        self.obs.destroy_node()
        rclpy.try_shutdown(context=self.context)
        return False

    def spin(self, predicate, timeout, what):
        t_end = time.monotonic() + timeout
        while not predicate():
            assert time.monotonic() < t_end, f"timed out after {timeout:g} s waiting for {what}"
            dead = [f"{n} ({p.returncode})" for n, (p, _) in self.procs.items() if p.poll() is not None
                    and n not in self.killed]
            assert not dead, f"node process(es) exited: {dead}"
            self.ex.spin_once(timeout_sec=0.02)

    def spin_for(self, seconds):
        t_end = time.monotonic() + seconds
        while time.monotonic() < t_end:
            self.ex.spin_once(timeout_sec=0.02)

    killed = set()

    def kill(self, name):
        """SIGKILL the node's process (a crash: nothing is cleaned up); returns the wall time."""
        p, _ = self.procs[name]
        self.killed = self.killed | {name}
        t = time.monotonic()
        p.send_signal(signal.SIGKILL)
        p.wait(timeout=10)
        return t

    def restart(self, name):
        """Start the node's process again (same parameters); returns the wall time."""
        (entry,) = processes.spawn(self.params, self.opts, names=[name])
        self.procs[name] = (entry[1], entry[2])
        self.killed = self.killed - {name}
        return time.monotonic()


def _list(values, key):
    import json

    return json.loads(values.get(key, "[]") or "[]")


def _sim_holds(name):
    return lambda d: d[1] == "simulator" and name in _list(d[4], "held")


def _sim_holds_none(d):
    return d[1] == "simulator" and "held" in d[4] and not _list(d[4], "held")


def _controller(status=None, lost=None):
    def pred(d):
        if d[1] != "controller" or "status" not in d[4]:
            return False
        return (status is None or d[4]["status"] == status) and (lost is None or _list(d[4], "lost") == lost)
    return pred


#: tracking mode on a long ellipse, so that the arm moves all through the test
TRACKING = ("--trajectory", "ellipse", "--controller", "tracking", "--segments", "4", "--dt", "0.01",
            "--duration", "60", "--time-limit", "200")


@pytest.mark.parametrize("policy,k", [("hold", 3), ("continue", 3), ("continue", 4)],
                         ids=["hold-segment_03", "continue-segment_03", "continue-segment_04"])
def test_segment_process_killed_and_restarted(policy, k, tmp_path):
    """SIGKILL segment k of a 4-segment arm mid-run (one process per node): its neighbours report it within
    0.5 s, the segment above bridges it (for k = N, the last one, the controller listens to segment N-1's
    chain), the simulator holds it still, the controller holds the arm (hold) or keeps tracking with the
    other three (continue); started again, it is commanded again and tracking resumes."""
    s = settings(*TRACKING)
    name = f"segment_{k:02d}"
    neighbours = [f"segment_{j:02d}" for j in (k - 1, k + 1) if 1 <= j <= 4]
    others = [i for i in range(1, 5) if i != k]
    # startup_grace 0.3 s: a neighbour whose first pose had not reached the other yet when it was killed (its
    # subscription discovered but not yet matched, on a loaded machine) counts as silent as soon as one heard
    with ProcessGraph(s, tmp_path, extra={"controller": {"on_segment_loss": policy},
                                          "segment": {"startup_grace": 0.3}}) as g:
        o = g.obs
        g.spin(lambda: o.sim_t >= 0.6, 120, "the arm to run")
        tk = g.kill(name)

        def reported(n):
            return o.first(tk, lambda d: d[1] == n and name in _list(d[4], "silent"))

        g.spin(lambda: all(reported(n) for n in neighbours), 5, "the neighbours' reports")
        latency = {n: round(reported(n)[0] - tk, 3) for n in neighbours}
        print(f"\n{policy}, {name} killed: neighbours report it after {latency} s")
        # 0.27-0.31 s on an idle machine (-s prints it); up to 3.3 s seen in CI while 8 processes share 2 cores
        assert max(latency.values()) < 4.0, latency
        assert all("silent for" in reported(n)[3] for n in neighbours)
        g.spin(lambda: o.first(tk, _sim_holds(name)), 10, f"the simulator to hold {name}")
        t_held = o.first(tk, _sim_holds(name))[0]
        want = _controller("holding" if policy == "hold" else "tracking", [name])
        g.spin(lambda: o.first(tk, want), 10, f"the controller to {policy}")
        t_ctrl = max(t_held, o.first(tk, want)[0])
        print(f"{policy}, {name} killed: the simulator holds it after {t_held - tk:.2f} s, the controller "
              f"{policy}s after {o.first(tk, want)[0] - tk:.2f} s")
        g.spin_for(2.0)
        w1 = time.monotonic()
        stamps, legs_k = o.legs_between(k, t_ctrl + 0.1, w1)
        assert len(stamps) > 20 and np.all(np.diff(stamps) > 0)       # the arm is stepped on
        assert np.ptp(legs_k, axis=0).max() == 0.0                     # the lost segment held still
        moved = max(np.ptp(o.legs_between(i, t_ctrl + 0.1, w1)[1], axis=0).max() for i in others)
        if policy == "hold":
            assert moved == 0.0
        else:
            assert moved > 1e-3                                        # the others track
            errs = [float(d[4]["tip_error_m"]) for d in o.diag if d[0] > t_ctrl + 0.5 and want(d)]
            print(f"continue, {name} killed: tip error while it is lost: max {1e3 * max(errs):.3f} mm")
            assert errs and max(errs) < 5e-3
            lost_err = [float(d[4]["lost_residual_m"]) for d in o.diag if d[0] > tk and want(d)]
            print(f"continue, {name} killed: |Eq. 15 recovery - last pose heard| = {1e3 * lost_err[-1]:.3f} mm")
        tr = g.restart(name)
        g.spin(lambda: o.first(tr, _controller("tracking", [])) and o.first(tr, _sim_holds_none), 60,
               "tracking to resume")
        t_back = max(o.first(tr, _controller("tracking", []))[0], o.first(tr, _sim_holds_none)[0])
        print(f"{policy}, {name} killed: tracking resumes {t_back - tr:.2f} s after the restart")
        g.spin_for(2.0)
        w2 = time.monotonic()
        assert np.ptp(o.legs_between(k, t_back, w2)[1], axis=0).max() > 1e-4   # it moves again
        last = [d for d in o.diag if d[0] > w2 - 0.5 and _controller("tracking", [])(d)]
        assert last and float(last[-1][4]["tip_error_m"]) < 5e-3, last[-1][3] if last else None


def test_controller_killed_the_simulator_holds_every_segment(tmp_path):
    """SIGKILL the controller: after command_timeout (1.5 s) the simulator holds every segment still, reports
    them, and steps on at real-time pace; a controller started again takes over (it starts the trajectory
    over) and lock-step resumes."""
    s = settings(*TRACKING)
    every = [f"segment_{i:02d}" for i in range(1, 5)]
    with ProcessGraph(s, tmp_path) as g:
        o = g.obs
        g.spin(lambda: o.sim_t >= 0.6, 120, "the arm to run")
        tk = g.kill("controller")
        held = lambda d: d[1] == "simulator" and _list(d[4], "held") == every  # noqa: E731
        g.spin(lambda: o.first(tk, held), 10, "the simulator to hold every segment")
        t_held = o.first(tk, held)[0]
        print(f"\ncontroller killed: the simulator holds every segment after {t_held - tk:.2f} s "
              f"({o.first(tk, held)[3]})")
        assert 1.5 - 0.1 <= t_held - tk < 1.5 + 1.0
        t_sim = o.sim_t
        g.spin_for(2.0)
        stamps, _ = o.legs_between(1, t_held + 0.05, time.monotonic())
        advanced = (stamps[-1] - stamps[0]) * 1e-9
        print(f"controller killed: {advanced:.2f} sim s stepped in 2 wall s, every leg held")
        assert advanced > 0.5 and o.sim_t > t_sim                  # time goes on, in real time
        for i in range(1, 5):
            assert np.ptp(o.legs_between(i, t_held + 0.05, time.monotonic())[1], axis=0).max() == 0.0
        tr = g.restart("controller")
        back = lambda d: d[1] == "simulator" and "held" in d[4] and not _list(d[4], "held")  # noqa: E731
        g.spin(lambda: o.first(tr, back), 60, "lock-step to resume")
        t_back = o.first(tr, back)[0]
        print(f"controller restarted: lock-step resumes {t_back - tr:.2f} s after the restart")
        g.spin_for(1.5)
        assert max(np.ptp(o.legs_between(i, t_back, time.monotonic())[1], axis=0).max() for i in range(1, 5)) > 1e-3


def test_tip_vision_silent_the_controller_holds_then_resumes(tmp_path):
    """SIGKILL tip_vision: after tip_timeout (1 s) the controller holds the arm and reports it; started
    again, tracking resumes and the tip catches the reference up."""
    s = settings(*TRACKING)
    with ProcessGraph(s, tmp_path) as g:
        o = g.obs
        g.spin(lambda: o.sim_t >= 0.6, 120, "the arm to run")
        tk = g.kill("tip_vision")
        silent = lambda d: _controller("holding")(d) and "tip_vision silent" in d[3]  # noqa: E731
        g.spin(lambda: o.first(tk, silent), 10, "the controller to hold")
        t_hold = o.first(tk, silent)[0]
        print(f"\ntip_vision killed: the controller holds after {t_hold - tk:.2f} s ({o.first(tk, silent)[3]})")
        assert 1.0 - 0.1 <= t_hold - tk < 1.0 + 0.5
        # lock-step goes on, the arm held (a loaded machine may step slowly: wait for 10 states, at most 10 s)
        g.spin(lambda: len(o.legs_between(1, t_hold + 0.1, time.monotonic())[0]) > 10, 10, "states while held")
        w1 = time.monotonic()
        for i in range(1, 5):
            assert np.ptp(o.legs_between(i, t_hold + 0.1, w1)[1], axis=0).max() == 0.0
        tr = g.restart("tip_vision")
        g.spin(lambda: o.first(tr, _controller("tracking")), 60, "tracking to resume")
        t_back = o.first(tr, _controller("tracking"))[0]
        print(f"tip_vision restarted: tracking resumes {t_back - tr:.2f} s after the restart")
        g.spin_for(2.0)
        last = [d for d in o.diag if d[0] > time.monotonic() - 0.5 and _controller("tracking")(d)]
        assert last and float(last[-1][4]["tip_error_m"]) < 5e-3, last[-1][3] if last else None


def test_tip_vision_noise_of_1_mm_tracking_stays_stable():
    """tip_vision noise 1 mm (sigma per axis), tracking controller, in-process lock-step graph: the run
    converges, the tip RMSE to p_d(t) stays near the noise-free value and does not grow over the run."""
    from octo_ros.control import ArmController
    from octo_ros.launch import run_graph
    from octo_ros.sim import run

    s = settings("--trajectory", "ellipse", "--controller", "tracking", "--segments", "6", "--dt", "0.005",
                 "--duration", "2")
    clean = run(s.arm, ArmController(s.arm, s.trajectory, s.controller_config), dt=s.dt, time_limit=s.time_limit,
                info=s.info).summary
    res = run_graph(s, GraphOptions(extra={"tip_vision": {"noise_position": 0.001, "seed": 3}}, quiet=True))
    sm = res.summary
    track = np.array([st == "tracking" for st in res.status])
    err = np.linalg.norm(res.tip - res.target, axis=1)[track]
    half = len(err) // 2
    first, second = np.sqrt(np.mean(err[:half] ** 2)), np.sqrt(np.mean(err[half:] ** 2))
    print(f"\nnoise 1 mm: rmse_time {1e3 * sm['rmse_time_m']:.3f} mm (noise-free {1e3 * clean['rmse_time_m']:.3f} "
          f"mm), max {1e3 * sm['max_error_m']:.3f} mm; first / second half of the tracking {1e3 * first:.3f} / "
          f"{1e3 * second:.3f} mm; {sm['steps']} steps")
    assert res.converged, res.stop_reason
    assert np.all(np.isfinite(res.tip)) and sm["limited_steps"] == 0 and sm["clamped_leg_steps"] == 0
    assert sm["rmse_time_m"] < 1.5e-3 and sm["max_error_m"] < 5e-3
    assert second < 1.5 * first + 2e-4                 # no drift, no growth


# --------------------------------------------------------------------------- malformed messages

def _joint_state(ns, names, position=(), velocity=()):
    m = JointState(name=list(names), position=[float(v) for v in position], velocity=[float(v) for v in velocity])
    m.header.stamp.sec, m.header.stamp.nanosec = divmod(int(ns), 10**9)
    return m


def _trajectory(ns, names, points, step_ns=5_000_000, sender="/octo/controller"):
    """A leg command: JointTrajectory stamped ``ns``, point h (positions, velocities) at (h + 1) step, naming
    ``sender`` in header.frame_id (default the commander, so that the checks behind the simulator's ownership
    check, octo_ros.policy.commander, see it)."""
    m = JointTrajectory(joint_names=list(names))
    m.header.frame_id = sender
    m.header.stamp.sec, m.header.stamp.nanosec = divmod(int(ns), 10**9)
    for h, (pos, vel) in enumerate(points):
        pt = JointTrajectoryPoint(positions=[float(v) for v in pos], velocities=[float(v) for v in vel])
        pt.time_from_start.sec, pt.time_from_start.nanosec = divmod((h + 1) * step_ns, 10**9)
        m.points.append(pt)
    return m


def _pose_stamped(ns, frame="world", xyz=(0.0, 0.0, 5.0), q=(0.0, 0.0, 0.0, 1.0)):
    from geometry_msgs.msg import PoseStamped

    m = PoseStamped()
    m.header.frame_id = frame
    m.header.stamp.sec, m.header.stamp.nanosec = divmod(int(ns), 10**9)
    m.pose.position.x, m.pose.position.y, m.pose.position.z = map(float, xyz)
    (m.pose.orientation.x, m.pose.orientation.y, m.pose.orientation.z, m.pose.orientation.w) = map(float, q)
    return m


def _transform(ns, frame, child, xyz=(0.0, 0.0, 0.1), q=(0.0, 0.0, 0.0, 1.0)):
    from geometry_msgs.msg import TransformStamped

    m = TransformStamped(child_frame_id=child)
    m.header.frame_id = frame
    m.header.stamp.sec, m.header.stamp.nanosec = divmod(int(ns), 10**9)
    t, r = m.transform.translation, m.transform.rotation
    t.x, t.y, t.z = map(float, xyz)
    r.x, r.y, r.z, r.w = map(float, q)
    return m


def _chain(ns, rows, frame="base"):
    from geometry_msgs.msg import Pose, PoseArray

    m = PoseArray()
    m.header.frame_id = frame
    m.header.stamp.sec, m.header.stamp.nanosec = divmod(int(ns), 10**9)
    for r in rows:
        p = Pose()
        p.position.x, p.position.y, p.position.z = map(float, r[:3])
        p.orientation.x, p.orientation.y, p.orientation.z, p.orientation.w = map(float, r[3:])
        m.poses.append(p)
    return m


def _path(points, q=(0.0, 0.0, 0.0, 1.0)):
    from nav_msgs.msg import Path as PathMsg

    m = PathMsg()
    m.header.frame_id = "world"
    for xyz in points:
        m.poses.append(_pose_stamped(0, "world", xyz, q))
    return m


def test_malformed_messages_are_rejected_counted_and_do_not_move_the_arm(ros_context):
    """Into a live lock-step graph (in-process, N = 4), on every subscription of every node: NaN, the wrong
    number of legs, wrong joint names, undecodable bytes, non-unit quaternions, wrong frames, a chain of the
    wrong length, stamps from the past and the future, Paths that are empty / NaN / non-unit / one pose /
    out of reach. Each node reports exactly the messages it was sent as rejected (``<node>/inputs``, with
    the last reason), and the run equals the ROS-free run to 1e-9 m at every step."""
    from geometry_msgs.msg import PoseArray, PoseStamped, TransformStamped
    from nav_msgs.msg import Path as PathMsg

    from octo_ros.control import ArmController
    from octo_ros.launch.inprocess import build_nodes
    from octo_ros.sim import run

    s = settings("--trajectory", "ellipse", "--controller", "switching", "--segments", "4", "--dt", "0.005")
    ref = run(s.arm, ArmController(s.arm, s.trajectory, s.controller_config), dt=s.dt, time_limit=s.time_limit,
              info=s.info)
    opts = GraphOptions(quiet=True)
    params = node_parameters(s, opts)
    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    ex = make_executor("events", ctx)
    collector = make_collector(s, opts, ctx)
    nodes = build_nodes(params, opts, ctx)
    sim = nodes[0]
    inj = Node("injector", namespace="/octo", context=ctx)
    reports = {}

    def on_diag(msg):
        for st in msg.status:
            if st.name.endswith("/inputs"):
                reports.setdefault(st.name, []).append((level_name(st.level), st.message, values_of(st)))

    inj.create_subscription(DiagnosticArray, "/diagnostics", on_diag, state_qos(100000))
    qos = state_qos(100)
    pub = {
        "cmd2": inj.create_publisher(JointTrajectory, "segment_02/leg_velocity_cmd", qos),
        "cmd3": inj.create_publisher(JointTrajectory, "segment_03/leg_velocity_cmd", qos),
        "path": inj.create_publisher(PathMsg, "controller/path", state_qos(10)),
        "joint2": inj.create_publisher(JointState, "segment_02/joint_states", qos),
        "pose1": inj.create_publisher(TransformStamped, "segment_01/local_pose", qos),
        "chain1": inj.create_publisher(PoseArray, "segment_01/chain", qos),
        "truth": inj.create_publisher(PoseStamped, "simulator/tip_pose", qos),
        "tip": inj.create_publisher(PoseStamped, "tip_vision/tip_pose", qos),
        "chain4": inj.create_publisher(PoseArray, "segment_04/chain", qos),
    }
    topics = {k: p.topic_name for k, p in pub.items()}
    try:
        for n in [collector, inj] + nodes:
            ex.add_node(n)
        t_end = time.monotonic() + 30
        while collector.missing_endpoints() or not all(p.get_subscription_count() for p in pub.values()):
            assert time.monotonic() < t_end, collector.missing_endpoints()
            ex.spin_once(timeout_sec=0.02)
        sim.start()
        while sim.sim.k < 40:
            ex.spin_once(timeout_sec=0.05)
        now = sim.state_ns
        past = now - 20 * 5_000_000           # a state the collector has recorded already
        future = now + 100 * 10**9
        names2 = [f"seg02_leg{k}" for k in range(1, 7)]
        nan6, ok6 = [np.nan] + [0.0] * 5, [0.0] * 6
        legs2 = sim.sim.legs[1].tolist()         # a set-point where segment 2 is
        pose = (0.0, 0.0, 0.2, 0.0, 0.0, 0.0, 1.0)
        sent = {
            "simulator/inputs": [
                ("cmd2", _trajectory(now, names2, [(legs2, nan6)]), "NaN"),
                ("cmd2", _trajectory(now, names2, [(nan6, ok6)]), "NaN"),
                ("cmd2", _trajectory(now, names2[:5], [(legs2[:5], ok6[:5])]), "5 joint names"),
                ("cmd2", _trajectory(now, [f"seg09_leg{k}" for k in range(1, 7)], [(legs2, ok6)]), "joint names"),
                ("cmd2", _trajectory(now, names2, []), "no points"),
                ("cmd2", _trajectory(now, names2, [(legs2[:5], ok6)]), "5 positions"),
                ("cmd2", _trajectory(future, names2, [(legs2, ok6)]), "future"),
                ("cmd2", _trajectory(1, names2, [(legs2, ok6)]), "past"),
                ("cmd3", b"\x00\x01\x00\x00\x07\x00", "undecodable"),
            ],
            "segment_02/inputs": [
                ("joint2", _joint_state(now, names2, position=[np.nan] + [0.3] * 5), "NaN"),
                ("joint2", _joint_state(now, names2[:5], position=[0.3] * 5), "5 joint names"),
                ("joint2", _joint_state(now, [f"seg03_leg{k}" for k in range(1, 7)], position=[0.3] * 6),
                 "joint names"),
                ("joint2", _joint_state(future, names2, position=[0.3] * 6), "future"),
                ("joint2", _joint_state(1, names2, position=[0.3] * 6), "past"),
                ("pose1", _transform(past, "base", "segment_01", xyz=(np.nan, 0, 0.1)), "NaN"),
                ("pose1", _transform(past, "base", "segment_01", q=(0, 0, 0, 2)), "non-unit"),
                ("pose1", _transform(past, "world", "segment_07"), "frames"),
                ("pose1", _transform(future, "base", "segment_01"), "future"),
                ("chain1", _chain(past, [(np.nan, 0, 0.2, 0, 0, 0, 1)]), "NaN"),
                ("chain1", _chain(past, [(0, 0, 0.2, 0, 0, 0.5, 0.5)]), "non-unit"),
                ("chain1", _chain(past, [pose, pose]), "2 poses, expected 1"),
                ("chain1", _chain(future, [pose]), "future"),
                ("chain1", _chain(1, [pose]), "past"),
            ],
            "tip_vision/inputs": [
                ("truth", _pose_stamped(past, xyz=(np.inf, 0, 5)), "NaN or inf"),
                ("truth", _pose_stamped(past, q=(0.1, 0, 0, 1)), "non-unit"),
                ("truth", _pose_stamped(past, frame="map"), "frame_id"),
                ("truth", _pose_stamped(future), "future"),
                ("truth", _pose_stamped(1), "past"),
            ],
            "controller/inputs": [
                ("tip", _pose_stamped(now, xyz=(np.nan, 0, 5)), "NaN"),
                ("tip", _pose_stamped(now, q=(0, 0, 0, 0)), "non-unit"),
                ("tip", _pose_stamped(now, frame="base"), "frame_id"),
                ("tip", _pose_stamped(future), "future"),
                ("tip", _pose_stamped(1), "past"),
                ("chain4", _chain(past, [pose] * 3 + [(0, 0, np.nan, 0, 0, 0, 1)]), "NaN"),
                ("chain4", _chain(past, [pose] * 3 + [(0, 0, 0.2, 1, 1, 0, 0)]), "non-unit"),
                ("chain4", _chain(past, [pose] * 2), "2 poses, expected 4"),
                ("chain4", _chain(past, [pose] * 4, frame="world"), "frame_id"),
                ("chain4", _chain(future, [pose] * 4), "future"),
                ("chain4", _chain(1, [pose] * 4), "past"),
            ],
        }
        paths = [(_path([]), "empty Path"), (_path([(0, 0, 5), (np.nan, 0, 5)]), "NaN"),
                 (_path([(0, 0, 5), (0.1, 0, 5)], q=(0, 0, 1, 1)), "non-unit"), (_path([(0, 0, 5)]), "at least 2"),
                 (_path([(0, 0, 5), (0, 0, 40)]), "beyond the arm's reach")]
        sent["simulator/inputs"] += [("path", m, why) for m, why in paths]
        sent["controller/inputs"] += [("path", m, why) for m, why in paths]
        for topic, msg, _ in [x for v in sent.values() for x in v if x[0] != "path"] + sent["simulator/inputs"][-5:]:
            pub[topic].publish(msg)
        guards = {"simulator/inputs": sim.guard, "segment_02/inputs": nodes[2].guard,
                  "tip_vision/inputs": nodes[-2].guard, "controller/inputs": nodes[-1].guard}
        t_end = time.monotonic() + 120
        while not collector.future.done():
            assert time.monotonic() < t_end, "the run did not end"
            ex.spin_once(timeout_sec=0.05)
        t_end = time.monotonic() + 2.0
        while time.monotonic() < t_end:
            ex.spin_once(timeout_sec=0.05)
    finally:
        ex.shutdown()                 # an EventsExecutor left running keeps its nodes in the graph
        for n in [collector, inj] + nodes:
            n.destroy_node()
        rclpy.try_shutdown(context=ctx)
    for name, msgs in sent.items():
        got = reports.get(name)
        assert got, f"no {name} report"
        level, message, values = max(got, key=lambda r: int(r[2]["rejected"]))
        print(f"\n{name}: {values['rejected']} rejected (sent {len(msgs)}); last: {values['last_reason']}")
        assert int(values["rejected"]) == len(msgs), (name, values)
        assert level == "WARN" and values["last_reason"] and "rejected" in message
        left = list(guards[name].recent)              # each message rejected for its own reason
        for topic, _, why in msgs:
            hit = next((r for r in left if r[0] == topics[topic] and why in r[1]), None)
            assert hit, (name, topic, why, left)
            left.remove(hit)
    # nothing moved the arm: the run is the ROS-free one, step by step
    res = collector.result
    assert (res.converged, res.stop_reason) == (ref.converged, ref.stop_reason)
    assert len(res.t) == len(ref.t) and np.array_equal(res.t, ref.t)
    assert np.abs(res.tip - ref.tip).max() <= 1e-9 and np.abs(res.target - ref.target).max() <= 1e-9
    assert list(res.status) == list(ref.status) and res.summary["waypoints_reached"] == 21


# --------------------------------------------------------------------------- limits

def test_limits_the_controller_reports_a_target_out_of_reach_within_them(tmp_path):
    """A target inside the straight-arm reach (5.943 m for N = 4, l_max = 1.5 m) that the isovolumetric arm
    cannot reach with legs <= l_max: the controller scales every step (l_max), keeps every leg inside the
    limits (the simulator never clamps), and says so on /diagnostics (``unreachable``) after stuck_time."""
    from octo_ros.launch.inprocess import build_nodes

    csv = tmp_path / "up.csv"
    csv.write_text("t,x,y,z\n0,0,0,5\n1,0,0,5.9\n")
    # absolute limits, the same for every segment (the defaults scale with the arm), and the resolution that scales
    # a step to keep inside them (limit_mode: scale): saturation in the null space reaches this target within them
    limits = tmp_path / "limits.yaml"
    limits.write_text("/**:\n  ros__parameters:\n    limits:\n      l_min: 0.08\n      l_max: 1.5\n"
                      "    controller:\n      limit_mode: scale\n")
    s = settings("--trajectory", str(csv), "--controller", "regulate", "--segments", "4", "--dt", "0.01",
                 "--time-limit", "1.5", "--config", str(limits))
    opts = GraphOptions(quiet=True)
    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    ex = make_executor("events", ctx)
    collector = make_collector(s, opts, ctx)
    nodes = build_nodes(node_parameters(s, opts), opts, ctx)
    obs = Observer(ctx, 4)
    try:
        for n in [collector, obs] + nodes:
            ex.add_node(n)
        t_end = time.monotonic() + 30
        while collector.missing_endpoints():
            assert time.monotonic() < t_end
            ex.spin_once(timeout_sec=0.02)
        nodes[0].start()
        t_end = time.monotonic() + 120
        while not collector.future.done():
            assert time.monotonic() < t_end
            ex.spin_once(timeout_sec=0.05)
    finally:
        ex.shutdown()                 # an EventsExecutor left running keeps its nodes in the graph
        for n in [collector, obs] + nodes:
            n.destroy_node()
        rclpy.try_shutdown(context=ctx)
    res = collector.result
    sm = res.summary
    flagged = [d for d in obs.diag if d[1] == "controller" and d[4].get("unreachable") == "true"]
    assert flagged, "no unreachable report"
    d = flagged[0]
    print(f"\nlimits: {d[3]} (at t = {float(d[4]['sim_time_s']):g} s); {sm['limited_steps']} of {sm['steps']} steps "
          f"scaled, {sm['clamped_leg_steps']} leg-steps clamped by the simulator; final |e| = "
          f"{1e3 * np.linalg.norm(res.tip[-1] - res.target[-1]):.1f} mm")
    assert d[2] == "WARN" and "cannot be reached within the leg limits" in d[3] and "l_max" in d[3]
    assert 0.5 - 1e-9 <= float(d[4]["sim_time_s"]) < 1.0
    assert not res.converged and sm["clamped_leg_steps"] == 0 and sm["limited_steps"] > 0.9 * sm["steps"]
    legs = np.vstack([np.array([r[2] for r in obs.legs[i]]) for i in range(1, 5)])
    assert legs.max() <= s.limits.l_max + 1e-12 and legs.min() >= s.limits.l_min - 1e-12


def test_limits_the_simulator_clamps_a_rogue_command_and_reports_it(ros_context):
    """A command far past v_max on every leg of segment 1 (lock-step, the test answers as the controller):
    the legs move at v_max exactly, stop at l_max exactly, and the simulator reports both on /diagnostics."""
    from rclpy.parameter import Parameter

    from octo_ros.nodes.simulator import SimulatorNode
    from octo_ros.ros.conversions import leg_joint_names
    from octo_ros.ros.wire import encode_joint_trajectory, joint_names_blob

    dt, N = 0.01, 4
    sim = SimulatorNode(context=ros_context, namespace="/octo", parameter_overrides=[
        Parameter(k, value=v) for k, v in {"arm.segments": N, "dt": dt, "autostart": False, "trajectory": "reach",
                                           "diagnostics_period": 0.0, "commander": "rogue_controller",
                                           "limits.l_max": 1.5, "limits.l_min": 0.08}.items()])
    io = Node("rogue_controller", namespace="/octo", context=ros_context)
    obs = Observer(ros_context, N)
    pubs = [io.create_publisher(JointTrajectory, segment_topic(i, "leg_velocity_cmd"), state_qos())
            for i in range(1, 5)]
    blobs = [joint_names_blob(leg_joint_names(i), io.get_fully_qualified_name()) for i in range(1, 5)]
    dt_ns = int(dt * 1e9)

    def answer(data):
        ns = decode_joint_state(data)[0]
        # segment 1: a set-point 0.5 m longer on every leg, asked of it at 50 m/s = 5 x v_max
        pubs[0].publish(encode_joint_trajectory(ns, blobs[0], (sim.sim.legs[0] + 0.5)[None], np.full((1, 6), 50.0),
                                                dt_ns))
        for i, (pub, blob) in enumerate(zip(pubs[1:], blobs[1:])):
            pub.publish(encode_joint_trajectory(ns, blob, sim.sim.legs[i + 1][None], np.zeros((1, 6)), dt_ns))

    io.create_subscription(JointState, segment_topic(4, "joint_states"), answer, state_qos(), raw=True)
    ex = make_executor("events", ros_context)
    for n in (sim, io, obs):
        ex.add_node(n)
    try:
        t_end = time.monotonic() + 20
        while not (all(p.get_subscription_count() for p in pubs) and sim.count_publishers(
                "/octo/segment_01/leg_velocity_cmd") and io.count_publishers("/octo/segment_04/joint_states")):
            assert time.monotonic() < t_end
            ex.spin_once(timeout_sec=0.02)
        sim.start()
        while sim.sim.k < 200:
            assert time.monotonic() < t_end + 60
            ex.spin_once(timeout_sec=0.05)
        for _ in range(5):
            ex.spin_once(timeout_sec=0.05)
    finally:
        ex.shutdown()                 # an EventsExecutor left running keeps its nodes in the graph
        for n in (sim, io, obs):
            n.destroy_node()
    legs = np.array([r[2] for r in obs.legs[1]])
    step = np.diff(legs, axis=0)
    lim = sim.limits
    assert np.abs(step).max() <= lim.v_max * dt * (1 + 1e-12)                # never faster than v_max
    assert np.allclose(step[0], min(lim.v_max * dt, lim.l_max - legs[0].max()), rtol=1e-12, atol=0)  # at v_max
    assert legs.max() == lim.l_max and np.all(legs[-1] == lim.l_max)          # stopped at l_max exactly
    assert all(np.all(np.array([r[2] for r in obs.legs[i]]) == obs.legs[i][0][2]) for i in (2, 3, 4))  # untouched
    warn = [d for d in obs.diag if d[1] == "simulator" and d[2] == "WARN" and "clamped" in d[3]]
    assert any("v_max" in d[3] for d in warn) and any("l_max" in d[3] for d in warn)
    print(f"\nsimulator clamps: {warn[0][3]} ... {warn[-1][3]}; clamped_leg_steps = "
          f"{warn[-1][4]['clamped_leg_steps']}")


def test_fault_parameters_are_declared_with_their_ranges(ros_context):
    """on_segment_loss (hold | continue, default hold) and the timeouts are declared with a description and
    a range; on_segment_loss can be switched at run time, and a value outside its choices is refused."""
    from rclpy.parameter import Parameter

    from octo_ros.nodes.controller import ControllerNode
    from octo_ros.nodes.segment import SegmentNode
    from octo_ros.nodes.simulator import SimulatorNode

    s = settings("--segments", "4", "--dt", "0.01")
    params = node_parameters(s, GraphOptions())
    ctrl = ControllerNode(context=ros_context, namespace="/octo",
                          parameter_overrides=[Parameter(k, value=v) for k, v in params["controller"].items()])
    seg = SegmentNode(2, context=ros_context, namespace="/octo",
                      parameter_overrides=[Parameter(k, value=v) for k, v in params["segment_02"].items()])
    sim = SimulatorNode(context=ros_context, namespace="/octo",
                        parameter_overrides=[Parameter(k, value=v) for k, v in params["simulator"].items()])
    try:
        d = ctrl.describe_parameter("on_segment_loss")
        assert ctrl.policy == "hold" and "hold" in d.description and "continue" in d.description
        assert ctrl.set_parameters([Parameter("on_segment_loss", value="continue")])[0].successful
        assert ctrl.policy == "continue"
        bad = ctrl.set_parameters([Parameter("on_segment_loss", value="sideways")])[0]
        assert not bad.successful and "hold, continue" in bad.reason and ctrl.policy == "continue"
        for node, name, default in [(ctrl, "tip_timeout", 1.0), (ctrl, "chain_timeout", 1.0),
                                    (ctrl, "stuck_time", 0.5), (ctrl, "stamp_tolerance", 0.5),
                                    (seg, "silence_timeout", 0.25), (seg, "bridge_timeout", 0.5),
                                    (seg, "startup_grace", 3.0), (seg, "watch_period", 0.05),
                                    (sim, "command_timeout", 1.5)]:
            assert node.get_parameter(name).value == default, name
            d = node.describe_parameter(name)
            assert d.description.endswith(("wall s.", "sim s.")) and d.floating_point_range, name
    finally:
        for n in (ctrl, seg, sim):
            n.destroy_node()
