"""Bringing the node graph up and running it: parameter composition (:mod:`.parameters`), the run
collector (:mod:`.collector`), the in-process runner (:mod:`.inprocess`), the process runner
(:mod:`.processes`) and the run itself (:mod:`.graph`).
"""

from octo_ros.launch.graph import run_graph
from octo_ros.launch.options import GraphError, GraphOptions

__all__ = ["GraphError", "GraphOptions", "run_graph"]
