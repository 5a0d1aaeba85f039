"""How a run of the node graph is asked for (:class:`GraphOptions`), how far its discovery reaches
(:func:`discovery_scope`) and how it fails (:class:`GraphError`)."""
from __future__ import annotations

import os
from dataclasses import dataclass, field
from typing import Callable, Mapping, NamedTuple, Optional

from octo_ros.ros.names import DEFAULT_NAMESPACE

__all__ = ["DiscoveryScope", "GraphError", "GraphOptions", "LAYOUTS", "NETWORKS", "check_process_layout",
           "discovery_scope", "parse_nodes", "process_units"]

#: ``--network``: ``host`` (discovery on this machine only, ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST) or
#: ``subnet`` (ROS_AUTOMATIC_DISCOVERY_RANGE=SUBNET: Jazzy's default, for a graph split across machines).
NETWORKS = {"host": "LOCALHOST", "subnet": "SUBNET"}
_RANGE = "ROS_AUTOMATIC_DISCOVERY_RANGE"

#: ``--processes LAYOUT``: ``node`` (one OS process per node) or ``split`` (two: every segment node in one,
#: the simulator, the camera and the controller in the other; each process spins its nodes on one executor).
LAYOUTS = ("node", "split")
#: the process of the ``split`` layout that runs the simulator, tip_vision and the controller
SPLIT_ARM = "simulator+tip_vision+controller"


class DiscoveryScope(NamedTuple):
    """How far the run's nodes discover (DDS participants they can see and be seen by)."""

    range: str      #: ROS_AUTOMATIC_DISCOVERY_RANGE of the nodes: LOCALHOST, SUBNET, OFF or SYSTEM_DEFAULT
    source: str     #: where it comes from: ``environment`` or ``--network host|subnet``
    peers: str      #: ROS_STATIC_PEERS from the environment ("" if none)
    env: dict       #: variables the launcher sets for its nodes (empty when the environment decides)

    def text(self) -> str:
        """One line for the run's header."""
        where = {"LOCALHOST": "this host only", "SUBNET": "the local subnet", "OFF": "no automatic discovery",
                 "SYSTEM_DEFAULT": "the middleware's default"}.get(self.range, "as the middleware reads it")
        peers = f"; static peers {self.peers}" if self.peers else ""
        return f"discovery range {self.range} ({where}; from {self.source}){peers}"

    def as_dict(self) -> dict:
        """The figures for summary.json."""
        return {"discovery_range": self.range, "from": self.source, "static_peers": self.peers}


def discovery_scope(network: str = "host", environ: Optional[Mapping[str, str]] = None) -> DiscoveryScope:
    """The discovery range of a run: the environment's ROS_AUTOMATIC_DISCOVERY_RANGE when set (it wins; so does
    the deprecated ROS_LOCALHOST_ONLY=1 when the range is not set), else the one ``network`` asks for:
    ``host`` -> LOCALHOST (a single-host run stays on the host), ``subnet`` -> SUBNET.

    :param network: a key of :data:`NETWORKS`.  :param environ: the environment (default ``os.environ``).
    :raises ValueError: an unknown ``network``.
    """
    if network not in NETWORKS:
        raise ValueError(f"network {network!r} is not one of {', '.join(NETWORKS)}")
    env = os.environ if environ is None else environ
    peers = env.get("ROS_STATIC_PEERS", "").strip()
    given = env.get(_RANGE, "").strip()
    if given:
        return DiscoveryScope(given.upper(), f"the environment ({_RANGE})", peers, {})
    if env.get("ROS_LOCALHOST_ONLY", "").strip() == "1":
        return DiscoveryScope("LOCALHOST", "the environment (ROS_LOCALHOST_ONLY=1, deprecated)", peers, {})
    value = NETWORKS[network]
    return DiscoveryScope(value, f"--network {network}", peers, {_RANGE: value})


class GraphError(RuntimeError):
    """The graph could not be brought up or died (a child process exited, discovery timed out)."""


