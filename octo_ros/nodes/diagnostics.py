"""diagnostic_msgs helpers: one DiagnosticStatus per report, key/values as strings, parsed back exactly.

Floats are written with ``repr`` (shortest round-trip form), so a reader recovers the very float64 the
writer had; lists and dicts travel as JSON.
"""
from __future__ import annotations

import json

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from std_msgs.msg import Header

from .conversions import ns_to_time

__all__ = ["OK", "WARN", "ERROR", "STALE", "status", "array", "values_of", "level_name"]

OK = DiagnosticStatus.OK
WARN = DiagnosticStatus.WARN
ERROR = DiagnosticStatus.ERROR
STALE = DiagnosticStatus.STALE



def _level_int(level) -> int:
    """A DiagnosticStatus level (bytes, as rclpy gives it and as the constants are, or int) as an int."""
    if isinstance(level, (bytes, bytearray)):
        return level[0]
    return int(level)


_LEVELS = {_level_int(OK): "OK", _level_int(WARN): "WARN", _level_int(ERROR): "ERROR", _level_int(STALE): "STALE"}


def level_name(level) -> str:
    """"OK" | "WARN" | "ERROR" | "STALE" of a DiagnosticStatus level (bytes or int)."""
    n = _level_int(level)
    return _LEVELS.get(n, str(n))


def _text(value) -> str:
    if isinstance(value, str):
        return value
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        return repr(value)
    if isinstance(value, (list, tuple, dict)):
        return json.dumps(value)
    return str(value)


def status(name: str, hardware_id: str, level, message: str, values: dict) -> DiagnosticStatus:
    """A DiagnosticStatus; ``values`` (str -> bool/int/float/str/list/dict) become KeyValues in order."""
    return DiagnosticStatus(level=level, name=name, message=message, hardware_id=hardware_id,
                            values=[KeyValue(key=k, value=_text(v)) for k, v in values.items()])


def array(stamp_ns: int, *statuses: DiagnosticStatus) -> DiagnosticArray:
    """A DiagnosticArray stamped with ``stamp_ns`` (the state the report is about)."""
    return DiagnosticArray(header=Header(stamp=ns_to_time(stamp_ns)), status=list(statuses))


def values_of(st: DiagnosticStatus) -> dict:
    """The KeyValues of a status as a dict of strings."""
    return {kv.key: kv.value for kv in st.values}
