"""Every configurable value of the arm, the controller and the leg limits, listed once.

The lists of :class:`~octo_ros.spec.params.ParamSpec` below (arm, the step ``dt``, controller, limits) are the
single source of the parameter names, defaults, units and ranges. The ROS 2 nodes declare the same specs
(so ``ros2 param describe`` shows the same text), ``config/arm.yaml``, ``config/controller.yaml`` and
``config/limits.yaml`` hold the same defaults in ROS 2 parameter-file format, and the command-line
tools read those files with :func:`load_config` and build the objects with the builders:

>>> values = load_config(default_config_paths())          # {"controller.gain": 20.0, ...}
>>> arm = arm_from(values)
>>> limits = leg_limits_from(values)
>>> config = controller_config_from(values, limits)

Names are stable: ``controller.*``, ``limits.*``, ``arm.*`` (nested YAML keys ``controller: {gain: ...}``), and
``dt``, the one step of the loop (the controller's control period and the simulator's step).

The arm's taper follows the arm: arm.alpha = 0 (the default) is 0.95 for N <= 20 and 0.95^(19/(N-1)) beyond (the
20-segment arm's total taper; :func:`~octo_ros.kinematics.default_alpha`), a value in (0, 1] holds for every N, and
:func:`resolved` writes the alpha in use back into the values of a run (summaries and node parameters never say 0).

Leg-limit defaults scale with the arm: limits.l_min, limits.l_max and limits.margin are 0 (relative), so each
segment's range is limits.l_min_ratio / limits.l_max_ratio times its own home legs
(:meth:`~octo_ros.control.LegLimits.for_arm`; the values and the runs they come from are in
:mod:`octo_ros.control.limits`), and every N from 1 to 100 starts inside its limits from both presets. A value
> 0 is absolute and wins for every segment; an arm whose home pose it excludes is refused in one line
(:func:`check_home_within_limits`). v_max = 10 m/s is absolute and slows only the first 40 ms of ``reach`` from
``paper`` at N = 20 (the controller scales the step and reports it; see README, "Limits").
"""

from __future__ import annotations

import os
import sys
from pathlib import Path
from typing import Any, Iterable, Mapping, Optional, Sequence, Union

import numpy as np

from octo_ros.control import MODES, RESOLUTIONS, ControllerConfig, LegLimits
from octo_ros.control.limits import L_MAX_RATIO, L_MIN_RATIO, MARGIN_RATIO
from octo_ros.control.resolution import LIMIT_MODES
from octo_ros.kinematics import ArmModel
from octo_ros.kinematics.arm import ALPHA_FOLLOW, PRESETS
from octo_ros.spec.params import ParamSpec, load_params_file

__all__ = [
    "ARM_SPECS",
    "ALL_SPECS",
    "COMMANDER_SPEC",
    "DEFAULT_COMMANDER",
    "CONFIG_FILES",
    "CONTROLLER_SPECS",
    "LIMIT_SPECS",
    "SPECS_BY_NAME",
    "arm_from",
    "resolved",
    "config_dir",
    "controller_config_from",
    "default_config_paths",
    "defaults",
    "check_value",
    "leg_limits_from",
    "load_config",
    "specs_for",
]

#: Node name used to pick sections out of the parameter files (``/**`` sections match it).
DEFAULT_NODE_NAME = "/octo/controller"

# Defaults come from the dataclasses, so the library, the CLIs and the nodes cannot drift apart.
_C = ControllerConfig()
_L = LegLimits()

