"""Progress of a controller along its task, kept outside it so that a controller started again resumes.

A controller process that dies loses where it was: the waypoint it was heading for (switching), the start time
of its tracking phase (tracking), whether it was done. A controller started again without that regulates back
to the start point and begins the trajectory over. :class:`Progress` is that state, written down as a small JSON
file (:func:`write_progress`, atomic) while the controller runs, when it changes and at least every
``period`` s of reference time (:class:`ProgressWriter`), and read back by the controller that replaces it
(:func:`read_progress`, then :func:`resume`).

Resuming a tracking phase: the arm was held while no controller ran (the simulator holds a segment whose
command stops), so the trajectory pauses with it rather than jumping ahead by the outage. The tracking time is
taken where the reference passes closest to the measured tip, searched forward from the written one over
``window`` s (the written time is at most ``period`` old, and the arm stood on the reference when it was held).

A progress written for another task (mode, reference curve, duration or waypoint count) is not used.
"""
from __future__ import annotations

import hashlib
import json
import os
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Optional

import numpy as np

__all__ = ["Progress", "ProgressWriter", "progress_of", "read_progress", "reference_key", "resume",
           "write_progress"]

#: reference-time samples per second of the tracking-time search in :func:`resume`
SEARCH_RATE = 2000.0


@dataclass(frozen=True)
class Progress:
    """Where a controller is along its task.

    :ivar mode: the controller's mode (switching, tracking, regulate).
    :ivar reference: :func:`reference_key` of its task.
    :ivar t: reference time of the step it describes, s.
    :ivar waypoint: index of the active waypoint (switching), else 0.
    :ivar phase: tracking: "regulating" (to p_d(0)) or "tracking".
    :ivar tau: tracking phase: time along the trajectory at ``t``, s (None before it started).
    :ivar t_first: switching: time the first waypoint was reached, s (None before).
    :ivar finished: the task is done.
    """

    mode: str
    reference: str
    t: float
    waypoint: int
    phase: str
    tau: Optional[float]
    t_first: Optional[float]
    finished: bool

    def text(self) -> str:
        """One line for the log."""
        if self.finished:
            return "task done"
        if self.mode == "switching":
            return f"waypoint {self.waypoint}"
        if self.mode == "tracking" and self.tau is not None:
            return f"tracking at tau = {self.tau:.3f} s"
        return f"{self.phase or self.mode}"


def reference_key(ctrl) -> str:
    """Identity of a controller's task: its mode, waypoints, tracking duration and reference curve (a hash).

    :param ctrl: an :class:`~octo_ros.control.ArmController`.
    :return: a 16-character hex string.
    """
    cfg = ctrl.config
    h = hashlib.sha1(cfg.mode.encode())
    h.update(np.ascontiguousarray(ctrl.P, dtype=float).round(12).tobytes())
    h.update(np.ascontiguousarray(ctrl.trajectory.position(np.linspace(0.0, 1.0, 33)), dtype=float)
             .round(12).tobytes())
    h.update(np.float64(cfg.duration).tobytes())
    return h.hexdigest()[:16]


def progress_of(ctrl, t: float, reference: Optional[str] = None) -> Progress:
    """The progress of ``ctrl`` after its step at reference time ``t`` (s); ``reference``: its
    :func:`reference_key` when the caller keeps it (computed here otherwise, ~20 µs)."""
    tau = None
    if ctrl.config.mode == "tracking" and ctrl.phase == "tracking" and ctrl.t_track0 is not None:
        tau = float(t - ctrl.t_track0)
    return Progress(mode=ctrl.config.mode, reference=reference_key(ctrl) if reference is None else reference,
                    t=float(t), waypoint=int(ctrl.waypoint),
                    phase=str(ctrl.phase), tau=tau, t_first=None if ctrl.t_first is None else float(ctrl.t_first),
                    finished=bool(ctrl.finished))


