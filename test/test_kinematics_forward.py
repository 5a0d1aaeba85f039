"""Forward kinematics (Newton) against its inverse (Eq. 3), convergence, and unreachable legs."""
import numpy as np
import pytest

from octo_ros.kinematics import ArmModel, UnreachableLegsError, exp_so3, make_T

from kin_helpers import random_local_T


@pytest.mark.parametrize("preset", ["paper", "equal_length"])
@pytest.mark.parametrize("n", [1, 7, 20])
def test_leg_lengths_of_forward_local_returns_the_legs(preset, n):
    arm = ArmModel.from_preset(preset, segments=n)
    rng = np.random.default_rng(n)
    T_true = random_local_T(arm, rng)
    legs = arm.leg_lengths(T_true)
    # warm start a few mm / mrad away, as a simulation step or a segment node would
    guess = T_true @ make_T(exp_so3(rng.normal(0, 0.01, (n, 3))), rng.normal(0, 0.003, (n, 3)))
    T = arm.forward_local(legs, guess=guess)
    assert np.abs(arm.leg_lengths(T) - legs).max() <= 1e-10
    assert np.abs(T - T_true).max() <= 1e-9   # and it is the pose nearest to the guess
    assert np.allclose(T[:, :3, :3] @ np.swapaxes(T[:, :3, :3], 1, 2), np.eye(3), atol=1e-12)


def test_inverse_of_forward_map_from_home():
    arm = ArmModel.from_preset("paper", segments=20)
    assert np.array_equal(arm.forward_local(arm.home_legs()), arm.home_local_T())


def test_warm_start_converges_quadratically():
    """About 2-3 Newton iterations from the last pose of a 1 ms step, at most 6 cold from home."""
    arm = ArmModel.from_preset("equal_length", segments=20)
    rng = np.random.default_rng(1)
    T0 = random_local_T(arm, rng, lo=1.2, hi=1.6)
    step = make_T(exp_so3(rng.normal(0, 1e-3, (20, 3))), rng.normal(0, 1e-3, (20, 3)))
    legs = arm.leg_lengths(T0 @ step)
    T, iters = arm.forward_local(legs, guess=T0, return_iterations=True)
    assert iters <= 3
    assert np.abs(arm.leg_lengths(T) - legs).max() <= 1e-12
    # a cold start from home on the tall branch
    legs_home_tall = arm.leg_lengths(arm.home_local_T() @ make_T(exp_so3(np.full((20, 3), 0.05)), np.zeros(3)))
    _, iters_cold = arm.forward_local(legs_home_tall, return_iterations=True)
    assert iters_cold <= 6


def test_unreachable_legs_name_segment_and_shortfall():
    """Segment 6 of the paper preset sits on the fold: its legs cannot get any shorter."""
    arm = ArmModel.from_preset("paper", segments=20)
    legs = arm.home_legs()
    assert abs(arm.home_heights[5] - arm.fold_height()[5]) < 5e-4
    legs[5] -= 0.002
    with pytest.raises(UnreachableLegsError) as info:
        arm.forward_local(legs)
    err = info.value
    assert err.segments == [6]
    msg = str(err)
    assert "segment 6" in msg and "too short" in msg and "\n" not in msg
    # the reported shortfall is what the legs miss the nearest reachable pose by (~2 mm here)
    assert 1.0e-3 < err.shortfall[0] <= 2.0e-3 + 1e-9
    assert np.all(np.isfinite(err.closest))


def test_bad_legs_are_rejected_with_one_line():
    arm = ArmModel.from_preset("paper", segments=3)
    legs = arm.home_legs()
    legs[1, 4] = np.nan
    with pytest.raises(ValueError, match="segment 2 leg 5"):
        arm.forward_local(legs)
    with pytest.raises(ValueError, match=r"shape \(3, 6\)"):
        arm.forward_local(np.ones((3, 5)))


def test_subset_keeps_segment_numbers():
    """A segment node's one-segment model solves its segment exactly as the whole-arm model does."""
    arm = ArmModel.from_preset("paper", segments=20)
    rng = np.random.default_rng(2)
    T = random_local_T(arm, rng)
    legs = arm.leg_lengths(T)
    seg = arm.subset(11)
    assert list(seg.index) == [12]
    T12 = seg.forward_local(legs[11:12], guess=T[11:12] @ make_T(np.eye(3), [1e-3, 0, 0]))
    assert np.abs(T12[0] - T[11]).max() <= 1e-10
    bad = legs[11:12] * 0.0 + 1e-3
    with pytest.raises(UnreachableLegsError, match="segment 12"):
        seg.forward_local(bad)


def test_a_quick_test_of_legs_with_no_pose_stops_its_line_search_early(monkeypatch):
    """A quick test (no fallback, QUICK_HALVINGS) refuses the same segments as the full solve, with the same
    shortfall reported for them as the full solve's quick stage, at most max_iter * QUICK_HALVINGS + 1 evaluations
    of the legs instead of max_iter * 30 + 1; and it still finds the pose of reachable legs."""
    import octo_ros.kinematics.forward as fwd

    arm = ArmModel.from_preset("paper", segments=20)
    home = arm.home_legs()
    bad = home.copy()
    bad[[0, 1]] *= 0.5                     # far below the shortest legs segments 1 and 2 have a pose for
    calls = []
    real = fwd.leg_geometry_pR

    def counted(*args, **kwargs):
        calls.append(1)
        return real(*args, **kwargs)

    monkeypatch.setattr(fwd, "leg_geometry_pR", counted)
    refused = {}
    for halvings in (30, fwd.QUICK_HALVINGS):
        calls.clear()
        with pytest.raises(UnreachableLegsError) as info:
            arm.forward_local(bad, fallback=False, max_iter=10, max_halvings=halvings)
        refused[halvings] = (info.value.segments, len(calls))
    assert refused[30][0] == refused[fwd.QUICK_HALVINGS][0] == [1, 2]
    assert refused[fwd.QUICK_HALVINGS][1] <= 10 * fwd.QUICK_HALVINGS + 1 < refused[30][1]
    legs = arm.leg_lengths(random_local_T(arm, np.random.default_rng(3)))
    T = arm.forward_local(legs, guess=arm.forward_local(legs), fallback=False, max_iter=10,
                          max_halvings=fwd.QUICK_HALVINGS)
    assert np.abs(arm.leg_lengths(T) - legs).max() <= 1e-12


def test_the_unreachable_legs_message_is_written_when_shown_and_survives_pickling():
    """The message is built on first use (a real-time step raises and catches this error several times a
    tick) and reads as before; the error pickles with its fields (it may cross a process boundary)."""
    import pickle

    arm = ArmModel.from_preset("paper", segments=20)
    bad = arm.home_legs()
    bad[5] -= 0.002                        # segment 6 sits on the fold: no shorter legs have a pose
    with pytest.raises(UnreachableLegsError) as info:
        arm.forward_local(bad)
    exc = info.value
    assert exc._message is None
    text = str(exc)
    assert text.startswith("unreachable leg lengths: segment 6: legs ") and " too short by up to " in text
    assert "nearest reachable [" in text and "\n" not in text and f"{exc}" == text
    back = pickle.loads(pickle.dumps(exc))
    assert str(back) == text and back.segments == [6] and np.array_equal(back.closest, exc.closest)
