"""The launcher as a supervisor (``--processes``): a node process that dies does not end the run.

Through the launcher's own command line, as a user runs it: ``scripts/launch_arm.py --processes`` is started,
one of its node processes is killed with SIGKILL once the arm is stepping, and the run is watched to its end.
The bounds are what a loaded 2-core machine still meets (every node is its own interpreter).
"""
import json
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

pytest.importorskip("rclpy")

REPO = Path(__file__).resolve().parents[1]


def _descendants(pid):
    """{pid: command line} of the processes below ``pid`` (the node processes are forked from a server the
    launcher started, so they are its grandchildren)."""
    parent, cmdline = {}, {}
    for entry in os.listdir("/proc"):
        if not entry.isdigit():
            continue
        try:
            stat = Path(f"/proc/{entry}/stat").read_text()
            parent[int(entry)] = int(stat[stat.rindex(")") + 2:].split()[1])
            cmdline[int(entry)] = Path(f"/proc/{entry}/cmdline").read_bytes().replace(b"\0", b" ").decode()
        except (OSError, ValueError):
            continue
    below, frontier = {}, {pid}
    while frontier:
        frontier = {p for p, pp in parent.items() if pp in frontier and p not in below}
        below.update({p: cmdline[p] for p in frontier})
    return below


def _node_pid(pid, node):
    """The pid of ``node``'s process below the launcher ``pid``: the forked child whose log is <node>.log is
    found by the log file its output goes to."""
    for p in _descendants(pid):
        try:
            if any(os.readlink(f"/proc/{p}/fd/{fd}").endswith(f"/{node}.log") for fd in (1, 2)):
                return p
        except OSError:
            pass
    raise AssertionError(f"no process of {node} below {pid}: {_descendants(pid)}")


def _fault_exit(summary, stderr):
    """The one node exit of a run besides the launcher's start-up restarts: a segment its neighbours never heard
    before the first state is killed for the supervisor to start again (``launch.graph``, announced as "start-up:
    segment_NN never heard ..."), a recovery from a slow start of the graph, not the fault under test. Those exits
    come first in their node's list and are left out, one per announcement."""
    exits = list(summary["supervision"]["exits"])
    for name in re.findall(r"start-up: (\S+) never heard by its neighbours", stderr):
        exits.remove(next(e for e in exits if e["node"] == name))
    (ev,) = exits
    return ev


def _run_and_kill(tmp_path, env, node, extra=(), segments=4, duration=8.0):
    """Run the launcher, SIGKILL ``node``'s process once the arm steps; returns (exit code, stderr, summary)."""
    out = tmp_path / "run"
    cmd = [sys.executable, str(REPO / "scripts" / "launch_arm.py"), "--processes", "--segments", str(segments),
           "--controller", "tracking", "--duration", str(duration), "--dt", "0.01", "--output", str(out), *extra]
    err_path = tmp_path / "stderr.txt"
    with open(err_path, "w") as err:
        p = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=err, env=env)
    try:
        t_end = time.monotonic() + 180
        while "tracking |e|" not in err_path.read_text():         # the progress line: the arm is stepping
            assert p.poll() is None, err_path.read_text()
            assert time.monotonic() < t_end, "the run did not start stepping"
            time.sleep(0.2)
        os.kill(_node_pid(p.pid, node), signal.SIGKILL)
        p.wait(timeout=240)
    finally:
        if p.poll() is None:
            p.kill()
    stderr = err_path.read_text()
    summary = json.loads((out / "summary.json").read_text())
    return p.returncode, stderr, summary


def test_a_killed_segment_is_respawned_and_the_run_converges(tmp_path, ros_subprocess_env):
    # continue: the tip keeps tracking while the segment is down (with hold the arm stands still meanwhile and
    # the rms error in time of a short run then depends on how long the machine took to respawn it)
    code, stderr, summary = _run_and_kill(tmp_path, ros_subprocess_env, "segment_02",
                                          extra=("--on-segment-loss", "continue"))
    assert code == 0, stderr[-2000:]
    assert "node process segment_02 was killed by signal 9; respawning it in 0.1 s (respawn 1 of 5)" in stderr
    assert "node process segment_02 respawned" in stderr
    assert "Traceback" not in stderr
    ev = _fault_exit(summary, stderr)
    assert ev["node"] == "segment_02" and ev["exit_code"] == -9 and ev["action"] == "respawn"
    assert 0.0 < ev["respawned_wall_s"] - ev["wall_s"] < 3.0
    assert summary["converged"] is True
    assert (tmp_path / "run" / "tip.csv").is_file()


