"""The SROS2 access-control policy of the node graph (config/sros2/octo_policy.xml): one enclave per node, each
allowed exactly the endpoints of the node table (README, "The node graph"), and what every rclpy node has.

Per node (names in ``namespace``, default ``/octo``; N segments):

- ``simulator``: publishes ``/clock``, ``segment_NN/joint_states`` (all N), ``simulator/tip_pose``,
  ``simulator/reference``, ``arm_markers``, ``/diagnostics``; subscribes ``segment_NN/leg_velocity_cmd`` (all N),
  ``controller/path``; answers ``simulator/start``.
- ``segment_NN``: publishes its own ``local_pose`` and ``chain`` and ``/diagnostics``, nothing else; subscribes its
  ``joint_states``, its neighbours' ``local_pose``, ``segment_{NN-1}/chain`` and ``/clock``; for a fault,
  ``segment_{NN-2}/chain`` (the bridge over a silent segment below, NN >= 3) and, while it has lost its pose, its
  ``pose_hint``.
- ``tip_vision``: publishes ``tip_vision/tip_pose``, ``/diagnostics``; subscribes ``simulator/tip_pose``, ``/clock``.
- ``controller``: publishes ``segment_NN/leg_velocity_cmd`` (all N), ``controller/target``, ``controller/tip_error``,
  ``/diagnostics``; subscribes ``segment_N/chain``, ``tip_vision/tip_pose``, ``controller/path``, ``/clock``; for a
  fault, ``segment_{N-1}/chain`` (the bypass of a silent last segment) and publishes ``segment_NN/pose_hint`` to a
  segment missing from the chain; calls ``simulator/get_parameters`` (who
  the commander is, :mod:`octo_ros.nodes.controller`).

What every rclpy node has, decided here:

- ``/rosout`` and ``/parameter_events``: publish only (rclpy logs to rosout and announces parameter changes; no
  node of the graph subscribes to either);
- the parameter services and Jazzy's type-description service (``~/describe_parameters``,
  ``~/get_parameter_types``, ``~/get_parameters``, ``~/get_type_description``, ``~/list_parameters``,
  ``~/set_parameters``, ``~/set_parameters_atomically``): reply, so that ``ros2 param`` works with an enclave
  allowed to call them (the ``/octo/operator`` enclave: ``ros2 param set /octo/simulator commander ...``);
  the controller may request the simulator's ``get_parameters`` (the commander), no other request is allowed;
- ``ros_discovery_info`` (rmw_dds_common's graph topic, not a ROS topic): not in the policy: SROS2's
  permission template grants it to every enclave (the graph queries need it), and rclpy does not list it.

:func:`policy_endpoints` gives the same as a dict, :func:`read_policy` reads a policy file back into one, so that
a test can hold the file against a live graph.
"""
from __future__ import annotations

import xml.etree.ElementTree as ET

from octo_ros.ros.names import (
    CLOCK,
    CONTROLLER_ERROR,
    CONTROLLER_PATH,
    CONTROLLER_TARGET,
    DEFAULT_NAMESPACE,
    DIAGNOSTICS,
    MARKERS,
    SIMULATOR_REFERENCE,
    SIMULATOR_TIP,
    VISION_TIP,
    segment_name,
    segment_topic,
)

__all__ = ["KINDS", "NODE_INFRASTRUCTURE", "PARAMETER_SERVICES", "OPERATOR", "policy_endpoints", "fault_endpoints",
           "policy_xml", "read_policy"]

#: Permission kinds of an SROS2 profile: topics publish / subscribe, services reply / request.
KINDS = ("publish", "subscribe", "reply", "request")
#: Topics every rclpy node publishes.
NODE_INFRASTRUCTURE = ("/rosout", "/parameter_events")
#: Services every rclpy node answers (parameters; Jazzy's type description), relative to the node (``~/``).
PARAMETER_SERVICES = ("describe_parameters", "get_parameter_types", "get_parameters", "get_type_description",
                      "list_parameters", "set_parameters", "set_parameters_atomically")
#: The operator's enclave (ros2 param on the simulator, ros2 topic echo /diagnostics): not a node of the graph.
OPERATOR = "operator"


def _abs(name: str, namespace: str) -> str:
    base = namespace.rstrip("/")
    return name if name.startswith("/") else f"{base}/{name}"


def _empty():
    return {k: set() for k in KINDS}


