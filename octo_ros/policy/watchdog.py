"""Watchdogs of the controller, ROS-free: each says when its condition starts and when it ends, once."""
from __future__ import annotations

from typing import Optional

__all__ = ["LimitWatch", "StepCheck"]


class LimitWatch:
    """A target out of reach within the leg limits: the steps have been scaled by the limits for
    ``stuck_time`` simulated seconds without the tip error falling by 1 %.

    :param stuck_time: s.
    """

    def __init__(self, stuck_time: float):
        self.stuck_time = float(stuck_time)
        self.unreachable = False
        self._window = None        # (sim t, |e|) when the limits began to scale the steps without progress

    def reset(self) -> None:
        self.unreachable = False
        self._window = None

    def restart_window(self) -> None:
        """Start the wait again (a new reference)."""
        self._window = None

    def update(self, t: float, error: float, limited: bool) -> Optional[str]:
        """One control step at sim time ``t`` with tip error ``error`` (m); ``limited``: the limits scaled it
        (and the controller neither stopped nor finished).

        :return: ``"began"`` when the target has just been found unreachable, ``"ended"`` when the steps are
            within the limits again, else None.
        """
        if not limited:
            self._window = None
            if self.unreachable:
                self.unreachable = False
                return "ended"
            return None
        if self._window is None or error <= 0.99 * self._window[1]:
            self._window = (t, error)       # the first limited step, or progress: a new window
        elif t - self._window[0] >= self.stuck_time - 1e-12 and not self.unreachable:
            self.unreachable = True
            return "began"
        return None

    def since(self, t: float) -> float:
        """Sim s from the start of the current window to ``t``."""
        return 0.0 if self._window is None else t - self._window[0]


class StepCheck:
    """The states answered come ``dt`` apart: judged once on the closest two of the first ``states`` states.

    :param dt: the step the controller integrates its law with, s.  :param states: states to judge on.
    """

    def __init__(self, dt: float, states: int = 20):
        self.dt = float(dt)
        self.states = int(states)
        self.reset()

    def reset(self) -> None:
        self.problem = ""
        self._gaps = []
        self._prev = None

    def check(self, ns: int) -> Optional[str]:
        """The state stamped ``ns`` is about to be answered; returns the problem text once, when found."""
        prev, self._prev = self._prev, ns
        if prev is None or ns <= prev or len(self._gaps) >= self.states:
            return None
        self._gaps.append(ns - prev)
        if len(self._gaps) < self.states:
            return None
        gap = min(self._gaps) * 1e-9
        if abs(gap - self.dt) > 1e-6:
            self.problem = (f"the states answered are at least {gap:g} s apart but the controller's dt = "
                            f"{self.dt:g} s: give the simulator and the controller the same dt (or the controller "
                            "does not keep up with the simulator)")
            return self.problem
        return None

