"""The process runner: one OS process per node (``python -m octo_ros.nodes.X --ros-args ...``) over DDS,
their start-up, their supervision (:class:`Supervisor`: a node that exits is respawned, left dead or ends
the run, by :class:`~octo_ros.policy.RespawnPolicy`) and their end."""
from __future__ import annotations

import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from std_srvs.srv import Trigger

from octo_ros.launch import child
from octo_ros.launch.options import GraphError, discovery_scope, process_units
from octo_ros.launch.parameters import params_file
from octo_ros.launch.spin import spin_until
from octo_ros.launch.transport import node_transport_env
from octo_ros.policy.respawn import RespawnPolicy

__all__ = ["spawn", "dead", "start_remote", "stop_children", "Supervisor"]

_MODULES = {"simulator": "simulator", "tip_vision": "tip_vision", "controller": "controller"}


def _child_preexec():  # pragma: no cover - runs in the child
    """Linux: the child gets SIGTERM (a clean rclpy shutdown) if the launcher dies."""
    try:
        import ctypes

        ctypes.CDLL("libc.so.6", use_errno=True).prctl(1, signal.SIGTERM)   # PR_SET_PDEATHSIG
    except Exception:  # noqa: BLE001 - not Linux: no parent-death signal
        pass


def spawn(params, options, names=None):
    """Start the node processes of ``names`` (default all: a process killed can be started again alone) in the
    layout ``options.layout`` (:func:`~octo_ros.launch.options.process_units`): one ``python -m
    octo_ros.nodes.X`` per node, or a ``python -m octo_ros.launch.container --nodes ...`` per group, forked
    from a server that imported the modules once (``options.fork``, :mod:`octo_ros.launch.child`) or as a new
    interpreter; returns [(process name, Popen-like, log path)]. Output goes to ``<log_dir>/<name>.log``
    (appended)."""
    log_dir = Path(options.log_dir or tempfile.mkdtemp(prefix="octo_graph_"))
    log_dir.mkdir(parents=True, exist_ok=True)
    pfile = params_file(params, options, log_dir)
    env = dict(os.environ)
    root = str(Path(__file__).resolve().parents[2])   # the directory holding octo_ros/
    env["PYTHONPATH"] = os.pathsep.join([root] + [p for p in env.get("PYTHONPATH", "").split(os.pathsep) if p])
    # the run's discovery range (launch.options.discovery_scope): the environment's when set, else --network's,
    # carried over UDP (launch.transport: shared memory lost the first messages between processes)
    scope = discovery_scope(getattr(options, "network", "host"), env)
    env.update(scope.env)
    env.update(node_transport_env(scope.range, log_dir, env))
    procs = []
    try:
        for name, members in process_units(params if names is None else names, getattr(options, "layout", "node")):
            if members != [name]:
                module = "octo_ros.launch.container"
                cmd = [sys.executable, "-m", module, "--nodes", ",".join(members), "--executor", options.executor,
                       "--ros-args", "-r", f"__ns:={options.namespace}", "--params-file", str(pfile)]
            else:
                module = "octo_ros.nodes." + ("segment" if name.startswith("segment_") else _MODULES[name])
                cmd = [sys.executable, "-m", module, "--executor", options.executor, "--ros-args",
                       "-r", f"__ns:={options.namespace}", "--params-file", str(pfile)]
                if name.startswith("segment_"):
                    cmd += ["-p", f"index:={params[name]['index']}"]
            if options.quiet:
                cmd += ["--log-level", "warn"]
            log_path = log_dir / f"{name}.log"
            if options.fork and child.available():
                # the same command line, run by a child forked from the server that imported the modules once
                p = child.start(module, [module] + cmd[3:], log_path, env)
            else:
                with open(log_path, "a") as log:
                    p = subprocess.Popen(cmd, stdin=subprocess.DEVNULL, stdout=log, stderr=subprocess.STDOUT,
                                         env=env,
                                         preexec_fn=_child_preexec if sys.platform.startswith("linux") else None)
            procs.append((name, p, log_path))
    except BaseException:
        stop_children(procs, quick=True)
        raise
    return procs


def _last_line(log_path) -> str:
    """The last non-empty line a child wrote, or ''."""
    try:
        tail = [ln for ln in Path(log_path).read_text().splitlines() if ln.strip()][-1:]
    except OSError:
        tail = []
    return tail[0].strip() if tail else ""


