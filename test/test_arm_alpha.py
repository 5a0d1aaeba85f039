"""The default taper alpha follows the arm (issue 13, "limits that scale with the arm"): alpha = 0.95 up to N = 20,
0.95^(19/(N-1)) beyond (the 20-segment arm's total taper); a user alpha wins for every N; every place shows the
resolved value."""

import json

import numpy as np
import pytest

from octo_ros.kinematics import ArmModel, default_alpha
from octo_ros.spec import settings
from octo_ros.spec.run import UserError, build_run_settings

PRESETS = ("paper", "equal_length")


def _values(**overrides):
    values = settings.defaults()
    values.update(overrides)
    return values


@pytest.mark.parametrize("n,expected", [(1, 0.95), (20, 0.95), (21, 0.95 ** (19 / 20)), (100, 0.95 ** (19 / 99)),
                                        (1000, 0.95 ** (19 / 999))])
def test_the_default_alpha_follows_n_beyond_20(n, expected):
    assert default_alpha(n) == expected
    for preset in PRESETS:
        arm = ArmModel.from_preset(preset, n)
        assert arm.alpha == expected
        # the total taper: the last segment's home base radius is r_0 0.95^19 beyond N = 20
        r = arm.radii(arm.home_local_T())
        if n >= 20:
            assert r[-1] / r[0] == pytest.approx(0.95 ** 19, rel=1e-12)
    # 0 and None mean "follow the arm"; the parameter's default is 0
    assert ArmModel.from_preset("paper", n, alpha=0).alpha == ArmModel.from_preset("paper", n, alpha=None).alpha
    assert settings.defaults()["arm.alpha"] == 0.0
    assert settings.arm_from(_values(**{"arm.segments": n})).alpha == expected


def test_the_default_alpha_is_monotone_and_bounded():
    a = np.array([default_alpha(n) for n in range(1, 2001)])
    assert np.all(np.diff(a[19:]) > 0) and np.all(a[:20] == 0.95) and np.all(a <= 1.0)


@pytest.mark.parametrize("n", [1, 20, 21, 100, 1000])
def test_a_user_alpha_wins_for_every_n(n):
    for alpha in (0.95, 0.99, 1.0):
        arm = ArmModel.from_preset("paper", n, alpha=alpha)
        assert arm.alpha == alpha
        r = arm.radii(arm.home_local_T())
        np.testing.assert_allclose(r, 0.25 * alpha ** np.arange(n), rtol=1e-12)
        assert settings.arm_from(_values(**{"arm.segments": n, "arm.alpha": alpha})).alpha == alpha
    for bad in (-0.1, 1.5, float("nan"), "x", True):
        with pytest.raises(ValueError, match=r"^alpha must be in \(0, 1\] \(Eq. 5\), or 0 to follow the arm"):
            ArmModel.from_preset("paper", n, alpha=bad)


@pytest.mark.parametrize("preset", PRESETS)
def test_arms_up_to_20_segments_are_those_of_a_fixed_alpha_095(preset):
    for n in range(1, 21):
        a, b = ArmModel.from_preset(preset, n), ArmModel.from_preset(preset, n, alpha=0.95)
        assert a.alpha == b.alpha == 0.95
        for x, y in ((a.volumes0, b.volumes0), (a.home_heights, b.home_heights), (a.c, b.c),
                     (a.home_legs(), b.home_legs())):
            assert np.array_equal(x, y)                                  # bit for bit


@pytest.mark.parametrize("preset", PRESETS)
def test_the_1000_segment_default_arm_has_sane_segments(preset):
    """With a fixed alpha = 0.95 segment 1 of the paper arm at N = 1000 is 1.5e-45 m tall; the followed alpha
    keeps every segment between 1.6 and 11.4 mm tall, plates 0.19-0.5 m wide, legs 0.09-0.25 m."""
    arm = ArmModel.from_preset(preset, 1000)
    h = arm.home_heights
    assert h.sum() == pytest.approx(5.0, rel=1e-12)
    assert h.min() > 1.5e-3 and h.max() < 1.2e-2
    legs = arm.home_legs()
    assert legs.min() > 0.09 and legs.max() < 0.26
    d = 2 * arm.radii(arm.home_local_T())
    assert d.min() > 0.18 and d.max() <= 0.5 + 1e-12
    assert ArmModel.from_preset("paper", 1000, alpha=0.95).home_heights[0] < 1e-44       # what it replaces


def test_the_run_settings_the_summary_and_the_nodes_see_the_resolved_alpha():
    from octo_ros.launch.options import GraphOptions
    from octo_ros.launch.parameters import node_parameters

    s = build_run_settings("ellipse", _values(**{"arm.segments": 100}), {}, [], no_output=True, quiet=True)
    assert s.arm.alpha == default_alpha(100) and s.values["arm.alpha"] == s.arm.alpha
    params = node_parameters(s, GraphOptions(quiet=True))
    assert {p["arm.alpha"] for p in params.values() if "arm.alpha" in p} == {s.arm.alpha}
    assert len([p for p in params.values() if "arm.alpha" in p]) == 100 + 2      # the segments, simulator, controller
    # a segment node builds its one-segment model from its parameters: the simulator's segment, exactly
    seg = settings.arm_from(params["segment_42"]).subset(41)
    assert np.array_equal(seg.c, s.arm.c[41:42]) and seg.alpha == s.arm.alpha
    # a user value stays as given
    s = build_run_settings("ellipse", _values(**{"arm.segments": 100, "arm.alpha": 0.95}), {}, [], no_output=True,
                           quiet=True)
    assert s.arm.alpha == 0.95 and s.values["arm.alpha"] == 0.95
    # an alpha out of range is refused in one line
    for bad in (1.5, 1e-4):      # below 1e-3 as before alpha could follow the arm
        with pytest.raises(UserError, match=r"^arm.alpha = .*: must be 0 \(follow the arm\) or in \[0.001, 1\]"):
            build_run_settings("ellipse", _values(**{"arm.alpha": bad}), {}, [], no_output=True, quiet=True)


def test_the_summary_file_and_table_show_the_resolved_alpha(tmp_path):
    import io

    from octo_ros.cli.common import print_summary
    from octo_ros.control import ArmController
    from octo_ros.outputs import write_outputs
    from octo_ros.sim import run

    s = build_run_settings("ellipse", _values(**{"arm.segments": 21, "dt": 0.01}), {}, [], no_output=True,
                           quiet=True)
    res = run(s.arm, ArmController(s.arm, s.trajectory, s.controller_config), dt=s.dt, time_limit=0.05,
              info=s.info)
    assert res.summary["alpha"] == 0.95 ** (19 / 20)
    out = io.StringIO()
    print_summary(res.summary, out)
    assert f"N = 21, alpha = {0.95 ** (19 / 20):.6g}," in out.getvalue().splitlines()[0]
    paths = write_outputs(s, res, tmp_path)
    doc = json.loads(paths["summary"].read_text())
    assert doc["alpha"] == doc["parameters"]["arm.alpha"] == 0.95 ** (19 / 20)


def test_the_parameter_file_and_from_yaml_follow_the_arm(tmp_path):
    from octo_ros.spec.settings import config_dir

    arm_yaml = config_dir() / "arm.yaml"
    assert ArmModel.from_yaml(arm_yaml).alpha == 0.95
    assert ArmModel.from_yaml(arm_yaml, segments=1000).alpha == default_alpha(1000)
    assert ArmModel.from_yaml(arm_yaml, segments=1000, alpha=0.99).alpha == 0.99
    assert settings.load_config([arm_yaml])["arm.alpha"] == 0.0
