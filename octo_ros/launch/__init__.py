"""Bringing the node graph up and running it: parameter composition (:mod:`.parameters`), the run
collector (:mod:`.collector`), the in-process runner (:mod:`.inprocess`), the process runner
(:mod:`.processes`) and the run itself (:mod:`.graph`).

``run_graph``, ``GraphOptions`` and ``GraphError`` are imported on first use (PEP 562), so that
``octo_ros.launch.child`` (the node processes' fork server) can be started before the heavy modules load.
"""
import importlib

__all__ = ["GraphError", "GraphOptions", "run_graph"]

_HOME = {"run_graph": "octo_ros.launch.graph", "GraphOptions": "octo_ros.launch.options",
         "GraphError": "octo_ros.launch.options"}


def __getattr__(name):
    if name in _HOME:
        return getattr(importlib.import_module(_HOME[name]), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
