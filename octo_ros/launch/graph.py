"""Orchestration of the node graph: in one process on one executor, or one OS process per node over DDS.

>>> from octo_ros.launch.graph import GraphOptions, run_graph
>>> result = run_graph(settings, GraphOptions(executor="events"))      # an octo_ros.sim.RunResult

Either way the launcher's own process hosts a :class:`Collector` node that listens to the run like any
observer (the ground-truth tip pose, the distal chain, the controller's target and /diagnostics, the
simulator's /diagnostics) and rebuilds the run record of :func:`octo_ros.sim.run` step by step (times,
tips, targets, statuses, waypoints, snapshots, dwell, clamped and limited steps, volume drift, fold
crossings) with :class:`~octo_ros.ros.run_record.RunRebuilder`, the code a bag replay runs, so that
:func:`octo_ros.sim.summarize` gives the same summary. In lock-step mode the numbers
equal the ROS-free run's (to round-off of the quaternions on the wire, far below 1e-9 m).

Start-up: the simulator is created with ``autostart: false``; the collector waits until every expected
publisher/subscriber pair of the graph is discovered, then starts it (a direct call in-process, the
``simulator/start`` std_srvs/Trigger service across processes).
"""
from __future__ import annotations

import os
import signal
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Optional

from octo_ros.ros.executor import StopFlag, make_executor
from octo_ros.ros.names import (
    CONTROLLER_PATH,
    CONTROLLER_TARGET,
    DEFAULT_NAMESPACE,
    DIAGNOSTICS,
    SIMULATOR_TIP,
    VISION_TIP,
    segment_name,
    segment_topic,
    step_seconds,
)
from octo_ros.ros.qos import record_qos, state_qos

__all__ = ["GraphOptions", "GraphError", "build_nodes", "make_collector", "node_parameters", "run_graph", "benchmark"]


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


# --------------------------------------------------------------------------- parameters

def node_parameters(settings, options: GraphOptions) -> dict:
    """Parameter values of every node: ``{node name: {param: value}}``.

    Sections of ``options.config_files`` matching the node's fully qualified name come first, then the run
    settings (arm, controller, limits, dt, trajectory, time limit: the command line wins), then
    ``options.extra``. For a camera that is late, slow or lossy the controller gets ``tip_max_age`` (the
    latency + 1/rate + 3 dt), for a noisy one ``controller.start_tolerance`` >= 4 noise_position (the tracking
    mode starts once the measured tip is that close to its start point).
    """
    from octo_ros.ros.params import load_params_file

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
        "controller": {**arm, **ctrl, **limits, "trajectory": source, "diagnostics_period": 0.0},
    }
    for i in range(1, N + 1):
        own[segment_name(i)] = {**arm, "index": i}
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


# --------------------------------------------------------------------------- the collector