def test_no_respawn_leaves_it_dead_and_continue_keeps_tracking(tmp_path, ros_subprocess_env):
    code, stderr, summary = _run_and_kill(tmp_path, ros_subprocess_env, "segment_03",
                                          extra=("--no-respawn", "--on-segment-loss", "continue"))
    assert "node process segment_03 was killed by signal 9; respawn is off (--no-respawn): it stays down" in stderr
    assert "respawned" not in stderr
    ev = _fault_exit(summary, stderr)
    assert ev["action"] == "dead" and "respawned_wall_s" not in ev
    # the controller kept tracking with the other three segments, the lost one held by the simulator
    assert code == 0 and summary["converged"] is True, stderr[-2000:]


def test_the_simulator_killed_ends_the_run_with_its_record(tmp_path, ros_subprocess_env):
    code, stderr, summary = _run_and_kill(tmp_path, ros_subprocess_env, "simulator", duration=30.0)
    line = "node process simulator was killed by signal 9; the run cannot go on without it: ending the run"
    assert line in stderr and "Traceback" not in stderr
    assert code != 0
    assert summary["converged"] is False and line in json.dumps(summary)
    assert summary["steps"] > 0 and (tmp_path / "run" / "tip.csv").is_file()


def test_faults_from_the_command_line_are_applied_detected_and_summarized(tmp_path, ros_subprocess_env):
    """``--fault`` kill and freeze at simulated times: each is applied at its time, its neighbours report it
    on /diagnostics, the run resumes and converges, and summary.json says what each fault did."""
    out = tmp_path / "run"
    cmd = [sys.executable, str(REPO / "scripts" / "launch_arm.py"), "--processes", "--segments", "4",
           "--controller", "tracking", "--duration", "8", "--dt", "0.01", "--output", str(out),
           "--on-segment-loss", "continue", "--fault", "kill:segment_02@1.5", "--fault", "freeze:segment_03@5.0+1.0",
           "--respawn-delay", "0.5"]
    # the freeze 3.5 s of simulated time after the kill: segment_02's new process must be up and have heard
    # segment_03 before it (a neighbour never heard is reported only after startup_grace, 3 s), and on a loaded
    # machine the respawn took long enough to miss a freeze 2 s after the kill (2 full runs in 6 of session 7)
    p = subprocess.run(cmd, capture_output=True, text=True, timeout=300, env=ros_subprocess_env)
    assert p.returncode == 0, p.stderr[-3000:]
    assert "fault kill:segment_02@1.5 at t = " in p.stderr and "segment_02: SIGKILL sent" in p.stderr
    assert "segment_03: SIGSTOP sent" in p.stderr and "segment_03: SIGCONT sent" in p.stderr
    summary = json.loads((out / "summary.json").read_text())
    assert summary["converged"] is True
    kill, freeze = summary["faults"]
    assert kill["fault"] == "kill:segment_02@1.5" and 1.5 <= kill["applied_s"] < 1.7
    assert freeze["fault"] == "freeze:segment_03@5+1" and 5.0 <= freeze["applied_s"] < 5.2
    assert 6.0 <= freeze["ended_s"] < 6.2
    for row, neighbours in ((kill, {"segment_01", "segment_03"}), (freeze, {"segment_02", "segment_04"})):
        by = {d["by"]: d["after_s"] for d in row["detected"]}
        assert neighbours <= set(by), row["detected"]
        # 0.27-0.37 s seen; a loaded 2-core machine with 7 node processes is given more
        assert max(by[n] for n in neighbours) < 4.0, row["detected"]
        assert row["resumed_s"] is not None and row["resumed_s"] >= row["ended_s"]
        assert row["tip_error_during_mm"] < 50.0      # continue: the other segments keep tracking
    ev = _fault_exit(summary, p.stderr)
    assert ev["node"] == "segment_02" and "respawned_wall_s" in ev
    assert (out / "tip_error_faults.png").stat().st_size > 10_000      # the figure with the faults shaded


def test_fault_arguments_are_checked_in_one_line(tmp_path, ros_subprocess_env):
    base = [sys.executable, str(REPO / "scripts" / "launch_arm.py"), "--segments", "4", "--no-output", "--quiet"]
    for extra, words in ((["--processes", "--fault", "kill:segment_09@1"], "segment_01..segment_04"),
                         (["--fault", "kill:segment_02@1+1"], "takes no duration"),
                         (["--processes", "--fault", "freeze:segment_02@1"], "needs a duration")):
        p = subprocess.run(base + extra, capture_output=True, text=True, timeout=60, env=ros_subprocess_env)
        assert p.returncode == 2 and "Traceback" not in p.stderr, p.stderr
        (line,) = p.stderr.splitlines()
        assert line.startswith("launch_arm: error: argument --fault: ") and words in line, line


# --------------------------------------------------------------------------- in one process

