"""Shared helpers of the kinematics tests: random poses on both branches of the fold."""
import numpy as np

from octo_ros.kinematics import exp_so3, make_T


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
