"""``launch_arm``: the closed loop through the ROS 2 node graph (simulator, N segments, tip_vision, controller).

    python scripts/launch_arm.py                                   # 20 segments, ellipse, switching, in-process
    python scripts/launch_arm.py --trajectory reach --controller tracking
    python scripts/launch_arm.py --processes                       # one OS process per node over DDS
    python scripts/launch_arm.py --realtime --executor single --namespace /arm2
    python scripts/launch_arm.py --processes --network subnet      # discoverable from the other machines

Same options, outputs and exit statuses as ``scripts/simulate.py`` (summary table on stdout, progress on
stderr, summary.json, tip.csv, snapshots.png, tip_xyz.png, with ``--animate`` arm.gif; 0 converged, 1 not
converged, 2 bad input, 130 interrupted). With ``--animate --record DIR`` the animation marks the held and
lost segments the bag's /diagnostics name (as ``replay_plot.py DIR --animate`` does); without a bag only the
controller's ``holding`` status marks segments held. In lock-step (the default) the numbers equal the
ROS-free run's. Parameters of the nodes that are not run settings (tip_vision noise, simulator markers
period, ...) come from the ``--config`` files' sections matching each node (default: the package's
config/*.yaml).

The run states its network scope first (``network: discovery range LOCALHOST (this host only; from --network
host)``, also ``graph.network`` in summary.json): the environment's ROS_AUTOMATIC_DISCOVERY_RANGE when set, else
``--network host`` (LOCALHOST, the default) or ``--network subnet`` (SUBNET, Jazzy's own default).
"""

from __future__ import annotations

import re
import sys
from pathlib import Path
from typing import Optional, Sequence

from octo_ros.cli.common import UserError, build_parser, finish_run, progress_printer, run_main, settings_from_args
from octo_ros.policy.faults import parse_fault
from octo_ros.ros.names import DEFAULT_NAMESPACE, EXECUTORS
from octo_ros.spec.settings import config_dir

PROG = "launch_arm"
DESCRIPTION = ("Run the octopus arm's node graph (simulator, one node per segment, tip camera, controller; "
               "DESIGN.md section 3) on a reference trajectory, print the metrics of DESIGN.md section 4 and "
               "write the run's files, as scripts/simulate.py does without ROS.")
NODE_CONFIG_FILES = ("simulator.yaml", "segment.yaml", "tip_vision.yaml", "controller_node.yaml")
_NAMESPACE = re.compile(r"^/?[A-Za-z_][A-Za-z0-9_]*(/[A-Za-z_][A-Za-z0-9_]*)*$")


def _parser():
    p = build_parser(PROG, DESCRIPTION)
    p.add_argument("--processes", nargs="?", const="node", default=None, metavar="LAYOUT",
                   help="the nodes in OS processes over DDS, this process hosting the run collector (default: "
                        "every node in this process on one executor). LAYOUT node (the default): one process "
                        "per node (python -m octo_ros.nodes.X); split: two, every segment in one, the "
                        "simulator, camera and controller in the other (python -m octo_ros.launch.container), "
                        "the layout that keeps real time on 2 cores")
    p.add_argument("--realtime", action="store_true",
                   help="the simulator steps on a timer at 1/dt and holds segments whose command is stale "
                        "(default: lock-step, deterministic, equal to the ROS-free run)")
    p.add_argument("--executor", choices=EXECUTORS, default="events",
                   help="rclpy executor: events (rclpy.experimental.EventsExecutor, measured fastest) or single "
                        "(SingleThreadedExecutor)")
    p.add_argument("--namespace", default=DEFAULT_NAMESPACE, help="namespace of every node and topic")
    sup = p.add_argument_group("supervision and faults")
    sup.add_argument("--no-respawn", action="store_false", dest="respawn",
                     help="leave a node process that exits dead (default: respawn it, as ros2 launch's respawn; "
                          "the simulator's exit always ends the run)")
    sup.add_argument("--respawn-delay", type=float, default=0.1, metavar="S",
                     help="wall seconds between a node's exit and its new start (default 0.1: back before its "
                          "neighbours bridge it, bridge_timeout 0.5 s)")
    sup.add_argument("--respawn-max-retries", type=int, default=5, metavar="N",
                     help="respawns per node over the run, negative for no limit (default 5)")
    sup.add_argument("--fault", action="append", default=[], metavar="KIND:NODE@T[+D]",
                     help="inject a fault at simulated time T (repeatable): kill:segment_05@2.0, "
                          "restart:segment_05@3.5, freeze:segment_03@2.0+2.0 (SIGSTOP for D s), "
                          "silence:tip_vision@2.0+1.0 (the camera silent for D s); summary.json lists what each did")
    p.add_argument("--on-segment-loss", choices=("hold", "continue"), dest="on_segment_loss",
                   help="what the controller does while a segment is lost: hold the arm, or continue with the "
                        "segments still heard (the controller's on_segment_loss parameter; default hold)")
    p.add_argument("--nodes", default="all", metavar="LIST",
                   help="the nodes this launcher runs: all (default), or a comma-separated list of simulator, "
                        "controller, tip_vision, segments, segment_NN; the others are started elsewhere on the same "
                        "ROS domain (another launcher, another host). The launcher with the simulator records the "
                        "run; the others serve their nodes until it has ended (README: a run across machines)")
    # the keys of octo_ros.launch.options.NETWORKS (not imported here: octo_ros.launch imports rclpy)
    p.add_argument("--network", choices=("host", "subnet"), default="host",
                   help="discovery range of the run's nodes when the environment sets no "
                        "ROS_AUTOMATIC_DISCOVERY_RANGE: host (LOCALHOST: nothing outside this machine sees the arm; "
                        "default) or subnet (SUBNET: for nodes on other machines)")
    p.add_argument("--record", metavar="DIR",
                   help="record every topic of the run into a rosbag2 bag with MCAP storage at DIR (ros2 bag, "
                        "Foxglove, PlotJuggler); python scripts/replay_plot.py DIR rebuilds the outputs from it")
    return p


