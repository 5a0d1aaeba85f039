"""diagnostic_msgs helpers: one DiagnosticStatus per report, key/values as strings, parsed back exactly.

Floats are written with ``repr`` (shortest round-trip form), so a reader recovers the very float64 the
writer had; lists and dicts travel as JSON. A status is a plain :class:`~octo_ros.ros.wire.Status` and
:func:`array` gives the serialized DiagnosticArray (publish it as it is: ``publisher.publish(bytes)``); the
launcher's collector reads the controller's and the simulator's report of every step, and rclpy message
objects with twenty key/values cost ~250 us each way. :func:`values_of` and :func:`level_name` take either
form (a Status or an rclpy DiagnosticStatus).
"""
from __future__ import annotations

import json

from diagnostic_msgs.msg import DiagnosticStatus

from octo_ros.ros.wire import Status, decode_diagnostic_array, encode_diagnostic_array

__all__ = ["OK", "WARN", "ERROR", "STALE", "Status", "status", "array", "decode", "values_of", "level_name"]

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


def status(name: str, hardware_id: str, level, message: str, values: dict) -> Status:
    """A status; ``values`` (str -> bool/int/float/str/list/dict) become key/value strings in order."""
    return Status(_level_int(level), name, message, hardware_id, tuple((k, _text(v)) for k, v in values.items()))


def array(stamp_ns: int, *statuses: Status) -> bytes:
    """The serialized DiagnosticArray stamped with ``stamp_ns`` (the state the report is about)."""
    return encode_diagnostic_array(stamp_ns, statuses)


def decode(data: bytes):
    """(stamp ns, [Status, ...]) of a serialized DiagnosticArray (see :func:`array`)."""
    return decode_diagnostic_array(data)


def values_of(st) -> dict:
    """The key/values of a status (:class:`Status` or rclpy DiagnosticStatus) as a dict of strings."""
    if isinstance(st, Status):
        return dict(st.values)
    return {kv.key: kv.value for kv in st.values}
