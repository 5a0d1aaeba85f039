#!/usr/bin/env python
"""Benchmarks of octo_ros: prints a table and, with ``--json FILE``, writes the figures.

Sections (each can be skipped):

- ``kinematics``: for N = 10, 15, 20, 25, 30, 100, 1000 the median time of one Jacobian-and-solve step
  (local poses -> exact tip Jacobian -> damped minimum-norm leg-rate solution, i.e. what Eq. 17 costs),
  of the package's default ``twist`` resolution step, and of a warm ``forward_local`` after a 1 ms
  motion, beside the paper's Table I.
- ``control``: one full controller step at N = 20 (Eq. 15 back-propagation, Jacobian, resolution,
  command), one whole simulated step (controller + integration + forward kinematics), and one segment's
  own forward kinematics with the Newton iterations it takes from each warm-start guess; then the controller
  step with the leg limits as constraints (the default: saturation in the null space and the second-order
  step) at N = 20 and N = 1000 (limits relative to the arm), once with v_max = 10 m/s and once with a v_max
  that makes legs saturate (the share of timed steps with saturated legs and with an infeasible task is printed).
- ``graph``: lock-step control cycles per second of the ROS 2 node graph (see octo_ros.launch.graph), and the
  milliseconds a cycle costs.
- ``realtime``: the graph in real time (N = 20, ellipse, tracking, T = 5 s) at dt = 10 ms and 20 ms, in one
  process, with one process per node and in the two-process split (``--processes split``), beside the lock-step
  (ROS-free) run at the same dt: rmse and max error, waypoints, late and skipped ticks, command age p50 / p99 /
  max, stale segment-steps, unreachable-leg steps, simulated / wall time (and the ticks that waited for the graph's
  answer, simulator ``answer_wait``). ``--realtime-trajectories all``,
  ``--realtime-modes``, ``--realtime-dt``, ``--realtime-segments``, ``--realtime-controller`` and
  ``--realtime-config`` (a camera, e.g. config/examples/camera_30hz.yaml) choose the runs.

Timing is wall-clock (time.perf_counter) over repeated calls, median reported. Run with numpy's
OpenBLAS unthrottled and single-threaded for the figures in the README:

    env -u OPENBLAS_CORETYPE -u OPENBLAS_L2_SIZE OPENBLAS_NUM_THREADS=1 python scripts/bench.py --json bench.json

The arms are the package's default (``arm.alpha`` = 0, "follow the arm"): alpha = 0.95 up to N = 20 and
0.95^(19 / (N - 1)) beyond, the total taper of the 20-segment arm (a fixed 0.95 would shrink the last radius to
1e-5 m at N = 100 and 1e-23 m at N = 1000). The N = 20, 100 and 1000 arms are those the bench used before the
default followed N; N = 25 and 30 used alpha = 0.95 then and use 0.95^(19/24), 0.95^(19/29) now.
"""
import argparse
import json
import os
import platform
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from octo_ros.control import ArmController, ControllerConfig, LegLimits  # noqa: E402
from octo_ros.control.dls import damped_solve  # noqa: E402
from octo_ros.control.resolution import resolve_twist  # noqa: E402
from octo_ros.kinematics import ArmModel, exp_so3, make_T  # noqa: E402
from octo_ros.sim import ArmSimulator, extrapolate, run  # noqa: E402
from octo_ros.sim.proprioception import Proprioception  # noqa: E402
from octo_ros.trajectories import get_trajectory  # noqa: E402

#: Table I of the paper, ms (MATLAB, i7-8750H)
PAPER_TABLE_I_MS = {10: 32.14, 15: 77.48, 20: 91.17, 25: 135.84, 30: 192.66}
SIZES = (10, 15, 20, 25, 30, 100, 1000)


def median_time(fn, repeat, warmup=3):
    """Median wall time of ``fn()`` over ``repeat`` calls, s."""
    for _ in range(warmup):
        fn()
    ts = np.empty(repeat)
    for i in range(repeat):
        t0 = time.perf_counter()
        fn()
        ts[i] = time.perf_counter() - t0
    return float(np.median(ts))


def bench_arm(n):
    """The default paper arm of ``n`` segments (its alpha follows N: :func:`octo_ros.kinematics.default_alpha`)."""
    return ArmModel.from_preset("paper", segments=n)


def bent_pose(arm, rng):
    """A bent, twisted configuration on the tall branch (30 % above the fold, small tilts)."""
    T = arm.home_local_T()
    T[:, 2, 3] = np.maximum(arm.home_heights, 1.3 * arm.fold_height())
    return T @ make_T(exp_so3(rng.normal(0, 0.05, (arm.N, 3))), np.zeros(3))


