"""Tests of octo_ros.ros.params: specs, declaring on a real rclpy node, parameter files."""

import math
import os
import textwrap

import pytest

rclpy = pytest.importorskip("rclpy")
from rclpy.node import Node  # noqa: E402
from rclpy.parameter import Parameter  # noqa: E402

from octo_ros.ros.params import (  # noqa: E402
    ParameterError,
    ParamSpec,
    declare,
    format_params_yaml,
    load_params_file,
    to_parameters,
)

SPECS = [
    ParamSpec("arm.preset", "paper", "Home preset.", choices=("paper", "equal_length"), read_only=True),
    ParamSpec("arm.segments", 20, "Number of segments N.", min=1, max=2000, read_only=True),
    ParamSpec("arm.alpha", 0.95, "Per-segment taper r_b / r_a.", min=0.0, max=1.0),
    ParamSpec("arm.length", 5.0, "Initial length L0, m.", min=0.0),
    ParamSpec("dt", 0.001, "Control period, s.", min=1e-6, max=1.0),
    ParamSpec("gains", [1.0, 2.0, 3.0], "Diagonal gain K, 1/s."),
    ParamSpec("verbose", False, "Log every cycle."),
    ParamSpec("timeout", math.inf, "Stale-command timeout, s.", min=0.0),
    ParamSpec("frame", "1e-3", "A string that looks like a number."),
    ParamSpec("names", ["on", "2"], "Strings that look like a bool and an int."),
    ParamSpec("tiny", 1e-9, "A float printed with an exponent."),
]


def write(tmp_path, text, name="p.yaml"):
    path = tmp_path / name
    path.write_text(textwrap.dedent(text))
    return path


# --------------------------------------------------------------------------- ParamSpec


def test_spec_checks_and_messages():
    alpha = SPECS[2]
    assert alpha.check(0.5) is None
    assert alpha.check(1) is None  # int accepted for a float parameter
    assert alpha.check(1.5) == "= 1.5 is out of range [0, 1]"
    assert "not of type float" in alpha.check("x")
    assert SPECS[0].check("foo") == "= 'foo' is not one of: paper, equal_length"
    assert SPECS[3].range_text() == ">= 0"
    assert SPECS[1].check(True) is not None  # a bool is not an int


def test_spec_rejects_bad_definitions():
    with pytest.raises(TypeError):
        ParamSpec("x", "a", "text", min=0)
    with pytest.raises(TypeError):
        ParamSpec("x", [], "empty list has no type")
    with pytest.raises(TypeError):
        ParamSpec("x", 1.0, "choices need int or str", choices=(1.0, 2.0))
    with pytest.raises(ValueError, match="default"):
        ParamSpec("x", 3, "default out of range", min=0, max=2)
    assert ParamSpec("x", [1, 2.5], "mixed promoted").default == [1.0, 2.5]


# --------------------------------------------------------------------------- declare on a node


def test_declare_defaults_descriptors(ros_context):
    node = Node("params_defaults", namespace="octo", context=ros_context)
    try:
        values = declare(node, SPECS)
        assert values == {s.name: s.default for s in SPECS}
        d = node.describe_parameter("arm.alpha")
        assert d.description == "Per-segment taper r_b / r_a."
        assert (d.floating_point_range[0].from_value, d.floating_point_range[0].to_value) == (0.0, 1.0)
        seg = node.describe_parameter("arm.segments")
        assert seg.read_only and (seg.integer_range[0].from_value, seg.integer_range[0].to_value) == (1, 2000)
        assert "paper" in node.describe_parameter("arm.preset").additional_constraints
        assert node.get_parameter("timeout").value == math.inf
    finally:
        node.destroy_node()


def test_declare_applies_overrides_and_coerces_int_to_float(ros_context):
    overrides = [
        Parameter("arm.length", value=4),  # YAML `length: 4` is an int; rclpy alone rejects it
        Parameter("gains", value=[1, 2, 3]),
        Parameter("arm.preset", value="equal_length"),
    ]
    node = Node("params_over", context=ros_context, parameter_overrides=overrides)
    try:
        values = declare(node, SPECS)
        assert values["arm.length"] == 4.0 and isinstance(values["arm.length"], float)
        assert values["gains"] == [1.0, 2.0, 3.0]
        assert values["arm.preset"] == "equal_length"
    finally:
        node.destroy_node()