CONTROLLER_SPECS: list[ParamSpec] = [
    ParamSpec("controller.mode", _C.mode,
              "Reference mode: switching (Eq. 21, waypoints), tracking (time-parametrised with "
              "feed-forward over duration), regulate (Eq. 17 to the trajectory's end point).",
              choices=MODES),
    ParamSpec("controller.resolution", _C.resolution,
              "Redundancy resolution: twist (minimum-norm segment twists, passes the fold) or "
              "leg_pinv (the paper's Qdot = -K J_v^+ E on the legs).",
              choices=RESOLUTIONS),
    ParamSpec("controller.gain", _C.gain, "Controller gain K of Eq. 17, 1/s (gain * dt must be < 1).",
              min=1e-3, max=1e4),
    ParamSpec("controller.gamma", _C.gamma, "Switching radius gamma of Eq. 21, m.", min=1e-6, max=10.0),
    ParamSpec("controller.waypoints", _C.waypoints, "Number m of waypoints of Eq. 20, start and end included.",
              min=2, max=100000),
    ParamSpec("controller.duration", _C.duration, "Duration T of the tracking phase (tracking mode), s.",
              min=1e-3, max=3600.0),
    ParamSpec("controller.start_tolerance", _C.start_tolerance,
              "Tracking starts once the tip is this close to p_d(0); regulate ends this close to "
              "the target, m.", min=1e-9, max=1.0),
    ParamSpec("controller.regulate_timeout", _C.regulate_timeout,
              "Give up regulating to the start point after this long, s.", min=1e-3, max=3600.0),
    ParamSpec("controller.approach_speed", _C.approach_speed,
              "Tracking: the largest tip speed of the approach to p_d(0) before the tracking phase (Eq. 17 with "
              "its speed cut to this; 0 = unlimited), m/s.", min=0.0, max=1e4),
    ParamSpec("controller.nullspace_gain", _C.nullspace_gain,
              "Gain of the null-space task keeping legs inside [l_min + margin, l_max - margin] "
              "(twist resolution; 0 = off), 1/s.", min=0.0, max=1e4),
    ParamSpec("controller.fold_gain", _C.fold_gain,
              "Gain of the null-space task keeping segments off the fold (twist resolution; 0 = off), m/s.",
              min=0.0, max=100.0),
    ParamSpec("controller.limit_mode", _C.limit_mode,
              "How the twist resolution meets the leg limits: saturate (redistribute the step over the other "
              "degrees of freedom, saturation in the null space; scale the task only when nothing fits) or scale "
              "(scale the whole step down at once).", choices=LIMIT_MODES),
    ParamSpec("controller.second_order", _C.second_order,
              "Twist resolution: correct each step by the tip of the predicted chain so the tip moves by v dt to "
              "O(dt^3) (tracking error O(dt^2)); false: first order (Lambda xi = v only)."),
    ParamSpec("controller.frozen_radii", _C.frozen_radii,
              "leg_pinv with the paper's frozen-radius Jacobian (Eq. 11) instead of the exact one."),
    ParamSpec("controller.epsilon", _C.epsilon,
              "Damped least squares: smallest singular value below which damping starts, m.",
              min=0.0, max=1.0),
    ParamSpec("controller.lambda_max", _C.lambda_max, "Damped least squares: damping at a singularity, m.",
              min=0.0, max=1.0),
    ParamSpec("controller.error_limit", _C.error_limit,
              "Tip error beyond which the controller stops as diverging, m.", min=1e-6, max=1e6),
    ParamSpec("controller.error_bound", _C.error_bound,
              "A run converges when it completes the trajectory with an rms tip error within this (to the curve "
              "when switching, to p_d(t) when tracking), m.", min=1e-9, max=1e3),
]

#: The step, one value for the whole loop: the controller's control period and the simulator's step.
TIMING_SPECS: list[ParamSpec] = [
    ParamSpec("dt", _C.dt, "Control period of the controller and step of the simulator (one value for both), s.",
              min=1e-6, max=1.0, read_only=True),
    ParamSpec("realtime", False, "Real time: the simulator steps on the wall clock at 1/dt whether or not commands "
              "came, and the controller predicts the tick its command acts at; false: lock-step (the simulator "
              "waits for every command; deterministic, equal to the ROS-free run).", read_only=True),
]

#: The simulator's commander when none is given: the controller of the simulator's namespace.
DEFAULT_COMMANDER = "controller"
#: The one node whose leg commands the simulator accepts (octo_ros.policy.commander); set at run time to hand over.
COMMANDER_SPEC = ParamSpec("commander", DEFAULT_COMMANDER, "The node whose leg commands the simulator accepts "
                           "(a name in the namespace, or an absolute /ns/name); other senders are refused and "
                           "reported, and a controller that is not it stands by. Set the simulator's at run time "
                           "to hand over (the node must be publishing the command topics); the controllers follow.")

LIMIT_SPECS: list[ParamSpec] = [
    ParamSpec("limits.l_min", 0.0, "Shortest leg length, m, for every segment (0: relative, l_min_ratio x each "
              "segment's shortest home leg).", min=0.0, max=100.0),
    ParamSpec("limits.l_max", 0.0, "Longest leg length, m, for every segment (0: relative, l_max_ratio x each "
              "segment's longest home leg); also bounds the reach checked before a run.", min=0.0, max=100.0),
    ParamSpec("limits.v_max", _L.v_max, "Largest leg speed |dl/dt|, m/s (absolute, every leg).", min=1e-6, max=1e6),
    ParamSpec("limits.margin", 0.0,
              "Band inside each length limit where the null-space task acts, m (0: relative, margin_ratio x "
              "(l_max - l_min) of each segment; 2 margin < l_max - l_min).", min=0.0, max=10.0),
    ParamSpec("limits.l_min_ratio", L_MIN_RATIO, "Relative l_min (when limits.l_min is 0): this times each "
              "segment's shortest home leg.", min=1e-6, max=1.0),
    ParamSpec("limits.l_max_ratio", L_MAX_RATIO, "Relative l_max (when limits.l_max is 0): this times each "
              "segment's longest home leg.", min=1.0, max=1e6),
    ParamSpec("limits.margin_ratio", MARGIN_RATIO, "Relative margin (when limits.margin is 0): this times each "
              "segment's l_max - l_min.", min=0.0, max=0.49),
]