def bench_kinematics(repeat):
    rows = []
    for n in SIZES:
        arm = bench_arm(n)
        rng = np.random.default_rng(n)
        local_T = bent_pose(arm, rng)
        G_T = arm.chain(local_T)
        legs = arm.leg_lengths(local_T)
        v = np.array([0.1, -0.2, 0.05])

        def jac_solve(arm=arm, local_T=local_T, v=v):
            J = arm.tip_jacobian(local_T)
            return damped_solve(J, v).x

        def twist_step(arm=arm, local_T=local_T, G_T=G_T, legs=legs, v=v):
            Gb = arm.back_propagate(G_T[-1], local_T)
            return resolve_twist(arm, local_T, Gb, legs, v, 1e-3).leg_rates

        moved = local_T @ make_T(exp_so3(rng.normal(0, 1e-3, (n, 3))), rng.normal(0, 1e-4, (n, 3)))
        legs_moved = arm.leg_lengths(moved)
        _, iters = arm.forward_local(legs_moved, guess=local_T, return_iterations=True)
        r = max(5, repeat // max(1, n // 20))
        row = {
            "segments": n,
            "alpha": arm.alpha,
            "jacobian_solve_ms": 1e3 * median_time(jac_solve, r),
            "twist_step_ms": 1e3 * median_time(twist_step, r),
            "fk_warm_ms": 1e3 * median_time(lambda a=arm, lm=legs_moved, g=local_T: a.forward_local(lm, guess=g), r),
            "fk_warm_iterations": int(iters),
            "paper_ms": PAPER_TABLE_I_MS.get(n),
        }
        row["speedup_vs_paper"] = row["paper_ms"] / row["jacobian_solve_ms"] if row["paper_ms"] else None
        rows.append(row)
    return rows


def bench_control(repeat):
    arm = ArmModel.from_preset("paper", segments=20)
    cfg = ControllerConfig(mode="tracking", dt=1e-3, approach_speed=0.0)   # as the README's figures were measured
    ctrl = ArmController(arm, get_trajectory("ellipse"), cfg)
    sim = ArmSimulator(arm, cfg.dt, limits=cfg.limits)
    # move off home first, so the timed steps are typical ones
    for _ in range(200):
        out = ctrl.step(sim.t, sim.G_T[-1], sim.local_T)
        sim.step(out.leg_rates)
    state = (sim.G_T[-1].copy(), sim.local_T.copy())
    step_times, sim_times = [], []
    for _ in range(repeat):
        t0 = time.perf_counter()
        out = ctrl.step(sim.t, sim.G_T[-1], sim.local_T)
        t1 = time.perf_counter()
        sim.step(out.leg_rates)
        t2 = time.perf_counter()
        step_times.append(t1 - t0)
        sim_times.append(t2 - t0)
    del state
    return {
        "segments": 20,
        "controller_step_ms": 1e3 * float(np.median(step_times)),
        "simulated_step_ms": 1e3 * float(np.median(sim_times)),
        "targets_ms": {"controller_step": 0.2, "simulated_step": 1.0, "constrained_step_20": 0.3,
                       "constrained_step_1000": 5.0},
        **bench_segment_fk(repeat),
        **bench_blocked_step(max(5, repeat // 20)),
        "constrained": [bench_constrained_step(n, v_max, repeat if n <= 100 else max(20, repeat // 10))
                        for n in (20, 1000) for v_max in (10.0, 0.1 if n == 20 else 0.05)],
        "constrained_run": bench_constrained_run(),
    }


def bench_constrained_run(n=20, v_max=0.5, duration=2.5):
    """Every controller step of a whole run (the ellipse, tracking, T = 2.5 s, v_max = 0.5 m/s: issue 13's
    benchmark), timed and grouped: free steps, feasible steps with saturated legs (and among them those after such a
    step, whose SNS is warm-started), infeasible (scaled) steps.

    :return: dict(segments, v_max, steps, and per group the count and the median step, ms).
    """
    arm = bench_arm(n)
    lim = LegLimits.for_arm(arm, v_max=v_max)
    # the approach to the start unlimited (approach_speed 0), as the figures in the README were measured: its
    # steps are the infeasible ones of the run
    cfg = ControllerConfig(mode="tracking", dt=1e-3, duration=duration, limits=lim, approach_speed=0.0)
    ctrl = ArmController(arm, get_trajectory("ellipse"), cfg)
    sim = ArmSimulator(arm, cfg.dt, limits=lim)
    groups = {"free": [], "saturated": [], "infeasible": [], "saturated_warm": []}
    warm = False                  # the last step was feasible with saturated legs: this one's SNS is warm-started
    while True:
        t0 = time.perf_counter()
        out = ctrl.step(sim.t, sim.G_T[-1], sim.local_T)
        dt_step = time.perf_counter() - t0
        if out.done or out.stopped or sim.t > 20.0:
            break
        kind = "infeasible" if not out.feasible else "saturated" if out.saturated else "free"
        groups[kind].append(dt_step)
        if kind == "saturated" and warm:
            groups["saturated_warm"].append(dt_step)
        warm = kind == "saturated"
        sim.command(sim.t + sim.dt, out.leg_setpoints, out.leg_rates)
        sim.step_command()
    return {"segments": n, "v_max": v_max, **{f"{k}_steps": len(v) for k, v in groups.items()},
            **{f"{k}_step_ms": 1e3 * float(np.median(v)) if v else None for k, v in groups.items()}}


def bench_constrained_step(n, v_max, repeat, warmup=200):
    """Median controller step of the tracking controller on the ellipse with the default resolution (saturation in
    the null space, second order) and limits relative to the arm with the given v_max, after ``warmup`` steps.

    :return: dict(segments, v_max, controller_step_ms, saturated_share, infeasible_share).
    """
    arm = bench_arm(n)
    lim = LegLimits.for_arm(arm, v_max=v_max)
    cfg = ControllerConfig(mode="tracking", dt=1e-3, limits=lim, approach_speed=0.0)   # as bench_constrained_run
    ctrl = ArmController(arm, get_trajectory("ellipse"), cfg)
    sim = ArmSimulator(arm, cfg.dt, limits=lim)
    for _ in range(warmup):
        out = ctrl.step(sim.t, sim.G_T[-1], sim.local_T)
        sim.command(sim.t + sim.dt, out.leg_setpoints, out.leg_rates)
        sim.step_command()
    times, saturated, infeasible = [], 0, 0
    for _ in range(repeat):
        t0 = time.perf_counter()
        out = ctrl.step(sim.t, sim.G_T[-1], sim.local_T)
        times.append(time.perf_counter() - t0)
        saturated += out.saturated > 0
        infeasible += not out.feasible
        sim.command(sim.t + sim.dt, out.leg_setpoints, out.leg_rates)
        sim.step_command()
    return {"segments": n, "v_max": v_max, "controller_step_ms": 1e3 * float(np.median(times)),
            "saturated_share": saturated / repeat, "infeasible_share": infeasible / repeat}


def bench_blocked_step(repeat, segments=20, dt=0.02):
    """The real-time simulator step (``ArmSimulator.step_command(blocked="shorten")``) when two segments' legs have
    no pose (every leg of segments 1 and 2 commanded to half its home length): the first such step (both quick
    warm starts fail, the chord stops the legs short) and the next ones toward the same goal (not solved again).

    :return: dict(blocked_step_ms, blocked_again_step_ms), medians.
    """
    arm = bench_arm(segments)
    home = arm.home_legs()
    goal = home.copy()
    goal[:2] *= 0.5

    def fresh():
        sim = ArmSimulator(arm, dt)
        sim.command(dt, goal, (goal - home) / dt)
        return sim

    first, again = [], []
    for _ in range(repeat):
        sim = fresh()
        t0 = time.perf_counter()
        rep = sim.step_command(blocked="shorten")
        first.append(time.perf_counter() - t0)
        if not rep.blocked[:2].all():
            raise RuntimeError("the blocked-step benchmark's goal has a pose: it no longer measures a blocked step")
        t0 = time.perf_counter()
        sim.step_command(blocked="shorten")
        again.append(time.perf_counter() - t0)
    return {"blocked_step_ms": 1e3 * float(np.median(first)), "blocked_again_step_ms": 1e3 * float(np.median(again))}


def bench_segment_fk(repeat, steps=1500):
    """A segment node's own solve along the launcher's default run (the ellipse, switching, N = 20,
    dt = 1 ms, the first 1.5 s): the time of one segment's ``forward_local`` from the constant-acceleration
    guess of :func:`octo_ros.sim.extrapolate`, and the mean Newton iterations of all segment solves from
    that guess and from the constant-velocity one."""
    arm = ArmModel.from_preset("paper", segments=20)
    cfg = ControllerConfig(mode="switching", dt=1e-3)
    ctrl = ArmController(arm, get_trajectory("ellipse"), cfg)
    sim = ArmSimulator(arm, cfg.dt, limits=cfg.limits)
    poses, legs = [sim.local_T.copy()], [sim.legs.copy()]
    for _ in range(steps):
        out = ctrl.step(sim.t, sim.G_T[-1], sim.local_T)
        sim.step(out.leg_rates)
        poses.append(sim.local_T.copy())
        legs.append(sim.legs.copy())
    models = [arm.subset(i) for i in range(arm.N)]
    its = {"constant_acceleration": [], "constant_velocity": []}
    for k in range(3, len(poses)):
        ca = extrapolate(poses[k - 3], poses[k - 2], poses[k - 1])
        cv = extrapolate(poses[k - 2], poses[k - 2], poses[k - 1])
        for i, m in enumerate(models):
            for key, g in (("constant_acceleration", ca), ("constant_velocity", cv)):
                its[key].append(m.forward_local(legs[k][i:i + 1], guess=g[i:i + 1], return_iterations=True)[1])
    k, i = len(poses) - 1, arm.N // 2
    g = extrapolate(poses[k - 3][i:i + 1], poses[k - 2][i:i + 1], poses[k - 1][i:i + 1])
    one = models[i]
    node = Proprioception(one)          # what a segment node runs per state: guess + solve
    for j in (k - 3, k - 2, k - 1):
        node.push(poses[j][i])
    return {
        "segment_fk_ms": 1e3 * median_time(lambda: one.forward_local(legs[k][i:i + 1], guess=g), repeat),
        "segment_proprioception_ms": 1e3 * median_time(lambda: node.solve(legs[k][i]), repeat),
        "segment_fk_iterations_mean": {key: float(np.mean(v)) for key, v in its.items()},
    }


def bench_graph(duration):
    try:
        import octo_ros.launch  # noqa: F401
    except ImportError as exc:   # the ROS extra not installed
        return {"skipped": f"octo_ros.launch unavailable: {exc}"}
    out = graph_benchmark(duration=duration, processes=True)
    out["cycle_breakdown"] = cycle_breakdown()
    out["markers_ms"] = bench_markers()
    return out


def bench_markers(segments=20, repeat=50):
    """The arm's MarkerArray at N = ``segments``: built as messages and serialized (``arm_markers``) against
    written into the CDR template (``MarkerEncoder.encode``), ms."""
    from rclpy.serialization import serialize_message

    from octo_ros.ros.markers import MarkerEncoder, arm_markers

    arm = ArmModel.from_preset("paper", segments=segments)
    T = arm.home_local_T()
    G = arm.chain(T)
    enc = MarkerEncoder(arm)
    return {"segments": segments,
            "message_ms": 1e3 * median_time(lambda: serialize_message(arm_markers(arm, G, T, 5)), repeat),
            "template_ms": 1e3 * median_time(lambda: enc.encode(G, T, 5), repeat)}


#: the callbacks a lock-step cycle runs, by who runs them: (module file suffix, function name) -> part
_CALLBACKS = {
    ("nodes/segment.py", "_on_joint"): "segments: own joint state (FK, local_pose, chain)",
    ("nodes/segment.py", "_on_chain"): "segments: chain from below",
    ("nodes/segment.py", "_on_neighbour"): "segments: neighbour local_pose",
    ("nodes/segment.py", "_watch_tick"): "segments: neighbour watch",
    ("nodes/simulator.py", "_on_command"): "simulator: commands and the step",
    ("nodes/simulator.py", "_on_tick"): "simulator: commands and the step",
    ("nodes/controller.py", "_on_chain"): "controller: chain, control step, commands",
    ("nodes/controller.py", "_on_tip"): "controller: chain, control step, commands",
    ("nodes/tip_vision.py", "_on_truth"): "tip_vision",
    ("launch/collector.py", "_feed"): "collector (the run record)",
    ("rclpy/time_source.py", "clock_callback"): "/clock",
    ("ros/sim_time.py", "_on_clock"): "/clock",     # one subscription for the process (ros.sim_time)
}


def cycle_breakdown(segments=20, dt=0.01, duration=2.0):
    """Where a lock-step cycle goes (N = ``segments``, tracking, dt, in one process): the graph run under
    cProfile, each top-level callback's cumulative time as a share of the executor's spin, per part of the
    graph; the rest is the executor and rclpy between callbacks. cProfile slows Python calls, so the shares
    are the figure (the absolute per-cycle cost is the unprofiled ``in-process/events`` rate).

    :return: ``{"steps": K, "shares": {part: fraction}, "profiled_ms_per_cycle": ...}``.
    """
    import cProfile
    import pstats

    from octo_ros.cli.common import build_parser, settings_from_args
    from octo_ros.launch import GraphOptions, run_graph

    argv = ["--segments", str(segments), "--dt", str(dt), "--controller", "tracking", "--duration", str(duration),
            "--no-output"]
    s = settings_from_args(build_parser("benchmark", "").parse_args(argv))
    prof = cProfile.Profile()
    prof.enable()
    sm = run_graph(s, GraphOptions(quiet=True)).summary
    prof.disable()
    stats = pstats.Stats(prof).stats
    spin = max((ct for (f, _, name), (_, _, _, ct, _) in stats.items() if name.startswith("<built-in method rclpy")
                and "spin" in name), default=0.0)
    parts = {}
    for (f, _, name), (_, _, _, ct, _) in stats.items():
        for (suffix, fn), part in _CALLBACKS.items():
            if name == fn and f.replace("\\", "/").endswith(suffix):
                parts[part] = parts.get(part, 0.0) + ct
    total = spin or sum(parts.values())
    shares = {k: v / total for k, v in sorted(parts.items(), key=lambda kv: -kv[1])}
    shares["executor and rclpy between callbacks"] = max(0.0, 1.0 - sum(shares.values()))
    return {"segments": segments, "dt_s": dt, "steps": sm["steps"], "shares": shares,
            "profiled_ms_per_cycle": 1e3 * total / max(sm["steps"], 1)}


def graph_benchmark(duration=1.0, segments=20, executors=("events", "single"), processes=False, dt=1e-3,
              single_duration=0.1, repeats=3):
    """Lock-step cycles per second of the graph (the ellipse, switching controller, ``segments`` segments).

    :param duration: simulated seconds per run (``single_duration`` for the SingleThreadedExecutor, about
        ten times slower).
    :param executors: the executors to measure in one process.
    :param processes: also measure one process per node (with the first executor).
    :param repeats: runs of the first executor in one process (the figure is their median; the machine's
        load moves single runs by 20 %).
    :return: ``{"segments": N, "<mode>/<executor>": {"cycles_per_s", "runs", "steps", "wall_time_s"}, ...}``.
    """
    from octo_ros.cli.common import build_parser, settings_from_args
    from octo_ros.launch import GraphOptions, run_graph

    out = {"segments": segments, "dt_s": dt}
    runs = [(False, ex) for ex in executors] + ([(True, executors[0])] if processes else [])
    for proc, ex in runs:
        limit = single_duration if ex == "single" else duration
        argv = ["--segments", str(segments), "--dt", str(dt), "--time-limit", str(limit), "--no-output"]
        s = settings_from_args(build_parser("benchmark", "").parse_args(argv))
        n = repeats if (not proc and ex == executors[0]) else 1
        sms = [run_graph(s, GraphOptions(processes=proc, executor=ex, quiet=True)).summary for _ in range(n)]
        rates = sorted(sm["cycles_per_s"] for sm in sms)
        sm = sms[-1]
        out[f"{'processes' if proc else 'in-process'}/{ex}"] = {
            "cycles_per_s": rates[len(rates) // 2], "runs": rates, "steps": sm["steps"],
            "wall_time_s": sm["wall_time_s"]}
    for r in out.values():
        if isinstance(r, dict) and r.get("cycles_per_s"):
            r["ms_per_cycle"] = 1e3 / r["cycles_per_s"]
    return out


def bench_startup(segments=20, repeats=2):
    """Start-up of ``launch_arm.py --processes`` at N = ``segments``: wall seconds from the command to its first
    progress line (the first step), ``repeats`` runs, each its own process as a user runs it (issue 12's target:
    6 s at N = 20)."""
    import subprocess
    import tempfile

    launcher = Path(__file__).resolve().parent / "launch_arm.py"
    times = []
    for _ in range(repeats):
        with tempfile.TemporaryFile(mode="w+") as err:
            t0 = time.monotonic()
            p = subprocess.Popen([sys.executable, str(launcher), "--processes", "--segments", str(segments),
                                  "--controller", "tracking", "--duration", "1", "--dt", "0.01", "--no-output"],
                                 stdout=subprocess.DEVNULL, stderr=err, text=True)
            first = None
            while p.poll() is None and first is None:
                err.seek(0)
                if "t = " in err.read():
                    first = time.monotonic() - t0
                else:
                    time.sleep(0.05)
            p.wait(timeout=300)
            times.append(first)
    return {"segments": segments, "first_step_s": times}


#: a process that loads what a graph process loads, then times its first rclpy log call (argv[1]: "primed" first
#: calls ros.executor.prime_log_callers); the warnings go to the bench's /dev/null
_FIRST_LOG = """
import sys, time
import octo_ros.launch.graph, octo_ros.nodes.controller, octo_ros.nodes.segment, octo_ros.nodes.simulator
import rclpy.logging
from octo_ros.ros.executor import prime_log_callers
if sys.argv[1] == "primed":
    prime_log_callers()
log = rclpy.logging.get_logger("bench")
t0 = time.perf_counter()
log.warning("first")
print(1e3 * (time.perf_counter() - t0))
"""


def bench_first_log(repeats=3):
    """The first rclpy log call of a fresh process that has loaded the graph's modules, ms: as it comes, and after
    ``ros.executor.prime_log_callers`` (what every node process now does before its loop; issue 11: the first
    warning of a real-time run stalled its process). ``repeats`` processes each."""
    import subprocess

    out = {}
    for mode in ("as it comes", "primed"):
        out[mode] = [float(subprocess.run([sys.executable, "-c", _FIRST_LOG, mode.split()[0]], check=True,
                                          capture_output=True, text=True).stdout) for _ in range(repeats)]
    return out


#: the real-time modes of the bench: launcher arguments (one process; one per node; the two-process split)
RT_MODES = {"in-process": [], "processes": ["--processes"], "split": ["--processes", "split"]}


def bench_realtime(duration=5.0, segments=20, dts=(0.01, 0.02), repeats=2, trajectories=("ellipse",),
                   modes=tuple(RT_MODES), extra=(), controller="tracking"):
    """Real time beside lock-step: N = ``segments``, paper preset, each of ``trajectories``, ``controller``
    (tracking over ``duration`` s), at each dt in each of ``modes`` (:data:`RT_MODES`), ``repeats`` runs each.

    Every real-time run is its own ``python scripts/launch_arm.py --realtime`` process, as a user runs it (runs
    made one after the other inside one process degrade: each leaves DDS participants, executor threads and
    frozen objects behind). The lock-step reference is the ROS-free loop, which the lock-step graph equals (with
    ``extra`` launcher arguments such as a camera ``--config``, the lock-step graph itself, one run).

    :return: ``{"<trajectory>/<dt>": {"lockstep": {...}, "<mode>": [runs]}}``; a run's figures are the
        summary's real-time figures (ticks, late share, command age p50/p99/max ms, stale / held segment-steps,
        unreachable steps, simulated / wall time) with rmse and max error (in time when tracking, to the curve
        when switching), mm, waypoints reached, converged and (where there is one) the stop reason.
    """
    import subprocess
    import tempfile

    from octo_ros.cli.common import build_parser, settings_from_args

    try:
        import octo_ros.launch  # noqa: F401
    except ImportError as exc:
        return {"skipped": f"octo_ros.launch unavailable: {exc}"}
    launcher = Path(__file__).resolve().parent / "launch_arm.py"
    out = {"segments": segments, "duration_s": duration, "controller": controller, "extra": list(extra)}
    key = "rmse_time_m" if controller == "tracking" else "rmse_curve_m"

    def figures(sm):
        fig = dict(sm.get("realtime") or {})
        fig.update(converged=bool(sm["converged"]), waypoints=sm.get("waypoints_reached"),
                   rmse_mm=None if sm.get(key) is None else 1e3 * sm[key],
                   max_error_mm=None if sm.get("max_error_m") is None else 1e3 * sm["max_error_m"])
        if sm.get("stop_reason"):
            fig["stop_reason"] = sm["stop_reason"]     # why a run was not converged, as the launcher said
        return fig

    def launch(argv):
        with tempfile.TemporaryDirectory(prefix="octo_bench_") as d:
            subprocess.run([sys.executable, str(launcher), *argv, "--quiet", "--output", d],
                           stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, timeout=600)
            return json.loads((Path(d) / "summary.json").read_text())

    for name in trajectories:
        for dt in dts:
            argv = ["--segments", str(segments), "--dt", str(dt), "--controller", controller, "--duration",
                    str(duration), "--trajectory", name, *extra]
            if extra:
                row = {"lockstep": figures(launch(argv))}
            else:
                s = settings_from_args(build_parser("benchmark", "").parse_args(argv + ["--no-output"]))
                row = {"lockstep": figures(run(s.arm, ArmController(s.arm, s.trajectory, s.controller_config),
                                               dt=s.dt, time_limit=s.time_limit).summary)}
            for mode in modes:
                row[mode] = [figures(launch(argv + ["--realtime", *RT_MODES[mode]])) for _ in range(repeats)]
            out[f"{name}/{dt:g}"] = row
    return out


def print_tables(res, out):
    if "kinematics" in res:
        out.write("\nJacobian-and-solve step vs the paper's Table I (median, ms)\n")
        out.write(f"{'N':>5} {'alpha':>7} {'jac+solve':>10} {'twist step':>11} {'FK warm':>9} {'iters':>5} "
                  f"{'paper':>8} {'speed-up':>9}\n")
        for r in res["kinematics"]:
            paper = f"{r['paper_ms']:8.2f}" if r["paper_ms"] else f"{'-':>8}"
            sp = f"{r['speedup_vs_paper']:8.0f}x" if r["speedup_vs_paper"] else f"{'-':>9}"
            out.write(f"{r['segments']:>5} {r['alpha']:7.4f} {r['jacobian_solve_ms']:10.3f} "
                      f"{r['twist_step_ms']:11.3f} {r['fk_warm_ms']:9.3f} {r['fk_warm_iterations']:>5} {paper} {sp}\n")
    if "control" in res:
        c = res["control"]
        out.write(f"\nN = 20: controller step {1e3 * c['controller_step_ms']:.0f} us (target <= 200 us), "
                  f"whole simulated step {1e3 * c['simulated_step_ms']:.0f} us (target <= 1000 us)\n")
        it = c["segment_fk_iterations_mean"]
        out.write(f"one segment's FK: forward_local {1e3 * c['segment_fk_ms']:.0f} us, a segment node's guess + solve "
                  f"(Proprioception) {1e3 * c['segment_proprioception_ms']:.0f} us; Newton iterations "
                  f"per segment solve {it['constant_acceleration']:.2f} from the constant-acceleration guess, "
                  f"{it['constant_velocity']:.2f} from the constant-velocity one\n")
        if "blocked_step_ms" in c:
            out.write(f"real-time simulator step with two segments' legs without a pose: {c['blocked_step_ms']:.2f} ms "
                      f"the first time, {c['blocked_again_step_ms']:.2f} ms again toward the same goal\n")
        for r in c.get("constrained", []):
            target = 0.3 if r["segments"] <= 20 else 5.0
            out.write(f"controller step with the limits as constraints, N = {r['segments']}, "
                      f"v_max = {r['v_max']:g} m/s: {r['controller_step_ms']:.3f} ms (target <= {target:g} ms); "
                      f"{100 * r['saturated_share']:.0f} % of the timed steps with saturated legs, "
                      f"{100 * r['infeasible_share']:.0f} % infeasible\n")
        r = c.get("constrained_run")
        if r:
            def ms(key):
                return "-" if r[key] is None else f"{r[key]:.3f} ms"

            out.write(f"a whole run, N = {r['segments']}, ellipse, tracking, T = 2.5 s, v_max = {r['v_max']:g} m/s: "
                      f"{r['free_steps']} free steps {ms('free_step_ms')}, {r['saturated_steps']} with saturated legs "
                      f"{ms('saturated_step_ms')} ({r['saturated_warm_steps']} of them after such a step, SNS "
                      f"warm-started: {ms('saturated_warm_step_ms')}), {r['infeasible_steps']} infeasible "
                      f"{ms('infeasible_step_ms')} (medians)\n")
    if "graph" in res:
        out.write("\nNode graph, lock-step\n")
        g = dict(res["graph"])
        cb = g.pop("cycle_breakdown", None)
        mk = g.pop("markers_ms", None)
        out.write(json.dumps(g, indent=2) + "\n")
        if cb:
            ms = 1e3 / g["in-process/events"]["cycles_per_s"] if g.get("in-process/events") else None
            out.write(f"\nWhere a lock-step cycle goes (N = {cb['segments']}, tracking, dt = {1e3 * cb['dt_s']:g} ms, "
                      f"one process, shares of the executor's spin under cProfile)\n")
            for part, share in cb["shares"].items():
                est = f"  ~{share * ms:.2f} ms" if ms else ""
                out.write(f"  {100 * share:5.1f} %  {part}{est}\n")
        if mk:
            out.write(f"\nthe arm's MarkerArray (N = {mk['segments']}): built as messages {mk['message_ms']:.2f} ms, "
                      f"written into the CDR template {mk['template_ms']:.3f} ms\n")
    if "startup" in res:
        st = res["startup"]
        shown = ", ".join("-" if x is None else f"{x:.1f}" for x in st["first_step_s"])
        out.write(f"\nStart-up, --processes, N = {st['segments']}: first step after {shown} s (target 6 s)\n")
        for mode, ms in st.get("first_log_ms", {}).items():
            out.write(f"first rclpy log call of a process, {mode}: {', '.join(f'{x:.1f}' for x in ms)} ms\n")
    rt = res.get("realtime")
    if rt and "skipped" not in rt:
        extra = " ".join(rt.get("extra") or [])
        out.write(f"\nReal time, N = {rt['segments']}, {rt.get('controller', 'tracking')}, T = {rt['duration_s']:g} s"
                  f"{', ' + extra if extra else ''} (rmse: in time when tracking, to the curve when switching)\n")
        out.write(f"{'trajectory/dt':>14} {'mode':>10} {'rmse mm':>9} {'max mm':>8} {'wp':>3} {'late %':>7} "
                  f"{'skipped':>7} {'waiting':>7} {'age p50/p99/max ms':>20} {'stale':>6} {'unreach':>7} "
                  f"{'sim/wall':>8} conv\n")

        def f(x, spec):
            return "-" if x is None else format(x, spec)

        for key, row in rt.items():
            if not isinstance(row, dict) or "lockstep" not in row:
                continue
            for mode, runs in row.items():
                for r in runs if isinstance(runs, list) else [runs]:
                    age = "/".join(f(r.get(k), ".3g") for k in ("command_age_p50_ms", "command_age_p99_ms",
                                                                "command_age_max_ms"))
                    rt_only = mode != "lockstep"
                    out.write(f"{key:>14} {mode:>10} {f(r.get('rmse_mm'), '9.4g'):>9} "
                              f"{f(r.get('max_error_mm'), '8.1f'):>8} {f(r.get('waypoints'), 'd'):>3} "
                              f"{100 * (r.get('late_share') or 0) if rt_only else 0:7.2f} "
                              f"{r.get('skipped_ticks', 0):>7} {r.get('waiting_ticks', 0):>7} "
                              f"{age if rt_only else '':>20} "
                              f"{r.get('stale_segment_steps', 0):>6} {r.get('unreachable_steps', 0):>7} "
                              f"{f(r.get('sim_per_wall'), '8.3f'):>8} {'yes' if r.get('converged') else 'no'}\n")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", type=Path, help="write the figures to this JSON file")
    ap.add_argument("--repeat", type=int, default=200, help="timed calls per figure (default 200)")
    ap.add_argument("--skip", action="append", default=[],
                    choices=["kinematics", "control", "graph", "realtime", "startup"],
                    help="skip a section (repeatable)")
    ap.add_argument("--graph-duration", type=float, default=1.0, help="simulated seconds per graph benchmark")
    ap.add_argument("--realtime-duration", type=float, default=5.0, help="tracking duration T of the real-time runs, s")
    ap.add_argument("--realtime-repeats", type=int, default=2, help="runs per real-time configuration")
    ap.add_argument("--realtime-trajectories", default="ellipse",
                    help="comma-separated trajectories of the real-time runs, or all (default ellipse)")
    ap.add_argument("--realtime-modes", default=",".join(RT_MODES),
                    help=f"comma-separated real-time modes (default {','.join(RT_MODES)})")
    ap.add_argument("--realtime-dt", default="0.01,0.02", help="comma-separated steps of the real-time runs, s")
    ap.add_argument("--realtime-segments", type=int, default=20, help="N of the real-time runs (default 20)")
    ap.add_argument("--realtime-controller", choices=["tracking", "switching"], default="tracking",
                    help="controller of the real-time runs (default tracking)")
    ap.add_argument("--realtime-config", type=Path, default=None,
                    help="a parameter file for the real-time runs (e.g. config/examples/camera_30hz.yaml)")
    args = ap.parse_args(argv)
    res = {
        "machine": {"python": platform.python_version(), "numpy": np.__version__, "cpus": os.cpu_count(),
                    "processor": platform.machine(),
                    "openblas_env": {k: os.environ.get(k) for k in ("OPENBLAS_CORETYPE", "OPENBLAS_L2_SIZE",
                                                                     "OPENBLAS_NUM_THREADS")}},
    }
    if "kinematics" not in args.skip:
        res["kinematics"] = bench_kinematics(args.repeat)
    if "control" not in args.skip:
        res["control"] = bench_control(args.repeat)
    if "realtime" not in args.skip:
        from octo_ros.trajectories import BUILTIN_NAMES

        names = list(BUILTIN_NAMES) if args.realtime_trajectories == "all" else \
            [t.strip() for t in args.realtime_trajectories.split(",") if t.strip()]
        modes = [m.strip() for m in args.realtime_modes.split(",") if m.strip()]
        bad = [m for m in modes if m not in RT_MODES] + [t for t in names if t not in BUILTIN_NAMES]
        if bad:
            ap.error(f"unknown real-time mode or trajectory {bad[0]!r} (modes: {', '.join(RT_MODES)}; trajectories: "
                     f"{', '.join(BUILTIN_NAMES)}, all)")
        try:
            dts = [float(x) for x in args.realtime_dt.split(",") if x.strip()]
        except ValueError:
            ap.error(f"argument --realtime-dt: {args.realtime_dt!r} is not a comma-separated list of seconds")
        extra = ["--config", str(args.realtime_config)] if args.realtime_config else []
        res["realtime"] = bench_realtime(args.realtime_duration, segments=args.realtime_segments, dts=dts,
                                         repeats=args.realtime_repeats, trajectories=names, modes=modes,
                                         extra=extra, controller=args.realtime_controller)
    if "graph" not in args.skip:
        res["graph"] = bench_graph(args.graph_duration)
    if "startup" not in args.skip:
        res["startup"] = bench_startup()
        res["startup"]["first_log_ms"] = bench_first_log()
    print_tables(res, sys.stdout)
    if args.json:
        args.json.write_text(json.dumps(res, indent=2))
        print(f"\nwrote {args.json}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
