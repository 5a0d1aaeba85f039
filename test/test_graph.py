"""The node graph end to end over real DDS: lock-step equals the ROS-free loop, every trajectory is tracked,
one process per node gives the same numbers, and the graph has the shape of DESIGN.md section 3.

Settings are coarser than the acceptance runs of test_control.py, to keep the suite short on 2 cores:
N = 10 segments, dt = 5 ms, tracking duration T = 1 s. The thresholds are those the ROS-free run meets at
these settings (measured: switching rmse to the curve 6-18 mm, tracking rmse in time 0.4-3.4 mm, max
error 0.4-6 mm; the tracking error grows as dt / T^2), and every graph run must also equal the ROS-free
run to 1e-9 m.
"""
import json
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("rclpy")

from octo_ros.cli.common import build_parser, settings_from_args  # noqa: E402
from octo_ros.control import ArmController  # noqa: E402
from octo_ros.launch import GraphOptions, run_graph  # noqa: E402
from octo_ros.sim import run  # noqa: E402
from octo_ros.trajectories import BUILTIN_NAMES  # noqa: E402

COARSE = ["--segments", "10", "--dt", "0.005", "--duration", "1.0", "--no-output"]
#: what the ROS-free run meets at the coarse settings (and the graph run, being equal to it)
SWITCHING_RMSE_CURVE = 0.020
TRACKING_RMSE_TIME = 5e-3
TRACKING_MAX_ERROR = 1e-2
TOL = 1e-9          # m, graph vs ROS-free at every step
V_MAX_05 = str(Path(__file__).resolve().parents[1] / "config" / "examples" / "v_max_0.5.yaml")

_cache = {}


def settings(trajectory, mode, *extra):
    argv = ["--trajectory", trajectory, "--controller", mode] + COARSE + list(extra)
    return settings_from_args(build_parser("test_graph", "").parse_args(argv))


def ros_free(trajectory, mode):
    key = ("ros_free", trajectory, mode)
    if key not in _cache:
        s = settings(trajectory, mode)
        _cache[key] = run(s.arm, ArmController(s.arm, s.trajectory, s.controller_config), dt=s.dt,
                          time_limit=s.time_limit, info=s.info)
    return _cache[key]


def graph(trajectory, mode, processes=False, executor="events", layout="node"):
    key = ("graph", trajectory, mode, processes, executor, layout)
    if key not in _cache:
        _cache[key] = run_graph(settings(trajectory, mode), GraphOptions(processes=processes, executor=executor,
                                                                         layout=layout))
    return _cache[key]


def assert_same_run(g, r, tol=TOL):
    """The graph run ``g`` equals the ROS-free run ``r``: every step, every snapshot, the summary."""
    assert len(g.t) == len(r.t), (len(g.t), len(r.t))
    assert np.array_equal(g.t, r.t)
    assert np.abs(g.tip - r.tip).max() <= tol
    assert np.abs(g.target - r.target).max() <= tol
    assert list(g.status) == list(r.status)
    assert np.array_equal(g.waypoint, r.waypoint)
    assert len(g.snapshots) == len(r.snapshots)
    for (tg, Gg, rg), (tr, Gr, rr) in zip(g.snapshots, r.snapshots):
        assert tg == tr and np.abs(Gg - Gr).max() <= tol and np.abs(rg - rr).max() <= tol
    assert [d["index"] for d in g.dwell] == [d["index"] for d in r.dwell]
    assert [d["t_reached"] for d in g.dwell] == [d["t_reached"] for d in r.dwell]
    assert g.converged == r.converged and g.stop_reason == r.stop_reason
    for k, v in r.summary.items():
        if k in ("wall_time_s", "cycles_per_s"):
            continue
        w = g.summary[k]
        if isinstance(v, float):
            assert w == pytest.approx(v, abs=tol, rel=0), k
        elif k == "dwell":
            assert len(w) == len(v)
            for a, b in zip(w, v):
                assert a["index"] == b["index"] and a["t_reached"] == b["t_reached"]
                assert a["observed_s"] == pytest.approx(b["observed_s"], abs=1e-12)
                assert a["predicted_s"] == pytest.approx(b["predicted_s"], abs=1e-6)
        else:
            assert w == v, k


def assert_thresholds(res, mode):
    s = res.summary
    assert res.converged and s["converged"], res.stop_reason
    assert s["volume_drift_max"] <= 1e-9
    assert s["limited_steps"] == 0 and s["clamped_leg_steps"] == 0
    if mode == "switching":
        assert s["waypoints_reached"] == 21
        assert s["rmse_curve_m"] <= SWITCHING_RMSE_CURVE
    else:
        assert s["rmse_time_m"] <= TRACKING_RMSE_TIME
        assert s["max_error_m"] <= TRACKING_MAX_ERROR


# --------------------------------------------------------------------------- lock-step = ROS-free

