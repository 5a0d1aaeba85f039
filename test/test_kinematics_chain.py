"""Eq. 8 chain, Eq. 15 back-propagation, the batched scan, SO(3) maps, presets, volumes."""
import numpy as np
import pytest

from octo_ros.kinematics import ArmModel, exp_so3, inv_T, log_so3, make_T, prefix_products

from kin_helpers import random_local_T


def test_prefix_products_equal_the_sequential_product():
    rng = np.random.default_rng(0)
    for n in (1, 2, 3, 7, 20, 33):
        T = make_T(exp_so3(rng.normal(0, 0.5, (n, 3))), rng.normal(0, 1, (n, 3)))
        P = prefix_products(T)
        acc = np.eye(4)
        for i in range(n):
            acc = acc @ T[i]
            assert np.abs(P[i] - acc).max() <= 1e-12


@pytest.mark.parametrize("preset", ["paper", "equal_length"])
def test_back_propagation_reproduces_the_chain(preset):
    arm = ArmModel.from_preset(preset, segments=20)
    T = random_local_T(arm, np.random.default_rng(4), tilt=0.3)
    G_T = arm.chain(T)
    assert np.array_equal(G_T[0], np.eye(4))
    G_T_b = arm.back_propagate(G_T[-1], T)
    assert np.abs(G_T_b - G_T).max() <= 1e-12


def test_back_propagation_with_a_noisy_tip_moves_the_base_by_the_error():
    """With a measured tip off by a rigid error E, Eq. 15 returns E times the true chain."""
    arm = ArmModel.from_preset("paper", segments=20)
    T = random_local_T(arm, np.random.default_rng(5))
    G_T = arm.chain(T)
    E = make_T(exp_so3([0.0, 0.0, 0.0]), [0.001, -0.002, 0.0005])
    G_T_b = arm.back_propagate(E @ G_T[-1], T)
    assert np.allclose(G_T_b[0][:3, 3], [0.001, -0.002, 0.0005], atol=1e-12)


def test_exp_log_round_trip():
    rng = np.random.default_rng(6)
    w = rng.normal(0, 1, (200, 3))
    w *= (rng.uniform(0, np.pi - 1e-3, 200) / np.linalg.norm(w, axis=1))[:, None]
    w[:3] = [[1e-9, 0, 0], [0, 0, 0], [0, np.pi - 1e-5, 0]]
    assert np.abs(log_so3(exp_so3(w)) - w).max() <= 1e-8
    R = exp_so3(w)
    assert np.abs(R @ np.swapaxes(R, 1, 2) - np.eye(3)).max() <= 1e-12
    T = make_T(R, rng.normal(0, 1, (200, 3)))
    assert np.abs(inv_T(T) @ T - np.eye(4)).max() <= 1e-12


def test_paper_preset_figures():
    """DESIGN.md section 2: segment lengths 0.0797 .. 0.5594 m, 0.0149 m^3 each, h* = 0.1333 m."""
    arm = ArmModel.from_preset("paper", segments=20)
    assert arm.home_heights[0] == pytest.approx(0.0797, abs=1e-4)
    assert arm.home_heights[-1] == pytest.approx(0.5594, abs=1e-4)
    assert arm.length0 == pytest.approx(5.0, abs=1e-12)
    assert np.allclose(arm.volumes(arm.home_local_T()), 0.0149, atol=1e-4)
    assert np.allclose(arm.fold_height(), 0.1333, atol=1e-4)
    assert np.allclose(arm.radii(arm.home_local_T()), 0.25 * 0.95 ** np.arange(20))
    # segments 1-5 start squat, segment 6 sits on the fold
    gap = arm.home_heights - arm.fold_height()
    assert np.all(gap[:5] < 0) and abs(gap[5]) < 5e-4 and np.all(gap[6:] > 0)


def test_equal_length_preset():
    arm = ArmModel.from_preset("equal_length", segments=20)
    assert np.allclose(arm.home_heights, 0.25)
    v = arm.volumes(arm.home_local_T())
    assert np.all(np.diff(v) < 0)       # each keeps its own volume, shrinking with the radius


@pytest.mark.parametrize("preset", ["paper", "equal_length"])
def test_volumes_stay_constant_over_random_motions(preset):
    """Isovolumetric: after 200 random steps through forward kinematics every volume is unchanged."""
    arm = ArmModel.from_preset(preset, segments=20)
    rng = np.random.default_rng(8)
    v0 = arm.volumes(arm.home_local_T())
    T = arm.home_local_T()
    T[:, 2, 3] *= 1.3     # start every segment well off the fold
    for _ in range(200):
        step = make_T(exp_so3(rng.normal(0, 2e-3, (20, 3))), rng.normal(0, 1e-3, (20, 3)))
        legs = arm.leg_lengths(T @ step)
        T = arm.forward_local(legs, guess=T)
        assert np.abs(arm.volumes(T) / v0 - 1).max() <= 1e-12


def test_bad_presets_say_what_is_valid():
    with pytest.raises(ValueError, match="valid: paper, equal_length"):
        ArmModel.from_preset("spiral")
    with pytest.raises(ValueError, match="segments"):
        ArmModel.from_preset("paper", segments=0)
    with pytest.raises(ValueError, match=r"alpha must be in \(0, 1\]"):
        ArmModel.from_preset("paper", alpha=1.5)


def test_from_yaml_reads_the_ros_parameter_file(tmp_path):
    import pathlib

    cfg = pathlib.Path(__file__).resolve().parents[1] / "config" / "arm.yaml"
    arm = ArmModel.from_yaml(cfg)
    assert arm.N == 20 and arm.preset == "paper" and arm.alpha == 0.95
    bad = tmp_path / "bad.yaml"
    bad.write_text("/**:\n  ros__parameters:\n    arm:\n      segmnets: 3\n")
    with pytest.raises(ValueError, match="unknown arm parameter"):
        ArmModel.from_yaml(bad)


def test_straight_height_inverts_the_leg_length_and_bounds_the_reach():
    arm = ArmModel.from_preset("paper", segments=20)
    T = arm.home_local_T()
    T[:, 2, 3] = arm.straight_height(0.9)
    assert np.abs(arm.leg_lengths(T) - 0.9).max() <= 1e-12
    assert np.all(arm.heights(T) > arm.fold_height())          # the tall branch
    assert np.all(np.isnan(arm.straight_height(0.1)))           # shorter than any fold allows
    assert arm.max_length(0.9) == pytest.approx(arm.heights(T).sum())
