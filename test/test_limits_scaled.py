"""Leg limits that scale with the arm (issue 13, part 3): defaults relative to each segment's home legs, absolute
values that win, and the per-segment limits obeyed by the resolution, the simulator and the reach check."""

import numpy as np
import pytest

from octo_ros.control import ArmController, LegLimits, resolve_twist
from octo_ros.control.limits import L_MAX_RATIO, L_MIN_RATIO, MARGIN_RATIO
from octo_ros.kinematics import ArmModel
from octo_ros.sim import ArmSimulator, run
from octo_ros.spec import settings
from octo_ros.spec.run import UserError, build_run_settings

PRESETS = ("paper", "equal_length")


def _values(**overrides):
    values = settings.defaults()
    values.update(overrides)
    return values


@pytest.mark.parametrize("preset", PRESETS)
def test_every_arm_from_1_to_100_segments_starts_inside_the_default_limits(preset):
    for n in range(1, 101):
        values = _values(**{"arm.segments": n, "arm.preset": preset})
        s = build_run_settings("ellipse", values, {}, [], no_output=True, quiet=True)   # the whole check of a run
        home = s.arm.home_legs()
        lim = s.limits
        assert lim.per_segment and s.controller_config.limits is lim
        np.testing.assert_allclose(np.ravel(lim.lo), L_MIN_RATIO * home.min(axis=1), rtol=1e-15)
        np.testing.assert_allclose(np.ravel(lim.hi), L_MAX_RATIO * home.max(axis=1), rtol=1e-15)
        np.testing.assert_allclose(np.ravel(lim.band), MARGIN_RATIO * (np.ravel(lim.hi) - np.ravel(lim.lo)))
        assert not lim.violations(home).any()
        # home sits inside the band too: the null-space task leaves the home pose alone
        assert not np.any(lim.band_rates(home, 5.0))


def test_the_former_absolute_limits_refused_these_arms():
    """What the relative defaults change: l_min = 0.08 m for every leg excludes N = 50 and 100 from paper (with the
    fixed alpha = 0.95 of before issue 13; the default alpha now follows N)."""
    for n, preset in ((50, "paper"), (100, "paper"), (100, "equal_length")):
        arm = ArmModel.from_preset(preset, n, alpha=0.95)
        with pytest.raises(ValueError, match="^limits.l_min = 0.08 m excludes the home pose"):
            settings.check_home_within_limits(arm, LegLimits())


def test_absolute_limits_win_and_a_home_they_exclude_is_refused_in_one_line():
    values = _values(**{"arm.segments": 50, "arm.alpha": 0.95, "limits.l_min": 0.08})     # the arm of before issue 13
    lim = settings.leg_limits_from(values)
    arm = settings.arm_from(values)
    assert np.all(np.ravel(lim.lo) == 0.08)                                 # the given value, every segment
    np.testing.assert_allclose(np.ravel(lim.hi), L_MAX_RATIO * arm.home_legs().max(axis=1))   # the rest relative
    with pytest.raises(UserError) as exc:
        build_run_settings("ellipse", values, {"limits.l_min": "my.yaml"}, [], no_output=True, quiet=True)
    text = str(exc.value)
    assert "\n" not in text
    for part in ("limits.l_min = 0.08 m excludes the home pose", "segments 26..28 (3)", "N = 50", "0.07925 m",
                 "limits.l_min from my.yaml"):
        assert part in text, text
    # all three absolute: plain scalar limits, as before
    lim = settings.leg_limits_from(_values(**{"limits.l_min": 0.08, "limits.l_max": 1.5, "limits.margin": 0.02}))
    assert lim == LegLimits(0.08, 1.5, 10.0, 0.02) and not lim.per_segment
    # ratios out of range, or per-segment limits that contradict each other: one line naming the segment
    with pytest.raises(ValueError, match="l_min < l_max at segment 1,"):
        LegLimits.for_arm(ArmModel.from_preset("paper", 20), l_min=2.0)
    with pytest.raises(ValueError, match="l_min_ratio must be in"):
        LegLimits.for_arm(ArmModel.from_preset("paper", 20), l_min_ratio=1.5)


def test_reach_uses_each_segments_own_l_max():
    arm = ArmModel.from_preset("paper", 20)
    l_max = LegLimits.for_arm(arm).l_max_of_segments(arm.N)
    per = arm.max_length(l_max)
    one_by_one = sum(arm.subset([i]).straight_height(l_max[i])[0] for i in range(arm.N))
    assert per == pytest.approx(one_by_one, rel=1e-12)
    assert arm.max_length(1.5) == pytest.approx(29.98, abs=0.01)       # the scalar form is unchanged
    assert 30.0 < per < 40.0


def test_a_small_segment_is_held_by_its_own_limit_not_the_envelope():
    """Per-segment limits bind where the envelope would not: a lower segment with a tight l_min of its own."""
    arm = ArmModel.from_preset("paper", 20)
    sim = ArmSimulator(arm, 1e-3)
    home = arm.home_legs()
    v = np.array([0.3, 0.0, 0.4])
    free = resolve_twist(arm, sim.local_T, sim.G_T, sim.legs, v, 1e-3, limits=None)
    shrink = np.max(home - free.setpoints, axis=1)
    j = int(np.argmax(shrink[:5]))                        # the lower segment whose legs shorten most
    assert shrink[j] > 0
    lo = L_MIN_RATIO * home.min(axis=1)
    lo[j] = home[j].min() - 0.3 * shrink[j]              # it may shorten its legs by 30 % of the step
    lim = LegLimits(float(lo.min()), float(L_MAX_RATIO * home.max()), 10.0, 0.0, lo, L_MAX_RATIO * home.max(axis=1),
                    np.zeros(arm.N))
    assert np.min(free.setpoints) > lim.l_min            # the envelope alone would not have limited the step
    res = resolve_twist(arm, sim.local_T, sim.G_T, sim.legs, v, 1e-3, limits=lim)
    assert res.limited_by.startswith(f"l_min seg {j + 1} ") and 0 < res.scale < 1
    assert np.min(res.setpoints[j]) >= lo[j] - 1e-12
    # the simulator clamps each segment at its own limit
    sim_l = ArmSimulator(arm, 1e-3, limits=lim)
    rep = sim_l.step(free.leg_rates)
    assert rep.length_clamped[j].any() and rep.length_clamped.sum() == rep.length_clamped[j].sum()
    assert np.min(sim_l.legs[j]) >= lo[j] - 1e-15


@pytest.mark.parametrize("preset", PRESETS)
@pytest.mark.parametrize("n", [1, 2, 50, 100])
def test_arms_the_former_limits_refused_or_never_ran_now_move(preset, n):
    """A tenth of a second of switching with the default (relative) limits: the tip approaches its first waypoint,
    no leg leaves its segment's range and the simulator never clamps."""
    values = _values(**{"arm.segments": n, "arm.preset": preset})
    s = build_run_settings("ellipse", values, {}, [], no_output=True, quiet=True)
    ctrl = ArmController(s.arm, s.trajectory, s.controller_config)
    sim = ArmSimulator(s.arm, s.dt, limits=s.limits)
    res = run(s.arm, ctrl, sim=sim, time_limit=0.1)
    e = np.linalg.norm(res.tip - ctrl.P[0], axis=1)
    assert res.stop_reason.startswith("time limit"), res.stop_reason
    assert e[-1] < 0.9 * e[0]
    assert res.summary["clamped_leg_steps"] == 0
    assert not s.limits.violations(sim.legs).any()