@pytest.mark.parametrize(
    "override, expected",
    [
        (Parameter("arm.alpha", value=1.5), "/params_bad: parameter arm.alpha = 1.5 is out of range [0, 1]"),
        (Parameter("arm.segments", value=0), "/params_bad: parameter arm.segments = 0 is out of range [1, 2000]"),
        (Parameter("arm.preset", value="bent"), "parameter arm.preset = 'bent' is not one of: paper, equal_length"),
        (Parameter("dt", value="fast"), "parameter dt = 'fast' (str) is not of type float"),
    ],
)
def test_declare_rejects_bad_override_in_one_line(ros_context, override, expected):
    node = Node("params_bad", context=ros_context, parameter_overrides=[override])
    try:
        with pytest.raises(ParameterError) as info:
            declare(node, SPECS)
        assert expected in str(info.value)
        assert "\n" not in str(info.value)
    finally:
        node.destroy_node()


def test_declare_from_ros_args_params_file(ros_context, tmp_path):
    path = write(
        tmp_path,
        """\
        /**:
          ros__parameters:
            arm:
              length: 6
              alpha: 0.9
        """,
    )
    node = Node("params_cli", context=ros_context, cli_args=["--ros-args", "--params-file", str(path)])
    try:
        values = declare(node, SPECS)
        assert values["arm.length"] == 6.0 and values["arm.alpha"] == 0.9
    finally:
        node.destroy_node()


def test_runtime_sets_are_checked(ros_context):
    node = Node("params_set", context=ros_context)
    try:
        declare(node, SPECS)
        (ok,) = node.set_parameters([Parameter("arm.alpha", value=0.5)])
        assert ok.successful
        (bad,) = node.set_parameters([Parameter("arm.alpha", value=2.0)])
        assert not bad.successful and "arm.alpha" in bad.reason and "2.0" in bad.reason
        (nan,) = node.set_parameters([Parameter("arm.length", value=math.nan)])
        assert not nan.successful
        (ro,) = node.set_parameters([Parameter("arm.segments", value=10)])
        assert not ro.successful and "read-only" in ro.reason
        (ch,) = node.set_parameters([Parameter("arm.preset", value="bent")])
        assert not ch.successful  # read-only and not a choice
        (inf,) = node.set_parameters([Parameter("timeout", value=math.inf)])
        assert inf.successful
    finally:
        node.destroy_node()


def test_choices_enforced_at_run_time_for_writable_parameter(ros_context):
    node = Node("params_choice", context=ros_context)
    try:
        declare(node, [ParamSpec("mode", "lockstep", "Timing mode.", choices=("lockstep", "realtime"))])
        (bad,) = node.set_parameters([Parameter("mode", value="fast")])
        assert not bad.successful and bad.reason == "parameter mode = 'fast' is not one of: lockstep, realtime"
        (ok,) = node.set_parameters([Parameter("mode", value="realtime")])
        assert ok.successful
    finally:
        node.destroy_node()


def test_declare_twice_is_one_line(ros_context):
    node = Node("params_twice", context=ros_context)
    try:
        declare(node, SPECS[:2])
        with pytest.raises(ParameterError, match="arm.preset") as info:
            declare(node, SPECS[:1])
        assert "\n" not in str(info.value)
        with pytest.raises(ParameterError, match="listed twice"):
            declare(node, [SPECS[3], SPECS[3]])
    finally:
        node.destroy_node()


# --------------------------------------------------------------------------- parameter files

FILE = """\
/**:
  ros__parameters:
    a: 1
    arm:
      preset: paper
      length: 5
    lst: [1, 2]
    small: 1e-3
    quoted: "1e-3"
simulator:
  ros__parameters:
    b: 2
    a: 10
/octo/simulator:
  ros__parameters:
    c: 3
/octo/*:
  ros__parameters:
    d: 4
/**/simulator:
  ros__parameters:
    e: 5
/octo:
  simulator:
    ros__parameters:
      f: 6
"""


def test_load_params_file_matches_like_rcl(tmp_path):
    path = write(tmp_path, FILE)
    octo = load_params_file(path, "/octo/simulator")
    assert octo == {
        "a": 1, "arm.preset": "paper", "arm.length": 5, "lst": [1, 2], "small": 1e-3, "quoted": "1e-3",
        "c": 3, "d": 4, "e": 5, "f": 6,
    }
    root = load_params_file(path, "simulator")
    assert root["a"] == 10 and root["b"] == 2 and root["e"] == 5 and "c" not in root and "d" not in root
    other = load_params_file(path, "/octo/controller")
    assert "e" not in other and other["d"] == 4