def make_collector(settings, options: GraphOptions, context):
    """The collector node: observes a run and rebuilds its record (see the module docstring).

    Its raw subscriptions hand the serialized messages to a :class:`~octo_ros.ros.run_record.RunRebuilder`
    (the code a bag replay runs too); the node adds what only a live observer has: the readiness of the
    graph, the progress line, the stall watch and the end of the run as a Future.

    :param settings: RunSettings (arm, trajectory, controller_config, dt, time_limit, info).
    :param options: :class:`GraphOptions` (namespace, realtime, progress, stall_timeout).
    :param context: rclpy Context.
    :return: the node; ``.future`` completes with the :class:`~octo_ros.sim.RunResult`.
    """
    from diagnostic_msgs.msg import DiagnosticArray
    from geometry_msgs.msg import PoseArray, PoseStamped
    from nav_msgs.msg import Path as PathMsg
    from rclpy.clock import Clock, ClockType
    from rclpy.node import Node
    from rclpy.task import Future

    from octo_ros.ros.run_record import RunRebuilder

    class Collector(Node):
        def __init__(self):
            super().__init__("collector", namespace=options.namespace, context=context)
            self.N = settings.arm.N
            self.dt = float(settings.dt)
            self.steady = Clock(clock_type=ClockType.STEADY_TIME)
            self.record = RunRebuilder(settings, namespace=self.get_namespace(), realtime=options.realtime,
                                       progress=options.progress)
            qos = record_qos(100000)      # transient-local: what was published before a writer matched us
            feeds = self.record.topics
            self._subs = [
                self.create_subscription(kind, topic, lambda data, t=topic: self._feed(t, data), q, raw=True)
                for kind, topic, q in [
                    (PoseStamped, self._abs(SIMULATOR_TIP), qos),
                    (PoseArray, self._abs(segment_topic(self.N, "chain")), qos),
                    (PoseStamped, self._abs(CONTROLLER_TARGET), qos),
                    (DiagnosticArray, DIAGNOSTICS, qos),
                    (PathMsg, self._abs(CONTROLLER_PATH), state_qos(10)),
                ]]
            assert all(sub.topic_name in feeds for sub in self._subs), "collector topics and the record disagree"
            self.future = Future()
            self.last_record_wall = None
            self.result = None
            self._watch = self.create_timer(0.5, self._check_stall, clock=self.steady)

        def _abs(self, name):
            base = self.get_namespace().rstrip("/")
            return name if name.startswith("/") else f"{base}/{name}"

        # ---------------------------------------------------------- graph readiness
        def expected_endpoints(self):
            """(topic, kind, minimum count) of every endpoint the run needs."""
            N = self.N
            t = self._abs
            need = []
            for i in range(1, N + 1):
                need += [(t(segment_topic(i, "joint_states")), "sub", 1),
                         (t(segment_topic(i, "local_pose")), "sub", (i > 1) + (i < N)),
                         (t(segment_topic(i, "chain")), "sub", 1 if i < N else 2),
                         (t(segment_topic(i, "chain")), "pub", 1),
                         (t(segment_topic(i, "leg_velocity_cmd")), "pub", 1),
                         (t(segment_topic(i, "leg_velocity_cmd")), "sub", 1)]
            need += [(t(SIMULATOR_TIP), "sub", 2), (t(SIMULATOR_TIP), "pub", 1), (t(VISION_TIP), "sub", 1),
                     (t(VISION_TIP), "pub", 1), (t(CONTROLLER_TARGET), "pub", 1), (DIAGNOSTICS, "pub", N + 3)]
            return need

        def missing_endpoints(self):
            """The expected endpoints not discovered yet (list of one-line texts)."""
            miss = []
            for topic, kind, n in self.expected_endpoints():
                have = self.count_subscribers(topic) if kind == "sub" else self.count_publishers(topic)
                if have < n:
                    miss.append(f"{topic}: {have}/{n} {'subscribers' if kind == 'sub' else 'publishers'}")
            # discovered is not yet matched: a reliable message published before its writer has matched this
            # reader is never delivered to it, and a lock-step record missing its first state waits for ever
            # (seen across processes), so the collector's own readers must be matched too
            # /diagnostics: the N segments, the simulator, tip_vision and the controller all publish there, and
            # the controller's and the simulator's report of every state are part of the record
            need = (1, 1, 1, self.N + 3)
            for sub, n in zip(self._subs, need):
                have = sub.get_publisher_count()
                if have < n:
                    miss.append(f"{sub.topic_name}: {have}/{n} publishers matched to the collector")
            return miss

        # ---------------------------------------------------------- inputs
        def _feed(self, topic, data):
            rec = self.record
            if rec.finished:
                return
            steps = len(rec.log.t)
            now = self.steady.now().nanoseconds
            try:
                rec.feed(topic, data, now)
            except Exception as exc:  # noqa: BLE001 - a message the record cannot read is not a run result
                self.get_logger().warning(f"{topic}: message not recorded: {type(exc).__name__}: {exc}",
                                          throttle_duration_sec=1.0)
                return
            if len(rec.log.t) > steps:
                self.last_record_wall = now
            if rec.finished:
                self._done()

        def _done(self):
            if self.future.done():
                return
            rec = self.record
            wall = (self.steady.now().nanoseconds - rec.wall0) * 1e-9 if rec.wall0 is not None else 0.0
            self.result = rec.result(wall=wall)
            self.future.set_result(self.result)

        # ---------------------------------------------------------- the end
        @property
        def finished(self):
            return self.record.finished

        def armed(self):
            """The simulator was started: from now on a silence of stall_timeout is a stall."""
            if self.last_record_wall is None:
                self.last_record_wall = self.steady.now().nanoseconds

        def fail(self, reason):
            """End the run now (a child died, Ctrl-C, a stall) with ``reason``."""
            self.record.finish(reason, 0)
            self._done()

        def _check_stall(self):
            if self.finished or self.last_record_wall is None:
                return
            quiet = (self.steady.now().nanoseconds - self.last_record_wall) * 1e-9
            if quiet > options.stall_timeout:
                rec = self.record
                silent = [f"{k}: {m}" for k, (lvl, m) in sorted(rec.neighbour_reports.items()) if lvl != "OK"]
                extra = f"; {'; '.join(silent[:4])}" if silent else ""
                at = "since the start" if rec.last_ns < 0 else f"after t = {step_seconds(rec.last_ns, self.dt):g} s"
                self.fail(f"graph stalled: no state recorded for {quiet:.0f} s {at}{extra}")

    return Collector()


