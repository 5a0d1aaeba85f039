"""Spinning nodes: the executors, ``use_sim_time``, SIGINT as a flag, and the ``main`` of a node run alone."""
from __future__ import annotations

import argparse
import gc
import inspect
import signal
import sys
import threading

import rclpy
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.experimental import EventsExecutor
from rclpy.parameter import Parameter
from rclpy.signals import SignalHandlerOptions
from rclpy.utilities import remove_ros_args

from octo_ros.ros.names import EXECUTORS
from octo_ros.ros.sim_time import SharedSimTime

__all__ = ["EXECUTORS", "make_executor", "default_use_sim_time", "quiet_gc", "prime_log_callers", "StopFlag",
           "node_main"]



def make_executor(kind: str = "events", context=None):
    """An rclpy executor: ``events`` (rclpy.experimental.EventsExecutor) or ``single``
    (SingleThreadedExecutor)."""
    if kind == "events":
        # EventsExecutor() calls faulthandler.enable(), which needs sys.stderr to have a file descriptor;
        # under a captured stderr (pytest's capsys, a notebook) lend it the process's real one
        try:
            sys.stderr.fileno()
        except (AttributeError, ValueError, OSError):
            saved, sys.stderr = sys.stderr, sys.__stderr__
            try:
                return EventsExecutor(context=context)
            finally:
                sys.stderr = saved
        return EventsExecutor(context=context)
    if kind == "single":
        return SingleThreadedExecutor(context=context)
    raise ValueError(f"unknown executor {kind!r}; valid: {', '.join(EXECUTORS)}")


def quiet_gc() -> None:
    """Keep the garbage collector's pauses out of the control loop: collect once, then freeze every object
    alive (the nodes, their messages' types, numpy, rclpy) so that no later collection walks them.

    CPython's full (generation 2) collection walks every tracked object: with 23 nodes in one process that
    took ~0.1 s, a real-time run saw the controller silent for 6 ticks of 20 ms at such a pause and the tip
    error jump from 0.3 mm to 96 mm. Objects made per cycle die by reference counting or in the cheap young
    collections. Call it once a process has built its nodes.
    """
    gc.collect()
    gc.freeze()


def prime_log_callers() -> None:
    """Pay once, before the loop runs, what rclpy's logger pays at its first call in a process.

    rclpy's logger names its caller through ``inspect.getframeinfo``, whose first call maps every module loaded
    to its file (``inspect.getmodule``), ~1400 modules in a graph process (``scripts/bench.py``'s start-up section
    times that first call as it comes and primed). The first warning of a real-time run (a condition that starts)
    stalled the simulator's process for ticks, and the late commands that followed set off more. Call it once a
    process has built its nodes, with :func:`quiet_gc`.
    """
    inspect.getframeinfo(sys._getframe())


def default_use_sim_time(node) -> None:
    """Switch ``use_sim_time`` on unless it was given at start-up (``-p use_sim_time:=false``).

    rclpy keeps the start-up overrides in ``node._parameter_overrides`` (no public accessor, as in
    :mod:`octo_ros.ros.params`).
    """
    if "use_sim_time" not in getattr(node, "_parameter_overrides", {}):
        node.set_parameters([Parameter("use_sim_time", Parameter.Type.BOOL, True)])


class StopFlag:
    """SIGINT / SIGTERM as a flag instead of an exception.

    A KeyboardInterrupt raised inside a callback is caught and logged as FATAL with a stack by the
    EventsExecutor; with this handler installed the spin loops check ``flag`` between callbacks and end
    cleanly. A second signal raises KeyboardInterrupt at once. Use as a context manager (the previous
    handlers come back on exit); outside the main thread it installs nothing.
    """

    def __init__(self):
        self.flag = False
        self.signum = None
        self._old = {}

    def _handler(self, signum, frame):
        if self.flag:
            raise KeyboardInterrupt
        self.flag, self.signum = True, signum

    def __enter__(self):
        if threading.current_thread() is threading.main_thread():
            for sig in (signal.SIGINT, signal.SIGTERM):
                self._old[sig] = signal.signal(sig, self._handler)
        return self

    def __exit__(self, *exc):
        for sig, old in self._old.items():
            signal.signal(sig, old if old is not None else signal.SIG_DFL)
        self._old.clear()
        return False


def node_main(factory, args=None, prog="node", description=""):
    """Run one node alone: ``python -m octo_ros.nodes.X [--executor events|single] --ros-args ...``.

    :param factory: callable(context) -> Node, or a list of nodes spun on the one executor (a container,
        :mod:`octo_ros.launch.container`); raises ValueError, one line, for bad parameters.
    :param args: the command line (default ``sys.argv``).
    :return: exit code: 0 after Ctrl-C / shutdown, 2 for bad parameters.

    Ctrl-C (KeyboardInterrupt) and an external shutdown (ExternalShutdownException) end the spin without a
    traceback; the node is destroyed and the context shut down.
    """
    args = list(sys.argv if args is None else args)
    parser = argparse.ArgumentParser(prog=prog, description=description)
    parser.add_argument("--executor", choices=EXECUTORS, default="events", help="rclpy executor (default events)")
    opts = parser.parse_args(remove_ros_args(args)[1:])
    context = rclpy.Context()
    nodes = []
    executor = None
    with StopFlag() as stop:
        try:
            rclpy.init(args=args, context=context, signal_handler_options=SignalHandlerOptions.NO)
            try:
                made = factory(context)
                nodes = list(made) if isinstance(made, (list, tuple)) else [made]
            except ValueError as exc:
                sys.stderr.write(f"{prog}: error: {' '.join(str(exc).split())}\n")
                return 2
            executor = make_executor(opts.executor, context)
            if len(nodes) > 1:          # a container: one /clock subscription for its nodes, not one each
                sim_time = SharedSimTime(nodes[0])
                for node in nodes:
                    sim_time.adopt(node)
            for node in nodes:
                executor.add_node(node)
            quiet_gc()
            prime_log_callers()
            # EventsExecutor.spin() of rclpy 7.1.6 busy-loops without running callbacks and ignores
            # signals (measured); spin_once in a loop works with both executors
            while context.ok() and not stop.flag:
                executor.spin_once(timeout_sec=0.1)
        except (KeyboardInterrupt, ExternalShutdownException):
            pass
        finally:
            if executor is not None:
                try:
                    executor.shutdown()
                except Exception:  # noqa: BLE001 - teardown after Ctrl-C must not raise
                    pass
            for node in nodes:
                node.destroy_node()
            rclpy.try_shutdown(context=context)
    return 0
