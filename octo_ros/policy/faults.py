"""Faults injected into a run at simulated times (``--fault`` on the launcher's command line), ROS-free.

A fault is ``KIND:NODE@T`` or ``KIND:NODE@T+D`` (T and D in simulated seconds):

- ``kill:segment_05@2.0``: the node's process is killed (SIGKILL, a crash); the supervisor then respawns it
  or not, as its respawn policy says;
- ``restart:segment_05@3.5``: the node is started again (when it is down: with ``--no-respawn``, or after
  its respawns ran out);
- ``freeze:segment_05@2.0+2.0``: the process is stopped for D s (SIGSTOP, then SIGCONT: a hung node);
- ``silence:tip_vision@2.0+1.0``: the camera is silent for D s (its process stopped: it measures nothing
  and publishes nothing meanwhile).

:func:`parse_fault` reads one (a one-line error naming what is wrong); :class:`FaultSchedule` hands out the
actions due at a simulated time and keeps when each was applied.
"""
from __future__ import annotations

import math
import re
from typing import NamedTuple, Optional

import numpy as np

__all__ = ["FAULT_KINDS", "Fault", "FaultAction", "FaultSchedule", "fault_summary", "parse_fault"]

#: the kinds of fault, and whether each takes a duration
FAULT_KINDS = {"kill": False, "restart": False, "freeze": True, "silence": True}

_NODE = re.compile(r"^(simulator|controller|tip_vision|segment_\d{2,})$")


class Fault(NamedTuple):
    """One fault: ``kind`` of FAULT_KINDS on ``node`` at simulated time ``t`` (for ``duration`` s)."""

    kind: str
    node: str
    t: float
    duration: float = 0.0

    def text(self) -> str:
        return f"{self.kind}:{self.node}@{self.t:g}" + (f"+{self.duration:g}" if FAULT_KINDS[self.kind] else "")


class FaultAction(NamedTuple):
    """What to do now: ``what`` is "kill" | "restart" | "stop" | "cont" on ``node``, for ``fault``."""

    what: str
    node: str
    fault: Fault


def parse_fault(text: str, segments: Optional[int] = None) -> Fault:
    """A fault from its text ``KIND:NODE@T[+D]``.

    :param text: e.g. ``kill:segment_05@2.0`` or ``freeze:segment_03@1.5+2``.
    :param segments: N, to check a segment's number (None: not checked).
    :raises ValueError: one line saying what is wrong and what would be valid.
    """
    m = re.match(r"^\s*([a-z_]+):([A-Za-z0-9_]+)@([^+]+)(?:\+(.+))?\s*$", str(text))
    if not m:
        raise ValueError(f"fault {text!r} is not KIND:NODE@T or KIND:NODE@T+D (e.g. kill:segment_05@2.0, "
                         "freeze:segment_03@1.5+2)")
    kind, node, t_s, d_s = m.groups()
    if kind not in FAULT_KINDS:
        raise ValueError(f"fault {text!r}: unknown kind {kind!r}; valid: {', '.join(FAULT_KINDS)}")
    if not _NODE.match(node):
        raise ValueError(f"fault {text!r}: unknown node {node!r}; valid: simulator, controller, tip_vision, "
                         "segment_NN")
    if node.startswith("segment_") and segments is not None and not 1 <= int(node[8:]) <= segments:
        raise ValueError(f"fault {text!r}: {node} is not a segment of this arm (segment_01..segment_{segments:02d})")
    if kind == "silence" and node != "tip_vision":
        raise ValueError(f"fault {text!r}: silence is for the camera (tip_vision); freeze stops any other node")
    try:
        t = float(t_s)
        d = float(d_s) if d_s is not None else 0.0
    except ValueError:
        raise ValueError(f"fault {text!r}: the time and the duration must be numbers of seconds") from None
    if not (math.isfinite(t) and t >= 0):
        raise ValueError(f"fault {text!r}: time {t_s!r} must be a simulated time >= 0 s")
    if FAULT_KINDS[kind] and not (math.isfinite(d) and d > 0):
        raise ValueError(f"fault {text!r}: {kind} needs a duration > 0 s: {kind}:{node}@{t_s}+D")
    if not FAULT_KINDS[kind] and d_s is not None:
        raise ValueError(f"fault {text!r}: {kind} takes no duration ({kind}:{node}@{t_s})")
    return Fault(kind, node, t, d)