def _node_config_files(args, s):
    """Parameter files read for the nodes: --config as given, else the package's config/*.yaml."""
    if getattr(args, "config", None):
        return list(args.config)
    d = config_dir()
    files = list(s.info.get("config_files", []))
    if d is not None:
        files += [str(d / f) for f in NODE_CONFIG_FILES if (d / f).is_file()]
    return files


def _launch(argv: Optional[Sequence[str]]) -> int:
    args = _parser().parse_args(None if argv is None else list(argv))
    if not _NAMESPACE.match(args.namespace):
        raise UserError(f"argument --namespace: {args.namespace!r} is not a ROS namespace (letters, digits and "
                        "underscores, segments separated by '/', not starting with a digit)")
    s = settings_from_args(args)
    try:   # rclpy is imported only when a graph runs, so that a missing ROS install is one line, not a traceback
        from octo_ros.launch import GraphError, GraphOptions, run_graph
        from octo_ros.launch.options import LAYOUTS, check_process_layout, discovery_scope, parse_nodes
        from octo_ros.launch.worker import WorkerResult
    except ImportError as exc:   # rclpy / message packages missing
        raise UserError(f"the ROS 2 node graph needs rclpy and common_interfaces ({exc}); install with "
                        "pip install 'ros-jazzy-rclpy[fastrtps]' ros-jazzy-common-interfaces") from None
    namespace = args.namespace if args.namespace.startswith("/") else "/" + args.namespace
    if args.record:
        rec = Path(args.record)
        if rec.exists() and not (rec.is_dir() and not any(rec.iterdir())):
            raise UserError(f"argument --record: '{rec}' exists already; give a new directory for the bag")
    if not (args.respawn_delay >= 0 and args.respawn_delay < float("inf")):
        raise UserError(f"argument --respawn-delay: {args.respawn_delay!r} is not a number of seconds >= 0")
    extra = {"controller": {"on_segment_loss": args.on_segment_loss}} if args.on_segment_loss else {}
    try:
        faults = [parse_fault(text, s.arm.N) for text in args.fault]
    except ValueError as exc:
        raise UserError(f"argument --fault: {exc}") from None
    layout = args.processes or "node"
    if layout not in LAYOUTS:
        raise UserError(f"argument --processes: {layout!r} is not a process layout; valid: {', '.join(LAYOUTS)}")
    try:
        check_process_layout(layout, faults)
    except ValueError as exc:
        raise UserError(f"argument --fault: {exc}") from None
    try:
        hosted = None if args.nodes.strip() == "all" else parse_nodes(args.nodes, s.arm.N)
    except ValueError as exc:
        raise UserError(f"argument --nodes: {exc}") from None
    progress = None if s.quiet else progress_printer(sys.stderr)
    realtime = bool(args.realtime or s.values.get("realtime"))     # --realtime, or realtime: true in a --config
    options = GraphOptions(processes=args.processes is not None, layout=layout, realtime=realtime,
                           executor=args.executor, namespace=namespace,
                           progress=progress, config_files=_node_config_files(args, s), quiet=s.quiet,
                           record=args.record, respawn=args.respawn, respawn_delay=args.respawn_delay,
                           respawn_max_retries=args.respawn_max_retries, extra=extra, faults=faults,
                           nodes=hosted, network=args.network,
                           # real time across processes: the collector yields the cores to the nodes at their ticks
                           launcher_nice=10 if (realtime and args.processes is not None) else 0)
    if not s.quiet:
        print(f"network: {discovery_scope(args.network).text()}", flush=True)
    try:
        try:
            result = run_graph(s, options)
        except GraphError as exc:
            sys.stderr.write(f"{PROG}: error: {' '.join(str(exc).split())}\n")
            return 1
        except ValueError as exc:   # a node refused its parameters (e.g. from a --config file)
            raise UserError(str(exc)) from None
    finally:
        if progress is not None:
            progress.done()
    if isinstance(result, WorkerResult):
        names = result.nodes
        shown = ", ".join(names[:4]) + (f" ... ({len(names)} nodes)" if len(names) > 4 else "")
        sys.stderr.write(f"{PROG}: served {shown}: {result.reason}\n")
        return 0
    marks = None
    if args.animate and args.record and s.output is not None:
        from octo_ros.recording.replay import segment_marks  # the held and lost segments, as a replay reads them

        marks = segment_marks(args.record, s.arm.N, s.dt)
    return finish_run(s, result, PROG, animate=args.animate, marks=marks)


def main(argv: Optional[Sequence[str]] = None) -> int:
    """Entry point (console_scripts ``launch_arm = octo_ros.cli.launch_arm:main``): returns the exit status."""
    from octo_ros.launch import child

    child.prestart(sys.argv[1:] if argv is None else argv)      # a no-op when already started
    return run_main(lambda: _launch(argv), prog=PROG)


if __name__ == "__main__":
    raise SystemExit(main())
