"""CPU time of the run's processes: what a control cycle costs each of them once the graph runs.

The launcher reads it when the run starts and when it ends, so that start-up (imports, discovery) is left out,
and gives the difference per simulated step: ``summary["graph"]["cpu_ms_per_step"]``. In one process that is the
whole graph's cost of a cycle; with ``--processes`` each process's share (the busiest one is what limits real
time on a machine with a core per process).
"""
from __future__ import annotations

import os
import resource

__all__ = ["CpuMeter", "process_cpu_s"]

_TICK = os.sysconf("SC_CLK_TCK") if hasattr(os, "sysconf") else 100


def process_cpu_s(pid: int):
    """User + system CPU seconds of the process ``pid`` (all its threads; Linux ``/proc``), or None if unknown."""
    try:
        with open(f"/proc/{int(pid)}/stat") as f:
            fields = f.read().rsplit(")", 1)[1].split()
        return (int(fields[11]) + int(fields[12])) / _TICK       # utime, stime (fields 14, 15 of proc(5))
    except (OSError, ValueError, IndexError):
        return None


def _self_cpu_s() -> float:
    r = resource.getrusage(resource.RUSAGE_SELF)
    return r.ru_utime + r.ru_stime


class CpuMeter:
    """CPU seconds of this process and of named child processes between :meth:`start` and :meth:`stop`."""

    def __init__(self):
        self._t0 = None
        self._pids = {}

    def start(self, children=()) -> None:
        """From now on; ``children``: [(name, pid)] (a child that is replaced later is left out)."""
        self._t0 = {"launcher": _self_cpu_s()}
        self._pids = {}
        for name, pid in children:
            t = process_cpu_s(pid)
            if t is not None:
                self._t0[name] = t
                self._pids[name] = pid

    def stop(self, steps: int, children=()) -> dict:
        """{name: CPU ms per step} since :meth:`start` (``steps`` > 0), for the processes still the same."""
        if self._t0 is None or steps <= 0:
            return {}
        now = {"launcher": _self_cpu_s()}
        for name, pid in children:
            if self._pids.get(name) == pid:
                t = process_cpu_s(pid)
                if t is not None:
                    now[name] = t
        return {k: round(1e3 * (now[k] - self._t0[k]) / steps, 3) for k in now if k in self._t0}