@dataclass
class GraphOptions:
    """How to run the graph.

    :ivar processes: one OS process per node (``python -m octo_ros.nodes.X``) instead of one executor.
    :ivar realtime: the simulator steps on a timer at 1/dt instead of lock-step.
    :ivar executor: ``events`` (rclpy.experimental.EventsExecutor) or ``single`` (SingleThreadedExecutor).
    :ivar namespace: namespace of every node.
    :ivar progress: callable(sim_t, text) (see octo_ros.cli.common.progress_printer) or None.
    :ivar discovery_timeout: wall seconds allowed for the graph to come up.
    :ivar stall_timeout: wall seconds without a recorded state before the run is declared stalled.
    :ivar extra: per-node parameter overrides ``{"tip_vision": {"noise_position": 0.001}, ...}``.
    :ivar config_files: ROS 2 parameter files read for every node (sections matched by node name).
    :ivar log_dir: where child processes write their output (default: a temporary directory).
    :ivar quiet: in-process nodes log warnings and errors only.
    :ivar record: directory of a rosbag2 (MCAP) bag recording every topic of the run (None: no bag).
    :ivar respawn: processes: a node process that exits is started again (ros2 launch's ``respawn``); the
        simulator's exit ends the run whatever this says (:class:`~octo_ros.policy.RespawnPolicy`).
    :ivar respawn_delay: wall seconds between the exit and the new start (``respawn_delay``).
    :ivar respawn_max_retries: respawns per node over the run (< 0: no limit).
    :ivar faults: :class:`~octo_ros.policy.faults.Fault` list injected at their simulated times (processes).
    :ivar nodes: the nodes this launcher runs (None: every node); the others are started elsewhere on the same
        ROS domain (another launcher, ``ros2 run``, another host). The launcher that runs the simulator hosts
        the collector and records the run; one without it serves its nodes until the run has ended.
    :ivar fork: processes: fork the node processes from a server that imported the modules once (fast
        start-up, :mod:`octo_ros.launch.child`); False: each is a new ``python -m octo_ros.nodes.X``.
    :ivar network: discovery range when the environment sets none (:func:`discovery_scope`): ``host`` or
        ``subnet``.
    :ivar layout: processes: how the nodes are put in processes (:data:`LAYOUTS`, :func:`process_units`).
    :ivar startup_stall: processes: wall seconds without progress in the graph's discovery after which the
        nodes whose links are still missing are started again (:class:`~octo_ros.policy.startup.StartupWatch`).
    :ivar startup_restarts: processes: times a node is started again so during the start-up (0: never).
    :ivar launcher_nice: processes: once the node processes run, this process (the collector) lowers its own
        priority by this much (``os.nice``; 0: unchanged), so that on a machine with fewer cores than busy
        processes the scheduler gives the nodes the cores at their ticks and the collector, which only records,
        the rest. ``launch_arm.py --realtime --processes`` sets 10. The niceness stays with the process (an
        unprivileged one cannot take it back): leave it 0 when calling :func:`run_graph` from a process that goes
        on working.
    """

    processes: bool = False
    realtime: bool = False
    executor: str = "events"
    namespace: str = DEFAULT_NAMESPACE
    progress: Optional[Callable[[float, str], None]] = None
    discovery_timeout: float = 60.0
    stall_timeout: float = 30.0
    extra: dict = field(default_factory=dict)
    config_files: list = field(default_factory=list)
    log_dir: Optional[str] = None
    quiet: bool = False
    record: Optional[str] = None
    network: str = "host"
    respawn: bool = True
    respawn_delay: float = 0.1
    respawn_max_retries: int = 5
    fork: bool = True
    nodes: Optional[list] = None
    faults: list = field(default_factory=list)
    layout: str = "node"
    launcher_nice: int = 0
    startup_stall: float = 15.0
    startup_restarts: int = 2


def parse_nodes(text: str, segments: int) -> list:
    """The node names of a ``--nodes`` list: ``all``, or comma-separated ``simulator``, ``controller``,
    ``tip_vision``, ``segments`` (every segment) and ``segment_NN``.

    :raises ValueError: one line naming the item that is not a node of this arm.
    """
    every = ["simulator"] + [f"segment_{i:02d}" for i in range(1, segments + 1)] + ["tip_vision", "controller"]
    chosen = set()
    for item in [x.strip() for x in str(text).split(",") if x.strip()]:
        if item == "all":
            chosen.update(every)
        elif item == "segments":
            chosen.update(n for n in every if n.startswith("segment_"))
        elif item in every:
            chosen.add(item)
        else:
            raise ValueError(f"{item!r} is not a node of this arm; valid: all, simulator, controller, tip_vision, "
                             f"segments, segment_01..segment_{segments:02d}")
    if not chosen:
        raise ValueError(f"{text!r} names no node")
    return [n for n in every if n in chosen]


def process_units(names, layout: str = "node") -> list:
    """The node processes of a run: [(process name, [node names])], in the order of ``names``.

    - ``node``: one process per node, named after it.
    - ``split``: the segment nodes in one process named ``segments``, the others (simulator, tip_vision,
      controller) in one named :data:`SPLIT_ARM`. On a 2-core machine the segments' proprioception then runs
      beside the simulator and the controller instead of after them, with 2 processes' DDS traffic instead of
      23's; only the joint states, the top chain and the commands cross between them (README, "Real time").

    :raises ValueError: an unknown layout.
    """
    names = list(names)
    if layout == "node":
        return [(n, [n]) for n in names]
    if layout != "split":
        raise ValueError(f"process layout {layout!r} is not one of {', '.join(LAYOUTS)}")
    segments = [n for n in names if n.startswith("segment_")]
    others = [n for n in names if not n.startswith("segment_")]
    units = []
    if others:
        units.append((SPLIT_ARM if sorted(others) == sorted(SPLIT_ARM.split("+")) else "+".join(others), others))
    if segments:
        units.append(("segments", segments))
    return units


def check_process_layout(layout: str, faults=()) -> None:
    """A process layout a run can use with its ``faults``.

    :raises ValueError: an unknown layout (:func:`process_units`), or a fault on a node that shares its process
        with others (a fault acts on one node: in one process, or with one process per node).
    """
    process_units([], layout)
    if faults and layout != "node":
        raise ValueError(f"with --processes {layout}, {faults[0].node} shares its process with other nodes; a fault "
                         "acts on one node in one process or with --processes (one per node)")