# --------------------------------------------------------------------------- running

def _spin_until(executor, collector, predicate, timeout, what, stop):
    """Spin until predicate() or timeout (wall s); raises GraphError naming ``what`` on timeout,
    KeyboardInterrupt on Ctrl-C (``stop.flag``)."""
    t_end = time.monotonic() + timeout
    while not predicate():
        if stop.flag:
            raise KeyboardInterrupt
        if time.monotonic() > t_end:
            missing = collector.missing_endpoints()
            raise GraphError(f"{what} not ready after {timeout:g} s; missing: {'; '.join(missing[:6])}"
                             f"{' ...' if len(missing) > 6 else ''}")
        executor.spin_once(timeout_sec=0.05)


def run_graph(settings, options: Optional[GraphOptions] = None):
    """Run the closed loop through the node graph.

    :param settings: :class:`octo_ros.cli.common.RunSettings` (arm, trajectory, controller_config, limits,
        dt, time_limit, info, values).
    :param options: :class:`GraphOptions`.
    :return: an :class:`octo_ros.sim.RunResult` (summary of DESIGN.md section 4 plus ``graph`` details).
    :raises GraphError: the graph did not come up or a node process died.
    :raises KeyboardInterrupt: on Ctrl-C, after every node was destroyed and every child ended.
    """
    import rclpy
    from rclpy.executors import ExternalShutdownException
    from rclpy.logging import LoggingSeverity
    from rclpy.signals import SignalHandlerOptions

    options = options or GraphOptions()
    if not options.namespace.startswith("/"):
        options.namespace = "/" + options.namespace
    params = node_parameters(settings, options)
    context = rclpy.Context()
    stop = StopFlag().__enter__()
    rclpy.init(args=["launch_arm"], context=context, signal_handler_options=SignalHandlerOptions.NO)
    nodes, procs, executor = [], [], None
    interrupted = False
    bag = None
    graph_info = {"mode": "processes" if options.processes else "in-process",
                  "timing": "realtime" if options.realtime else "lockstep",
                  "executor": options.executor, "namespace": options.namespace, "nodes": len(params)}
    try:
        executor = make_executor(options.executor, context)
        collector = make_collector(settings, options, context)
        nodes.append(collector)
        executor.add_node(collector)
        if options.processes:
            procs = _spawn(params, options)
            sim = None
        else:
            made = build_nodes(params, options, context)
            sim = made[0]
            for n in made:
                nodes.append(n)
                executor.add_node(n)
                if options.quiet:
                    n.get_logger().set_level(LoggingSeverity.WARN)
        _spin_until(executor, collector, lambda: bool(_dead(procs)) or not collector.missing_endpoints(),
                    options.discovery_timeout, "the node graph", stop)
        if _dead(procs):
            raise GraphError(f"node process {_dead(procs)} exited")
        if options.record:
            from octo_ros.recording import add_recorder, run_info_dict

            bag = add_recorder(executor, options.record, namespace=options.namespace, context=context,
                               run_info=run_info_dict(settings, graph=graph_info))
            bag.wait_until_ready(timeout=options.discovery_timeout)
        if sim is not None:
            sim.start()
        else:
            _start_remote(executor, collector, options, stop)
        collector.armed()
        while not collector.future.done():
            if stop.flag or not context.ok():
                raise KeyboardInterrupt
            executor.spin_once(timeout_sec=0.1)
            dead = _dead(procs)
            if dead:
                collector.fail(f"node process {dead} exited")
        if bag is not None:
            bag.drain(executor)
        res = collector.result
        if sim is not None and options.realtime:
            graph_info["ticks"] = int(sim.ticks)
            graph_info["late_steps"] = int(sim.late_ticks)
        res.summary["graph"] = graph_info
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
        _stop_children(procs, quick=interrupted)
        stop.__exit__(None, None, None)