def resume(ctrl, progress: Progress, t: float, p_tip, window: float, reference: Optional[str] = None) -> str:
    """Put ``ctrl`` (fresh, before its first step) where ``progress`` says, at reference time ``t``.

    :param ctrl: the :class:`~octo_ros.control.ArmController` that goes on.
    :param progress: the :class:`Progress` its predecessor wrote.
    :param t: reference time of the first step of ``ctrl``, s.
    :param p_tip: (3,) measured tip position at ``t``, m.
    :param window: tracking: s of the trajectory searched forward from ``progress.tau``.
    :param reference: the :func:`reference_key` of ``ctrl`` (None: computed here).
    :return: one line saying what was resumed, or why nothing was ("" never).
    :raises ValueError: ``progress`` is for another task (:func:`reference_key`).
    """
    key = reference_key(ctrl) if reference is None else reference
    if progress.mode != ctrl.config.mode or progress.reference != key:
        raise ValueError("the progress written is for another task (mode or reference differ)")
    p_tip = np.asarray(p_tip, dtype=float)
    if progress.finished:
        ctrl.finished = True
        ctrl.waypoint = progress.waypoint
        ctrl.phase = progress.phase
        return "the task was done: holding the arm"
    if progress.mode == "switching":
        ctrl.waypoint = int(np.clip(progress.waypoint, 0, len(ctrl.P) - 1))
        ctrl.t_first = progress.t_first
        ctrl.t_switch = float(t)
        return f"heading for waypoint {ctrl.waypoint} again"
    if progress.mode == "tracking" and progress.phase == "tracking" and progress.tau is not None:
        T = float(ctrl.config.duration)
        lo = min(max(float(progress.tau), 0.0), T)
        hi = min(lo + max(float(window), 0.0), T)
        taus = np.linspace(lo, hi, max(2, int(np.ceil((hi - lo) * SEARCH_RATE)) + 1))
        dist = np.linalg.norm(ctrl.trajectory.position(taus / T) - p_tip, axis=1)
        tau = float(taus[int(np.argmin(dist))])
        ctrl.phase = "tracking"
        ctrl.t_track0 = float(t) - tau
        return (f"tracking again at tau = {tau:.3f} s (written {progress.tau:.3f} s; the reference is "
                f"{1e3 * float(dist.min()):.2f} mm from the tip there)")
    return f"nothing to resume ({progress.text()}): starting from the beginning"


def write_progress(path, progress: Progress) -> None:
    """Write ``progress`` to ``path`` as JSON, atomically (a reader sees the old file or the new one)."""
    path = Path(path)
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(json.dumps(asdict(progress)))
    os.replace(tmp, path)


def read_progress(path) -> Optional[Progress]:
    """The :class:`Progress` in ``path``, or None if there is no such file.

    :raises ValueError: the file is not a progress file (one line naming what is wrong).
    """
    path = Path(path)
    try:
        text = path.read_text()
    except FileNotFoundError:
        return None
    except OSError as exc:
        raise ValueError(f"{path}: cannot be read: {exc.strerror}") from None
    try:
        raw = json.loads(text)
        p = Progress(**raw)
    except (ValueError, TypeError) as exc:
        raise ValueError(f"{path}: not a controller progress file ({' '.join(str(exc).split())[:120]})") from None
    for name, ok in (("t", np.isfinite(p.t)), ("waypoint", isinstance(p.waypoint, int) and p.waypoint >= 0),
                     ("tau", p.tau is None or np.isfinite(p.tau))):
        if not ok:
            raise ValueError(f"{path}: invalid {name} {getattr(p, name)!r}")
    return p


class ProgressWriter:
    """When a running controller writes its progress: at its first step, whenever the waypoint, the phase or
    ``finished`` change, and at least every ``period`` s of reference time.

    :param period: s of reference time between two writes of an unchanged progress (> 0).
    """

    def __init__(self, period: float):
        if not period > 0:
            raise ValueError(f"period must be > 0, got {period!r}")
        self.period = float(period)
        self.last = None

    def due(self, progress: Progress) -> bool:
        """Whether ``progress`` should be written now (then it counts as written)."""
        last = self.last
        if (last is None or (progress.waypoint, progress.phase, progress.finished)
                != (last.waypoint, last.phase, last.finished) or progress.t - last.t >= self.period - 1e-12
                or progress.t < last.t):
            self.last = progress
            return True
        return False
