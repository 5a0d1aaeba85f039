"""The in-process runner: every node of the graph in the launcher's process, on one executor."""
from __future__ import annotations

from octo_ros.nodes.controller import ControllerNode
from octo_ros.nodes.segment import SegmentNode
from octo_ros.nodes.simulator import SimulatorNode
from octo_ros.nodes.tip_vision import TipVisionNode
from octo_ros.ros.params import to_parameters

__all__ = ["build_nodes"]


def build_nodes(params, options, context):
    """Every node of the graph in one context: [simulator, segment_01 .. segment_NN, tip_vision, controller].

    :param params: :func:`node_parameters`.  :param options: :class:`GraphOptions` (namespace).
    """
    kw = {"context": context, "namespace": options.namespace}
    sim = SimulatorNode(parameter_overrides=to_parameters(params["simulator"]), **kw)
    made = [sim]
    for name, vals in params.items():
        if name.startswith("segment_"):
            made.append(SegmentNode(vals["index"], parameter_overrides=to_parameters(vals), **kw))
    made.append(TipVisionNode(parameter_overrides=to_parameters(params["tip_vision"]), **kw))
    made.append(ControllerNode(parameter_overrides=to_parameters(params["controller"]), **kw))
    return made
