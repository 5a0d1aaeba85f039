"""What the command-line tools share: options, validation, outputs, progress and error handling.

>>> parser = build_parser("simulate", "Run the closed loop without ROS.")
>>> args = parser.parse_args(argv)
>>> s = settings_from_args(args)          # RunSettings, or UserError (one line) for bad input
>>> result = run(s.arm, ArmController(s.arm, s.trajectory, s.controller_config), time_limit=s.time_limit)
>>> print_summary(result.summary, sys.stdout)
>>> write_outputs(s, result, s.output)

Values come from the parameter files (``--config``, default the package's config/arm.yaml,
controller.yaml and limits.yaml), and the command-line options override them. Every bad value
gives one line that names the option (or the file and the parameter) and what would be valid;
:func:`run_main` turns it into ``prog: error: ...`` on stderr and exit status 2.
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import os
import sys
import time
import warnings
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Optional, TextIO

import numpy as np

from octo_ros.control import MODES, RESOLUTIONS, ControllerConfig, LegLimits
from octo_ros.kinematics import ArmModel
from octo_ros.kinematics.arm import PRESETS
from octo_ros.spec import settings
from octo_ros.trajectories import BUILTIN_NAMES, Trajectory, TrajectoryError, get_trajectory

__all__ = [
    "PAPER_CLAIM_PCT",
    "OPTION_PARAMS",
    "RunSettings",
    "UserError",
    "build_parser",
    "check_reach",
    "finish_run",
    "print_summary",
    "progress_printer",
    "run_main",
    "settings_from_args",
    "write_outputs",
]

#: The paper's claim: tip RMSE below 0.3 % of the initial length L0.
PAPER_CLAIM_PCT = 0.3

#: Command-line option -> (argparse dest, parameter name) for the options that override a parameter.
OPTION_PARAMS = {
    "--segments": ("segments", "arm.segments"),
    "--preset": ("preset", "arm.preset"),
    "--controller": ("controller", "controller.mode"),
    "--resolution": ("resolution", "controller.resolution"),
    "--dt": ("dt", "controller.dt"),
    "--gain": ("gain", "controller.gain"),
    "--gamma": ("gamma", "controller.gamma"),
    "--waypoints": ("waypoints", "controller.waypoints"),
    "--duration": ("duration", "controller.duration"),
}

_PROG = [None]  # prog of the last parser built (for run_main's messages)


class UserError(ValueError):
    """Bad input from the user; ``str()`` is one line saying what is wrong and what would be valid."""

    def __init__(self, message: str):
        super().__init__(" ".join(str(message).split()))


def _one_line(text: Any) -> str:
    return " ".join(str(text).split())


# --------------------------------------------------------------------------- parser

class _Parser(argparse.ArgumentParser):
    """ArgumentParser whose errors are one line, ``prog: error: ...``, exit status 2."""

    def error(self, message):  # noqa: D401 - argparse API
        self.exit(2, f"{self.prog}: error: {_one_line(message)}\n")


def build_parser(prog: str, description: str) -> argparse.ArgumentParser:
    """An argparse parser with the options shared by the command-line tools.

    :param prog: program name used in messages (``simulate``, ``launch_arm``).
    :param description: first paragraph of ``--help``.
    :return: the parser; add tool-specific options to it before parsing. Its ``error()`` prints one
        line ``prog: error: ...`` on stderr and exits with status 2.
    """
    _PROG[0] = prog
    p = _Parser(prog=prog, description=description,
                epilog="Values not given here come from the --config files (default: the package's "
                       "config/arm.yaml, controller.yaml, limits.yaml); command-line values override them. "
                       "Exit status: 0 converged, 1 ended without converging, 2 bad input, 130 interrupted.")
    def dflt(name):
        value = settings.SPECS_BY_NAME[name].default
        return f"; default {value:g}" if isinstance(value, float) else f"; default {value}"

    p.add_argument("--trajectory", default="ellipse", metavar="NAME|FILE.csv",
                   help=f"reference: one of {', '.join(BUILTIN_NAMES)} (Eqs. 26-30), or a CSV file with a "
                        "header t,x,y,z (s, m); default ellipse")
    p.add_argument("--segments", type=int, metavar="N",
                   help="number of segments N (arm.segments" + dflt("arm.segments") + ")")
    p.add_argument("--preset", choices=PRESETS, help="home preset (arm.preset" + dflt("arm.preset") + ")")
    p.add_argument("--controller", choices=MODES,
                   help="controller mode (controller.mode" + dflt("controller.mode") + ")")
    p.add_argument("--resolution", choices=RESOLUTIONS,
                   help="redundancy resolution (controller.resolution" + dflt("controller.resolution") + ")")
    p.add_argument("--dt", type=float, metavar="S",
                   help="control period and simulation step, s (controller.dt" + dflt("controller.dt") + ")")
    p.add_argument("--gain", type=float, metavar="K",
                   help="controller gain K, 1/s (controller.gain" + dflt("controller.gain") + ")")
    p.add_argument("--gamma", type=float, metavar="G",
                   help="switching radius, m (controller.gamma" + dflt("controller.gamma") + ")")
    p.add_argument("--waypoints", type=int, metavar="M",
                   help="number of waypoints m (controller.waypoints" + dflt("controller.waypoints") + ")")
    p.add_argument("--duration", type=float, metavar="T",
                   help="tracking duration T, s (controller.duration" + dflt("controller.duration") + ")")
    p.add_argument("--time-limit", type=float, metavar="S", dest="time_limit",
                   help="simulated seconds before giving up (default: 60 s; for tracking at least "
                        "regulate_timeout + duration + 1 s)")
    out = p.add_mutually_exclusive_group()
    out.add_argument("--output", metavar="DIR",
                     help="directory for summary.json, tip.csv, snapshots.png, tip_xyz.png "
                          "(default: runs/<trajectory>-<controller>)")
    out.add_argument("--no-output", action="store_true", dest="no_output", help="write no files")
    p.add_argument("--config", action="append", metavar="FILE", type=str,
                   help="ROS 2 parameter file (repeatable; later files override earlier ones)")
    p.add_argument("--quiet", action="store_true", help="no progress and no summary table (errors still shown)")
    return p


# --------------------------------------------------------------------------- settings

@dataclass
class RunSettings:
    """Everything a run needs, validated.

    :ivar arm: the arm model.  :ivar trajectory: the reference.
    :ivar controller_config: controller settings (with ``limits``).  :ivar limits: the leg limits.
    :ivar dt: control period and simulation step, s.  :ivar time_limit: simulated seconds allowed.
    :ivar output: directory for the outputs, or None (``--no-output``).
    :ivar info: extra summary fields (trajectory, trajectory_source, preset, config_files).
    :ivar values: every parameter value used (``{name: value}``).
    :ivar sources: where each value came from (file path or command-line option), for messages.
    :ivar quiet: ``--quiet`` was given.
    """

    arm: ArmModel
    trajectory: Trajectory
    controller_config: ControllerConfig
    limits: LegLimits
    dt: float
    time_limit: float
    output: Optional[Path]
    info: dict
    values: dict = field(default_factory=dict)
    sources: dict = field(default_factory=dict)
    quiet: bool = False


def _strip_value(reason: str) -> str:
    """A ParamSpec.check reason ``= value is ...`` -> ``value is ...``."""
    return reason[2:] if reason.startswith("= ") else reason


def _where(name: str, sources: dict) -> str:
    src = sources.get(name)
    return f"{name} from {src}" if src else f"{name} (default)"


def check_reach(arm: ArmModel, trajectory: Trajectory, waypoints: int, l_max: float, mode: str = "switching",
                duration: Optional[float] = None) -> None:
    """Raise :class:`UserError` naming the first reference point farther from the base than the arm reaches.

    The reach is :meth:`ArmModel.max_length` (the straight arm with every leg at ``l_max``). The
    waypoints of Eq. 20 are checked first, then (tracking mode) the densely sampled curve.
    """
    reach = arm.max_length(l_max)
    base = np.asarray(arm.G_T_0, dtype=float)[:3, 3]
    P = trajectory.waypoints(int(waypoints))
    d = np.linalg.norm(P - base, axis=1)
    far = np.flatnonzero(~(d <= reach))
    what = None
    if far.size:
        i = int(far[0])
        what = f"waypoint {i} (of 0..{len(P) - 1})", P[i], d[i]
    elif mode == "tracking":
        s = np.linspace(0.0, 1.0, 4001)
        C = trajectory.position(s)
        dc = np.linalg.norm(C - base, axis=1)
        farc = np.flatnonzero(~(dc <= reach))
        if farc.size:
            i = int(farc[0])
            at = f", t = {s[i] * duration:.4g} s" if duration else ""
            what = f"point at s = {s[i]:.4g}{at}", C[i], dc[i]
    if what is not None:
        label, p, dist = what
        raise UserError(
            f"argument --trajectory: trajectory '{trajectory.name}' {label} at ({p[0]:.4g}, {p[1]:.4g}, {p[2]:.4g}) m "
            f"is {dist:.4g} m from the base, beyond the arm's reach of {reach:.4g} m (N = {arm.N}, every leg at "
            f"limits.l_max = {l_max:g} m); move the point closer or raise limits.l_max")


def settings_from_args(args: argparse.Namespace) -> RunSettings:
    """Validated :class:`RunSettings` from parsed arguments (config files, then command-line overrides).

    :raises UserError: one line naming the option, or the file and the parameter, and what would be valid.
    """
    paths = list(args.config) if getattr(args, "config", None) else settings.default_config_paths()
    for path in paths:
        if not Path(path).is_file():
            raise UserError(f"argument --config: parameter file '{path}' not found")
    sources: dict = {}
    try:
        values = settings.load_config(paths, sources=sources)
    except ValueError as exc:
        raise UserError(str(exc)) from None

    for flag, (dest, name) in OPTION_PARAMS.items():
        given = getattr(args, dest, None)
        if given is None:
            continue
        reason = settings.check_value(name, given)
        if reason:
            raise UserError(f"argument {flag}: {_strip_value(reason)} ({name})")
        values[name] = settings.SPECS_BY_NAME[name].coerce(given)
        sources[name] = flag

    gain, dt = float(values["controller.gain"]), float(values["controller.dt"])
    if gain * dt >= 1.0:
        raise UserError(
            f"gain * dt = {gain:g} * {dt:g} = {gain * dt:g} must be < 1 for the discrete loop to be stable "
            f"({_where('controller.gain', sources)}, {_where('controller.dt', sources)}); lower --gain or --dt")

    try:
        limits = settings.leg_limits_from(values)
    except ValueError as exc:
        names = [n for n in ("limits.l_min", "limits.l_max", "limits.margin") if n in sources]
        where = ", ".join(_where(n, sources) for n in names) or "defaults"
        raise UserError(f"{exc} ({where})") from None
    try:
        config = settings.controller_config_from(values, limits)
        arm = settings.arm_from(values)
    except ValueError as exc:
        raise UserError(str(exc)) from None
    try:
        settings.check_home_within_limits(arm, limits)
    except ValueError as exc:
        names = [n for n in ("arm.segments", "arm.preset", "limits.l_min", "limits.l_max")
                 if n in sources and (n.startswith("arm.") or str(exc).startswith(n))]
        where = ", ".join(_where(n, sources) for n in names) or "defaults"
        raise UserError(f"{exc} ({where})") from None

    try:
        trajectory = get_trajectory(args.trajectory)
    except TrajectoryError as exc:
        raise UserError(f"argument --trajectory: {exc}") from None
    check_reach(arm, trajectory, config.waypoints, limits.l_max, config.mode, config.duration)

    time_limit = getattr(args, "time_limit", None)
    if time_limit is None:
        time_limit = 60.0
        if config.mode == "tracking":
            time_limit = max(time_limit, config.regulate_timeout + config.duration + 1.0)
    elif not (math.isfinite(time_limit) and time_limit > 0):
        raise UserError(f"argument --time-limit: {time_limit!r} is not valid; give a finite number of seconds > 0")

    if getattr(args, "no_output", False):
        output = None
    elif getattr(args, "output", None):
        output = Path(args.output)
    else:
        output = Path("runs") / f"{trajectory.name}-{config.mode}"
    if output is not None and output.exists() and not output.is_dir():
        raise UserError(f"argument --output: '{output}' exists and is not a directory")

    info = {
        "trajectory": trajectory.name,
        "trajectory_source": str(args.trajectory),
        "preset": arm.preset,
        "config_files": [str(p) for p in paths],
    }
    return RunSettings(arm=arm, trajectory=trajectory, controller_config=config, limits=limits, dt=config.dt,
                       time_limit=float(time_limit), output=output, info=info, values=values, sources=sources,
                       quiet=bool(getattr(args, "quiet", False)))


# --------------------------------------------------------------------------- outputs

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


def write_outputs(s: RunSettings, result, outdir) -> dict:
    """Write a run's files into ``outdir`` (created if needed).

    - ``summary.json``: ``result.summary`` (DESIGN.md section 4) with trajectory, segments, preset,
      controller, resolution, converged, and the parameter values used; non-finite numbers as null.
    - ``tip.csv``: ``t,x,y,z,x_d,y_d,z_d`` per control step (s, m): the tip and the reference point of
      the step (the active waypoint when switching, p_d(t) when tracking).
    - ``snapshots.png``: the arm at up to 8 instants with the reference curve (the paper's Figs. 3a-6a).
    - ``tip_xyz.png``: x, y, z of the tip and the reference over time, waypoints when reached.

    :return: ``{"summary": path, "tip": path, "snapshots": path, "tip_xyz": path}``.
    """
    from octo_ros.plots import plot_snapshots, plot_tip_xyz

    out = Path(outdir)
    out.mkdir(parents=True, exist_ok=True)
    cfg = s.controller_config
    summary = dict(result.summary)
    summary.update({
        "trajectory": s.trajectory.name,
        "segments": s.arm.N,
        "preset": s.arm.preset,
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

    title = (f"{s.trajectory.name}, {s.arm.preset} preset, N = {s.arm.N}, {cfg.mode} / {cfg.resolution}"
             + ("" if result.converged else " (not converged)"))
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
    return paths


def _mm(x: Optional[float]) -> str:
    return "-" if x is None else f"{1e3 * x:.4g} mm"


def _pct(x: Optional[float], L0: float) -> str:
    return "-" if x is None or not L0 else f"{100.0 * x / L0:.3g} %"


def print_summary(summary: dict, stream: TextIO = sys.stdout) -> None:
    """Print a run's summary as a readable table: metrics in mm and in % of L0, beside the paper's
    claim (tip RMSE < 0.3 % of L0)."""
    L0 = float(summary.get("length0_m") or 0.0)
    mode = summary.get("controller", "?")
    dt = summary.get("dt_s")
    head = (f"{summary.get('trajectory', '?')}: {summary.get('preset', '?')} preset, "
            f"N = {summary.get('segments', '?')}, {mode} / {summary.get('resolution', '?')}, "
            f"K = {summary.get('gain', 0):g} 1/s")
    if mode == "switching":
        head += f", gamma = {summary.get('gamma', 0):g} m, m = {summary.get('waypoints', '?')}"
    elif mode == "tracking":
        head += f", T = {summary.get('duration_s', 0):g} s"
    if dt:
        head += f", dt = {1e3 * dt:g} ms"
    lines = [head]
    wp = summary.get("waypoints_reached")
    reached = f", {wp}/{summary.get('waypoints')} waypoints" if wp is not None else ""
    wall, cps = summary.get("wall_time_s"), summary.get("cycles_per_s")
    timing = (f"{summary.get('sim_time_s', 0):.3f} s simulated in {summary.get('steps', 0)} steps"
              + (f", {wall:.2f} s wall" if wall is not None else "")
              + (f" ({cps:.0f} steps/s)" if cps else ""))
    if summary.get("converged"):
        lines.append(f"  result: converged{reached}; {timing}")
    else:
        lines.append(f"  result: NOT converged{reached}; {timing}")
        lines.append(f"  stopped: {_one_line(summary.get('stop_reason') or 'unknown reason')}")
    claim_m = PAPER_CLAIM_PCT / 100.0 * L0
    rows = [("metric", "value", "% of L0", "paper's claim")]

    def claim(x):
        if x is None or not L0:
            return ""
        verdict = "within" if x < claim_m else "ABOVE"
        return f"< {PAPER_CLAIM_PCT:g} % L0 = {1e3 * claim_m:.1f} mm: {verdict}"

    for key, label in (("rmse_curve_m", "rmse to the curve"), ("rmse_time_m", "rmse in time (p_d(t))"),
                       ("max_error_m", "max error"), ("paper_metric_m", "paper's metric (mean |E|)")):
        x = summary.get(key)
        if x is None and key == "rmse_time_m" and mode != "tracking":
            continue
        rows.append((label, _mm(x), _pct(x, L0), claim(x) if key in ("rmse_curve_m", "rmse_time_m") else ""))
    widths = [max(len(r[i]) for r in rows) for i in range(3)]
    for r in rows:
        lines.append(f"  {r[0]:<{widths[0]}}  {r[1]:>{widths[1]}}  {r[2]:>{widths[2]}}  {r[3]}".rstrip())
    lines.append(f"  volume drift (max relative): {summary.get('volume_drift_max', 0):.2g}; "
                 f"fold crossings: {summary.get('fold_crossings', 0)}; L0 = {L0:g} m")
    lines.append(f"  leg limits: {summary.get('limited_steps', 0)} control steps scaled, "
                 f"{summary.get('clamped_leg_steps', 0)} leg-steps clamped by the simulator")
    stream.write("\n".join(lines) + "\n")
    stream.flush()


# --------------------------------------------------------------------------- progress

class _Progress:
    """callable(sim_t, text): a \\r-updated line on a terminal, else a line every ``every`` s of sim time."""

    def __init__(self, stream: TextIO, every: float = 0.5):
        self.stream = stream
        self.every = every
        try:
            self.tty = bool(stream.isatty())
        except (AttributeError, ValueError):
            self.tty = False
        self.next_t = 0.0
        self.width = 0
        self.wall0 = time.perf_counter()

    def __call__(self, sim_t: float, text: str) -> None:
        line = f"t = {sim_t:7.3f} s  {_one_line(text)}  [{time.perf_counter() - self.wall0:.1f} s wall]"
        if self.tty:
            pad = max(0, self.width - len(line))
            self.stream.write("\r" + line + " " * pad)
            self.width = len(line)
            self.stream.flush()
        elif sim_t >= self.next_t - 1e-9:
            self.stream.write(line + "\n")
            self.stream.flush()
            self.next_t = sim_t + self.every

    def done(self) -> None:
        """End the \\r-updated line (call after the run)."""
        if self.tty and self.width:
            self.stream.write("\n")
            self.stream.flush()
            self.width = 0


def progress_printer(stream: TextIO = sys.stderr, every: float = 0.5) -> Callable[[float, str], None]:
    """A progress callback for :func:`octo_ros.sim.run`: ``callable(sim_t, text)``.

    On a terminal it rewrites one line (``\\r``); otherwise it prints a line every ``every`` s of
    simulated time. Call its ``done()`` after the run to end the terminal line.
    """
    return _Progress(stream, every)


# --------------------------------------------------------------------------- main wrapper

def run_main(main_fn: Callable[[], Optional[int]], prog: Optional[str] = None) -> int:
    """Run a command-line main and turn expected failures into exit statuses.

    - returns main_fn()'s int (None -> 0);
    - :class:`UserError`, :class:`~octo_ros.trajectories.TrajectoryError` or another ValueError
      escaping main_fn (bad input; main functions convert internal ValueErrors from the run phase
      into RuntimeError so that they keep their traceback): ``prog: error: <one line>`` on stderr, 2;
    - KeyboardInterrupt: ``prog: interrupted`` on stderr, 130, no traceback;
    - SystemExit (argparse): its code;
    - anything else propagates with its traceback.
    """
    name = prog or _PROG[0] or os.path.basename(sys.argv[0] or "octo_ros")
    try:
        rc = main_fn()
    except KeyboardInterrupt:
        sys.stderr.write(f"{name}: interrupted\n")
        return 130
    except SystemExit as exc:
        code = exc.code
        if code is None:
            return 0
        if isinstance(code, int):
            return code
        sys.stderr.write(f"{code}\n")
        return 1
    except ValueError as exc:  # UserError, TrajectoryError, ParameterError, ...: bad input
        sys.stderr.write(f"{name}: error: {_one_line(exc) or type(exc).__name__}\n")
        return 2
    return 0 if rc is None else int(rc)


def finish_run(s: "RunSettings", result, prog: str) -> int:
    """What every run command does at the end: the summary table, the output files, the exit status.

    :return: 0 when the run converged, 1 otherwise (the stop reason as one line on stderr).
    """
    if not s.quiet:
        print_summary(result.summary, sys.stdout)
    if s.output is not None:
        paths = write_outputs(s, result, s.output)
        if not s.quiet:
            print(f"  wrote {', '.join(str(p) for p in paths.values())}")
    if not result.converged:
        reason = " ".join((result.stop_reason or "no reason given").split())
        sys.stderr.write(f"{prog}: not converged: {reason}\n")
        return 1
    return 0