def build_nodes(params, options, context):
    """Every node of the graph in one context: [simulator, segment_01 .. segment_NN, tip_vision, controller].

    :param params: :func:`node_parameters`.  :param options: :class:`GraphOptions` (namespace).
    """
    from octo_ros.nodes.controller import ControllerNode
    from octo_ros.nodes.segment import SegmentNode
    from octo_ros.nodes.simulator import SimulatorNode
    from octo_ros.nodes.tip_vision import TipVisionNode
    from octo_ros.ros.params import to_parameters

    kw = {"context": context, "namespace": options.namespace}
    sim = SimulatorNode(parameter_overrides=to_parameters(params["simulator"]), **kw)
    made = [sim]
    for name, vals in params.items():
        if name.startswith("segment_"):
            made.append(SegmentNode(vals["index"], parameter_overrides=to_parameters(vals), **kw))
    made.append(TipVisionNode(parameter_overrides=to_parameters(params["tip_vision"]), **kw))
    made.append(ControllerNode(parameter_overrides=to_parameters(params["controller"]), **kw))
    return made


# --------------------------------------------------------------------------- processes

_MODULES = {"simulator": "simulator", "tip_vision": "tip_vision", "controller": "controller"}


def _params_file(params, options, directory):
    """One ROS 2 parameter file with a section per node (fully qualified names)."""
    import yaml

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


def _child_preexec():  # pragma: no cover - runs in the child
    """Linux: the child gets SIGTERM (a clean rclpy shutdown) if the launcher dies."""
    try:
        import ctypes

        ctypes.CDLL("libc.so.6", use_errno=True).prctl(1, signal.SIGTERM)   # PR_SET_PDEATHSIG
    except Exception:  # noqa: BLE001 - not Linux: no parent-death signal
        pass


def _spawn(params, options, names=None):
    """Start one ``python -m octo_ros.nodes.X`` per node (of ``names``, default all: a node killed can be
    started again alone); returns [(name, Popen, log path)]. Output goes to ``<log_dir>/<name>.log``
    (appended)."""
    log_dir = Path(options.log_dir or tempfile.mkdtemp(prefix="octo_graph_"))
    log_dir.mkdir(parents=True, exist_ok=True)
    pfile = _params_file(params, options, log_dir)
    env = dict(os.environ)
    root = str(Path(__file__).resolve().parents[2])
    env["PYTHONPATH"] = os.pathsep.join([root] + [p for p in env.get("PYTHONPATH", "").split(os.pathsep) if p])
    # Fast DDS shared memory drops data between processes that a loaded machine does not schedule within its
    # port health check (seen here: a run stalled at t = 0 with every endpoint discovered); UDP on the
    # loopback does not. A value given by the user wins.
    env.setdefault("FASTDDS_BUILTIN_TRANSPORTS", "UDPv4")
    procs = []
    try:
        for name in params if names is None else names:
            module = "segment" if name.startswith("segment_") else _MODULES[name]
            cmd = [sys.executable, "-m", f"octo_ros.nodes.{module}", "--executor", options.executor, "--ros-args",
                   "-r", f"__ns:={options.namespace}", "--params-file", str(pfile)]
            if module == "segment":
                cmd += ["-p", f"index:={params[name]['index']}"]
            log_path = log_dir / f"{name}.log"
            with open(log_path, "a") as log:
                p = subprocess.Popen(cmd, stdin=subprocess.DEVNULL, stdout=log, stderr=subprocess.STDOUT, env=env,
                                     preexec_fn=_child_preexec if sys.platform.startswith("linux") else None)
            procs.append((name, p, log_path))
    except BaseException:
        _stop_children(procs, quick=True)
        raise
    return procs


def _dead(procs):
    """Name and last output line of the first child that exited, or ''."""
    for name, p, log_path in procs:
        if p.poll() is not None:
            try:
                tail = [ln for ln in Path(log_path).read_text().splitlines() if ln.strip()][-1:]
            except OSError:
                tail = []
            return f"{name} (exit code {p.returncode}{': ' + tail[0].strip() if tail else ''})"
    return ""