class FaultSchedule:
    """The faults of a run, handed out as actions when their simulated time comes.

    :param faults: :class:`Fault` list.
    """

    def __init__(self, faults=()):
        self.faults = sorted(faults, key=lambda f: (f.t, f.node))
        self._steps = []                 # (sim t, action) still to come
        for f in self.faults:
            first = {"kill": "kill", "restart": "restart", "freeze": "stop", "silence": "stop"}[f.kind]
            self._steps.append((f.t, FaultAction(first, f.node, f)))
            if FAULT_KINDS[f.kind]:
                self._steps.append((f.t + f.duration, FaultAction("cont", f.node, f)))
        self._steps.sort(key=lambda s: s[0])
        self.applied = []                # (action, sim t applied, wall t applied)

    def due(self, sim_t: float) -> list:
        """The actions whose simulated time has come by ``sim_t``, in order (each handed out once)."""
        out = []
        while self._steps and self._steps[0][0] <= sim_t + 1e-9:
            out.append(self._steps.pop(0)[1])
        return out

    def done(self, action: FaultAction, sim_t: float, wall_t: float) -> None:
        """``action`` was carried out at ``sim_t`` (wall ``wall_t``)."""
        self.applied.append((action, float(sim_t), float(wall_t)))

    @property
    def next_time(self):
        """Simulated time of the next action, s (None: none left)."""
        return self._steps[0][0] if self._steps else None

    @property
    def pending(self) -> int:
        """Actions still to come."""
        return len(self._steps)


def fault_summary(applied, statuses, t, err, t0_wall=0.0):
    """What each fault did, for summary.json: when it was applied, who reported it first and how soon, when it
    ended (the process continued, respawned or restarted), when tracking resumed (the controller's first OK
    report after that: ``resumed_s`` simulated, ``resumed_after_s`` wall seconds after the fault), and the tip
    error during it and in the second after.

    :param applied: :attr:`FaultSchedule.applied` [(FaultAction, sim s, wall s)].
    :param statuses: [(wall s, sim s, status name, level "OK" | "WARN" | "ERROR", message, values dict)] of the
        run's /diagnostics: the reports that are not OK, the launcher's, and each node's return to OK.
    :param t: (K,) step times, s.  :param err: (K,) tip error per step, m.
    :param t0_wall: wall time of the run's start (the summary's wall times count from it), s.
    :return: [dict] one per fault, in the order applied.
    """
    t = np.asarray(t, dtype=float)
    err = np.asarray(err, dtype=float)
    out, rows = [], {}
    for action, sim_t, wall in applied:
        f = action.fault
        if action.what == "cont":
            if f in rows:
                rows[f].update(ended_s=round(sim_t, 6), _end_wall=wall)
            continue
        row = {"fault": f.text(), "applied_s": round(sim_t, 6), "applied_wall_s": round(wall - t0_wall, 3),
               "detected": [], "ended_s": None, "resumed_s": None, "_wall": wall, "_end_wall": None}
        rows[f] = row
        out.append(row)
        first = {}
        for w, _, name, level, message, values in statuses:
            if w < wall or name in first or level == "OK" or str(values.get("action", "")).startswith("fault"):
                continue
            if f.node in message or f.node in str(values.get("held", "")) or f.node in str(values.get("lost", "")):
                first[name] = {"by": name, "after_s": round(w - wall, 3), "message": message[:200]}
        row["detected"] = sorted(first.values(), key=lambda d: d["after_s"])[:6]
        if action.what in ("kill", "restart"):
            back = [(w, s_t) for w, s_t, name, level, message, values in statuses
                    if name == "launcher" and w >= wall and values.get("node") == f.node
                    and values.get("action") in ("respawned", "restarted")]
            if back:
                row.update(ended_s=round(back[0][1], 6), _end_wall=back[0][0])
    for row in out:
        wall, end_wall = row.pop("_wall"), row.pop("_end_wall")
        row["resumed_after_s"] = None
        if end_wall is not None:
            ok = [(w, s_t) for w, s_t, name, level, _, _ in statuses if name == "controller" and level == "OK"
                  and w >= end_wall]
            busy = [w for w, _, name, level, _, _ in statuses if name == "controller" and level != "OK" and w >= wall]
            # the controller never left OK (a fault it did not notice): tracking never stopped
            if ok:
                row["resumed_s"] = round(ok[0][1], 6)
                row["resumed_after_s"] = round(ok[0][0] - wall, 3)
            elif not busy:
                row["resumed_s"], row["resumed_after_s"] = row["ended_s"], round(end_wall - wall, 3)
        t_a = row["applied_s"]
        stop = row["resumed_s"] if row["resumed_s"] is not None else (float(t[-1]) if len(t) else t_a)
        during = (t >= t_a) & (t <= stop)
        row["tip_error_during_mm"] = round(1e3 * float(err[during].max()), 4) if during.any() else None
        row["tip_error_after_mm"] = None
        if row["resumed_s"] is not None:
            after = (t >= row["resumed_s"]) & (t <= row["resumed_s"] + 1.0)
            row["tip_error_after_mm"] = round(1e3 * float(err[after].max()), 4) if after.any() else None
    return out
