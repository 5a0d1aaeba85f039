"""The controller's report on /diagnostics, typed: what the controller node writes and the run record reads.

One :class:`ControllerReport` per answered state (or per ``diagnostics_period``) travels as the key/values
of the ``controller`` DiagnosticStatus. Its fields are the schema: :meth:`ControllerReport.values` writes
them in order (floats with ``repr``, so the reader recovers the very float64, lists and dicts as JSON,
:func:`octo_ros.ros.diagnostics.status`), and :meth:`ControllerReport.parse` reads them back, exact, from
the strings; a key a newer writer adds is ignored, a key an older writer lacks keeps its default.
"""
from __future__ import annotations

import json
from dataclasses import dataclass, field, fields

__all__ = ["ControllerReport"]


@dataclass
class ControllerReport:
    """The controller's state after one control step.

    :ivar step: control steps taken.  :ivar sim_time_s: simulated time of the state answered, s.
    :ivar status: ``regulating``, ``tracking``, ``switching``, ``done``, ``stopped`` or ``holding``.
    :ivar waypoint: active waypoint (0-based; -1: none).  :ivar tip_error_m: |p_tip - target|, m.
    :ivar condition: condition number of the resolved matrix.  :ivar damping: damped-least-squares lambda.
    :ivar scale: factor (0, 1] by which the leg limits scaled the step.  :ivar limited_by: which limit, or "".
    :ivar reason: why the controller stopped or holds, or "".  :ivar segment: segment of the stop (1-based; 0).
    :ivar base_error_m: |G_T_0 recovered by Eq. 15 - G_T_0|, m.  :ivar dwell_count: waypoints reached so far.
    :ivar dwell_new: waypoints reached since the last report (dicts: index, t_reached, predicted_s, observed_s).
    :ivar lost: names of the segments missing from the chain.  :ivar on_segment_loss: ``hold`` or ``continue``.
    :ivar lost_residual_m: |p| of Eq. 15's recovery of a lost segment - its last pose heard, m.
    :ivar vision_silent: tip_vision silent.  :ivar unreachable: a target out of reach within the leg limits.
    :ivar dt_problem: the states come at another step than ``dt``, or "".
    :ivar latency_ticks: the command latency d the controller measured, ticks (median of the last 50 states;
        its command acts from t_a = t_k + d dt, the time this report is stamped with); -1: not measured.
    :ivar delay_ticks: this step's d: its command acts from t_a = t_k + d dt (0 in lock-step). With d >= 1 the
        ticks in between run on the previous command's later points (its twists along their trend).
    :ivar feasible: the step's task was realised within the leg limits (not scaled; ``ControlOutput.feasible``).
    :ivar saturated: legs the step held at a limit while the others did the task (SNS; ``ControlOutput.saturated``).
    :ivar reports_corrected: segment-states so far whose report was the other pose of its command's legs (its
        mirror through the base plane, the other side of the fold) and inconsistent with the tip: taken for the
        command's pose (real time; :meth:`~octo_ros.control.latency.StatePredictor._reconcile`).
    :ivar followed_other_pose: segment-states so far that kept the other pose of their command's legs, consistent
        with the tip (the arm did not follow the command across the fold): predicted from the report.
    """

    step: int = 0
    sim_time_s: float = 0.0
    status: str = ""
    waypoint: int = -1
    tip_error_m: float = 0.0
    condition: float = 0.0
    damping: float = 0.0
    scale: float = 0.0
    limited_by: str = ""
    reason: str = ""
    segment: int = 0
    base_error_m: float = 0.0
    dwell_count: int = 0
    dwell_new: list = field(default_factory=list)
    lost: list = field(default_factory=list)
    on_segment_loss: str = "hold"
    lost_residual_m: float = 0.0
    vision_silent: bool = False
    unreachable: bool = False
    dt_problem: str = ""
    latency_ticks: int = -1
    delay_ticks: int = 0
    feasible: bool = True
    saturated: int = 0
    reports_corrected: int = 0
    followed_other_pose: int = 0

    def values(self) -> dict:
        """The fields in order, as :func:`octo_ros.ros.diagnostics.status` takes them."""
        return {name: getattr(self, name) for name, _ in _SCHEMA}

    @classmethod
    def parse(cls, values: dict) -> "ControllerReport":
        """A report from the key/value strings of a ``controller`` DiagnosticStatus (floats exact)."""
        kw = {}
        for name, kind in _SCHEMA:
            if name not in values:
                continue
            text = values[name]
            if kind is bool:
                kw[name] = text == "true"
            elif kind is list:
                kw[name] = json.loads(text)
            else:
                kw[name] = kind(text)
        return cls(**kw)


#: (field name, type of its default) in order: the schema, read once (dataclasses.fields costs more than the
#: report's other work, and the controller writes and the collector reads one report a state)
_SCHEMA = tuple((f.name, type(getattr(ControllerReport(), f.name))) for f in fields(ControllerReport))