#: the smallest alpha a run accepts besides 0 (follow the arm), as before alpha could follow the arm
ALPHA_MIN = 1e-3

ARM_SPECS: list[ParamSpec] = [
    ParamSpec("arm.preset", "paper",
              "Home preset: paper (equal volumes, h_i ~ alpha^-2(i-1)) or equal_length (h_i = L0/N).",
              choices=PRESETS, read_only=True),
    ParamSpec("arm.segments", 20, "Number N of Gough-Stewart segments.", min=1, max=2000, read_only=True),
    ParamSpec("arm.alpha", ALPHA_FOLLOW, "Ratio r_b / r_a of every segment (Eq. 5); 0: follow the arm, 0.95 for "
              "N <= 20 and 0.95^(19/(N-1)) beyond (the 20-segment arm's total taper); a value in (0, 1] holds for "
              "every N.", min=0.0, max=1.0, read_only=True),
    ParamSpec("arm.base_radius", 0.25, "Base radius r_0 of segment 1 at home, m.", min=1e-4, max=100.0,
              read_only=True),
    ParamSpec("arm.length", 5.0, "Initial length L0 of the straight arm, m.", min=1e-3, max=1000.0,
              read_only=True),
]

ALL_SPECS: list[ParamSpec] = ARM_SPECS + TIMING_SPECS + CONTROLLER_SPECS + LIMIT_SPECS
SPECS_BY_NAME: dict[str, ParamSpec] = {s.name: s for s in ALL_SPECS}
_PREFIXES = tuple(sorted({s.name.split(".")[0] + "." for s in ALL_SPECS if "." in s.name}))

#: The package's parameter files, in the order they are read.
CONFIG_FILES = ("arm.yaml", "controller.yaml", "limits.yaml")


def defaults() -> dict[str, Any]:
    """``{name: default}`` of every spec (arm, controller, limits)."""
    return {s.name: s.default for s in ALL_SPECS}


# --------------------------------------------------------------------------- config files

def config_dir() -> Optional[Path]:
    """The package's ``config/`` directory, or None if it cannot be found.

    Looked for next to the package (a source checkout or an editable install), then in
    ``share/octo_ros/config`` of the ament index (a colcon install), of ``sys.prefix`` and of
    the user's base (a pip install).
    """
    def complete(d: Path) -> bool:
        return all((d / f).is_file() for f in CONFIG_FILES)

    package = Path(__file__).resolve().parents[1]          # octo_ros/
    candidates = [package.parent / "config", package / "config"]
    for c in candidates:
        if complete(c):
            return c
    installed = []
    # a colcon / ament install: <prefix>/share/octo_ros of the prefix whose ament index holds the package
    # (what ament_index_python's get_package_share_directory finds, without importing a ROS package here)
    for prefix in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep):
        if prefix and (Path(prefix) / "share" / "ament_index" / "resource_index" / "packages" / "octo_ros").is_file():
            installed.append(Path(prefix) / "share" / "octo_ros" / "config")
    import site

    for prefix in (sys.prefix, sys.base_prefix, getattr(site, "USER_BASE", None) or ""):
        if prefix:
            installed.append(Path(prefix) / "share" / "octo_ros" / "config")
    for c in installed:
        if complete(c):
            return c
    for c in candidates + installed:
        if c.is_dir() and any((c / f).is_file() for f in CONFIG_FILES):
            return c
    return None


def default_config_paths() -> list[Path]:
    """The package's arm.yaml, controller.yaml and limits.yaml that exist (possibly none)."""
    d = config_dir()
    if d is None:
        return []
    return [d / f for f in CONFIG_FILES if (d / f).is_file()]


