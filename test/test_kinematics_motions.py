"""The paper's four motions of one segment (Section II-A), the fold, and the joint layout (DESIGN E1)."""
import numpy as np
import pytest

from octo_ros.kinematics import ArmModel, log_so3


def one_segment(height_factor, layout="octahedral"):
    arm = ArmModel.from_preset("paper", segments=1, layout=layout)
    T = arm.home_local_T()
    T[0, 2, 3] = arm.fold_height()[0] * height_factor
    return arm, T


def move(arm, T, dlegs):
    legs = arm.leg_lengths(T) + np.asarray(dlegs, dtype=float)
    return arm.forward_local(legs, guess=T)[0]


@pytest.mark.parametrize("sign", [1, -1])
def test_all_legs_together_elongate_or_shorten_above_the_fold(sign):
    arm, T = one_segment(2.0)
    d = 0.01 * sign
    T1 = move(arm, T, np.full(6, d))
    dz = T1[2, 3] - T[0, 2, 3]
    assert np.sign(dz) == sign and abs(dz) > 0.5 * abs(d)
    assert np.abs(T1[:2, 3]).max() < 1e-12 and np.abs(log_so3(T1[:3, :3])).max() < 1e-12
    r0, r1 = arm.radii(T)[0], arm.radii(T1[None])[0]
    assert np.sign(r0 - r1) == sign          # longer segment, thinner (isovolumetric)


def test_all_legs_longer_shortens_a_squat_segment():
    arm, T = one_segment(0.6)
    T1 = move(arm, T, np.full(6, 0.002))
    assert T1[2, 3] < T[0, 2, 3]
    assert arm.radii(T1[None])[0] > arm.radii(T)[0]


def test_legs_on_one_side_longer_bend():
    arm, T = one_segment(2.0)
    a, _ = arm.joint_points(T)
    side = a[0, :, 0] > 0                    # the base joints on the +x side (legs 5, 6)
    T1 = move(arm, T, np.where(side, 0.01, -0.01))
    w = log_so3(T1[:3, :3])
    assert abs(w[1]) > 0.02                  # tilts about y, away from the longer side
    assert w[1] < 0
    assert abs(w[2]) < 0.1 * abs(w[1])       # no twist


def test_alternate_legs_twist_about_z():
    arm, T = one_segment(2.0)
    T1 = move(arm, T, [0.005, -0.005] * 3)
    w = log_so3(T1[:3, :3])
    assert abs(w[2]) > 0.02
    assert np.abs(w[:2]).max() < 1e-9 * abs(w[2]) + 1e-12
    # "almost no translation": only the small height change of the twisted frustum
    assert np.abs(T1[:2, 3]).max() < 1e-12
    assert abs(T1[2, 3] - T[0, 2, 3]) < 0.1 * 0.005


def test_eq4_as_printed_has_rank_three_and_the_package_layout_rank_six():
    arm, T = one_segment(2.0, layout="paper_eq4")
    s = np.linalg.svd(arm.segment_inverse_jacobian(T)[0], compute_uv=False)
    assert np.sum(s > 1e-10 * s[0]) == 3
    arm6, T6 = one_segment(2.0)
    s6 = np.linalg.svd(arm6.segment_inverse_jacobian(T6)[0], compute_uv=False)
    assert np.sum(s6 > 1e-10 * s6[0]) == 6
    assert s6[-1] / s6[0] > 1e-3


def test_inverse_jacobian_is_singular_at_the_fold():
    """At h* a segment elongates with all legs locked: M loses rank (the fold)."""
    arm, T = one_segment(1.0)
    s = np.linalg.svd(arm.segment_inverse_jacobian(T)[0], compute_uv=False)
    assert s[-1] / s[0] < 1e-8
    # and legs a little shorter than at the fold have no pose at all
    legs = arm.leg_lengths(T) - 1e-3
    from octo_ros.kinematics import UnreachableLegsError
    with pytest.raises(UnreachableLegsError):
        arm.forward_local(legs, guess=T)
