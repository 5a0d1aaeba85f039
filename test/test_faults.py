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
import os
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

from octo_ros.cli.common import build_parser, settings_from_args  # noqa: E402
from octo_ros.nodes import StopFlag, decode_joint_state, make_executor, segment_topic, state_qos  # noqa: E402
from octo_ros.nodes import graph as graph_mod  # noqa: E402
from octo_ros.nodes.diagnostics import level_name, values_of  # noqa: E402
from octo_ros.nodes.graph import GraphOptions, make_collector, node_parameters  # noqa: E402

REPO = Path(__file__).resolve().parents[1]


def settings(*argv):
    return settings_from_args(build_parser("test_faults", "").parse_args(list(argv) + ["--no-output"]))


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
        try:
            for name, p, log in graph_mod._spawn(self.params, self.opts):
                self.procs[name] = (p, log)
            graph_mod._spin_until(self.ex, collector, lambda: not collector.missing_endpoints(), 90.0,
                                  "the node graph", self.stop)
            graph_mod._start_remote(self.ex, collector, self.opts, self.stop)
        except BaseException:
            self.__exit__()
            raise
        finally:
            self.ex.remove_node(collector)
            collector.destroy_node()
        return self

    def __exit__(self, *exc):
        graph_mod._stop_children([(n, p, log) for n, (p, log) in self.procs.items()], quick=True)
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
        (entry,) = graph_mod._spawn(self.params, self.opts, names=[name])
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


@pytest.mark.parametrize("policy", ["hold", "continue"])
def test_segment_process_killed_and_restarted(policy, tmp_path):
    """SIGKILL segment_03 of a 4-segment arm mid-run (one process per node): its neighbours report it within
    0.5 s, segment_04 bridges it, the simulator holds it still, the controller holds the arm (hold) or keeps
    tracking with segments 1, 2, 4 (continue); started again, it is commanded again and tracking resumes."""
    s = settings(*TRACKING)
    with ProcessGraph(s, tmp_path, extra={"controller": {"on_segment_loss": policy}}) as g:
        o = g.obs
        g.spin(lambda: o.sim_t >= 0.6, 120, "the arm to run")
        tk = g.kill("segment_03")

        def reported(n):
            return o.first(tk, lambda d: d[1] == n and "segment_03" in _list(d[4], "silent"))

        g.spin(lambda: reported("segment_02") and reported("segment_04"), 5, "the neighbours' reports")
        latency = {n: reported(n)[0] - tk for n in ("segment_02", "segment_04")}
        print(f"\n{policy}: neighbours report segment_03 after {latency} s")
        assert max(latency.values()) < 0.5, latency
        assert "silent for" in reported("segment_02")[3]
        g.spin(lambda: o.first(tk, _sim_holds("segment_03")), 10, "the simulator to hold segment_03")
        t_held = o.first(tk, _sim_holds("segment_03"))[0]
        want = _controller("holding" if policy == "hold" else "tracking", ["segment_03"])
        g.spin(lambda: o.first(tk, want), 10, f"the controller to {policy}")
        t_ctrl = max(t_held, o.first(tk, want)[0])
        print(f"{policy}: simulator holds segment_03 after {t_held - tk:.2f} s, controller {policy}s after "
              f"{o.first(tk, want)[0] - tk:.2f} s")
        g.spin_for(2.0)
        w1 = time.monotonic()
        stamps, legs3 = o.legs_between(3, t_ctrl + 0.1, w1)
        assert len(stamps) > 20 and np.all(np.diff(stamps) > 0)       # the arm is stepped on
        assert np.ptp(legs3, axis=0).max() == 0.0                      # segment 3 held still
        moved = max(np.ptp(o.legs_between(i, t_ctrl + 0.1, w1)[1], axis=0).max() for i in (1, 2, 4))
        if policy == "hold":
            assert moved == 0.0
        else:
            assert moved > 1e-3                                        # the others track
            errs = [float(d[4]["tip_error_m"]) for d in o.diag if d[0] > t_ctrl + 0.5 and want(d)]
            print(f"continue: tip error while segment_03 is lost: max {1e3 * max(errs):.3f} mm")
            assert errs and max(errs) < 5e-3
            lost_err = [float(d[4]["lost_residual_m"]) for d in o.diag if d[0] > tk and want(d)]
            print(f"continue: |Eq. 15 recovery - last pose heard| = {1e3 * lost_err[-1]:.3f} mm")
        tr = g.restart("segment_03")
        g.spin(lambda: o.first(tr, _controller("tracking", [])) and o.first(tr, _sim_holds_none), 60,
               "tracking to resume")
        t_back = max(o.first(tr, _controller("tracking", []))[0], o.first(tr, _sim_holds_none)[0])
        print(f"{policy}: tracking resumes {t_back - tr:.2f} s after the restart")
        g.spin_for(2.0)
        w2 = time.monotonic()
        assert np.ptp(o.legs_between(3, t_back, w2)[1], axis=0).max() > 1e-4   # segment 3 moves again
        last = [d for d in o.diag if d[0] > w2 - 0.5 and _controller("tracking", [])(d)]
        assert last and float(last[-1][4]["tip_error_m"]) < 5e-3, last[-1][3] if last else None
