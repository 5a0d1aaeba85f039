"""Waiting for a graph of node processes to come up, starting again the processes whose links never come.

The launcher (:func:`~octo_ros.launch.graph.run_graph` with ``processes``) and the tests' process graphs call
:func:`wait_for_graph` between spawning the node processes and starting the simulator. What to start again, and
when, is :class:`~octo_ros.policy.startup.StartupWatch`'s decision; this module is the wiring: the collector's
view of what is missing, the processes, the log line.
"""
from __future__ import annotations

import time

from octo_ros.launch.options import GraphError, process_units
from octo_ros.launch.processes import dead, spawn, stop_children
from octo_ros.launch.spin import not_ready
from octo_ros.policy.startup import StartupWatch

__all__ = ["wait_for_graph"]


def wait_for_graph(executor, collector, procs, params, options, stop, timeout=None, watch=None):
    """Spin ``executor`` until every expected link of the graph is up (``collector.missing_endpoints()`` empty).

    A node whose links made no progress for ``options.startup_stall`` wall s has its process stopped and
    started again (a container: all its nodes), at most ``options.startup_restarts`` times per node, each said
    in one WARN line of the collector's logger.

    :param procs: [(process name, Popen-like, log path)] as :func:`~octo_ros.launch.processes.spawn` gives; a
        restarted process's entry is replaced in place.
    :param params: the run's node parameters (:func:`~octo_ros.launch.parameters.node_parameters`).
    :param options: :class:`~octo_ros.launch.options.GraphOptions` (``discovery_timeout``, ``startup_stall``,
        ``startup_restarts``, ``layout``).
    :param stop: :class:`~octo_ros.ros.executor.StopFlag` (Ctrl-C).
    :param timeout: wall s before giving up (default ``options.discovery_timeout``).
    :param watch: a :class:`~octo_ros.policy.startup.StartupWatch` (default: from ``options``).
    :return: {node name: times started again} (empty when the graph came up at once).
    :raises GraphError: a node process exited, or the graph is not up within ``timeout`` (the message names
        what is missing and which nodes were seen on those topics).
    :raises KeyboardInterrupt: ``stop.flag`` was set.
    """
    timeout = float(options.discovery_timeout if timeout is None else timeout)
    if watch is None:
        watch = StartupWatch(float(options.startup_stall), int(options.startup_restarts))
    running = {name for name, _, _ in procs}
    units = {unit: members for unit, members in process_units(params, options.layout) if unit in running}
    unit_of = {node: unit for unit, members in units.items() for node in members}
    log = collector.get_logger()
    t_end = time.monotonic() + timeout
    while collector.missing_endpoints():
        if stop.flag:
            raise KeyboardInterrupt
        gone = dead(procs)
        if gone:
            raise GraphError(f"node process {gone} exited")
        now = time.monotonic()
        if now > t_end:
            raise not_ready(collector, "the node graph", timeout)
        due = watch.due(now, collector.missing_nodes())
        for unit in dict.fromkeys(unit_of[n] for n in due if n in unit_of):
            at = next(k for k, (name, _, _) in enumerate(procs) if name == unit)
            members = units[unit]
            counts = ", ".join(f"{n} {watch.restarts.get(n, 0)} of {watch.max_restarts}" for n in members if n in due)
            missing = collector.missing_endpoints(detail=True)
            log.warning(f"start-up: the links of {', '.join(n for n in members if n in due)} not discovered after "
                        f"{watch.stall_after:g} s without progress ({'; '.join(missing[:3])}"
                        f"{' ...' if len(missing) > 3 else ''}); starting process {unit} again ({counts})")
            stop_children([procs[at]], quick=True)
            procs[at] = spawn(params, options, names=members)[0]
        executor.spin_once(timeout_sec=0.05)
    if watch.restarts:
        log.info(f"start-up: the graph is up after starting again "
                 f"{', '.join(f'{n} ({k}x)' for n, k in sorted(watch.restarts.items()))}")
    return dict(watch.restarts)
