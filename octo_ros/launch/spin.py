"""Spinning the launcher's executor until something holds."""
from __future__ import annotations

import time

from octo_ros.launch.options import GraphError

__all__ = ["not_ready", "spin_until"]


def spin_until(executor, collector, predicate, timeout, what, stop):
    """Spin until predicate() or timeout (wall s); raises GraphError naming ``what`` on timeout,
    KeyboardInterrupt on Ctrl-C (``stop.flag``)."""
    t_end = time.monotonic() + timeout
    while not predicate():
        if stop.flag:
            raise KeyboardInterrupt
        if time.monotonic() > t_end:
            raise not_ready(collector, what, timeout)
        executor.spin_once(timeout_sec=0.05)


def not_ready(collector, what, timeout):
    """The GraphError for ``what`` not up after ``timeout`` wall s: what is missing, and which nodes were seen on
    those topics (``collector.missing_endpoints(detail=True)``, the first six)."""
    missing = collector.missing_endpoints(detail=True)
    return GraphError(f"{what} not ready after {timeout:g} s; missing: {'; '.join(missing[:6])}"
                      f"{' ...' if len(missing) > 6 else ''}")