def test_load_params_file_agrees_with_rcl(ros_context, tmp_path):
    """Same values as rcl's own parser gives through --ros-args --params-file."""
    path = write(tmp_path, FILE)
    for ns, name in (("octo", "/octo/simulator"), ("", "/simulator"), ("octo", "/octo/controller")):
        node_name = name.rsplit("/", 1)[1]
        node = Node(node_name, namespace=ns, context=ros_context, cli_args=["--ros-args", "--params-file", str(path)])
        try:
            from_rcl = {k: p.value for k, p in node._parameter_overrides.items()}
        finally:
            node.destroy_node()
        assert load_params_file(path, name) == from_rcl


def test_later_sections_override_earlier(tmp_path):
    path = write(
        tmp_path,
        """\
        /octo/simulator:
          ros__parameters:
            a: 3
        /**:
          ros__parameters:
            a: 1
        """,
    )
    assert load_params_file(path, "/octo/simulator") == {"a": 1}


def test_repository_config_file():
    path = os.path.join(os.path.dirname(__file__), "..", "config", "arm.yaml")
    values = load_params_file(path, "/octo/segment_01")
    assert values["arm.preset"] in ("paper", "equal_length")
    assert isinstance(values["arm.segments"], int)


@pytest.mark.parametrize(
    "text, fragment",
    [
        ("/**:\n  a: 1\n", "has a value before ros__parameters"),
        ("/**:\n  ros__parameters:\n    a: [1, 'x']\n", "is not a scalar or a list of one type"),
        ("/**:\n  ros__parameters:\n    a: [1, 2.0]\n", "mixes integers and floats"),
        ("/**:\n  ros__parameters:\n    a: []\n", "empty list"),
        ("/**:\n  ros__parameters:\n    a:\n", "has no value"),
        ("/**:\n  ros__parameters: 3\n", "must be a mapping"),
        ("/**:\n  ros__parameters:\n    a: 1\n    a: 2\n", "duplicate key"),
        ("/**:\n  ros__parameters:\n    a: [1\n", "invalid YAML at line"),
        ("ros__parameters:\n  a: 1\n", "needs a node name"),
        ("", "empty parameter file"),
        ("- 1\n", "expected a mapping"),
    ],
)
def test_malformed_files_give_one_line(tmp_path, text, fragment):
    path = write(tmp_path, text, "bad.yaml")
    with pytest.raises(ValueError) as info:
        load_params_file(path, "/octo/simulator")
    message = str(info.value)
    assert fragment in message and str(path) in message and "\n" not in message


def test_missing_file(tmp_path):
    with pytest.raises(ValueError, match="cannot read parameter file"):
        load_params_file(tmp_path / "nope.yaml", "/x")


def test_format_params_yaml_round_trip(tmp_path, ros_context):
    text = format_params_yaml(SPECS, "/octo/simulator")
    assert "# Per-segment taper r_b / r_a. ([0, 1])" in text
    path = write(tmp_path, text)
    values = load_params_file(path, "/octo/simulator")
    assert values == {s.name: s.default for s in SPECS}
    # and rcl reads it too
    node = Node("simulator", namespace="octo", context=ros_context, cli_args=["--ros-args", "--params-file", str(path)])
    try:
        assert declare(node, SPECS) == values
    finally:
        node.destroy_node()


def test_to_parameters_for_in_process_launch(tmp_path, ros_context):
    path = write(tmp_path, FILE)
    overrides = to_parameters(load_params_file(path, "/octo/simulator"))
    node = Node("simulator", namespace="octo", context=ros_context, parameter_overrides=overrides)
    try:
        values = declare(node, [ParamSpec("arm.length", 1.0, "m"), ParamSpec("arm.preset", "x", "preset")])
        assert values == {"arm.length": 5.0, "arm.preset": "paper"}
    finally:
        node.destroy_node()


# --------------------------------------------------------------------------- test isolation (conftest)


def test_context_and_subprocesses_share_the_run_domain(ros_context, ros_domain_id):
    import subprocess
    import sys

    assert ros_context.get_domain_id() == ros_domain_id == int(os.environ["ROS_DOMAIN_ID"])
    assert os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] == "LOCALHOST"
    code = "import os; print(os.environ['ROS_DOMAIN_ID'], os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'])"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.split() == [str(ros_domain_id), "LOCALHOST"]
