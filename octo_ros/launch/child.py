"""Node processes forked from a server that has imported the heavy modules once (fast start-up).

A node process started as ``python -m octo_ros.nodes.X`` spends most of its start-up importing numpy, scipy,
rclpy and the message packages, and 23 of them at once on 2 cores took 15 s to the first step at N = 20.
Here the launcher starts them through a multiprocessing *forkserver*: a fresh interpreter (not a fork of
the launcher, whose DDS threads a fork would not carry) imports :data:`PRELOAD` once, then forks one child
per node. Each child is still its own OS process with its own rclpy context, initialised in the child from
its own command line, exactly as ``python -m octo_ros.nodes.X --ros-args ...`` would; it writes to its log
file and gets SIGTERM if its parent dies. :class:`ForkedChild` gives it the part of the
:class:`subprocess.Popen` interface the launcher uses.
"""
from __future__ import annotations

import importlib
import importlib.machinery
import multiprocessing
import os
import signal
import subprocess
import sys

__all__ = ["PRELOAD", "ForkedChild", "available", "prestart", "start"]

#: imported once by the fork server: every node module (and with them numpy, scipy, rclpy, the messages and
#: their C type support)
PRELOAD = ["octo_ros.launch.preload"]

_CTX = None


def available() -> bool:
    """Whether this platform has a multiprocessing forkserver (POSIX)."""
    return "forkserver" in multiprocessing.get_all_start_methods()


def _context():
    global _CTX
    if _CTX is None:
        _CTX = multiprocessing.get_context("forkserver")
        _CTX.set_forkserver_preload(PRELOAD)
    return _CTX


def prestart(argv) -> None:
    """Start the fork server now if the command line ``argv`` will need it (``--processes``), so that its
    imports (1.5 s of one core) run beside the launcher's own instead of after them. Call it before the heavy
    imports; ``sys.path`` must already hold the package."""
    argv = list(argv)
    if "--processes" not in argv or "-h" in argv or "--help" in argv or not available():
        return
    from multiprocessing import forkserver

    _context()
    forkserver.ensure_running()


def _run(module: str, argv: list, log_path: str, env: dict) -> None:  # pragma: no cover - runs in the child
    """The child: its environment, its output to ``log_path``, then the node's own ``main(argv)``."""
    os.environ.clear()
    os.environ.update(env)
    fd = os.open(log_path, os.O_WRONLY | os.O_CREAT | os.O_APPEND, 0o644)
    os.dup2(fd, 1)
    os.dup2(fd, 2)
    os.close(fd)
    sys.stdout = open(1, "w", buffering=1, closefd=False)
    sys.stderr = open(2, "w", buffering=1, closefd=False)
    try:
        import ctypes

        ctypes.CDLL("libc.so.6", use_errno=True).prctl(1, signal.SIGTERM)   # PR_SET_PDEATHSIG
    except Exception:  # noqa: BLE001 - not Linux: no parent-death signal
        pass
    code = importlib.import_module(module if "." in module else f"octo_ros.nodes.{module}").main(argv)
    sys.stdout.flush()
    sys.stderr.flush()
    sys.exit(code)


class ForkedChild:
    """A forked node process with the :class:`subprocess.Popen` methods the launcher uses."""

    def __init__(self, proc):
        self._proc = proc
        self.pid = proc.pid

    def poll(self):
        """Exit status (negative: the signal that ended it), or None while it runs."""
        return self._proc.exitcode

    @property
    def returncode(self):
        return self._proc.exitcode

    def send_signal(self, sig) -> None:
        if self._proc.exitcode is None:
            os.kill(self.pid, sig)

    def wait(self, timeout=None):
        self._proc.join(timeout)
        if self._proc.exitcode is None:
            raise subprocess.TimeoutExpired(f"node process {self.pid}", timeout)
        return self._proc.exitcode


def start(module: str, argv: list, log_path: str, env: dict) -> ForkedChild:
    """Fork the node ``octo_ros.nodes.<module>`` (or the module of that dotted name, e.g. a container) with
    command line ``argv`` (argv[0] is its name) from the server; its output goes to ``log_path`` (appended)."""
    proc = _context().Process(target=_run, args=(module, list(argv), str(log_path), dict(env)),
                              name=os.path.basename(str(log_path)), daemon=False)
    # multiprocessing runs the parent's main script again in every child (as __mp_main__) unless the main
    # module is named "__main__": the launcher's script imports the command line, the plots and matplotlib,
    # 0.5 s of CPU per child, 23 of them at N = 20 (measured), and a child needs none of it (its target is
    # this module's _run)
    main = sys.modules.get("__main__")
    spec = getattr(main, "__spec__", None)
    if main is not None:
        main.__spec__ = importlib.machinery.ModuleSpec("__main__", None)
    try:
        proc.start()
    finally:
        if main is not None:
            main.__spec__ = spec
    return ForkedChild(proc)
