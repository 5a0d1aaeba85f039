"""The in-process runner: every node of the graph in the launcher's process, on one executor, and its
supervision (:class:`InProcessSupervisor`: faults and a node that raises, as the process runner's
:class:`~octo_ros.launch.processes.Supervisor` does for processes)."""
from __future__ import annotations

import time

from octo_ros.nodes.controller import ControllerNode
from octo_ros.nodes.segment import SegmentNode
from octo_ros.nodes.simulator import SimulatorNode
from octo_ros.nodes.tip_vision import TipVisionNode
from octo_ros.ros.params import to_parameters

__all__ = ["NODE_CLASSES", "build_node", "build_nodes", "InProcessSupervisor"]

#: the node classes by name, besides the segments (``segment_NN``: :class:`SegmentNode`)
NODE_CLASSES = {"simulator": SimulatorNode, "tip_vision": TipVisionNode, "controller": ControllerNode}


def build_node(name, params, options, context):
    """The node ``name`` (simulator, segment_NN, tip_vision, controller) with its parameters ``params[name]``."""
    kw = {"context": context, "namespace": options.namespace}
    vals = params[name]
    if name.startswith("segment_"):
        return SegmentNode(vals["index"], parameter_overrides=to_parameters(vals), **kw)
    return NODE_CLASSES[name](parameter_overrides=to_parameters(vals), **kw)


def build_nodes(params, options, context, names=None):
    """The nodes of the graph in one context, in the order simulator, segment_01 .. segment_NN, tip_vision,
    controller.

    :param params: :func:`node_parameters`.  :param options: :class:`GraphOptions` (namespace).
    :param names: the nodes to build (default every node).
    """
    order = ["simulator"] + [n for n in params if n.startswith("segment_")] + ["tip_vision", "controller"]
    return [build_node(n, params, options, context) for n in order if names is None or n in names]


class InProcessSupervisor:
    """The nodes of an in-process graph, supervised: a fault (kill: the node destroyed; stop / cont: taken off
    the executor and put back, a hung node; restart) or a node whose callback raised is handled as a process
    exit is (:class:`~octo_ros.policy.RespawnPolicy`: re-created after the delay, left down, or the end of the
    run for the simulator), said in one line and handed to ``report``.

    :param nodes: {name: node} of the graph (the collector not among them).
    :param executor: the executor they spin on.  :param params, options, context: to build a node again.
    :param policy: the :class:`~octo_ros.policy.RespawnPolicy`.
    :param report: callable(level, one-line text, values dict).
    """

    def __init__(self, nodes, executor, params, options, context, policy, report, clock=time.monotonic):
        self.nodes = dict(nodes)
        self.executor, self.params, self.options, self.context = executor, params, options, context
        self.policy, self.report, self.clock = policy, report, clock
        self.t0 = clock()
        self.down = set()
        self.stopped = set()
        self.events = []
        self._pending_end = None         # the reason to end the run a fault's kill gave, for the next poll
        self.on_new_node = None          # callable(node) for a node built again (e.g. its log level)

    def node_of(self, exc):
        """The name of the graph's node whose callback raised ``exc`` (from its traceback), or None."""
        names = {id(node): name for name, node in self.nodes.items()}
        tb, found = exc.__traceback__, None
        while tb is not None:                    # the innermost frame of one of our nodes
            found = names.get(id(tb.tb_frame.f_locals.get("self")), found)
            tb = tb.tb_next
        return found

    def _take_down(self, name, code, how):
        node = self.nodes.get(name)
        if node is None or name in self.down:
            return None
        if name not in self.stopped:
            self.executor.remove_node(node)
        self.stopped.discard(name)
        try:
            node.destroy_node()
        except Exception:  # noqa: BLE001 - a broken node is taken down whatever it says
            pass
        self.down.add(name)
        now = self.clock()
        ex = self.policy.exited(name, code, now)
        line = f"node {name} {how}; {ex.reason}"
        self.events.append({"node": name, "exit_code": code, "wall_s": round(now - self.t0, 3), "action": ex.action,
                            "how": how})
        self.report("ERROR" if ex.action == "end" else "WARN", line, {"node": name, "action": ex.action})
        return line if ex.action == "end" else None

    def raised(self, name, exc):
        """The node ``name`` raised ``exc`` in a callback: destroyed and handled as an exit; returns the reason
        to end the run, or None."""
        text = " ".join(str(exc).split())[:200]
        return self._take_down(name, None, f"raised {type(exc).__name__}: {text}")

    def _build(self, name, how):
        node = build_node(name, self.params, self.options, self.context)
        if self.on_new_node is not None:
            self.on_new_node(node)
        self.nodes[name] = node
        self.executor.add_node(node)
        self.down.discard(name)
        now = self.clock()
        for ev in reversed(self.events):
            if ev["node"] == name and "respawned_wall_s" not in ev:
                ev["respawned_wall_s"] = round(now - self.t0, 3)
                break
        self.report("OK", f"node {name} {how} (created again in this process)", {"node": name, "action": how})

    def act(self, what, name):
        """A fault on node ``name``: "kill", "stop", "cont" or "restart"; returns one line on what was done."""
        if name not in self.nodes:
            return f"{name}: no such node"
        if what == "restart":
            if name not in self.down:
                return f"{name} is running: nothing to restart"
            self.policy.pending.pop(name, None)
            self._build(name, "restarted")
            return f"{name} restarted"
        if name in self.down:
            return f"{name} is down: nothing to {what}"
        if what == "kill":
            self._pending_end = self._take_down(name, None, "was destroyed (fault kill)")
            return f"{name} destroyed"
        if what == "stop" and name not in self.stopped:
            self.executor.remove_node(self.nodes[name])
            self.stopped.add(name)
            return f"{name} taken off the executor (frozen)"
        if what == "cont" and name in self.stopped:
            self.executor.add_node(self.nodes[name])
            self.stopped.discard(name)
            return f"{name} back on the executor"
        return f"{name}: nothing to {what}"

    def poll(self):
        """Due re-creations; returns the reason to end the run (a fault killed the simulator), or None."""
        end, self._pending_end = self._pending_end, None
        if end is None:
            for name in self.policy.due(self.clock()):
                self._build(name, "respawned")
        return end

    def entries(self):
        return []
