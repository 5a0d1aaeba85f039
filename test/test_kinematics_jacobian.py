"""The exact tip Jacobian and the segment inverse Jacobian against central finite differences
(the robotics-toolbox-python test_jacob.py habit)."""
import numpy as np
import pytest

from octo_ros.kinematics import ArmModel, exp_so3, make_T

from kin_helpers import random_local_T

CASES = [(preset, n) for preset in ("paper", "equal_length") for n in (1, 7, 20)]


def fd_tip_jacobian(arm, local_T, eps=1e-5):
    """Central differences of p_tip(Q) through forward_local (warm) and chain."""
    legs = arm.leg_lengths(local_T)
    J = np.zeros((3, 6 * arm.N))
    for j in range(6 * arm.N):
        d = np.zeros(6 * arm.N)
        d[j] = eps
        tp = arm.chain(arm.forward_local(legs + d.reshape(arm.N, 6), guess=local_T, tol=1e-14))[-1, :3, 3]
        tm = arm.chain(arm.forward_local(legs - d.reshape(arm.N, 6), guess=local_T, tol=1e-14))[-1, :3, 3]
        J[:, j] = (tp - tm) / (2 * eps)
    return J


@pytest.mark.parametrize("preset,n", CASES)
def test_tip_jacobian_matches_finite_differences(preset, n):
    arm = ArmModel.from_preset(preset, segments=n)
    rng = np.random.default_rng(100 + n)
    local_T = random_local_T(arm, rng)
    branches = arm.branch(local_T)
    if n >= 7:
        assert set(branches) == {-1, 1}, "the test poses must visit both branches of the fold"
    J = arm.tip_jacobian(local_T)
    Jn = fd_tip_jacobian(arm, local_T)
    assert J.shape == (3, 6 * n)
    rel = np.linalg.norm(J - Jn) / np.linalg.norm(Jn)
    assert rel <= 1e-6, rel
    # column by column too: no column may be wrong while the norm hides it
    col_rel = np.linalg.norm(J - Jn, axis=0) / np.linalg.norm(Jn, axis=0).max()
    assert col_rel.max() <= 1e-6


def test_frozen_radius_jacobian_is_the_papers_approximation():
    """Eq. 11 with constant radii misses the radius coupling of Eq. 7 (DESIGN.md E5): off by percent."""
    arm = ArmModel.from_preset("paper", segments=20)
    local_T = random_local_T(arm, np.random.default_rng(7))
    J = arm.tip_jacobian(local_T)
    Jf = arm.tip_jacobian(local_T, frozen_radii=True)
    rel = np.linalg.norm(Jf - J) / np.linalg.norm(J)
    assert 0.01 < rel < 0.5


def test_segment_inverse_jacobian_matches_finite_differences():
    """dL = M xi for the twist convention p' = v, R' = [w] R, radius coupling included."""
    arm = ArmModel.from_preset("paper", segments=7)
    local_T = random_local_T(arm, np.random.default_rng(3))
    M = arm.segment_inverse_jacobian(local_T)
    eps = 1e-6
    Mn = np.zeros_like(M)
    for j in range(6):
        xi = np.zeros((arm.N, 6))
        xi[:, j] = eps
        plus = make_T(exp_so3(xi[:, 3:]) @ local_T[:, :3, :3], local_T[:, :3, 3] + xi[:, :3])
        minus = make_T(exp_so3(-xi[:, 3:]) @ local_T[:, :3, :3], local_T[:, :3, 3] - xi[:, :3])
        Mn[:, :, j] = (arm.leg_lengths(plus) - arm.leg_lengths(minus)) / (2 * eps)
    assert np.abs(M - Mn).max() <= 1e-8 * np.abs(Mn).max()
    # J_i of Eq. 11 is its inverse
    Ji = arm.segment_jacobian(local_T)
    assert np.allclose(Ji @ M, np.eye(6), atol=1e-9)


def test_angular_rows_match_finite_differences():
    """The 6 x 6N [J_v; J_w]: angular rows against differences of the tip rotation."""
    arm = ArmModel.from_preset("equal_length", segments=5)
    local_T = random_local_T(arm, np.random.default_rng(11))
    J6 = arm.tip_jacobian(local_T, angular=True)
    legs = arm.leg_lengths(local_T)
    R0 = arm.chain(local_T)[-1, :3, :3]
    eps = 1e-6
    for j in range(0, 6 * arm.N, 5):
        d = np.zeros(6 * arm.N)
        d[j] = eps
        Rp = arm.chain(arm.forward_local(legs + d.reshape(-1, 6), guess=local_T, tol=1e-14))[-1, :3, :3]
        Rm = arm.chain(arm.forward_local(legs - d.reshape(-1, 6), guess=local_T, tol=1e-14))[-1, :3, :3]
        W = (Rp - Rm) / (2 * eps) @ R0.T      # = [w]
        w = np.array([W[2, 1], W[0, 2], W[1, 0]])
        assert np.allclose(J6[3:, j], w, atol=1e-6 * np.abs(J6[3:]).max())


def test_jacobian_accepts_back_propagated_poses():
    """tip_jacobian with G_T from Eq. 15 equals the one from the chain (what the controller uses)."""
    arm = ArmModel.from_preset("paper", segments=20)
    local_T = random_local_T(arm, np.random.default_rng(5))
    G_T = arm.chain(local_T)
    J1 = arm.tip_jacobian(local_T)
    J2 = arm.tip_jacobian(local_T, G_T=arm.back_propagate(G_T[-1], local_T))
    assert np.abs(J1 - J2).max() <= 1e-12 * np.abs(J1).max()
