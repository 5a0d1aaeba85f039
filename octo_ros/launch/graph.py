"""Orchestration of the node graph: in one process on one executor, or one OS process per node over DDS.

>>> from octo_ros.launch import GraphOptions, run_graph
>>> result = run_graph(settings, GraphOptions(executor="events"))      # an octo_ros.sim.RunResult

Either way the launcher's own process hosts a :class:`Collector` node that listens to the run like any
observer (the ground-truth tip pose, the distal chain, the controller's target and /diagnostics, the
simulator's /diagnostics) and rebuilds the run record of :func:`octo_ros.sim.run` step by step (times,
tips, targets, statuses, waypoints, snapshots, dwell, clamped and limited steps, volume drift, fold
crossings) with :class:`~octo_ros.ros.run_record.RunRebuilder`, the code a bag replay runs, so that
:func:`octo_ros.sim.summarize` gives the same summary. In lock-step mode the numbers
equal the ROS-free run's (to round-off of the quaternions on the wire, far below 1e-9 m).

Network scope: the nodes (this process's and the children) discover within the range of
:func:`~octo_ros.launch.options.discovery_scope`: the environment's ROS_AUTOMATIC_DISCOVERY_RANGE when set,
else LOCALHOST (``network="host"``, the default: a single-host run stays on the host) or SUBNET
(``network="subnet"``, a run across machines); it is in ``summary["graph"]["network"]``.

Start-up: the simulator is created with ``autostart: false``; the collector waits until every expected
publisher/subscriber pair of the graph is discovered, then starts it (a direct call in-process, the
``simulator/start`` std_srvs/Trigger service across processes).
"""
from __future__ import annotations

import os
import shutil
import tempfile
import time
from contextlib import contextmanager
from pathlib import Path
from typing import Optional

import numpy as np
import rclpy
from rclpy.executors import ExternalShutdownException
from rclpy.logging import LoggingSeverity
from rclpy.signals import SignalHandlerOptions

from octo_ros.launch.collector import make_collector
from octo_ros.launch.cpu import CpuMeter
from octo_ros.launch.inprocess import InProcessSupervisor, build_nodes
from octo_ros.launch.options import GraphOptions, check_process_layout, discovery_scope, process_units
from octo_ros.launch.parameters import node_parameters
from octo_ros.launch.processes import Supervisor, spawn, start_remote, stop_children
from octo_ros.launch.spin import spin_until
from octo_ros.launch.startup import wait_for_graph
from octo_ros.launch.transport import node_transport
from octo_ros.launch.worker import serve
from octo_ros.policy.faults import FaultSchedule, fault_summary
from octo_ros.policy.respawn import RespawnPolicy
from octo_ros.policy.startup import StartupWatch
from octo_ros.recording.recorder import add_recorder, run_info_dict
from octo_ros.ros.executor import StopFlag, make_executor, prime_log_callers, quiet_gc
from octo_ros.ros.sim_time import SharedSimTime

__all__ = ["run_graph"]


def _restart_never_heard(watch, collector, supervisor):
    """Kill the process of each segment its neighbours never heard while the graph has not recorded its first
    state for ``watch.stall_after`` s (:meth:`Collector.never_heard_at_start`); the supervisor respawns it.
    Returns ``watch``, or None once a state is recorded (the watch is over)."""
    if collector.finished or collector.record.last_ns >= 0:
        return None
    due = watch.due(time.monotonic(), collector.never_heard_at_start())
    unit_of = {n: u for u, members in supervisor.members.items() for n in members} if due else {}
    for name in due:
        unit = unit_of.get(name, name)
        collector.get_logger().warning(
            f"start-up: {name} never heard by its neighbours and no state recorded for {watch.stall_after:g} s; "
            f"killing its process {unit} for the supervisor to start it again "
            f"({watch.restarts[name]} of {watch.max_restarts})")
        supervisor.act("kill", unit)
        collector.rearm()
    return watch


def _new_node(node, sim_time, quiet):
    """A node built again in this process: fed by the process's /clock, quiet if the run is."""
    sim_time.adopt(node)
    if quiet:
        node.get_logger().set_level(LoggingSeverity.WARN)


@contextmanager
def _environment(values):
    """``os.environ`` with ``values`` set, restored afterwards (the launcher's own process is not changed)."""
    saved = {k: os.environ.get(k) for k in values}
    os.environ.update(values)
    try:
        yield
    finally:
        for k, v in saved.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v