def dead(procs):
    """Name and last output line of the first child that exited, or ''."""
    for name, p, log_path in procs:
        if p.poll() is not None:
            tail = _last_line(log_path)
            return f"{name} (exit code {p.returncode}{': ' + tail if tail else ''})"
    return ""


class Supervisor:
    """The node processes of a running graph, watched: an exit is decided by a
    :class:`~octo_ros.policy.RespawnPolicy` (respawn after its delay, leave dead, or end the run), said in one
    line and handed to ``report``.

    :param procs: [(name, Popen, log path)] as :func:`spawn` returns them.
    :param params: the node parameters (to start a node again with the same ones).
    :param options: the :class:`~octo_ros.launch.options.GraphOptions`.
    :param policy: the :class:`~octo_ros.policy.RespawnPolicy`.
    :param report: callable(level "WARN" | "ERROR" | "OK", one-line text, values dict).
    :param clock: callable() -> monotonic s.
    """

    def __init__(self, procs, params, options, policy: RespawnPolicy, report, clock=time.monotonic):
        self.procs = {name: (p, log) for name, p, log in procs}
        # the nodes of each process (a container holds several; spawn starts them again under its name)
        self.members = {u: m for u, m in process_units(params, getattr(options, "layout", "node"))}
        self.params, self.options, self.policy = params, options, policy
        self.report = report
        self.clock = clock
        self.t0 = clock()
        self.down = set()                # nodes whose process has exited and is not running again
        self.events = []                 # the run's supervision record (summary.json)

    def act(self, what: str, node: str) -> str:
        """A fault on ``node``'s process: "kill" (SIGKILL; the respawn policy then decides), "stop" (SIGSTOP),
        "cont" (SIGCONT) or "restart" (start it again if it is down); returns one line on what was done."""
        entry = self.procs.get(node)
        if entry is None:
            return f"{node}: no such node process"
        p = entry[0]
        if what == "restart":
            if node not in self.down and p.poll() is None:
                return f"{node} is running: nothing to restart"
            self.policy.pending.pop(node, None)
            (new,) = spawn(self.params, self.options, names=self.members.get(node, [node]))
            self.procs[node] = (new[1], new[2])
            self.down.discard(node)
            self.report("OK", f"node process {node} restarted (pid {new[1].pid})",
                        {"node": node, "action": "restarted", "pid": new[1].pid})
            return f"{node} restarted"
        if p.poll() is not None:
            return f"{node} is not running: nothing to {what}"
        sig = {"kill": signal.SIGKILL, "stop": signal.SIGSTOP, "cont": signal.SIGCONT}[what]
        p.send_signal(sig)
        return f"{node}: {sig.name} sent"

    def entries(self):
        """[(name, Popen, log path)] of the current processes (for :func:`stop_children`)."""
        return [(n, p, log) for n, (p, log) in self.procs.items()]

    def poll(self):
        """Handle exits and due respawns; returns the one-line reason to end the run, or None."""
        now = self.clock()
        end = None
        for name, (p, log) in list(self.procs.items()):
            if name in self.down or p.poll() is None:
                continue
            ex = self.policy.exited(name, p.returncode, now)
            self.down.add(name)
            tail = _last_line(log)
            line = ex.text() + (f" (its last output: {tail[:160]})" if tail and ex.code not in (-9, -15) else "")
            self.events.append({"node": name, "exit_code": p.returncode, "wall_s": round(now - self.t0, 3),
                                "action": ex.action})
            self.report("ERROR" if ex.action == "end" else "WARN", line,
                        {"node": name, "exit_code": p.returncode, "action": ex.action})
            if ex.action == "end":
                end = line
        if end is None:
            for name in self.policy.due(now):
                (entry,) = spawn(self.params, self.options, names=self.members.get(name, [name]))
                self.procs[name] = (entry[1], entry[2])
                self.down.discard(name)
                for ev in reversed(self.events):
                    if ev["node"] == name and "respawned_wall_s" not in ev:
                        ev["respawned_wall_s"] = round(now - self.t0, 3)
                        break
                self.report("OK", f"node process {name} respawned (pid {entry[1].pid})",
                            {"node": name, "action": "respawned", "pid": entry[1].pid})
        return end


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
                p.send_signal(signal.SIGCONT)     # a process stopped by a freeze fault must run to end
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
