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
import os
import sys
import time
from pathlib import Path
from typing import Any, Callable, Optional, TextIO

from octo_ros.control import MODES, RESOLUTIONS
from octo_ros.kinematics.arm import PRESETS
from octo_ros.outputs import write_animation_of, write_outputs
from octo_ros.spec import settings
from octo_ros.spec.run import RunSettings, UserError, build_run_settings
from octo_ros.trajectories import BUILTIN_NAMES

__all__ = [
    "PAPER_CLAIM_PCT",
    "animation_line",
    "OPTION_PARAMS",
    "UserError",
    "build_parser",
    "finish_run",
    "print_summary",
    "progress_printer",
    "run_main",
    "settings_from_args",
]

#: The paper's claim: tip RMSE below 0.3 % of the initial length L0.
PAPER_CLAIM_PCT = 0.3

#: Command-line option -> (argparse dest, parameter name) for the options that override a parameter.
OPTION_PARAMS = {
    "--segments": ("segments", "arm.segments"),
    "--preset": ("preset", "arm.preset"),
    "--controller": ("controller", "controller.mode"),
    "--resolution": ("resolution", "controller.resolution"),
    "--dt": ("dt", "dt"),
    "--gain": ("gain", "controller.gain"),
    "--gamma": ("gamma", "controller.gamma"),
    "--waypoints": ("waypoints", "controller.waypoints"),
    "--duration": ("duration", "controller.duration"),
}

_PROG = [None]  # prog of the last parser built (for run_main's messages)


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
                   help="control period and simulation step, s (dt" + dflt("dt") + ")")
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
    p.add_argument("--animate", action="store_true",
                   help="also write arm.gif (and arm.mp4 when ffmpeg is on the PATH) into the output directory: "
                        "the arm in 3-D over the run, a few seconds long")
    return p


# --------------------------------------------------------------------------- settings

def _strip_value(reason: str) -> str:
    """A ParamSpec.check reason ``= value is ...`` -> ``value is ...``."""
    return reason[2:] if reason.startswith("= ") else reason


def settings_from_args(args: argparse.Namespace) -> RunSettings:
    """Validated :class:`RunSettings` from parsed arguments (config files, then command-line overrides).

    :raises UserError: one line naming the option, or the file and the parameter, and what would be valid.
    """
    if getattr(args, "animate", False) and getattr(args, "no_output", False):
        raise UserError("argument --animate: not allowed with --no-output (the animation is written into the output "
                        "directory)")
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

    return build_run_settings(args.trajectory, values, sources, paths, time_limit=getattr(args, "time_limit", None),
                              output=getattr(args, "output", None), no_output=bool(getattr(args, "no_output", False)),
                              quiet=bool(getattr(args, "quiet", False)))


# --------------------------------------------------------------------------- outputs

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
            f"N = {summary.get('segments', '?')}"
            + (f", alpha = {summary['alpha']:.6g}" if summary.get("alpha") is not None else "")
            + f", {mode} / {summary.get('resolution', '?')}, "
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
    rt = summary.get("realtime")
    if rt:
        def ms(key):
            x = rt.get(key)
            return "-" if x is None else f"{x:.3g}"

        spw = rt.get("sim_per_wall")
        lines.append(f"  real time: {rt.get('ticks', 0)} ticks, {rt.get('late_ticks', 0)} late "
                     f"({100.0 * float(rt.get('late_share') or 0.0):.2g} %), {rt.get('skipped_ticks', 0)} skipped, "
                     f"{rt.get('waiting_ticks', 0)} waiting for an answer ({rt.get('answer_timeouts', 0)} timed out); "
                     f"command age p50 / p99 / max {ms('command_age_p50_ms')} / {ms('command_age_p99_ms')} / "
                     f"{ms('command_age_max_ms')} ms; latency {rt.get('latency_ticks_p50', '-')} tick(s), "
                     f"{rt.get('delayed_steps', 0)} step(s) commanded for a later tick")
        if rt.get("reports_corrected") or rt.get("followed_other_pose"):
            lines.append(f"             poses with their command's legs: {rt.get('reports_corrected', 0)} segment "
                         f"report(s) on the other one corrected, {rt.get('followed_other_pose', 0)} segment-state(s) "
                         "that kept the other one followed")
        lines.append(f"             {rt.get('stale_segment_steps', 0)} stale and {rt.get('held_segment_steps', 0)} "
                     f"held segment-steps, {rt.get('unreachable_steps', 0)} steps with unreachable legs; "
                     f"simulated / wall time "
                     f"{'-' if spw is None else format(spw, '.3f')}")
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


def animation_line(anim: dict, wall_time_s: Optional[float]) -> str:
    """One line on a written animation: its files, frames, and the time it took against the run's wall time."""
    files = ", ".join(str(anim[k]) for k in ("gif", "mp4") if k in anim)
    share = ""
    if wall_time_s:
        share = f" = {100.0 * anim['seconds'] / wall_time_s:.0f} % of the run's {wall_time_s:.2f} s wall time"
    return f"  animation {files}: {anim['frames']} frames, written in {anim['seconds']:.2f} s{share}"


def finish_run(s: "RunSettings", result, prog: str, animate: bool = False, marks=None) -> int:
    """What every run command does at the end: the summary table, the output files, the exit status.

    :param animate: also write the animation (``--animate``; :func:`octo_ros.outputs.write_animation_of`).
    :param marks: its per-segment held / lost reports, or None.
    :return: 0 when the run converged, 1 otherwise (the stop reason as one line on stderr).
    """
    if not s.quiet:
        print_summary(result.summary, sys.stdout)
    if s.output is not None:
        paths = write_outputs(s, result, s.output)
        if not s.quiet:
            print(f"  wrote {', '.join(str(p) for p in paths.values())}")
        if animate:
            anim = write_animation_of(s, result, Path(s.output) / "arm.gif", marks=marks)
            if not s.quiet:
                print(animation_line(anim, result.summary.get("wall_time_s")))
    if not result.converged:
        reason = " ".join((result.stop_reason or "no reason given").split())
        sys.stderr.write(f"{prog}: not converged: {reason}\n")
        return 1
    return 0
