"""Declarative parameters and ROS 2 parameter files, ROS-free.

Every configurable value of the package is listed once as a :class:`ParamSpec` (name, default,
description with unit, range, choices), the way MoveIt Servo documents ``servo_parameters.yaml``.
The CLIs validate with the same specs the nodes declare (:func:`octo_ros.ros.params.declare`
turns a spec into a ParameterDescriptor on an rclpy node). :func:`load_params_file` reads a ROS 2
parameter file for one node with the node-name matching of rcl (``/**``, ``/*``, ``/<ns>/<node>``,
``<node>``, nested namespace keys; later matching sections override earlier ones), so in-process
launch can pass ``parameter_overrides`` and get what ``--ros-args --params-file`` would give;
:func:`format_params_yaml` writes a commented file from specs.

Only :meth:`ParamSpec.descriptor` needs ROS (rcl_interfaces), and imports it when called.
"""

from __future__ import annotations

import json
import math
import re
from array import array
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Optional, Sequence, Union

import yaml

__all__ = ["ParamSpec", "ParameterError", "ParamValue", "load_params_file", "format_params_yaml"]

INT64_MIN, INT64_MAX = -(2**63), 2**63 - 1
ParamValue = Union[bool, int, float, str, list]


class ParameterError(ValueError):
    """A parameter value that a node cannot accept; the message is one line."""


def _plain(value: Any) -> Any:
    """array.array / numpy arrays / tuples (as rclpy may hand back arrays) -> list; others as they are."""
    if isinstance(value, (tuple, array)) or type(value).__name__ == "ndarray":
        return [v.item() if hasattr(v, "item") else v for v in value]
    return value


def _kind(value: Any) -> str:
    """Parameter kind of a Python value: bool, int, float, str, or list[<kind>]."""
    value = _plain(value)
    if isinstance(value, bool):
        return "bool"
    if isinstance(value, int):
        return "int"
    if isinstance(value, float):
        return "float"
    if isinstance(value, str):
        return "str"
    if isinstance(value, (list, tuple)):
        kinds = {_kind(v) for v in value}
        if kinds <= {"int", "float"} and "float" in kinds:
            return "list[float]"
        if len(kinds) == 1 and next(iter(kinds)) in ("bool", "int", "float", "str"):
            return f"list[{next(iter(kinds))}]"
        if not kinds:
            return "list[]"
        return "list[mixed]"
    return type(value).__name__


@dataclass(frozen=True)
class ParamSpec:
    """One node parameter.

    :param name: parameter name; dots separate the levels of a nested YAML key (``arm.preset``).
    :param default: default value; its type (bool, int, float, str, or a non-empty list of one of
        them) is the parameter's type.
    :param description: one sentence with the unit, e.g. ``"Control period, s."``.
    :param min: inclusive lower bound (int and float parameters only); None for unbounded.
    :param max: inclusive upper bound (int and float parameters only); None for unbounded.
    :param choices: allowed values (str and int parameters only); None for any.
    :param read_only: the value can only be set at start-up (override or parameter file).
    """

    name: str
    default: ParamValue
    description: str
    min: Optional[float] = None
    max: Optional[float] = None
    choices: Optional[tuple] = None
    read_only: bool = False

    def __post_init__(self) -> None:
        kind = self.kind
        if kind in ("list[]", "list[mixed]") or kind not in (
            "bool", "int", "float", "str", "list[bool]", "list[int]", "list[float]", "list[str]",
        ):
            raise TypeError(f"ParamSpec {self.name!r}: unsupported default {self.default!r} ({kind})")
        if kind == "list[float]":
            object.__setattr__(self, "default", [float(v) for v in _plain(self.default)])
        elif isinstance(self.default, (tuple, list)):
            object.__setattr__(self, "default", list(_plain(self.default)))
        if (self.min is not None or self.max is not None) and kind not in ("int", "float"):
            raise TypeError(f"ParamSpec {self.name!r}: min/max need an int or float parameter, not {kind}")
        if self.choices is not None:
            if kind not in ("int", "str"):
                raise TypeError(f"ParamSpec {self.name!r}: choices need an int or str parameter, not {kind}")
            object.__setattr__(self, "choices", tuple(self.choices))
        reason = self.check(self.default)
        if reason:
            raise ValueError(f"ParamSpec {self.name!r}: default {reason}")

    @property
    def kind(self) -> str:
        """``bool``, ``int``, ``float``, ``str`` or ``list[<one of them>]``."""
        return _kind(self.default)

    def range_text(self) -> str:
        """The allowed values as text, e.g. ``[0, 1]``, ``>= 0``, ``one of: a, b``; '' if any."""
        if self.choices is not None:
            return "one of: " + ", ".join(str(c) for c in self.choices)
        if self.min is not None and self.max is not None:
            return f"[{self.min:g}, {self.max:g}]"
        if self.min is not None:
            return f">= {self.min:g}"
        if self.max is not None:
            return f"<= {self.max:g}"
        return ""

    def coerce(self, value: Any) -> Any:
        """``value`` converted to this parameter's type where that loses nothing (int -> float)."""
        value = _plain(value)
        kind = self.kind
        if kind == "float" and _kind(value) == "int":
            return float(value)
        if kind == "list[float]" and _kind(value) in ("list[int]", "list[float]"):
            return [float(v) for v in value]
        return value

    def check(self, value: Any) -> Optional[str]:
        """None if ``value`` (after :meth:`coerce`) is acceptable, else a one-line reason."""
        value = self.coerce(value)
        kind = self.kind
        if _kind(value) != kind:
            return f"= {value!r} ({_kind(value)}) is not of type {kind}"
        if kind == "float" and math.isnan(value):
            return "= nan is not a number"
        if self.choices is not None and value not in self.choices:
            return f"= {value!r} is not {self.range_text()}"
        if (self.min is not None and value < self.min) or (self.max is not None and value > self.max):
            return f"= {value!r} is out of range {self.range_text()}"
        return None