def test_faults_in_one_process(tmp_path, ros_subprocess_env):
    """The same faults with every node in the launcher's process: kill destroys the node (re-created after the
    respawn delay), freeze takes it off the executor; each is detected by its neighbours and the run converges."""
    out = tmp_path / "run"
    cmd = [sys.executable, str(REPO / "scripts" / "launch_arm.py"), "--segments", "4", "--controller", "tracking",
           "--duration", "6", "--dt", "0.01", "--output", str(out), "--on-segment-loss", "continue",
           "--fault", "kill:segment_02@1.5", "--fault", "freeze:segment_03@3.0+1.0",
           "--respawn-delay", "0.5"]   # down long enough for its neighbours to report it (silence_timeout 0.25 s)
    p = subprocess.run(cmd, capture_output=True, text=True, timeout=300, env=ros_subprocess_env)
    assert p.returncode == 0, p.stderr[-3000:]
    assert "segment_02 destroyed" in p.stderr and "node segment_02 respawned (created again in this process)" \
        in p.stderr
    summary = json.loads((out / "summary.json").read_text())
    kill, freeze = summary["faults"]
    assert kill["applied_s"] == 1.5 and freeze["applied_s"] == 3.0 and freeze["ended_s"] == 4.0   # to the step
    for row, neighbours in ((kill, {"segment_01", "segment_03"}), (freeze, {"segment_02", "segment_04"})):
        assert neighbours <= {d["by"] for d in row["detected"]}, row["detected"]
        assert row["resumed_s"] is not None
    (ev,) = summary["supervision"]["exits"]
    assert ev["node"] == "segment_02" and ev["action"] == "respawn" and "respawned_wall_s" in ev
    assert summary["converged"] is True


def test_a_node_that_raises_is_destroyed_reported_and_created_again(monkeypatch):
    """In one process, a callback that raises (here segment 2's joint state at t = 1 s, once) does not end the
    run: that node is destroyed, reported in one line and created again; the run goes on to the end."""
    from octo_ros.cli.common import build_parser, settings_from_args
    from octo_ros.launch import GraphOptions, run_graph
    from octo_ros.nodes.segment import SegmentNode

    original = SegmentNode._on_joint
    raised = []

    def flaky(self, data):
        if self.index == 2 and not raised and self.stamp_ns >= 1_000_000_000:
            raised.append(self.stamp_ns)
            raise RuntimeError("a bug in segment 2's callback")
        return original(self, data)

    monkeypatch.setattr(SegmentNode, "_on_joint", flaky)
    s = settings_from_args(build_parser("t", "").parse_args(
        ["--segments", "4", "--controller", "tracking", "--duration", "3", "--dt", "0.01", "--no-output"]))
    res = run_graph(s, GraphOptions(extra={"controller": {"on_segment_loss": "continue"}}, quiet=True))
    assert raised
    (ev,) = res.summary["supervision"]["exits"]
    assert ev["node"] == "segment_02" and ev["how"] == "raised RuntimeError: a bug in segment 2's callback"
    assert ev["action"] == "respawn" and "respawned_wall_s" in ev
    assert res.summary["sim_time_s"] >= 3.0 and res.converged


# --------------------------------------------------------------------------- a run split over launchers

def test_a_run_split_over_two_launchers_is_recorded_as_one(tmp_path, ros_subprocess_env):
    """Two launchers on one machine and one ROS domain, as on two hosts: one runs the segments, the other the
    simulator, the controller and the camera with the collector; the run starts once every endpoint is
    matched, is recorded once and converges; the serving launcher ends when the run has ended."""
    base = [sys.executable, str(REPO / "scripts" / "launch_arm.py"), "--segments", "4", "--controller", "tracking",
            "--duration", "3", "--dt", "0.01"]
    segs = subprocess.Popen(base + ["--nodes", "segments", "--no-output"], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, env=ros_subprocess_env)
    try:
        rest = subprocess.run(base + ["--nodes", "simulator,controller,tip_vision", "--processes", "--output",
                                      str(tmp_path / "run")], capture_output=True, text=True, timeout=300,
                              env=ros_subprocess_env)
        out, err = segs.communicate(timeout=120)
    finally:
        if segs.poll() is None:
            segs.kill()
    assert rest.returncode == 0, rest.stderr[-3000:]
    summary = json.loads((tmp_path / "run" / "summary.json").read_text())
    assert summary["converged"] is True and summary["steps"] > 300
    assert summary["graph"]["hosted"] == ["simulator", "tip_vision", "controller"]
    assert segs.returncode == 0, err[-2000:]
    assert err.strip().splitlines()[-1] == ("launch_arm: served segment_01, segment_02, segment_03, segment_04: the "
                                            "simulator has been silent for 5 s: its run has ended")


