"""How the launcher puts the nodes in processes (``--processes node|split``) and the container that runs several
nodes in one process (octo_ros.launch.container)."""
import subprocess
import sys

import pytest

from octo_ros.launch.container import split_nodes_arg
from octo_ros.launch.options import SPLIT_ARM, process_units

NODES = ["simulator", "segment_01", "segment_02", "segment_03", "tip_vision", "controller"]


def test_node_layout_is_one_process_per_node():
    assert process_units(NODES, "node") == [(n, [n]) for n in NODES]


def test_split_layout_puts_the_segments_together_and_the_rest_together():
    assert process_units(NODES, "split") == [(SPLIT_ARM, ["simulator", "tip_vision", "controller"]),
                                             ("segments", ["segment_01", "segment_02", "segment_03"])]
    # a launcher hosting part of the graph (--nodes) splits what it hosts
    assert process_units(["segment_02"], "split") == [("segments", ["segment_02"])]
    assert process_units(["controller", "tip_vision"], "split") == [("controller+tip_vision",
                                                                     ["controller", "tip_vision"])]


def test_an_unknown_layout_is_refused():
    with pytest.raises(ValueError, match="process layout 'threads' is not one of node, split"):
        process_units(NODES, "threads")


def test_the_container_reads_its_node_list():
    assert split_nodes_arg(["--nodes", "segment_01,segment_02", "--executor", "single", "--ros-args", "-r", "x"]) == (
        ["segment_01", "segment_02"], ["--executor", "single", "--ros-args", "-r", "x"])
    assert split_nodes_arg(["--nodes=simulator"]) == (["simulator"], [])
    with pytest.raises(ValueError, match="--nodes LIST is required"):
        split_nodes_arg(["--executor", "events"])
    with pytest.raises(ValueError, match="'segment_x' is not a node of the graph"):
        split_nodes_arg(["--nodes", "segment_01,segment_x"])


def test_the_container_says_what_is_wrong_in_one_line(ros_subprocess_env):
    r = subprocess.run([sys.executable, "-m", "octo_ros.launch.container", "--nodes", "camera"],
                       capture_output=True, text=True, env=ros_subprocess_env, timeout=60)
    assert r.returncode == 2
    assert r.stderr.strip().splitlines() == [
        "octo_ros.launch.container: error: --nodes: 'camera' is not a node of the graph (simulator, tip_vision, "
        "controller, segment_NN)"]


def test_a_container_that_exits_is_respawned_with_all_its_nodes(tmp_path):
    """The supervisor of --processes split treats a container as one node process: killed, it is started
    again under its name with every node it held (respawn delay 0), and the process that runs the
    simulator is the critical one."""
    import signal
    import time

    from octo_ros.cli.common import build_parser, settings_from_args
    from octo_ros.launch.options import GraphOptions
    from octo_ros.launch.parameters import node_parameters
    from octo_ros.launch.processes import Supervisor, spawn, stop_children
    from octo_ros.policy.respawn import RespawnPolicy

    s = settings_from_args(build_parser("t", "").parse_args(["--segments", "2", "--no-output"]))
    options = GraphOptions(processes=True, layout="split", log_dir=str(tmp_path), quiet=True)
    params = node_parameters(s, options)
    procs = spawn(params, options, names=["segment_01", "segment_02"])
    reports = []
    sup = Supervisor(procs, params, options, RespawnPolicy(True, 0.0, 5, critical=[SPLIT_ARM]),
                     lambda level, line, values: reports.append((level, line)))
    try:
        assert [n for n, _, _ in procs] == ["segments"]
        old = procs[0][1]
        time.sleep(1.0)
        assert old.poll() is None                              # both segment nodes spin in it
        old.send_signal(signal.SIGKILL)
        old.wait(timeout=10)
        assert sup.poll() is None                              # not critical: no end of the run
        new = dict((n, p) for n, p, _ in sup.entries())["segments"]
        assert new.pid != old.pid and new.poll() is None
        assert [lv for lv, _ in reports] == ["WARN", "OK"]
        assert "node process segments respawned" in reports[1][1]
        assert sup.events[0]["node"] == "segments" and sup.events[0]["action"] == "respawn"
        assert "segment_02" in (tmp_path / "graph_params.yaml").read_text()
    finally:
        stop_children(sup.entries())


def test_the_cpu_meter_counts_what_a_process_spends_between_start_and_stop():
    import os
    import time

    from octo_ros.launch.cpu import CpuMeter, process_cpu_s

    child = subprocess.Popen([sys.executable, "-c", "import time\nt = time.time()\nwhile time.time() - t < 3: pass"])
    try:
        assert process_cpu_s(os.getpid()) > 0 and process_cpu_s(10 ** 9) is None
        meter = CpuMeter()
        meter.start([("busy", child.pid)])
        t0 = time.process_time()
        while time.process_time() - t0 < 0.3:      # this process works 0.3 s of CPU too
            pass
        time.sleep(0.7)
        got = meter.stop(10, [("busy", child.pid), ("other", os.getpid())])
    finally:
        child.kill()
        child.wait()
    assert set(got) == {"launcher", "busy"}           # a process not there at the start is left out
    assert 25.0 <= got["launcher"] <= 60.0            # >= 0.3 s / 10 steps
    assert got["busy"] >= 10.0                        # the busy child: up to 1 s of CPU over 10 steps


def test_a_real_time_run_across_processes_lowers_the_collector_not_the_nodes(tmp_path, ros_subprocess_env):
    """launch_arm.py --realtime --processes split: the launcher (the collector) lowers its own priority once the
    node processes run; the nodes' processes, forked from the fork server, keep theirs (read from /proc while
    the run goes on)."""
    import json
    import os
    import time

    out = tmp_path / "run"
    cmd = [sys.executable, "scripts/launch_arm.py", "--processes", "split", "--realtime", "--segments", "4",
           "--controller", "tracking", "--duration", "2", "--dt", "0.02", "--quiet", "--output", str(out)]
    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    p = subprocess.Popen(cmd, cwd=root, env=ros_subprocess_env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                         text=True)
    base = os.getpriority(os.PRIO_PROCESS, 0)
    seen = {}
    t_end = time.monotonic() + 120
    while p.poll() is None and time.monotonic() < t_end:
        for pid in [int(x) for x in os.listdir("/proc") if x.isdigit()]:
            try:
                links = [os.readlink(f"/proc/{pid}/fd/{fd}") for fd in os.listdir(f"/proc/{pid}/fd")]
                nice = os.getpriority(os.PRIO_PROCESS, pid)
            except OSError:
                continue
            for name in ("segments.log", "simulator+tip_vision+controller.log"):
                if any(link.endswith(name) for link in links):
                    seen[name] = nice
        time.sleep(0.5)
    _, err = p.communicate(timeout=60)
    assert p.returncode == 0, err
    s = json.loads((out / "summary.json").read_text())
    assert s["graph"]["launcher_nice"] == base + 10
    assert seen == {"segments.log": base, "simulator+tip_vision+controller.log": base}
