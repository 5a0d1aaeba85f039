"""The files of a run (ROS-free): summary.json, tip.csv, the two figures and, on request, the animation (arm.gif,
arm.mp4 with ffmpeg), from a :class:`~octo_ros.sim.RunResult`."""
from __future__ import annotations

import csv
import json
import math
import time
import warnings
from pathlib import Path
from typing import Any

import numpy as np

# matplotlib (the plots and the animation) is imported when a run's outputs are written, not with the command
# line: half a second off every launcher's start-up

__all__ = ["write_animation_of", "write_outputs"]


def _one_line(text: Any) -> str:
    return " ".join(str(text).split())


def _jsonable(x: Any) -> Any:
    """JSON-ready copy: numpy -> Python, non-finite floats -> None, tuples -> lists."""
    if isinstance(x, dict):
        return {str(k): _jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_jsonable(v) for v in x]
    if isinstance(x, np.ndarray):
        return _jsonable(x.tolist())
    if isinstance(x, (np.bool_, bool)):
        return bool(x)
    if isinstance(x, np.integer):
        return int(x)
    if isinstance(x, (float, np.floating)):
        x = float(x)
        return x if math.isfinite(x) else None
    if isinstance(x, Path):
        return str(x)
    return x


def _pick(n: int, k: int) -> list:
    """k indices spread evenly over range(n), first and last included."""
    if n <= k:
        return list(range(n))
    return sorted({int(round(i)) for i in np.linspace(0, n - 1, k)})


def _title(s, result) -> str:
    cfg = s.controller_config
    return (f"{s.trajectory.name}, {s.arm.preset} preset, N = {s.arm.N}, {cfg.mode} / {cfg.resolution}"
            + ("" if result.converged else " (not converged)"))


def write_animation_of(s, result, path, marks=None, mp4=None) -> dict:
    """Write the animation of a run (:mod:`octo_ros.animation`): ``arm.gif``, and ``arm.mp4`` with ffmpeg.

    :param s: the run's RunSettings (arm, trajectory, controller_config).
    :param result: the RunResult (snapshots, t, tip, target, status).
    :param path: the GIF file to write.
    :param marks: ``(times (M,), held (M, N), lost (M, N))`` per-segment reports, or None (a run without
        messages: only the controller's ``holding`` status marks segments held).
    :param mp4: see :func:`octo_ros.animation.write_animation`.
    :return: ``{"gif": path, ["mp4": path,] "frames": F, "seconds": wall time spent, s}``.
    """
    from octo_ros.animation import arm_frames, write_animation

    t0 = time.perf_counter()
    frames = arm_frames(s.arm, result.snapshots, result.t, result.tip, result.target, result.status, marks=marks)
    out = write_animation(path, frames, s.trajectory.dense(2001), title=_title(s, result), mp4=mp4)
    out.update(frames=frames.count, seconds=time.perf_counter() - t0)
    return out


def write_outputs(s, result, outdir) -> dict:
    """Write a run's files into ``outdir`` (created if needed).

    - ``summary.json``: ``result.summary`` (DESIGN.md section 4) with trajectory, segments, preset, alpha (the
      resolved taper, never the 0 of "follow the arm"), controller, resolution, converged, and the parameter
      values used (``arm.alpha`` resolved too); non-finite numbers as null.
    - ``tip.csv``: ``t,x,y,z,x_d,y_d,z_d`` per control step (s, m): the tip and the reference point of
      the step (the active waypoint when switching, p_d(t) when tracking).
    - ``snapshots.png``: the arm at up to 8 instants with the reference curve (the paper's Figs. 3a-6a).
    - ``tip_xyz.png``: x, y, z of the tip and the reference over time, waypoints when reached.
    - ``tip_error_faults.png`` (a run with ``--fault``): the tip error over time, each fault shaded.

    The animation (``--animate``) is :func:`write_animation_of`.

    :return: ``{"summary": path, "tip": path, "snapshots": path, "tip_xyz": path}``.
    """
    out = Path(outdir)
    out.mkdir(parents=True, exist_ok=True)
    cfg = s.controller_config
    summary = dict(result.summary)
    summary.update({
        "trajectory": s.trajectory.name,
        "segments": s.arm.N,
        "preset": s.arm.preset,
        "alpha": float(s.arm.alpha),
        "controller": cfg.mode,
        "resolution": cfg.resolution,
        "converged": bool(result.converged),
        "stop_reason": _one_line(result.stop_reason),
        "parameters": dict(s.values),
    })
    for k, v in s.info.items():
        summary.setdefault(k, v)
    paths = {"summary": out / "summary.json", "tip": out / "tip.csv", "snapshots": out / "snapshots.png",
             "tip_xyz": out / "tip_xyz.png"}
    paths["summary"].write_text(json.dumps(_jsonable(summary), indent=2, allow_nan=False) + "\n")

    t = np.asarray(result.t, dtype=float).reshape(-1)
    tip = np.asarray(result.tip, dtype=float).reshape(-1, 3)
    target = np.asarray(result.target, dtype=float).reshape(-1, 3)
    with open(paths["tip"], "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["t", "x", "y", "z", "x_d", "y_d", "z_d"])
        for k in range(len(t)):
            w.writerow([f"{t[k]:.9g}"] + [f"{v:.9g}" for v in tip[k]] + [f"{v:.9g}" for v in target[k]])

    from octo_ros.plots import plot_snapshots, plot_tip_error_faults, plot_tip_xyz

    title = _title(s, result)
    curve = s.trajectory.dense(2001)
    P = s.trajectory.waypoints(int(cfg.waypoints))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # e.g. matplotlib on a one-sample run (identical axis limits)
        snaps = result.snapshots
        idx = _pick(len(snaps), 8)
        if idx:
            G = np.stack([snaps[i][1] for i in idx])
            radii = np.stack([snaps[i][2] for i in idx])
            plot_snapshots(paths["snapshots"], G, curve, P if cfg.mode == "switching" else None, radii, title=title)
        else:
            plot_snapshots(paths["snapshots"], np.stack([s.arm.chain(s.arm.home_local_T())]), curve, P, title=title)
        dwell = [d for d in (result.dwell or []) if 0 <= int(d["index"]) < len(P)]
        wt = np.array([d["t_reached"] for d in dwell], dtype=float) if dwell else None
        wp = P[[int(d["index"]) for d in dwell]] if dwell else None
        if len(t):
            plot_tip_xyz(paths["tip_xyz"], t, tip, target, wt, wp, title=title)
        else:
            plot_tip_xyz(paths["tip_xyz"], np.zeros(1), np.zeros((1, 3)), title=title)
        if summary.get("faults") and len(t):
            paths["faults"] = out / "tip_error_faults.png"
            plot_tip_error_faults(paths["faults"], t, np.linalg.norm(tip - target, axis=1), summary["faults"],
                                  title=title)
    return paths