def test_nodes_argument_is_checked_in_one_line(ros_subprocess_env):
    p = subprocess.run([sys.executable, str(REPO / "scripts" / "launch_arm.py"), "--segments", "4", "--nodes",
                        "segments,segment_07", "--no-output"], capture_output=True, text=True, timeout=60,
                       env=ros_subprocess_env)
    assert p.returncode == 2 and "Traceback" not in p.stderr
    (line,) = p.stderr.splitlines()
    assert line.startswith("launch_arm: error: argument --nodes: 'segment_07' is not a node of this arm")


def _launch(tmp_path, env, name, *args):
    """Run ``launch_arm.py`` (N = 4, tracking, dt = 10 ms) with ``args``; returns (completed process, summary)."""
    out = tmp_path / name
    cmd = [sys.executable, str(REPO / "scripts" / "launch_arm.py"), "--segments", "4", "--controller", "tracking",
           "--dt", "0.01", "--output", str(out), *args]
    p = subprocess.run(cmd, capture_output=True, text=True, timeout=300, env=env)
    assert p.returncode == 0, p.stderr[-3000:]
    return p, json.loads((out / "summary.json").read_text())


@pytest.mark.parametrize("node", ["controller", "tip_vision"])
def test_a_killed_controller_or_camera_is_respawned_and_tracking_resumes(tmp_path, ros_subprocess_env, node):
    """--processes: the controller (or the camera) SIGKILLed at t = 1.5 s is respawned; the arm is held meanwhile
    (the simulator holds segments without a command, the controller holds without tip poses) and the run resumes
    where it was: the controller from its progress file (not regulating back to p_d(0) and starting over), the
    tracking time paused while the arm was held, so the tip is back on the reference at once and the run converges."""
    p, summary = _launch(tmp_path, ros_subprocess_env, "run", "--processes", "--duration", "4",
                         "--fault", f"kill:{node}@1.5")
    assert f"node process {node} respawned" in p.stderr and "Traceback" not in p.stderr
    ev = _fault_exit(summary, p.stderr)
    assert ev["node"] == node and ev["action"] == "respawn" and ev["respawned_wall_s"] - ev["wall_s"] < 3.0
    (row,) = summary["faults"]
    assert row["resumed_s"] is not None
    assert summary["converged"] is True, summary["stop_reason"]
    assert row["tip_error_after_mm"] < 20.0, row        # 3.4 mm seen: back on the reference, not 1.4 m away
    assert summary["rmse_time_m"] < 0.01
    if node == "controller":
        text = (Path(summary["graph"]["log_dir"]) / "controller.log").read_text()    # the node processes' logs
        assert "resuming from" in text and "tracking again at tau" in text


def test_faults_in_one_process_lock_step_are_repeatable(tmp_path, ros_subprocess_env):
    """In one process in lock-step a kill and a camera silence are applied at their step and recovered at the same
    states, as long as no two of the graph's wall-clock timers race: here the node is created again (respawn delay
    0.1 s) before its neighbours would bridge it (bridge_timeout 0.5 s) or the simulator hold it (command_timeout
    1.5 s). Two runs give the same record, tip for tip, and the same fault summary."""
    faults = ["--fault", "kill:segment_02@1.0", "--fault", "kill:controller@2.0", "--fault",
              "silence:tip_vision@2.5+0.5", "--on-segment-loss", "continue", "--duration", "4",
              "--respawn-delay", "0.1"]
    runs = [_launch(tmp_path, ros_subprocess_env, f"run{i}", *faults) for i in range(2)]
    tips = [(tmp_path / f"run{i}" / "tip.csv").read_text() for i in range(2)]
    assert tips[0] == tips[1]
    keep = ("fault", "applied_s", "ended_s", "resumed_s", "tip_error_during_mm", "tip_error_after_mm")
    rows = [[{k: f[k] for k in keep} for f in s["faults"]] for _, s in runs]
    assert rows[0] == rows[1] and len(rows[0]) == 3
    assert all(r["resumed_s"] is not None for r in rows[0])
    assert all(s["converged"] for _, s in runs)


def test_the_last_segment_frozen_in_one_process_is_passed_over_and_the_run_completes(tmp_path, ros_subprocess_env):
    """Segment N has no segment above it to relay its chain: while it is frozen no state is complete (its chain is
    part of the record), yet the fault still ends at its simulated time (the faults' clock is the simulator's, not
    the record's), the states without its chain are counted, and the run resumes and converges."""
    p, s = _launch(tmp_path, ros_subprocess_env, "run", "--duration", "5", "--on-segment-loss", "continue",
                   "--fault", "freeze:segment_04@2.0+1.0")
    (row,) = s["faults"]
    assert row["ended_s"] == 3.0 and row["resumed_s"] is not None
    assert s["converged"] is True and s["graph"]["unrecorded_states"] > 0
    assert "graph stalled" not in p.stderr