def test_lockstep_equals_ros_free_at_every_step():
    g, r = graph("ellipse", "switching"), ros_free("ellipse", "switching")
    assert_same_run(g, r)
    assert g.summary["graph"]["timing"] == "lockstep"


def test_lockstep_counts_infeasible_and_saturated_steps_as_ros_free():
    """With v_max = 0.5 m/s (config/examples/v_max_0.5.yaml, through the run settings) the ellipse tracked in
    T = 1 s saturates legs and has infeasible steps; the graph's record, from the controller's reports on
    /diagnostics (RunRebuilder), counts them and gives the error over the feasible steps as the ROS-free run."""
    s = settings("ellipse", "tracking", "--config", V_MAX_05)
    r = run(s.arm, ArmController(s.arm, s.trajectory, s.controller_config), dt=s.dt, time_limit=s.time_limit,
            info=s.info)
    g = run_graph(settings("ellipse", "tracking", "--config", V_MAX_05), GraphOptions())
    rs, gs = r.summary, g.summary
    assert rs["infeasible_steps"] > 0 and rs["saturated_steps"] > 0 and rs["rmse_feasible_m"] is not None
    assert rs["rmse_feasible_m"] < rs["rmse_time_m"]     # the infeasible steps are left out
    for k in ("infeasible_steps", "saturated_steps", "limited_steps"):
        assert gs[k] == rs[k], k
    for k in ("rmse_feasible_m", "max_error_feasible_m"):
        assert gs[k] == pytest.approx(rs[k], abs=TOL, rel=0), k
    assert_same_run(g, r)


def test_two_lockstep_runs_give_identical_numbers():
    a = graph("ellipse", "switching")
    b = run_graph(settings("ellipse", "switching"), GraphOptions())
    assert np.array_equal(a.t, b.t) and np.array_equal(a.tip, b.tip) and np.array_equal(a.target, b.target)
    assert list(a.status) == list(b.status) and a.dwell == b.dwell
    for k, v in a.summary.items():
        if k == "graph":      # what a step cost the processes (CPU) is a measurement, not a result
            v = {g: x for g, x in v.items() if g != "cpu_ms_per_step"}
            assert {g: x for g, x in b.summary[k].items() if g != "cpu_ms_per_step"} == v
        elif k not in ("wall_time_s", "cycles_per_s"):
            assert b.summary[k] == v, k


# --------------------------------------------------------------------------- every trajectory

@pytest.mark.parametrize("name", BUILTIN_NAMES)
def test_tracking_controller_through_the_graph(name):
    g, r = graph(name, "tracking"), ros_free(name, "tracking")
    assert_thresholds(r, "tracking")
    assert_thresholds(g, "tracking")
    assert_same_run(g, r)


@pytest.mark.parametrize("name", BUILTIN_NAMES)
def test_switching_controller_through_the_graph(name):
    g, r = graph(name, "switching"), ros_free(name, "switching")
    assert_thresholds(r, "switching")
    assert_thresholds(g, "switching")
    assert_same_run(g, r)


# --------------------------------------------------------------------------- one process per node

def test_processes_give_the_same_result_as_in_process():
    p = graph("line", "switching", processes=True)
    assert p.summary["graph"]["mode"] == "processes"
    assert_thresholds(p, "switching")
    assert_same_run(p, ros_free("line", "switching"))
    i = graph("line", "switching")
    assert np.array_equal(p.tip, i.tip) and np.array_equal(p.target, i.target) and p.dwell == i.dwell


def test_the_split_layout_gives_the_same_result_in_two_processes():
    """--processes split: every segment in one container process, the simulator, camera and controller in
    another; lock-step is the in-process run, bit for bit."""
    p = graph("line", "switching", processes=True, layout="split")
    g = p.summary["graph"]
    assert g["mode"] == "processes" and g["layout"] == "split" and g["node_processes"] == 2
    assert_thresholds(p, "switching")
    i = graph("line", "switching")
    assert np.array_equal(p.tip, i.tip) and np.array_equal(p.target, i.target) and p.dwell == i.dwell
    logs = {f.name for f in Path(g["log_dir"]).glob("*.log")}
    assert logs == {"segments.log", "simulator+tip_vision+controller.log"}
    cpu = g["cpu_ms_per_step"]               # what a step cost each process once the graph ran
    assert set(cpu) == {"launcher", "segments", "simulator+tip_vision+controller"}
    assert all(v > 0 for v in cpu.values()), cpu
    assert set(i.summary["graph"]["cpu_ms_per_step"]) == {"launcher"}


def test_the_split_layout_refuses_a_fault_on_a_shared_process(capsys):
    from octo_ros.cli.launch_arm import main

    assert main(["--processes", "split", "--fault", "kill:segment_02@1", "--no-output"] + COARSE) == 2
    err = capsys.readouterr().err
    assert "argument --fault: with --processes split, segment_02 shares its process" in err
    assert "Traceback" not in err
    assert main(["--processes", "threads", "--no-output"] + COARSE) == 2
    assert "argument --processes: 'threads' is not a process layout; valid: node, split" in capsys.readouterr().err


