"""The one-segment fast path of forward kinematics and the warm-start predictor.

The fast path (octo_ros.kinematics.forward_single) must give the pose the batched solver gives, and hand
over to it whenever it would take a different step; the predictor (octo_ros.sim.extrapolate) must be exact
for the motions it models and fall back to constant velocity where the motion jumps.
"""
import numpy as np
import pytest

from octo_ros.kinematics import ArmModel, exp_so3, log_so3, make_T
from octo_ros.kinematics.forward import solve_forward
from octo_ros.kinematics.forward_single import solve_forward_single
from octo_ros.sim import extrapolate
from octo_ros.sim.simulator import SMOOTH_RATIO
from octo_ros.sim.warm_start import _extrapolate_one, _power, extrapolate_timed

from kin_helpers import random_local_T


def _batched(arm, legs, guess):
    """The general (batched) iteration on a stack of 2 copies, so the N = 1 fast path is not taken."""
    L = np.repeat(legs, 2, axis=0)
    G = np.repeat(guess, 2, axis=0)
    p, R, it = solve_forward(L, G[:, :3, 3], G[:, :3, :3], np.repeat(arm.c, 2), arm.alpha, arm.A_hat, arm.B_hat)
    return make_T(R[:1], p[:1]), it


@pytest.mark.parametrize("preset", ["paper", "equal_length"])
def test_fast_path_gives_the_batched_pose(preset):
    arm = ArmModel.from_preset(preset, segments=20)
    rng = np.random.default_rng(7)
    used = 0
    for trial in range(40):
        T_true = random_local_T(arm, rng)
        i = int(rng.integers(arm.N))
        one = arm.subset(i)
        legs = one.leg_lengths(T_true[i:i + 1])
        scale = [1e-6, 1e-4, 1e-3, 1e-2][trial % 4]           # warm starts from a 1 ms step to a few cm
        guess = T_true[i:i + 1] @ make_T(exp_so3(rng.normal(0, scale, (1, 3))), rng.normal(0, scale, (1, 3)))
        fast = solve_forward_single(legs[0], guess[0, :3, 3], guess[0, :3, :3], one.c[0], one.alpha, one.A_hat,
                                    one.B_hat)
        T_ref, it_ref = _batched(one, legs, guess)
        T = one.forward_local(legs, guess=guess)       # through the public API (fast path or hand-over)
        assert np.abs(one.leg_lengths(T) - legs).max() <= 1e-12
        assert np.abs(T - T_ref).max() <= 1e-10
        if fast is not None:
            used += 1
            p, R, it = fast
            assert it == it_ref                            # the same Newton steps
            assert np.abs(p - T_ref[0, :3, 3]).max() <= 1e-10 and np.abs(R - T_ref[0, :3, :3]).max() <= 1e-10
            assert np.abs(R @ R.T - np.eye(3)).max() <= 1e-12
    assert used >= 30                                      # the warm starts take the fast path


def test_fast_path_hands_over_what_needs_the_line_search_or_the_fallback():
    """A cold guess far from the pose (a step beyond the limits) and unreachable legs: None from the fast
    path; the public API still solves the first and raises UnreachableLegsError for the second."""
    from octo_ros.kinematics import UnreachableLegsError

    arm = ArmModel.from_preset("paper", segments=20)
    one = arm.subset(9)
    home = one.home_local_T()
    far = home @ make_T(exp_so3(np.array([[0.6, 0.0, 0.0]])), np.array([[0.0, 0.05, 0.0]]))
    legs = one.leg_lengths(far)
    assert solve_forward_single(legs[0], home[0, :3, 3], home[0, :3, :3], one.c[0], one.alpha, one.A_hat,
                                one.B_hat) is None
    T = one.forward_local(legs, guess=home)
    assert np.abs(one.leg_lengths(T) - legs).max() <= 1e-10
    short = one.home_legs() * 0.5
    assert solve_forward_single(short[0], home[0, :3, 3], home[0, :3, :3], one.c[0], one.alpha, one.A_hat,
                                one.B_hat) is None
    with pytest.raises(UnreachableLegsError):
        one.forward_local(short, guess=home)


def _pose(p, w):
    return make_T(exp_so3(np.asarray(w, dtype=float)[None]), np.asarray(p, dtype=float)[None])


def test_predictor_is_exact_for_constant_acceleration_and_constant_turn():
    """Positions on a parabola and a rotation at constant angular velocity are predicted exactly."""
    a, v0, p0 = np.array([0.02, -0.01, 0.03]), np.array([0.1, 0.2, -0.1]), np.array([0.0, 0.0, 0.5])
    w = np.array([0.01, -0.02, 0.005])
    T = [make_T(exp_so3(w[None] * k), (p0 + v0 * k + 0.5 * a * k * k)[None]) for k in range(4)]
    pred = extrapolate(T[0], T[1], T[2])
    assert np.abs(pred - T[3]).max() <= 1e-14
    R = pred[0, :3, :3]
    assert np.abs(R @ R.T - np.eye(3)).max() <= 1e-15


