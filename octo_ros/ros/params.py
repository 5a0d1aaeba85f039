"""Declarative node parameters and ROS 2 parameter files.

Each node lists its parameters once as :class:`ParamSpec` entries (name, default, description,
range, choices), the way MoveIt Servo documents ``servo_parameters.yaml``. :func:`declare`
declares them on an rclpy node with a ParameterDescriptor (description, FloatingPointRange /
IntegerRange, read_only) and returns their values; :func:`format_params_yaml` writes the same
list as a commented parameter file. :func:`load_params_file` reads a ROS 2 parameter file for one
node, with the node-name matching of rcl (``/**``, ``/*``, ``/<ns>/<node>``, ``<node>``, nested
namespace keys; later matching sections override earlier ones), so that in-process launch can
pass ``parameter_overrides`` and get what ``--ros-args --params-file`` would give.

Behaviour of rclpy 7.1 (Jazzy) that this module smooths over:

- A value out of a descriptor's range, given as an override, makes ``declare_parameter`` raise
  ``InvalidParameterValueException('Invalid parameter value (5.0) for parameter. Reason:
  Parameter x out of range Min: 0.0, Max: 1.0, value: 5.0: x')``; a value of the wrong type
  raises ``InvalidParameterTypeException``. Both become one :class:`ParameterError` line here.
- An integer override (``length: 5`` in YAML) for a double parameter is rejected by rclpy as a
  type error; here it is converted to float (and an int list to a float list) before declaring.
- A set at run time out of range is refused by rclpy with a one-line SetParametersResult.reason;
  choices are enforced at run time by an on-set callback installed by :func:`declare`.
"""

from __future__ import annotations

import math
from typing import Sequence

from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor, SetParametersResult
from rclpy.exceptions import ParameterException
from rclpy.node import Node
from rclpy.parameter import Parameter

from octo_ros.spec.params import (
    INT64_MAX,
    INT64_MIN,
    ParameterError,
    ParamSpec,
    ParamValue,
    _kind,
    format_params_yaml,
    load_params_file,
)

__all__ = [
    "ParamSpec",
    "ParameterError",
    "declare",
    "load_params_file",
    "to_parameters",
    "format_params_yaml",
]


#: ``qos_depth``, declared by every node of the graph.
#: Every node that checks stamps: how far ahead of its ROS clock a message may be stamped.
STAMP_TOLERANCE_SPEC = ParamSpec("stamp_tolerance", 0.5, "A message stamped more than this ahead of the ROS clock "
                                 "is rejected as from the future (keep it above the simulator's clock_period), "
                                 "sim s.", min=0.0)

QOS_DEPTH_SPEC = ParamSpec("qos_depth", 100, "Depth of every reliable keep-last stream.", min=2, max=100000,
                           read_only=True)


def descriptor(spec: ParamSpec) -> ParameterDescriptor:
    """The rcl_interfaces ParameterDescriptor of a spec: its description, its range and read_only."""
    d = ParameterDescriptor(description=spec.description, read_only=spec.read_only)
    if spec.choices is not None:
        d.additional_constraints = spec.range_text()
    kind = spec.kind
    if kind == "float":
        lo = -math.inf if spec.min is None else float(spec.min)
        hi = math.inf if spec.max is None else float(spec.max)
        # Also installed when unbounded: rclpy then refuses NaN (it fails every comparison).
        d.floating_point_range = [FloatingPointRange(from_value=lo, to_value=hi, step=0.0)]
    elif kind == "int" and (spec.min is not None or spec.max is not None):
        lo = INT64_MIN if spec.min is None else int(math.ceil(spec.min))
        hi = INT64_MAX if spec.max is None else int(math.floor(spec.max))
        d.integer_range = [IntegerRange(from_value=lo, to_value=hi, step=1)]
    return d


def _node_label(node: Node) -> str:
    return node.get_fully_qualified_name()


def declare(node: Node, specs: Sequence[ParamSpec]) -> dict[str, ParamValue]:
    """Declare ``specs`` on ``node`` and return ``{name: value}`` (overrides applied), kept current: a value
    set at run time (``ros2 param set``) is written into the same dict.

    Overrides come from the node's ``parameter_overrides`` and ``--ros-args`` (``-p``,
    ``--params-file``). An integer override for a double parameter is converted to float.

    :raises ParameterError: (one line naming the node, the parameter, the value and the allowed
        range or type) if an override is not acceptable, or a name is declared twice.
    """
    by_name = {spec.name: spec for spec in specs}
    if len(by_name) != len(specs):
        dup = next(s.name for i, s in enumerate(specs) if s.name in [t.name for t in specs[:i]])
        raise ParameterError(f"{_node_label(node)}: parameter {dup!r} is listed twice")
    # rclpy keeps the start-up overrides (parameter_overrides + --ros-args) in this dict and
    # offers no public accessor; it is read to check and coerce them before declaring.
    overrides = getattr(node, "_parameter_overrides", {})
    values: dict[str, ParamValue] = {}
    for spec in specs:
        if spec.name in overrides:
            given = overrides[spec.name].value
            reason = spec.check(given)
            if reason:
                raise ParameterError(f"{_node_label(node)}: parameter {spec.name} {reason}")
            coerced = spec.coerce(given)
            if _kind(coerced) != _kind(given) or not isinstance(given, (bool, int, float, str, list)):
                overrides[spec.name] = Parameter(spec.name, value=coerced)
        try:
            param = node.declare_parameter(spec.name, spec.default, descriptor(spec))
        except ParameterException as exc:
            first = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
            raise ParameterError(f"{_node_label(node)}: parameter {spec.name}: {first}") from None
        values[spec.name] = param.value

    def _track(params: list[Parameter]) -> None:
        # keep the returned dict current: a node reading values[name] sees a value set at run time
        for p in params:
            if p.name in by_name:
                values[p.name] = p.value

    node.add_post_set_parameters_callback(_track)

    with_choices = {s.name: s for s in specs if s.choices is not None}
    if with_choices:

        def _check_choices(params: list[Parameter]) -> SetParametersResult:
            for p in params:
                spec = with_choices.get(p.name)
                reason = spec.check(p.value) if spec is not None else None
                if reason:
                    return SetParametersResult(successful=False, reason=f"parameter {p.name} {reason}")
            return SetParametersResult(successful=True)

        node.add_on_set_parameters_callback(_check_choices)
    return values


def to_parameters(values: dict[str, ParamValue]) -> list[Parameter]:
    """``{name: value}`` (e.g. from :func:`load_params_file`) -> rclpy Parameters for ``parameter_overrides``."""
    return [Parameter(name, value=value) for name, value in values.items()]