# --------------------------------------------------------------------------- the launcher

def test_launch_arm_writes_the_outputs_of_simulate(tmp_path, capsys):
    from octo_ros.cli.launch_arm import main

    out = tmp_path / "run"
    argv = ["--trajectory", "line", "--controller", "switching"] + [a for a in COARSE if a != "--no-output"]
    assert main(argv + ["--output", str(out), "--quiet"]) == 0
    for f in ("summary.json", "tip.csv", "snapshots.png", "tip_xyz.png"):
        assert (out / f).is_file(), f
    s = json.loads((out / "summary.json").read_text())
    r = ros_free("line", "switching").summary
    assert s["converged"] and s["steps"] == r["steps"] and s["waypoints_reached"] == 21
    assert s["rmse_curve_m"] == pytest.approx(r["rmse_curve_m"], abs=TOL, rel=0)
    assert s["graph"]["mode"] == "in-process"


def test_launch_arm_exit_statuses(capsys):
    from octo_ros.cli.launch_arm import main

    assert main(["--namespace", "9bad", "--no-output"]) == 2
    assert "--namespace" in capsys.readouterr().err
    assert main(["--segments", "0", "--no-output"]) == 2
    # not converged within the time limit: 1, with the reason on one line
    argv = ["--trajectory", "line"] + COARSE + ["--time-limit", "0.05", "--quiet"]
    assert main(argv) == 1
    err = capsys.readouterr().err
    assert "not converged: time limit 0.05 s reached at step 10" in err and "Traceback" not in err


# --------------------------------------------------------------------------- real time

@pytest.mark.parametrize("layout", [None, "split"])
def test_realtime_graph_tracks_at_20_ms_within_its_bound(layout):
    """Real time, in one process and in the two-process split, dt = 20 ms (N = 6, ellipse, tracking, T = 2 s):
    what a loaded 2-core machine still guarantees. The run completes within the error bound (converged), no step
    leaves the legs without a pose, every recorded tip is finite, the tip follows p_d(t) (rms in time within
    10 mm; ~0.5 mm on an idle machine), simulated time keeps pace with wall time, and the summary carries the
    real-time figures."""
    s = settings_from_args(build_parser("t", "").parse_args(
        ["--segments", "6", "--dt", "0.02", "--controller", "tracking", "--duration", "2", "--no-output"]))
    opts = GraphOptions(realtime=True, quiet=True)
    if layout is not None:
        opts = GraphOptions(realtime=True, quiet=True, processes=True, layout=layout)
    res = run_graph(s, opts)
    sm = res.summary
    assert res.converged, res.stop_reason
    assert np.all(np.isfinite(res.tip)) and len(res.t) >= 20
    assert sm["rmse_time_m"] <= 0.010, sm["rmse_time_m"]
    rt = sm["realtime"]
    assert rt["unreachable_steps"] == 0
    assert rt["ticks"] == rt["published_ticks"] + rt["skipped_ticks"] + rt["waiting_ticks"]
    assert rt["late_ticks"] <= rt["ticks"] and 0 <= rt["answer_timeouts"] <= rt["published_ticks"]
    assert 0.9 <= rt["sim_per_wall"] <= 1.05, rt
    assert rt["command_age_p50_ms"] is not None and rt["command_age_max_ms"] >= rt["command_age_p50_ms"]
    assert 0 <= rt["delayed_steps"] <= sm["steps"]
    assert 0 <= rt["reports_corrected"] and 0 <= rt["followed_other_pose"]
    assert sm["error_bound_m"] == s.controller_config.error_bound


def test_realtime_fetch_from_the_paper_home_converges_at_20_ms():
    """The issue's arm in real time (N = 20, paper, fetch, tracking, T = 5 s, dt = 20 ms, one process): fetch
    starts 7.1 m from the tip, where it used to fail (a stall at the first pass through the graph, then legs with
    no pose and 1.9 m rms). Now the arm waits for its first commands at rest, the approach is capped at
    approach_speed: the run converges with no step leaving legs without a pose (0.05-0.14 mm on an idle machine;
    the bound here is what a loaded machine still guarantees)."""
    s = settings_from_args(build_parser("t", "").parse_args(
        ["--trajectory", "fetch", "--dt", "0.02", "--controller", "tracking", "--duration", "5", "--no-output"]))
    res = run_graph(s, GraphOptions(realtime=True, quiet=True))
    sm = res.summary
    assert res.converged, res.stop_reason
    assert np.all(np.isfinite(res.tip))
    assert sm["rmse_time_m"] <= 0.010, sm["rmse_time_m"]
    assert sm["realtime"]["unreachable_steps"] == 0
