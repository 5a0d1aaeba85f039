"""The process runner: one OS process per node (``python -m octo_ros.nodes.X --ros-args ...``) over DDS,
their start-up, their death and their end."""
from __future__ import annotations

import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from std_srvs.srv import Trigger

from octo_ros.launch.options import GraphError, discovery_scope
from octo_ros.launch.parameters import params_file
from octo_ros.launch.spin import spin_until

__all__ = ["spawn", "dead", "start_remote", "stop_children"]

_MODULES = {"simulator": "simulator", "tip_vision": "tip_vision", "controller": "controller"}


def _child_preexec():  # pragma: no cover - runs in the child
    """Linux: the child gets SIGTERM (a clean rclpy shutdown) if the launcher dies."""
    try:
        import ctypes

        ctypes.CDLL("libc.so.6", use_errno=True).prctl(1, signal.SIGTERM)   # PR_SET_PDEATHSIG
    except Exception:  # noqa: BLE001 - not Linux: no parent-death signal
        pass


def spawn(params, options, names=None):
    """Start one ``python -m octo_ros.nodes.X`` per node (of ``names``, default all: a node killed can be
    started again alone); returns [(name, Popen, log path)]. Output goes to ``<log_dir>/<name>.log``
    (appended)."""
    log_dir = Path(options.log_dir or tempfile.mkdtemp(prefix="octo_graph_"))
    log_dir.mkdir(parents=True, exist_ok=True)
    pfile = params_file(params, options, log_dir)
    env = dict(os.environ)
    root = str(Path(__file__).resolve().parents[2])   # the directory holding octo_ros/
    env["PYTHONPATH"] = os.pathsep.join([root] + [p for p in env.get("PYTHONPATH", "").split(os.pathsep) if p])
    # Fast DDS shared memory drops data between processes that a loaded machine does not schedule within its
    # port health check (seen here: a run stalled at t = 0 with every endpoint discovered); UDP on the
    # loopback does not. A value given by the user wins.
    env.setdefault("FASTDDS_BUILTIN_TRANSPORTS", "UDPv4")
    # the run's discovery range (launch.options.discovery_scope): the environment's when set, else --network's
    env.update(discovery_scope(getattr(options, "network", "host"), env).env)
    procs = []
    try:
        for name in params if names is None else names:
            module = "segment" if name.startswith("segment_") else _MODULES[name]
            cmd = [sys.executable, "-m", f"octo_ros.nodes.{module}", "--executor", options.executor, "--ros-args",
                   "-r", f"__ns:={options.namespace}", "--params-file", str(pfile)]
            if module == "segment":
                cmd += ["-p", f"index:={params[name]['index']}"]
            if options.quiet:
                cmd += ["--log-level", "warn"]
            log_path = log_dir / f"{name}.log"
            with open(log_path, "a") as log:
                p = subprocess.Popen(cmd, stdin=subprocess.DEVNULL, stdout=log, stderr=subprocess.STDOUT, env=env,
                                     preexec_fn=_child_preexec if sys.platform.startswith("linux") else None)
            procs.append((name, p, log_path))
    except BaseException:
        stop_children(procs, quick=True)
        raise
    return procs


def dead(procs):
    """Name and last output line of the first child that exited, or ''."""
    for name, p, log_path in procs:
        if p.poll() is not None:
            try:
                tail = [ln for ln in Path(log_path).read_text().splitlines() if ln.strip()][-1:]
            except OSError:
                tail = []
            return f"{name} (exit code {p.returncode}{': ' + tail[0].strip() if tail else ''})"
    return ""


def start_remote(executor, collector, options, stop):
    client = collector.create_client(Trigger, "simulator/start")
    try:
        spin_until(executor, collector, client.service_is_ready, options.discovery_timeout,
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


def stop_children(procs, quick=False, timeout=10.0):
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