def _start_remote(executor, collector, options, stop):
    from std_srvs.srv import Trigger

    client = collector.create_client(Trigger, "simulator/start")
    try:
        _spin_until(executor, collector, client.service_is_ready, options.discovery_timeout,
                    "the simulator/start service", stop)
        fut = client.call_async(Trigger.Request())
        t_end = time.monotonic() + options.discovery_timeout
        while not fut.done():
            if stop.flag:
                raise KeyboardInterrupt
            if time.monotonic() > t_end:
                raise GraphError("simulator/start did not answer")
            executor.spin_once(timeout_sec=0.05)
        if not fut.result().success:
            raise GraphError(f"simulator/start refused: {fut.result().message}")
    finally:
        collector.destroy_client(client)


def _stop_children(procs, quick=False, timeout=10.0):
    """SIGINT every child (by pid), wait, then SIGTERM / SIGKILL the ones still running."""
    if not procs:
        return
    for _, p, _ in procs:
        if p.poll() is None:
            try:
                p.send_signal(signal.SIGINT)
            except OSError:
                pass
    t_end = time.monotonic() + (3.0 if quick else timeout)
    for sig in (None, signal.SIGTERM, signal.SIGKILL):
        for _, p, _ in procs:
            if p.poll() is None:
                if sig is not None:
                    try:
                        p.send_signal(sig)
                    except OSError:
                        pass
                try:
                    p.wait(timeout=max(0.05, t_end - time.monotonic()))
                except subprocess.TimeoutExpired:
                    pass
        if all(p.poll() is not None for _, p, _ in procs):
            return
        t_end = time.monotonic() + 2.0


# --------------------------------------------------------------------------- benchmark

def benchmark(duration=1.0, segments=20, executors=("events", "single"), processes=False, dt=1e-3,
              single_duration=0.1, realtime_dt=0.01, realtime_duration=2.0, repeats=3):
    """Lock-step cycles per second of the graph (the ellipse, switching controller, ``segments`` segments).

    :param duration: simulated seconds per run (``single_duration`` for the SingleThreadedExecutor, about
        ten times slower).
    :param executors: the executors to measure in one process.
    :param processes: also measure one process per node (with the first executor).
    :param realtime_dt: also run real time at this step (0: skip) for ``realtime_duration`` simulated s and
        count the late steps (timer ticks at which some segment had no fresh command, so it was held).
    :param repeats: runs of the first executor in one process (the figure is their median; the machine's
        load moves single runs by 20 %).
    :return: ``{"segments": N, "<mode>/<executor>": {"cycles_per_s", "runs", "steps", "wall_time_s"}, ...}``.
    """
    from octo_ros.cli.common import build_parser, settings_from_args

    out = {"segments": segments, "dt_s": dt}
    runs = [(False, ex) for ex in executors] + ([(True, executors[0])] if processes else [])
    for proc, ex in runs:
        limit = single_duration if ex == "single" else duration
        argv = ["--segments", str(segments), "--dt", str(dt), "--time-limit", str(limit), "--no-output"]
        s = settings_from_args(build_parser("benchmark", "").parse_args(argv))
        n = repeats if (not proc and ex == executors[0]) else 1
        sms = [run_graph(s, GraphOptions(processes=proc, executor=ex, quiet=True)).summary for _ in range(n)]
        rates = sorted(sm["cycles_per_s"] for sm in sms)
        sm = sms[-1]
        out[f"{'processes' if proc else 'in-process'}/{ex}"] = {
            "cycles_per_s": rates[len(rates) // 2], "runs": rates, "steps": sm["steps"],
            "wall_time_s": sm["wall_time_s"]}
    if realtime_dt:
        argv = ["--segments", str(segments), "--dt", str(realtime_dt), "--time-limit", str(realtime_duration),
                "--no-output"]
        s = settings_from_args(build_parser("benchmark", "").parse_args(argv))
        g = run_graph(s, GraphOptions(realtime=True, executor=executors[0], quiet=True)).summary["graph"]
        out[f"realtime/{executors[0]}"] = {"dt_s": realtime_dt, "ticks": g["ticks"], "late_steps": g["late_steps"],
                                           "late_share": g["late_steps"] / max(g["ticks"], 1)}
    return out
