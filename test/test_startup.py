"""Start-up of a graph of node processes (octo_ros.policy.startup, octo_ros.launch.startup): a node whose links
never come up is started again, a bounded number of times; the graph then comes up, over real DDS."""
import subprocess
import sys
import time

import pytest

from octo_ros.policy.startup import StartupWatch

# --------------------------------------------------------------------------- the policy, ROS-free

def test_nothing_is_started_again_while_discovery_makes_progress():
    w = StartupWatch(stall_after=10.0, max_restarts=2)
    missing = [{"segment_01", "segment_02", "controller"}, {"segment_01", "segment_02"}, {"segment_02"}]
    t = 0.0
    for m in missing * 3:          # the missing set changes at every call: progress (or churn), never a stall
        assert w.due(t, m) == []
        t += 9.0
    assert w.restarts == {}


def test_a_node_missing_for_stall_after_is_started_again_then_the_wait_starts_over():
    w = StartupWatch(stall_after=10.0, max_restarts=2)
    assert w.due(0.0, {"segment_02"}) == []
    assert w.due(9.9, {"segment_02"}) == []
    assert w.due(10.0, {"segment_02"}) == ["segment_02"]
    assert w.restarts == {"segment_02": 1}
    assert w.due(19.9, {"segment_02"}) == []          # a new process gets stall_after of its own
    assert w.due(20.0, {"segment_02"}) == ["segment_02"]
    assert w.due(30.0, {"segment_02"}) == []          # max_restarts reached
    assert w.due(100.0, {"segment_02"}) == []
    assert w.restarts == {"segment_02": 2}


def test_every_node_of_a_stalled_set_is_due_once_each_and_an_empty_set_is_not_a_stall():
    w = StartupWatch(stall_after=1.0, max_restarts=1)
    assert w.due(0.0, set()) == [] and w.due(5.0, set()) == []
    assert w.due(5.0, {"tip_vision", "segment_01"}) == []
    assert w.due(6.0, ["segment_01", "tip_vision"]) == ["segment_01", "tip_vision"]
    assert w.due(7.0, {"segment_01", "tip_vision"}) == []
    assert w.restarts == {"segment_01": 1, "tip_vision": 1}


def test_max_restarts_zero_never_restarts_and_bad_settings_are_refused():
    w = StartupWatch(stall_after=1.0, max_restarts=0)
    assert w.due(0.0, {"simulator"}) == [] and w.due(10.0, {"simulator"}) == []
    with pytest.raises(ValueError, match="stall_after"):
        StartupWatch(stall_after=0.0)
    with pytest.raises(ValueError, match="max_restarts"):
        StartupWatch(max_restarts=-1)


# --------------------------------------------------------------------------- the launcher's wait, over DDS

rclpy = pytest.importorskip("rclpy")
from octo_ros.cli.common import build_parser, settings_from_args  # noqa: E402
from octo_ros.launch import processes  # noqa: E402
from octo_ros.launch.collector import make_collector  # noqa: E402
from octo_ros.launch.options import GraphError, GraphOptions  # noqa: E402
from octo_ros.launch.parameters import node_parameters  # noqa: E402
from octo_ros.launch.startup import wait_for_graph  # noqa: E402
from octo_ros.ros.executor import StopFlag, make_executor  # noqa: E402

_ARGS = ["--segments", "3", "--dt", "0.01", "--controller", "tracking", "--duration", "0.5", "--no-output"]


class _Graph:
    """A 3-segment graph of node processes in which segment_02's process never brings up its node (a process
    that only sleeps), observed by a collector in this process."""

    def __init__(self, tmp_path, **opts):
        self.s = settings_from_args(build_parser("test_startup", "").parse_args(_ARGS))
        self.opts = GraphOptions(processes=True, log_dir=str(tmp_path), **opts)
        self.params = node_parameters(self.s, self.opts)
        self.context = rclpy.Context()
        rclpy.init(context=self.context)
        self.ex = make_executor("events", self.context)
        self.collector = make_collector(self.s, self.opts, self.context)
        self.ex.add_node(self.collector)
        self.procs = processes.spawn(self.params, self.opts, names=[n for n in self.params if n != "segment_02"])
        self.mute = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(600)"])
        self.procs.append(("segment_02", self.mute, tmp_path / "segment_02.log"))

    def close(self):
        processes.stop_children(self.procs + [("mute", self.mute, None)], quick=True)
        self.ex.shutdown()
        self.collector.destroy_node()
        rclpy.try_shutdown(context=self.context)


def test_a_node_process_whose_links_never_come_up_is_started_again_and_the_graph_comes_up(tmp_path):
    g = _Graph(tmp_path, startup_stall=3.0, startup_restarts=2)
    try:
        restarted = wait_for_graph(g.ex, g.collector, g.procs, g.params, g.opts, StopFlag(), timeout=60.0)
        # segment_02 at least; on a loaded machine a node merely slow to start while nothing else came up for
        # startup_stall may be started again too (harmless: the graph still comes up)
        assert restarted.get("segment_02", 0) >= 1 and set(restarted) <= set(g.params), restarted
        assert g.collector.missing_endpoints() == [] and g.collector.missing_nodes() == set()
        entry = [p for name, p, _ in g.procs if name == "segment_02"]
        assert len(entry) == 1 and entry[0] is not g.mute and entry[0].poll() is None
        assert g.mute.poll() is not None                  # the mute process was stopped
    finally:
        g.close()