def test_predictor_keeps_constant_velocity_where_the_motion_jumps():
    """From rest (the same pose twice) a step is not doubled: the guess is the constant-velocity one; a
    halt predicts no motion; three equal poses predict that pose."""
    T0, T1 = _pose([0, 0, 0.5], [0, 0, 0]), _pose([0.01, 0, 0.5], [0.02, 0, 0])
    start = extrapolate(T0, T0, T1)
    assert np.abs(start[0, :3, 3] - [0.02, 0, 0.5]).max() <= 1e-15             # p1 + (p1 - p0), not 3 p1 - 2 p0
    assert np.abs(start[0, :3, :3] - exp_so3(np.array([0.04, 0, 0]))).max() <= 1e-14
    assert np.abs(extrapolate(T0, T1, T1) - T1).max() <= 1e-15
    assert np.abs(extrapolate(T1, T1, T1) - T1).max() <= 1e-15
    # just below / above the smoothness bound: acceleration used / not used
    for ratio, used in [(0.9 * SMOOTH_RATIO, True), (1.1 * SMOOTH_RATIO, False)]:
        change = 0.01 * ratio / (1.0 - ratio)             # the step grows from 0.01 m to 0.01 m + change
        Ta, Tb = _pose([0, 0, 0.5], [0, 0, 0]), _pose([0, 0, 0.51], [0, 0, 0])
        Tc = _pose([0, 0, 0.52 + change], [0, 0, 0])
        z = extrapolate(Ta, Tb, Tc)[0, 2, 3]
        expected = Tc[0, 2, 3] + (0.01 + change) + (change if used else 0.0)
        assert abs(z - expected) <= 1e-14, (ratio, z, expected)


def test_predictor_saves_newton_iterations_along_a_smooth_motion():
    """Along a smooth motion (1 ms steps) the guess is close enough for one Newton iteration, where the
    constant-velocity guess needs two."""
    arm = ArmModel.from_preset("paper", segments=20)
    rng = np.random.default_rng(3)
    T_mid = random_local_T(arm, rng)
    v = rng.normal(0, 1e-4, (arm.N, 3))
    w = rng.normal(0, 2e-4, (arm.N, 3))
    acc = rng.normal(0, 2e-6, (arm.N, 3))

    def pose(k):
        return T_mid @ make_T(exp_so3(w * k + 0.5 * 0.1 * acc * k * k), v * k + 0.5 * acc * k * k)

    T = [pose(k) for k in range(4)]
    legs = arm.leg_lengths(T[3])
    _, it_ca = arm.forward_local(legs, guess=extrapolate(T[0], T[1], T[2]), return_iterations=True)
    _, it_cv = arm.forward_local(legs, guess=extrapolate(T[1], T[1], T[2]), return_iterations=True)
    assert it_ca == 1 and it_cv >= 2


def test_predictor_of_one_segment_equals_the_batched_one():
    """A segment node predicts its pose alone (the unbatched path): the same guess as the simulator's."""
    arm = ArmModel.from_preset("paper", segments=20)
    rng = np.random.default_rng(5)
    base = random_local_T(arm, rng)
    for acc in (1e-7, 1e-3):        # smooth motions and jumps
        v, w = rng.normal(0, 1e-3, (arm.N, 3)), rng.normal(0, 1e-3, (arm.N, 3))
        a = rng.normal(0, acc, (arm.N, 3))
        T = [base @ make_T(exp_so3(w * k + a * k * k), v * k + a * k * k) for k in range(3)]
        batched = extrapolate(*T)
        for i in range(arm.N):
            one = extrapolate(*[t[i:i + 1] for t in T])
            assert np.abs(one - batched[i:i + 1]).max() <= 1e-15


def test_predictor_over_unequal_gaps_follows_the_stamps():
    """States that come 1 and 3 ticks apart (real time: ticks the simulator stepped unpublished): a motion of
    constant velocity and constant turn is predicted exactly at the stamp of the next state, where the
    predictor of equal steps guesses one step on. Equal gaps, the first states (the same pose and stamp three
    times) and gaps longer than MAX_GAP_RATIO give the predictor of equal steps bit for bit."""
    v, w, p0 = np.array([0.03, -0.01, 0.02]), np.array([0.02, -0.04, 0.01]), np.array([0.0, 0.0, 0.4])

    def pose(k):
        return make_T(exp_so3(w[None] * k), (p0 + v * k)[None])[0]

    T = [pose(k) for k in (0, 3, 4)]
    got = extrapolate_timed(*T, stamps=(0, 3, 4), t_next=7)
    assert np.abs(got - pose(7)).max() <= 1e-14
    assert np.abs(_extrapolate_one(*T) - pose(7)).max() > 0.05                 # one step on: 3 steps short
    R = got[:3, :3]
    assert np.abs(R @ R.T - np.eye(3)).max() <= 1e-15
    rng = np.random.default_rng(2)
    arm = ArmModel.from_preset("paper", segments=3)
    T = [random_local_T(arm, rng)[0] for _ in range(3)]
    # equal gaps, the first states, and a gap of more than MAX_GAP_RATIO (= 4) gaps (a segment frozen for a second:
    # its last motion says nothing of the time since) give the predictor of equal steps
    for stamps, t_next in [((10, 20, 30), 40), ((10, 10, 20), 30), ((10, 10, 10), 20), ((5, 5, 5), 20),
                           ((10, 20, 30), 30 + 10 * 100), ((10, 20, 30), 71)]:
        assert np.array_equal(extrapolate_timed(*T, stamps=stamps, t_next=t_next), _extrapolate_one(*T))
    assert not np.array_equal(extrapolate_timed(*T, stamps=(10, 20, 30), t_next=70), _extrapolate_one(*T))


def test_the_power_of_a_rotation_is_exp_of_its_scaled_log():
    """The timed guess's D^r (scalar arithmetic) against exp(r log D) of the batched so3 maps, small turns to
    turns near pi (where it hands over to them)."""
    rng = np.random.default_rng(7)
    for angle in (0.0, 1e-9, 1e-5, 0.01, 0.5, 2.0, 3.0, np.pi - 1e-5):
        for _ in range(20):
            w = rng.normal(size=3)
            w *= angle / np.linalg.norm(w)
            D, r = exp_so3(w), rng.uniform(0.0, 4.0)
            assert np.abs(_power(D, r) - exp_so3(r * log_so3(D))).max() <= 1e-10