# --------------------------------------------------------------------------- parameter files

# YAML 1.1 (PyYAML) reads an unquoted 1e-3 as a string; rcl reads it as a double. Resolve plain
# scalars like 1e-3, 5E+2, .5 as floats, as rcl does (quoted scalars stay strings).
_FLOAT_RE = re.compile(
    r"""^(?:[-+]?(?:[0-9][0-9_]*)\.[0-9_]*(?:[eE][-+]?[0-9]+)?
    |[-+]?(?:[0-9][0-9_]*)(?:[eE][-+]?[0-9]+)
    |[-+]?\.[0-9_]+(?:[eE][-+]?[0-9]+)?
    |[-+]?\.(?:inf|Inf|INF)
    |\.(?:nan|NaN|NAN))$""",
    re.X,
)


class _Loader(yaml.SafeLoader):
    """SafeLoader with rcl's float syntax, without timestamps, refusing duplicate keys."""


_REPLACED_TAGS = ("tag:yaml.org,2002:float", "tag:yaml.org,2002:timestamp")
_Loader.yaml_implicit_resolvers = {
    first: [(tag, regexp) for tag, regexp in resolvers if tag not in _REPLACED_TAGS]
    for first, resolvers in yaml.SafeLoader.yaml_implicit_resolvers.items()
}
_Loader.add_implicit_resolver("tag:yaml.org,2002:float", _FLOAT_RE, list("-+0123456789."))


def _construct_mapping(loader: yaml.SafeLoader, node: yaml.MappingNode) -> dict:
    seen: dict = {}
    for key_node, value_node in node.value:
        key = loader.construct_object(key_node, deep=True)
        if key in seen:
            raise yaml.constructor.ConstructorError(
                None, None, f"duplicate key {key!r}", key_node.start_mark
            )
        seen[key] = loader.construct_object(value_node, deep=True)
    return seen


_Loader.add_constructor(yaml.resolver.BaseResolver.DEFAULT_MAPPING_TAG, _construct_mapping)


def _fq_node_name(node_name: str) -> str:
    name = node_name.strip()
    if not name or name.endswith("/") or "//" in name:
        raise ValueError(f"invalid node name {node_name!r}")
    return name if name.startswith("/") else "/" + name


def _pattern_matches(pattern: list[str], name: list[str]) -> bool:
    """rcl node-name matching: ``*`` is one token, ``**`` zero or more tokens."""
    if not pattern:
        return not name
    head, rest = pattern[0], pattern[1:]
    if head == "**":
        return any(_pattern_matches(rest, name[i:]) for i in range(len(name) + 1))
    if not name:
        return False
    return (head == "*" or head == name[0]) and _pattern_matches(rest, name[1:])


def _flatten(params: Any, prefix: str, out: dict, where: str) -> None:
    if not isinstance(params, dict):
        raise ValueError(f"{where}: ros__parameters must be a mapping, got {type(params).__name__}")
    for key, value in params.items():
        if not isinstance(key, str) or not key:
            raise ValueError(f"{where}: parameter name {key!r} is not a non-empty string")
        name = f"{prefix}.{key}" if prefix else key
        if isinstance(value, dict):
            if not value:
                raise ValueError(f"{where}: parameter {name} is an empty mapping")
            _flatten(value, name, out, where)
            continue
        kind = _kind(value)
        if value is None:
            raise ValueError(f"{where}: parameter {name} has no value")
        if kind == "list[]":
            raise ValueError(f"{where}: parameter {name} is an empty list (its type is unknown)")
        if kind not in ("bool", "int", "float", "str", "list[bool]", "list[int]", "list[str]", "list[float]"):
            raise ValueError(f"{where}: parameter {name} = {value!r} is not a scalar or a list of one type")
        if kind == "list[float]" and any(isinstance(v, int) for v in value):
            raise ValueError(f"{where}: parameter {name} = {value!r} mixes integers and floats")
        out[name] = list(value) if isinstance(value, list) else value


