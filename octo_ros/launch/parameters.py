"""Parameter composition: the values of every node of a run, and the parameter file the node processes read."""
from __future__ import annotations

from pathlib import Path

import yaml

from octo_ros.launch.options import GraphOptions
from octo_ros.ros.names import segment_name
from octo_ros.spec.params import load_params_file

__all__ = ["POSE_FILE", "PROGRESS_FILE", "REALTIME_CLOCK_PERIOD", "REALTIME_QOS_DEPTH", "REALTIME_REPORT_PERIOD",
           "node_parameters", "params_file"]

#: the controller's progress file in the run's log directory (a respawned controller resumes from it)
PROGRESS_FILE = "controller_progress.json"
#: a segment's last pose in the run's log directory (a respawned segment solves its first pose from it)
POSE_FILE = "{name}_pose.json"

#: Depth of every stream of a real-time graph (lock-step: the nodes' qos_depth, 100 by default).
REALTIME_QOS_DEPTH = 2
#: Real time: the simulator's /diagnostics period and its /clock period (at least dt), sim s.
REALTIME_REPORT_PERIOD = 0.1
REALTIME_CLOCK_PERIOD = 0.05


def node_parameters(settings, options: GraphOptions) -> dict:
    """Parameter values of every node: ``{node name: {param: value}}``.

    Sections of ``options.config_files`` matching the node's fully qualified name come first, then the run
    settings (arm, controller, limits, dt, trajectory, time limit: the command line wins), then
    ``options.extra``. For a camera that is late, slow or lossy the controller gets ``tip_max_age`` (the
    latency + 1/rate + 3 dt), for a noisy one ``controller.start_tolerance`` >= 4 noise_position (the tracking
    mode starts once the measured tip is that close to its start point). With ``options.log_dir`` the controller
    keeps its progress in :data:`PROGRESS_FILE` there (unless a config file names one).
    """
    ns = options.namespace.rstrip("/") or ""
    values = dict(settings.values)
    arm = {k: v for k, v in values.items() if k.startswith("arm.")}
    limits = {k: v for k, v in values.items() if k.startswith("limits.")}
    ctrl = {k: v for k, v in values.items() if k.startswith("controller.")}
    source = str(settings.info.get("trajectory_source", settings.trajectory.name))
    N = settings.arm.N
    own = {
        "simulator": {**arm, **limits, "dt": float(settings.dt), "realtime": bool(options.realtime),
                      "trajectory": source, "time_limit": float(settings.time_limit), "autostart": False,
                      "diagnostics_period": 0.0},
        "tip_vision": {},
        "controller": {**arm, **ctrl, **limits, "dt": float(settings.dt), "realtime": bool(options.realtime),
                       "trajectory": source,
                       "diagnostics_period": 0.0},
    }
    for i in range(1, N + 1):
        own[segment_name(i)] = {**arm, "index": i, "realtime": bool(options.realtime)}
    if options.realtime:
        # real time: a node that falls behind takes the newest states, never a backlog of old ones (keep-last
        # REALTIME_QOS_DEPTH on every stream; a later state supersedes an earlier one everywhere in the graph)
        for vals in own.values():
            vals["qos_depth"] = REALTIME_QOS_DEPTH
        # the real-time record needs no simulator report per state (only the controller's), and the nodes'
        # ROS clock need not tick at every state (the controller extrapolates its own /clock on the wall clock)
        own["simulator"].update(diagnostics_period=REALTIME_REPORT_PERIOD,
                                clock_period=max(float(settings.dt), REALTIME_CLOCK_PERIOD))
    out = {}
    for name, vals in own.items():
        merged = {}
        for path in options.config_files:
            merged.update(load_params_file(path, f"{ns}/{name}"))
        merged.update(vals)
        merged.update(options.extra.get(name, {}))
        if name.startswith("segment_"):
            merged.update(options.extra.get("segment", {}))
            merged["index"] = vals["index"]
        out[name] = merged
    cam, ctrl_p = out["tip_vision"], out["controller"]
    if options.log_dir and not str(ctrl_p.get("progress_file", "")).strip():
        # one progress file per run: a controller respawned or restarted resumes the task where it was
        ctrl_p["progress_file"] = str(Path(options.log_dir) / PROGRESS_FILE)
    for name, vals in out.items():
        if options.log_dir and name.startswith("segment_") and not str(vals.get("pose_file", "")).strip():
            # a segment started again solves its first pose from its last one (the side of the fold it was on)
            vals["pose_file"] = str(Path(options.log_dir) / POSE_FILE.format(name=name))
    late = float(cam.get("latency", 0.0)) + (1.0 / float(cam["rate"]) if float(cam.get("rate", 0.0)) > 0 else 0.0)
    if "tip_max_age" not in ctrl_p and (late > 0 or float(cam.get("dropout", 0.0)) > 0):
        # a camera that is late, slow or lossy: the controller must not wait for the tip of each state
        ctrl_p["tip_max_age"] = late + 3.0 * float(settings.dt)
    sigma = float(cam.get("noise_position", 0.0))
    if sigma > 0 and "controller.start_tolerance" in ctrl_p:
        # a noisy camera: the measured tip is never within 10 um of the start point; 4 sigma per axis bounds
        # the measured error with probability 0.999 (a 3-D Gaussian), so tracking starts once regulated
        ctrl_p["controller.start_tolerance"] = max(float(ctrl_p["controller.start_tolerance"]), 4.0 * sigma)
    return out


def params_file(params, options, directory):
    """One ROS 2 parameter file with a section per node (fully qualified names)."""
    doc = {}
    ns = options.namespace.rstrip("/")
    for name, vals in params.items():
        tree = {}
        for key, value in vals.items():
            level = tree
            parts = key.split(".")
            for part in parts[:-1]:
                level = level.setdefault(part, {})
            level[parts[-1]] = value
        doc[f"{ns}/{name}"] = {"ros__parameters": tree}
    path = Path(directory) / "graph_params.yaml"
    path.write_text(yaml.safe_dump(doc, sort_keys=False))
    return path
