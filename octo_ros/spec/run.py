"""A run, specified and validated (ROS-free): :class:`RunSettings` and every check of it, reach included.

The command-line tools, the node graph's launcher, the run record and the bag replay all work from a
:class:`RunSettings`; :func:`build_run_settings` makes one from parameter values and says, in one line,
what is wrong when it cannot (:class:`UserError`).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Optional, Sequence

import numpy as np

from octo_ros.control import ControllerConfig, LegLimits
from octo_ros.kinematics import ArmModel
from octo_ros.spec import settings
from octo_ros.trajectories import Trajectory, TrajectoryError, get_trajectory

__all__ = ["RunSettings", "UserError", "build_run_settings", "check_reach"]


class UserError(ValueError):
    """Bad input from the user; ``str()`` is one line saying what is wrong and what would be valid."""

    def __init__(self, message: str):
        super().__init__(" ".join(str(message).split()))


@dataclass
class RunSettings:
    """Everything a run needs, validated.

    :ivar arm: the arm model.  :ivar trajectory: the reference.
    :ivar controller_config: controller settings (with ``limits``).  :ivar limits: the leg limits.
    :ivar dt: control period and simulation step, s.  :ivar time_limit: simulated seconds allowed.
    :ivar output: directory for the outputs, or None (``--no-output``).
    :ivar info: extra summary fields (trajectory, trajectory_source, preset, config_files).
    :ivar values: every parameter value used (``{name: value}``; ``arm.alpha`` resolved, never 0).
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


def _where(name: str, sources: dict) -> str:
    src = sources.get(name)
    return f"{name} from {src}" if src else f"{name} (default)"


def check_reach(arm: ArmModel, trajectory: Trajectory, waypoints: int, l_max, mode: str = "switching",
                duration: Optional[float] = None) -> None:
    """Raise :class:`UserError` naming the first reference point farther from the base than the arm reaches.

    The reach is :meth:`ArmModel.max_length` (the straight arm with every leg at ``l_max``: m, one for every
    segment, or (N,) one per segment). The waypoints of Eq. 20 are checked first, then (tracking mode) the
    densely sampled curve.
    """
    reach = arm.max_length(l_max)
    l_max_text = (f"limits.l_max = {float(l_max):g} m" if np.ndim(l_max) == 0 else
                  f"each segment's l_max, {float(np.min(l_max)):.3g}-{float(np.max(l_max)):.3g} m")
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
            f"{l_max_text}); move the point closer or raise limits.l_max (or limits.l_max_ratio)")


def build_run_settings(trajectory_source: str, values: dict, sources: dict, paths: Sequence[Path],
                       time_limit: Optional[float] = None, output: Optional[Path] = None, no_output: bool = False,
                       quiet: bool = False) -> RunSettings:
    """Validated :class:`RunSettings` from parameter values (every check of a run in one place).

    :param trajectory_source: a builtin trajectory name or a CSV path.
    :param values: ``{parameter name: value}`` (the config files with the user's overrides applied).
    :param sources: ``{parameter name: where it came from}`` (a file path or a command-line option), for messages.
    :param paths: the parameter files read.  :param time_limit: simulated seconds allowed (None: the default).
    :param output: the output directory (None: ``runs/<trajectory>-<mode>``).  :param no_output: write no files.
    :param quiet: no progress and no summary table.
    :raises UserError: one line naming the option, or the file and the parameter, and what would be valid.
    """
    gain, dt = float(values["controller.gain"]), float(values["dt"])
    if gain * dt >= 1.0:
        raise UserError(
            f"gain * dt = {gain:g} * {dt:g} = {gain * dt:g} must be < 1 for the discrete loop to be stable "
            f"({_where('controller.gain', sources)}, {_where('dt', sources)}); lower --gain or --dt")

    try:
        arm = settings.arm_from(values)
    except ValueError as exc:
        raise UserError(str(exc)) from None
    # arm.alpha = 0 ("follow the arm") becomes the alpha in use: the summary, the nodes' parameters and every
    # report show the resolved value, and every node of a graph builds this very arm
    values = settings.resolved(values, arm)
    try:
        limits = settings.leg_limits_from(values, arm)
    except ValueError as exc:
        names = [n for n in ("limits.l_min", "limits.l_max", "limits.margin", "limits.l_min_ratio",
                             "limits.l_max_ratio", "limits.margin_ratio") if n in sources]
        where = ", ".join(_where(n, sources) for n in names) or "defaults"
        raise UserError(f"{exc} ({where})") from None
    try:
        config = settings.controller_config_from(values, limits)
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
        trajectory = get_trajectory(trajectory_source)
    except TrajectoryError as exc:
        raise UserError(f"argument --trajectory: {exc}") from None
    check_reach(arm, trajectory, config.waypoints, limits.l_max_of_segments(arm.N) if limits.per_segment else
                limits.l_max, config.mode, config.duration)

    if time_limit is None:
        time_limit = 60.0
        if config.mode == "tracking":
            time_limit = max(time_limit, config.regulate_timeout + config.duration + 1.0)
    elif not (math.isfinite(time_limit) and time_limit > 0):
        raise UserError(f"argument --time-limit: {time_limit!r} is not valid; give a finite number of seconds > 0")

    if no_output:
        output = None
    elif output is not None:
        output = Path(output)
    else:
        output = Path("runs") / f"{trajectory.name}-{config.mode}"
    if output is not None and output.exists() and not output.is_dir():
        raise UserError(f"argument --output: '{output}' exists and is not a directory")

    info = {
        "trajectory": trajectory.name,
        "trajectory_source": str(trajectory_source),
        "preset": arm.preset,
        "config_files": [str(p) for p in paths],
    }
    return RunSettings(arm=arm, trajectory=trajectory, controller_config=config, limits=limits, dt=config.dt,
                       time_limit=float(time_limit), output=output, info=info, values=values, sources=sources,
                       quiet=bool(quiet))
