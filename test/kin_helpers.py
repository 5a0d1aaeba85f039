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


def random_saturation_problem(rng, trial):
    """A random problem of the leg-limit resolution (SNS): (N, task blocks (N, 3, 6), M (N, 6, 6), v (3,),
    locked (N,) bool or None (every third trial), lo, hi (N, 6)), the bounds between 0.2 and 1.2 times the peak
    leg rate of the minimum-norm solution, so that legs saturate."""
    N = int(rng.integers(1, 8))
    blocks = rng.normal(size=(N, 3, 6))
    M = rng.normal(size=(N, 6, 6)) + 3 * np.eye(6)
    v = rng.normal(size=3)
    locked = (rng.random(N) < 0.3) if trial % 3 == 0 else None
    if locked is not None and locked.all():
        locked[0] = False
    free = np.linalg.lstsq(np.hstack(list(blocks)), v, rcond=None)[0].reshape(N, 6)
    peak = np.max(np.abs(np.einsum("nij,nj->ni", M, free)))
    hi = np.full((N, 6), rng.uniform(0.2, 1.2) * peak)
    lo = -hi * rng.uniform(0.5, 1.0)
    return N, blocks, M, v, locked, lo, hi


def assert_saturation_valid(sat, blocks, M, v, lo, hi, locked, trial):
    """An SNS result meets the task it reports (Lambda xi = s v over the segments not locked) with every leg rate
    within its bounds, and is feasible exactly when unscaled."""
    moving = blocks if locked is None else blocks * ~locked[:, None, None]
    np.testing.assert_allclose(np.einsum("nij,nj->i", moving, sat.twists), sat.task_scale * v, atol=1e-9,
                               err_msg=f"trial {trial}")
    rates = np.einsum("nij,nj->ni", M, sat.twists)
    assert np.all(rates <= hi + 1e-9) and np.all(rates >= lo - 1e-9), trial
    assert sat.feasible == (sat.task_scale == 1.0)