def policy_endpoints(N: int, namespace: str = DEFAULT_NAMESPACE, faults: bool = True, infrastructure: bool = True):
    """``{node name: {kind: {absolute name}}}`` of every node of the graph (see the module docstring).

    :param N: number of segments.  :param namespace: the graph's namespace.
    :param faults: include the fault-path subscriptions (:func:`fault_endpoints`).
    :param infrastructure: include /rosout, /parameter_events and the parameter services.
    """
    ns = "/" + namespace.strip("/") if namespace.strip("/") else "/"
    a = lambda name: _abs(name, ns)   # noqa: E731 - a short local alias
    out = {}
    sim = _empty()
    sim["publish"] |= {CLOCK, DIAGNOSTICS, a(SIMULATOR_TIP), a(SIMULATOR_REFERENCE), a(MARKERS)}
    sim["publish"] |= {a(segment_topic(i, "joint_states")) for i in range(1, N + 1)}
    sim["subscribe"] |= {a(segment_topic(i, "leg_velocity_cmd")) for i in range(1, N + 1)} | {a(CONTROLLER_PATH)}
    sim["reply"].add(a("simulator/start"))
    out["simulator"] = sim
    for i in range(1, N + 1):
        seg = _empty()
        seg["publish"] |= {a(segment_topic(i, "local_pose")), a(segment_topic(i, "chain")), DIAGNOSTICS}
        seg["subscribe"] |= {CLOCK, a(segment_topic(i, "joint_states"))}
        seg["subscribe"] |= {a(segment_topic(j, "local_pose")) for j in (i - 1, i + 1) if 1 <= j <= N}
        if i > 1:
            seg["subscribe"].add(a(segment_topic(i - 1, "chain")))
        out[segment_name(i)] = seg
    cam = _empty()
    cam["publish"] |= {a(VISION_TIP), DIAGNOSTICS}
    cam["subscribe"] |= {a(SIMULATOR_TIP), CLOCK}
    out["tip_vision"] = cam
    ctrl = _empty()
    ctrl["publish"] |= {a(segment_topic(i, "leg_velocity_cmd")) for i in range(1, N + 1)}
    ctrl["publish"] |= {a(CONTROLLER_TARGET), a(CONTROLLER_ERROR), DIAGNOSTICS}
    ctrl["subscribe"] |= {a(segment_topic(N, "chain")), a(VISION_TIP), a(CONTROLLER_PATH), CLOCK}
    ctrl["request"].add(a("simulator/get_parameters"))
    out["controller"] = ctrl
    if faults:
        for node, kinds in fault_endpoints(N, ns).items():
            for kind, names in kinds.items():
                out[node][kind] |= names
    if infrastructure:
        for node, kinds in out.items():
            kinds["publish"] |= set(NODE_INFRASTRUCTURE)
            kinds["reply"] |= {a(f"{node}/{s}") for s in PARAMETER_SERVICES}
    return out


def fault_endpoints(N: int, namespace: str = DEFAULT_NAMESPACE):
    """The endpoints a node makes only for a fault: segment_NN (NN >= 3) subscribes to ``segment_{NN-2}/chain``
    (bridging a silent segment below), the controller to ``segment_{N-1}/chain`` (the bypass of a silent last
    segment); a segment that lost its pose subscribes to its ``pose_hint``, which the controller publishes for every
    segment missing from the chain (where it believes the segment is)."""
    ns = "/" + namespace.strip("/") if namespace.strip("/") else "/"
    out = {segment_name(i): {"subscribe": {_abs(segment_topic(i, "pose_hint"), ns)}} for i in range(1, N + 1)}
    for i in range(3, N + 1):
        out[segment_name(i)]["subscribe"].add(_abs(segment_topic(i - 2, "chain"), ns))
    out["controller"] = {"publish": {_abs(segment_topic(i, "pose_hint"), ns) for i in range(1, N + 1)}}
    if N > 1:
        out["controller"]["subscribe"] = {_abs(segment_topic(N - 1, "chain"), ns)}
    return out


def _operator(namespace: str):
    ns = "/" + namespace.strip("/") if namespace.strip("/") else "/"
    op = _empty()
    op["publish"] |= set(NODE_INFRASTRUCTURE)
    op["subscribe"] |= {DIAGNOSTICS, "/rosout"}
    op["request"] |= {_abs(f"simulator/{s}", ns) for s in PARAMETER_SERVICES}
    return op


