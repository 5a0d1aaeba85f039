"""Shared helpers of the kinematics tests: random poses on both branches of the fold, a bent arm."""
import numpy as np

from octo_ros.kinematics import ArmModel, exp_so3, make_T


def bent_arm(preset="paper", N=20, seed=3):
    """A bent, twisted arm on its tall branch (as scripts/bench.py's): (arm, local_T (N, 4, 4), G_T (N+1, 4, 4))."""
    arm = ArmModel.from_preset(preset, N)
    rng = np.random.default_rng(seed)
    T = arm.home_local_T()
    T[:, 2, 3] = np.maximum(arm.home_heights, 1.3 * arm.fold_height())
    T = T @ make_T(exp_so3(rng.normal(0, 0.08, (N, 3))), rng.normal(0, 0.005, (N, 3)))
    return arm, T, arm.chain(T)


def random_local_T(arm, rng, tilt=0.15, shift=0.15, lo=0.55, hi=1.8, fold_gap=0.15):
    """Random local poses: heights spread over both branches of the fold, kept ``fold_gap`` (relative)
    away from it; small random tilts and lateral shifts."""
    hstar = arm.fold_height()
    ratio = rng.uniform(lo, hi, arm.N)
    near = np.abs(ratio - 1.0) < fold_gap
    ratio[near] = np.where(ratio[near] < 1.0, 1.0 - fold_gap, 1.0 + fold_gap)
    h = hstar * ratio
    p = rng.normal(0.0, shift, (arm.N, 3)) * h[:, None]
    p[:, 2] = h
    R = exp_so3(rng.normal(0.0, tilt, (arm.N, 3)))
    return make_T(R, p)