def run_graph(settings, options: Optional[GraphOptions] = None):
    """Run the closed loop through the node graph.

    :param settings: :class:`octo_ros.cli.common.RunSettings` (arm, trajectory, controller_config, limits,
        dt, time_limit, info, values).
    :param options: :class:`GraphOptions`.
    :return: an :class:`octo_ros.sim.RunResult` (summary of DESIGN.md section 4 plus ``graph`` details), or
        a :class:`~octo_ros.launch.worker.WorkerResult` when ``options.nodes`` leaves the simulator (and the
        record) to another launcher.
    :raises GraphError: the graph did not come up or a node process died.
    :raises KeyboardInterrupt: on Ctrl-C, after every node was destroyed and every child ended.
    """
    options = options or GraphOptions()
    if options.processes:
        check_process_layout(options.layout, options.faults)     # before anything is made
    if not options.namespace.startswith("/"):
        options.namespace = "/" + options.namespace
    made_log_dir = None
    if options.log_dir is None:     # one place for every node's log and the controller's progress, respawns included
        options.log_dir = made_log_dir = tempfile.mkdtemp(prefix="octo_graph_")
    params = node_parameters(settings, options)
    for name in options.nodes or params:         # a new run starts afresh in a reused log directory
        for key in ("progress_file", "pose_file"):
            kept = params.get(name, {}).get(key)
            if kept:
                Path(kept).unlink(missing_ok=True)
    scope = discovery_scope(options.network)     # raises ValueError on an unknown network
    context = rclpy.Context()
    stop = StopFlag().__enter__()
    # quiet: every logger of this process (nodes, collector, recorder) from its first line on, as
    # `--ros-args --log-level warn` does for a node run alone; the children get the same argument
    args = ["launch_arm"] + (["--ros-args", "--log-level", "warn"] if options.quiet else [])
    with _environment(scope.env):       # rcl reads the discovery range when the context is initialised
        rclpy.init(args=args, context=context, signal_handler_options=SignalHandlerOptions.NO)
    nodes, procs, executor, supervisor = [], [], None, None
    interrupted = False
    bag = None
    graph_info = {"mode": "processes" if options.processes else "in-process",
                  "timing": "realtime" if options.realtime else "lockstep",
                  "executor": options.executor, "namespace": options.namespace, "nodes": len(params),
                  "network": scope.as_dict()}
    if options.processes:
        graph_info["network"]["node_transport"] = node_transport(scope.range)[1]
        graph_info["log_dir"] = str(options.log_dir)       # every node process's log, respawns appended
        graph_info["layout"] = options.layout
        units = process_units(params, options.layout)     # [(process, its nodes)]
        graph_info["node_processes"] = len(units)
    hosted = [n for n in params if options.nodes is None or n in options.nodes]
    graph_info["hosted"] = "all" if len(hosted) == len(params) else hosted
    try:
        executor = make_executor(options.executor, context)
        if "simulator" not in hosted:
            return serve(params, hosted, options, context, executor, stop)
        collector = make_collector(settings, options, context)
        nodes.append(collector)
        executor.add_node(collector)
        if options.processes:
            procs = spawn(params, options, names=hosted)
            sim = None
            if options.launcher_nice > 0 and hasattr(os, "nice"):
                # the nodes' processes (forked from the fork server, respawns too) keep their priority; this one
                # only records: measured at N = 20, dt = 10 ms, --processes split, 3-5 % late ticks instead of
                # 13-30 % (README, "Real time")
                graph_info["launcher_nice"] = os.nice(int(options.launcher_nice))
        else:
            made = build_nodes(params, options, context, names=hosted)
            sim = made[0]
            sim_time = SharedSimTime(collector)      # one /clock subscription for the process, not one per node
            for n in made:
                sim_time.adopt(n)
                nodes.append(n)
                executor.add_node(n)
                if options.quiet:   # logging is configured once per process: a process that had a context
                    n.get_logger().set_level(LoggingSeverity.WARN)   # before (a test) ignores --log-level
        if options.processes:
            restarted = wait_for_graph(executor, collector, procs, params, options, stop)
            if restarted:
                graph_info["startup_restarts"] = restarted
        else:
            spin_until(executor, collector, lambda: not collector.missing_endpoints(), options.discovery_timeout,
                       "the node graph", stop)
        if options.record:
            bag = add_recorder(executor, options.record, namespace=options.namespace, context=context,
                               run_info=run_info_dict(settings, graph=graph_info))
            bag.wait_until_ready(timeout=options.discovery_timeout)
        quiet_gc()                  # the graph is up: what was built until now is never collected again
        prime_log_callers()
        if sim is not None:
            sim.start()
            supervisor = InProcessSupervisor({n.get_name(): n for n in made}, executor, params, options, context,
                                             RespawnPolicy(options.respawn, options.respawn_delay,
                                                           options.respawn_max_retries),
                                             collector.report_launcher)
            supervisor.on_new_node = lambda n: _new_node(n, sim_time, options.quiet)
        else:
            start_remote(executor, collector, options, stop)
            # from the first step on, a node process that exits is supervised (respawned, left dead, or the
            # end of the run), no longer a failure of the start-up
            # the process that runs the simulator ends the run when it exits (a container with it too)
            critical = [u for u, m in units if "simulator" in m]
            supervisor = Supervisor(procs, params, options,
                                    RespawnPolicy(options.respawn, options.respawn_delay, options.respawn_max_retries,
                                                  critical=critical),
                                    collector.report_launcher)
        collector.armed()
        # a graph that never takes its first step because a segment's links to its neighbours never came up
        # (the collector saw them discovered): its process is killed and the supervisor starts it again
        first_step = (StartupWatch(float(options.startup_stall), int(options.startup_restarts))
                      if options.processes and options.respawn else None)
        cpu = CpuMeter()
        cpu.start([(n, p.pid) for n, p, _ in procs])
        schedule = FaultSchedule(options.faults)
        wall0 = time.monotonic()
        while not collector.future.done():
            if stop.flag or not context.ok():
                raise KeyboardInterrupt
            # many callbacks per call: spin_once returns after every callback, and this loop's own checks
            # (the context, the future, the children) then cost ~5 % of a lock-step cycle
            soon = schedule.next_time is not None and schedule.next_time - collector.sim_time < 0.1
            try:
                if sim is not None and (schedule.pending or supervisor.policy.pending):
                    # in one process the executor is never idle, so its spin timeouts do not come: one callback at
                    # a time while a fault or a respawn is to come, which also puts a fault at its very step
                    executor.spin_once(timeout_sec=0.005)
                else:
                    executor.spin_until_future_complete(collector.future, timeout_sec=0.02 if soon else 0.1)
            except Exception as exc:  # noqa: BLE001 - a node that raised is the supervisor's (in one process)
                name = supervisor.node_of(exc) if isinstance(supervisor, InProcessSupervisor) else None
                if name is None:
                    raise
                end = supervisor.raised(name, exc)
                if end:
                    collector.fail(end)
                continue
            if supervisor is not None:
                for action in schedule.due(collector.sim_time):
                    line = supervisor.act(action.what, action.node)
                    collector.report_launcher("WARN", f"fault {action.fault.text()} at t = {collector.sim_time:g} s: "
                                              f"{line}", {"node": action.node, "action": f"fault {action.what}"})
                    schedule.done(action, collector.sim_time, time.monotonic())
                if first_step is not None:
                    first_step = _restart_never_heard(first_step, collector, supervisor)
                end = supervisor.poll()
                procs = supervisor.entries()
                if end:
                    collector.fail(end)
        if bag is not None:
            bag.drain(executor)
        res = collector.result
        # what a step cost each process once the graph ran (start-up left out): the launcher is the whole graph
        # in one process, the collector alone with --processes
        graph_info["cpu_ms_per_step"] = cpu.stop(int(res.summary.get("steps") or 0),
                                                 [(n, p.pid) for n, p, _ in procs])
        graph_info["unrecorded_states"] = int(collector.record.unrecorded)
        res.summary["graph"] = graph_info      # real time: the figures are in res.summary["realtime"]
        if schedule.faults:
            log = collector.record.log
            err = [float(np.linalg.norm(a - b)) for a, b in zip(log.tip, log.target)]
            res.summary["faults"] = fault_summary(schedule.applied, collector.statuses, log.t, err, t0_wall=wall0)
        if supervisor is not None and supervisor.events:     # the launcher's record (not in a bag's replay)
            res.summary["supervision"] = {"respawn": bool(options.respawn), "respawn_delay_s": options.respawn_delay,
                                          "respawn_max_retries": options.respawn_max_retries,
                                          "exits": supervisor.events}
        return res
    except (KeyboardInterrupt, ExternalShutdownException):
        interrupted = True
        raise KeyboardInterrupt from None
    finally:
        if bag is not None:
            bag.close()  # a complete bag (index, metadata.yaml) on Ctrl-C too
            nodes.append(bag)
        if executor is not None:
            try:
                executor.shutdown()
            except Exception:  # noqa: BLE001 - teardown must go on
                pass
        for n in nodes:
            try:
                n.destroy_node()
            except Exception:  # noqa: BLE001
                pass
        rclpy.try_shutdown(context=context)
        stop_children(procs, quick=interrupted)
        stop.__exit__(None, None, None)
        if made_log_dir is not None and not options.processes:      # in one process it held the progress only
            shutil.rmtree(made_log_dir, ignore_errors=True)
            options.log_dir = None