def load_config(paths: Iterable[Union[str, os.PathLike]], node_name: str = DEFAULT_NODE_NAME,
                sources: Optional[dict] = None) -> dict[str, Any]:
    """The parameter values that ROS 2 parameter files give, over the spec defaults.

    :param paths: parameter files (``/**: ros__parameters: {controller: {...}}``...), read in order;
        a later file overrides an earlier one.
    :param node_name: node whose sections are read (``/**`` sections match every node).
    :param sources: if a dict, filled with ``{name: file}`` for every value a file gave.
    :return: ``{name: value}`` for every spec of :data:`ALL_SPECS` (defaults where no file gives
        one), values converted to the spec's type (an integer for a float parameter becomes a float).
    :raises ValueError: one line naming the file, the parameter, the value and the valid range,
        for a value out of range or of the wrong type, or a name under ``arm.``, ``controller.``
        or ``limits.`` that is not a parameter (a typo); parameters of other nodes are ignored.
    """
    values = defaults()
    for path in paths:
        given = load_params_file(path, node_name)
        for name, value in given.items():
            spec = SPECS_BY_NAME.get(name)
            if spec is None:
                if name.startswith(_PREFIXES):
                    group = name.split(".")[0] + "."
                    known = ", ".join(s.name[len(group):] for s in ALL_SPECS if s.name.startswith(group))
                    raise ValueError(f"{path}: unknown parameter {name}; valid {group[:-1]} parameters: {known}")
                continue
            reason = spec.check(value)
            if reason:
                rng = spec.range_text()
                valid = f"; valid: {rng}" if rng and "is not of type" in reason else ""
                raise ValueError(f"{path}: parameter {name} {reason}{valid}")
            values[name] = spec.coerce(value)
            if sources is not None:
                sources[name] = str(path)
    return values


def check_value(name: str, value: Any) -> Optional[str]:
    """None if ``value`` is valid for parameter ``name``, else the reason (one line)."""
    spec = SPECS_BY_NAME[name]
    reason = spec.check(value)
    if reason and spec.range_text() and "is not of type" in reason:
        reason += f"; valid: {spec.range_text()}"
    return reason


# --------------------------------------------------------------------------- builders

def _get(values: Mapping[str, Any], name: str) -> Any:
    if name in values:
        return SPECS_BY_NAME[name].coerce(values[name]) if name in SPECS_BY_NAME else values[name]
    return SPECS_BY_NAME[name].default


def arm_from(values: Mapping[str, Any]) -> ArmModel:
    """The :class:`~octo_ros.kinematics.ArmModel` of ``arm.*`` values (defaults for missing ones).

    ``arm.alpha`` = 0 (the default) follows the arm (:func:`~octo_ros.kinematics.default_alpha` of
    ``arm.segments``); the model's ``alpha`` is the resolved value, which :func:`resolved` writes back.

    :raises ValueError: ``arm.alpha`` neither 0 nor in [ALPHA_MIN, 1] (one line).
    """
    alpha = float(_get(values, "arm.alpha"))
    if alpha != ALPHA_FOLLOW and not ALPHA_MIN <= alpha <= 1.0:
        raise ValueError(f"arm.alpha = {alpha:g}: must be 0 (follow the arm) or in [{ALPHA_MIN:g}, 1] (Eq. 5)")
    return ArmModel.from_preset(
        preset=_get(values, "arm.preset"),
        segments=int(_get(values, "arm.segments")),
        alpha=alpha,
        base_radius=float(_get(values, "arm.base_radius")),
        length=float(_get(values, "arm.length")),
    )


def resolved(values: Mapping[str, Any], arm: Optional[ArmModel] = None) -> dict[str, Any]:
    """``values`` with ``arm.alpha`` set to the alpha the arm is built with (0, "follow the arm", resolved for
    ``arm.segments``), so that summaries, reports and the nodes of a run all see the value in use.

    :param values: ``{name: value}``.  :param arm: the arm of ``values`` if already built.
    :return: a new dict.
    """
    arm = arm_from(values) if arm is None else arm
    return {**values, "arm.alpha": float(arm.alpha)}


def leg_limits_from(values: Mapping[str, Any], arm: Optional[ArmModel] = None) -> LegLimits:
    """The :class:`~octo_ros.control.LegLimits` of ``limits.*`` values (defaults for missing ones).

    A length limit or margin of 0 is relative to each segment's home legs (:meth:`LegLimits.for_arm`, with the
    ``limits.*_ratio`` values), of ``arm`` (default: the arm of the ``arm.*`` values); a value > 0 is absolute and
    holds for every segment. With all three absolute the limits are plain scalars.

    :raises ValueError: the limits contradict each other (l_min >= l_max, margin too wide).
    """
    absolute = {n: float(_get(values, f"limits.{n}")) for n in ("l_min", "l_max", "margin")}
    given = {n: (v if v > 0 else None) for n, v in absolute.items()}
    if given["margin"] is None and absolute["margin"] == 0.0 and given["l_min"] and given["l_max"]:
        given["margin"] = float(_get(values, "limits.margin_ratio")) * (given["l_max"] - given["l_min"])
    if all(v is not None for v in given.values()):
        return LegLimits(given["l_min"], given["l_max"], float(_get(values, "limits.v_max")), given["margin"])
    return LegLimits.for_arm(
        arm if arm is not None else arm_from(values), l_min=given["l_min"], l_max=given["l_max"],
        v_max=float(_get(values, "limits.v_max")), margin=given["margin"],
        l_min_ratio=float(_get(values, "limits.l_min_ratio")), l_max_ratio=float(_get(values, "limits.l_max_ratio")),
        margin_ratio=float(_get(values, "limits.margin_ratio")))