def _sections(doc: Any, path: list[str], out: list, where: str) -> None:
    """Collect (node-name tokens, parameters) in file order from nested namespace/node keys."""
    if not isinstance(doc, dict):
        raise ValueError(f"{where}: expected a mapping under {'/'.join(path) or 'the top level'}")
    for key, value in doc.items():
        if key == "ros__parameters":
            if not path:
                raise ValueError(f"{where}: ros__parameters needs a node name above it")
            out.append((path, value))
            continue
        if not isinstance(key, str) or not key.strip("/"):
            raise ValueError(f"{where}: invalid node or namespace key {key!r}")
        if not isinstance(value, dict):
            raise ValueError(f"{where}: {'/'.join(path + [key])} has a value before ros__parameters")
        _sections(value, path + [t for t in key.split("/") if t], out, where)


def load_params_file(path: Union[str, Path], node_name: str) -> dict[str, ParamValue]:
    """Parameters that a ROS 2 parameter file gives the node ``node_name``.

    :param path: the YAML file (``<node pattern>: {ros__parameters: {...}}`` sections).
    :param node_name: fully qualified node name, e.g. ``/octo/simulator``; a name without a
        leading slash is in the root namespace (as rcl treats section keys).
    :return: ``{name: value}`` with nested keys flattened with dots (``arm.preset``); sections
        that match are applied in file order, later ones overriding earlier ones. Empty if no
        section matches.
    :raises ValueError: one line with the file name and what is wrong (unreadable file, YAML
        syntax error, missing ros__parameters, empty list, mixed-type list, ...).
    """
    where = str(path)
    fq = _fq_node_name(node_name)
    try:
        text = Path(path).read_text()
    except OSError as exc:
        raise ValueError(f"{where}: cannot read parameter file ({exc.strerror or exc})") from None
    try:
        doc = yaml.load(text, Loader=_Loader)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        problem = getattr(exc, "problem", None) or str(exc).splitlines()[0]
        at = f" at line {mark.line + 1}, column {mark.column + 1}" if mark is not None else ""
        raise ValueError(f"{where}: invalid YAML{at}: {problem}") from None
    if doc is None:
        raise ValueError(f"{where}: empty parameter file")
    sections: list = []
    _sections(doc, [], sections, where)
    if not sections:
        raise ValueError(f"{where}: no ros__parameters section")
    name_tokens = [t for t in fq.split("/") if t]
    values: dict[str, ParamValue] = {}
    for pattern, params in sections:
        section_values: dict[str, ParamValue] = {}
        _flatten(params, "", section_values, f"{where} [/{'/'.join(pattern)}]")
        if _pattern_matches(pattern, name_tokens):
            values.update(section_values)
    return values


def _yaml_value(value: ParamValue) -> str:
    """YAML text of a parameter value that rcl and :func:`load_params_file` read back unchanged."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        if math.isnan(value):
            return ".nan"
        if math.isinf(value):
            return ".inf" if value > 0 else "-.inf"
        text = repr(value)
        return text if any(c in text for c in ".en") else text + ".0"
    if isinstance(value, str):
        return json.dumps(value)  # double-quoted: never read back as a number or a bool
    return "[" + ", ".join(_yaml_value(v) for v in value) + "]"


def format_params_yaml(specs: Sequence[ParamSpec], node_name: str = "/**") -> str:
    """The specs' defaults as a ROS 2 parameter file, each line commented with description and range.

    Nested names (``arm.preset``) become nested keys. The output loads back with
    :func:`load_params_file` to the defaults.
    """
    tree: dict = {}
    for spec in specs:
        level = tree
        parts = spec.name.split(".")
        for part in parts[:-1]:
            level = level.setdefault(part, {})
            if not isinstance(level, dict):
                raise ValueError(f"parameter {spec.name!r} nests under a parameter that has a value")
        level[parts[-1]] = spec

    lines = [f"{node_name}:", "  ros__parameters:"]

    def emit(level: dict, indent: int) -> None:
        for key, item in level.items():
            pad = "  " * indent
            if isinstance(item, dict):
                lines.append(f"{pad}{key}:")
                emit(item, indent + 1)
                continue
            text = _yaml_value(item.default)
            comment = item.description
            if item.range_text():
                comment += f" ({item.range_text()})"
            if item.read_only:
                comment += " [read-only]"
            lines.append(f"{pad}{key}: {text}  # {comment}")

    emit(tree, 2)
    return "\n".join(lines) + "\n"
