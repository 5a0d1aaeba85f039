"""A node container: several of the graph's nodes in one OS process on one executor (``--processes split``).

    python -m octo_ros.launch.container --nodes segment_01,...,segment_20 [--executor events|single] \\
        --ros-args -r __ns:=/octo --params-file graph_params.yaml

It is what ``python -m octo_ros.nodes.X`` is for one node (:func:`~octo_ros.ros.executor.node_main`: the same
arguments, parameters from the file's section of each node, Ctrl-C and SIGTERM as a clean end), for a list of
nodes, as a ROS 2 component container hosts several components. A node that refuses its parameters ends the
process with one line (exit code 2).
"""
from __future__ import annotations

import sys

from octo_ros.launch.inprocess import NODE_CLASSES
from octo_ros.nodes.segment import SegmentNode
from octo_ros.ros.executor import node_main

__all__ = ["main", "split_nodes_arg"]


def split_nodes_arg(args):
    """(node names, the other arguments) of a command line with ``--nodes a,b,c`` (or ``--nodes=a,b,c``).

    :raises ValueError: no ``--nodes``, or a name that is no node of the graph.
    """
    args = list(args)
    names, rest, i = None, [], 0
    while i < len(args):
        a = args[i]
        if a == "--nodes" and i + 1 < len(args):
            names, i = args[i + 1], i + 2
            continue
        if a.startswith("--nodes="):
            names = a.split("=", 1)[1]
        else:
            rest.append(a)
        i += 1
    if not names:
        raise ValueError("--nodes LIST is required (comma-separated: simulator, tip_vision, controller, segment_NN)")
    out = [n.strip() for n in names.split(",") if n.strip()]
    for n in out:
        if not (n in NODE_CLASSES or (n.startswith("segment_") and n[8:].isdigit() and int(n[8:]) >= 1)):
            raise ValueError(f"--nodes: {n!r} is not a node of the graph (simulator, tip_vision, controller, "
                             "segment_NN)")
    return out, rest


def main(args=None):
    """Run the nodes of ``--nodes`` in this process until Ctrl-C / SIGTERM; returns the exit code."""
    args = list(sys.argv if args is None else args)
    try:
        names, rest = split_nodes_arg(args[1:])
    except ValueError as exc:
        sys.stderr.write(f"octo_ros.launch.container: error: {exc}\n")
        return 2

    def factory(context):
        return [SegmentNode(int(n[8:]), context=context) if n.startswith("segment_")
                else NODE_CLASSES[n](context=context) for n in names]

    return node_main(factory, [args[0]] + rest, prog="octo_ros.launch.container",
                     description="Several nodes of the octo_ros graph in one process.")


if __name__ == "__main__":
    raise SystemExit(main())