def check_home_within_limits(arm, limits: LegLimits) -> None:
    """Raise ValueError (one line) when legs of the home pose lie outside [limits.l_min, limits.l_max].

    Actuators cannot start beyond their own limits: such a leg can only move back toward its range, and
    the controller scales to zero every step that would move it further out, so the arm may never move
    (the paper preset at N = 50, whose shortest home legs are 0.0792 m under the default l_min = 0.08 m,
    stays at home for ever).

    :param arm: :class:`~octo_ros.kinematics.ArmModel`.  :param limits: :class:`~octo_ros.control.LegLimits`.
    """
    legs = arm.home_legs()
    for name, bad, worst, fix in (
            ("limits.l_min", legs < limits.lo, float(legs.min()), "lower limits.l_min below {:.4g} m, or use "
                                                                     "fewer segments or another preset"),
            ("limits.l_max", legs > limits.hi, float(legs.max()), "raise limits.l_max above {:.4g} m, or use "
                                                                     "more segments or another preset")):
        if bad.any():
            segs = [int(arm.index[i]) for i in np.flatnonzero(bad.any(axis=1))]
            if len(segs) == 1:
                which = f"segment {segs[0]}"
            elif segs[-1] - segs[0] == len(segs) - 1:
                which = f"segments {segs[0]}..{segs[-1]} ({len(segs)})"
            else:
                which = f"segments {', '.join(map(str, segs[:5]))}{' ...' if len(segs) > 5 else ''} ({len(segs)})"
            worst = float(legs[bad].min() if name == "limits.l_min" else legs[bad].max())
            raise ValueError(
                f"{name} = {getattr(limits, name.split('.')[1]):g} m excludes the home pose: {which} of the "
                f"'{arm.preset}' arm (N = {arm.N}) start with legs of {worst:.4g} m, outside the leg limits "
                f"[{limits.l_min:g}, {limits.l_max:g}] m; {fix.format(worst)}")


def controller_config_from(values: Mapping[str, Any], limits: Optional[LegLimits] = None) -> ControllerConfig:
    """The :class:`~octo_ros.control.ControllerConfig` of ``controller.*`` values.

    :param values: ``{name: value}``; missing names take the spec defaults.
    :param limits: leg limits for the controller (None: unlimited).
    :raises ValueError: values that do not fit together (gain * dt >= 1).
    """
    return ControllerConfig(
        mode=_get(values, "controller.mode"),
        resolution=_get(values, "controller.resolution"),
        gain=float(_get(values, "controller.gain")),
        gamma=float(_get(values, "controller.gamma")),
        waypoints=int(_get(values, "controller.waypoints")),
        duration=float(_get(values, "controller.duration")),
        dt=float(_get(values, "dt")),
        start_tolerance=float(_get(values, "controller.start_tolerance")),
        regulate_timeout=float(_get(values, "controller.regulate_timeout")),
        approach_speed=float(_get(values, "controller.approach_speed")),
        limits=limits,
        nullspace_gain=float(_get(values, "controller.nullspace_gain")),
        fold_gain=float(_get(values, "controller.fold_gain")),
        second_order=bool(_get(values, "controller.second_order")),
        limit_mode=_get(values, "controller.limit_mode"),
        frozen_radii=bool(_get(values, "controller.frozen_radii")),
        epsilon=float(_get(values, "controller.epsilon")),
        lambda_max=float(_get(values, "controller.lambda_max")),
        error_limit=float(_get(values, "controller.error_limit")),
        error_bound=float(_get(values, "controller.error_bound")),
    )


def specs_for(prefixes: Sequence[str]) -> list[ParamSpec]:
    """The specs whose names start with one of ``prefixes`` (e.g. ``("arm.", "limits.")``)."""
    return [s for s in ALL_SPECS if s.name.startswith(tuple(prefixes))]