def test_with_no_restarts_the_wait_ends_naming_what_is_missing_and_the_nodes_seen(tmp_path):
    g = _Graph(tmp_path, startup_stall=1.0, startup_restarts=0)
    try:
        with pytest.raises(GraphError) as err:
            wait_for_graph(g.ex, g.collector, g.procs, g.params, g.opts, StopFlag(), timeout=8.0)
        text = str(err.value)
        assert text.startswith("the node graph not ready after 8 s; missing: ")
        assert "segment_02/joint_states: 0/1 subscribers (seen: none)" in text
        assert "segment_01/local_pose: 0/1 subscribers (seen: none)" in text
        assert "segment_03/local_pose: 0/1 subscribers (seen: none)" in text or " ..." in text
        assert g.collector.missing_nodes() == {"segment_02"}
        assert g.mute.poll() is None                      # never touched
    finally:
        g.close()


def test_the_segments_never_heard_before_the_first_state_are_named_and_only_then(ros_context):
    """The collector names the segments its neighbours report never heard while no state is recorded since the
    start (what the launcher kills for the supervisor to start again), and none before the start or after the
    first state."""
    from octo_ros.ros import diagnostics as diag
    from octo_ros.ros.names import DIAGNOSTICS

    s = settings_from_args(build_parser("test_startup", "").parse_args(_ARGS))
    col = make_collector(s, GraphOptions(processes=True), ros_context)
    try:
        def report(name, level, text):
            col._feed(DIAGNOSTICS, diag.array(0, diag.status(name, name, level, text, {})))

        report("segment_01", diag.WARN, "segment_02 never heard")
        report("segment_03", diag.WARN, "segment_02 never heard; segment_04 silent for 1.2 s")
        assert col.never_heard_at_start() == set()            # not started: nothing is late yet
        col.armed()
        assert col.never_heard_at_start() == {"segment_02"}
        report("segment_03", diag.OK, "neighbours OK")
        report("segment_01", diag.WARN, "segment_02 silent for 2.0 s")
        assert col.never_heard_at_start() == set()            # heard since: a silence is the supervisor's
        report("segment_01", diag.WARN, "segment_02 never heard")
        col.record.last_ns = 0                                # the first state is recorded
        assert col.never_heard_at_start() == set()
    finally:
        col.destroy_node()


def test_a_segment_never_heard_before_the_first_state_is_killed_and_the_supervisor_starts_it_again(tmp_path,
                                                                                                    ros_context):
    """The launcher's watch after the start (graph._restart_never_heard): segment_02's process (here one that
    never brings up its node) is killed once its neighbours' never-heard reports stood for startup_stall with no
    state recorded, the stall clock starts over, and the launcher's Supervisor respawns it as a real segment
    process."""
    from octo_ros.launch.graph import _restart_never_heard
    from octo_ros.launch.processes import Supervisor
    from octo_ros.policy.respawn import RespawnPolicy
    from octo_ros.ros import diagnostics as diag
    from octo_ros.ros.names import DIAGNOSTICS

    s = settings_from_args(build_parser("test_startup", "").parse_args(_ARGS))
    opts = GraphOptions(processes=True, log_dir=str(tmp_path), startup_stall=1.0, startup_restarts=1)
    params = node_parameters(s, opts)
    col = make_collector(s, opts, ros_context)
    mute = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(600)"])
    events = []
    sup = Supervisor([("segment_02", mute, tmp_path / "segment_02.log")], params, opts,
                     RespawnPolicy(True, 0.0, 5), lambda *a: events.append(a))
    try:
        col.armed()
        for by in ("segment_01", "segment_03"):
            col._feed(DIAGNOSTICS, diag.array(0, diag.status(by, by, diag.WARN, "segment_02 never heard", {})))
        armed_at = col.last_record_wall
        watch = StartupWatch(opts.startup_stall, opts.startup_restarts)
        t_end = time.monotonic() + 30.0
        while mute.poll() is None:
            assert time.monotonic() < t_end, "segment_02's process was never killed"
            _restart_never_heard(watch, col, sup)
            time.sleep(0.05)
        assert mute.returncode == -9 and watch.restarts == {"segment_02": 1}
        assert col.last_record_wall > armed_at                  # the stall timeout counts from the restart
        assert sup.poll() is None                               # not the end of the run: a respawn
        (name, new, _), = sup.entries()
        assert name == "segment_02" and new is not mute and new.poll() is None
        assert [e[2]["action"] for e in events] == ["respawn", "respawned"], events
        for _ in range(30):                                     # max_restarts reached: never again
            _restart_never_heard(watch, col, sup)
        assert new.poll() is None and watch.restarts == {"segment_02": 1}
    finally:
        processes.stop_children(sup.entries() + [("mute", mute, None)], quick=True)
        col.destroy_node()