def _relative(name: str, node: str, ns: str) -> str:
    """The name as the policy writes it: ``~/x`` for the node's own services, relative to the namespace inside it,
    absolute outside."""
    own = f"{ns.rstrip('/')}/{node}/"
    if name.startswith(own) and name[len(own):] in PARAMETER_SERVICES:
        return "~/" + name[len(own):]
    base = ns.rstrip("/") + "/"
    return name[len(base):] if ns != "/" and name.startswith(base) else name


def policy_xml(N: int, namespace: str = DEFAULT_NAMESPACE) -> str:
    """The SROS2 policy (``<policy version="0.2.0">``) of the graph: one enclave ``<namespace>/<node>`` per node with
    one profile, and the operator's enclave. Names inside the namespace are written relative to it."""
    ns = "/" + namespace.strip("/") if namespace.strip("/") else "/"
    nodes = policy_endpoints(N, ns)
    nodes[OPERATOR] = _operator(ns)
    faults = fault_endpoints(N, ns)
    lines = ['<?xml version="1.0" encoding="UTF-8"?>',
             f"<!-- SROS2 policy of the octo_ros node graph: N = {N} segments in {ns}, one enclave per node.",
             "     Written by scripts/sros2_policy.py (octo_ros/ros/sros2.py, where the choices are explained);",
             "     README, section 'One commander, network scope, security'. -->",
             '<policy version="0.2.0">', "  <enclaves>"]
    for node, kinds in nodes.items():
        path = f"{ns.rstrip('/')}/{node}"
        lines += [f'    <enclave path="{path}">', "      <profiles>", f'        <profile ns="{ns}" node="{node}">']
        fault = faults.get(node, {}).get("subscribe", set())
        for kind, tag in (("publish", "topics"), ("subscribe", "topics"), ("reply", "services"),
                          ("request", "services")):
            names = kinds[kind] - (fault if kind == "subscribe" else set())
            groups = [(names, "")] + ([(fault, "fault path (bridging a silent segment)")]
                                      if kind == "subscribe" and fault else [])
            for group, note in groups:
                if not group:
                    continue
                if note:
                    lines.append(f"          <!-- {note} -->")
                lines.append(f'          <{tag} {kind}="ALLOW">')
                item = tag[:-1]
                for name in sorted(_relative(n, node, ns) for n in group):
                    lines.append(f"            <{item}>{name}</{item}>")
                lines.append(f"          </{tag}>")
        lines += ["        </profile>", "      </profiles>", "    </enclave>"]
    lines += ["  </enclaves>", "</policy>", ""]
    return "\n".join(lines)


def read_policy(text: str):
    """``{enclave path: {kind: {absolute name}}}`` of an SROS2 policy (ALLOW rules; relative names resolved in the
    profile's ``ns``, ``~/x`` in the profile's node).

    :raises ValueError: not a policy, or a DENY rule (this package's policies allow only).
    """
    root = ET.fromstring(text)
    if root.tag != "policy":
        raise ValueError(f"not an SROS2 policy: root element <{root.tag}>")
    out = {}
    for enclave in root.iter("enclave"):
        kinds = out.setdefault(enclave.get("path"), _empty())
        for profile in enclave.iter("profile"):
            ns, node = profile.get("ns", "/"), profile.get("node", "")
            for group in list(profile):
                for kind in KINDS:
                    verdict = group.get(kind)
                    if verdict is None:
                        continue
                    if verdict != "ALLOW":
                        raise ValueError(f"enclave {enclave.get('path')}: {kind}={verdict!r}; only ALLOW is used")
                    for el in group:
                        name = (el.text or "").strip()
                        if name.startswith("~/"):
                            name = f"{ns.rstrip('/')}/{node}/{name[2:]}"
                        kinds[kind].add(_abs(name, ns))
    return out


def main(argv=None) -> int:
    """``python scripts/sros2_policy.py [--segments N] [--namespace NS] [--output FILE]``: write the policy."""
    import argparse
    import sys

    p = argparse.ArgumentParser(prog="sros2_policy", description="Write the SROS2 policy of the octo_ros node graph.")
    p.add_argument("--segments", type=int, default=20, help="number of segments N (default 20, config/arm.yaml)")
    p.add_argument("--namespace", default=DEFAULT_NAMESPACE, help="namespace of the graph (default /octo)")
    p.add_argument("--output", help="file to write (default: stdout)")
    args = p.parse_args(argv)
    if args.segments < 1:
        p.error(f"argument --segments: {args.segments} is not >= 1")
    text = policy_xml(args.segments, args.namespace)
    if args.output:
        with open(args.output, "w") as f:
            f.write(text)
    else:
        sys.stdout.write(text)
    return 0
