#!/usr/bin/env python
"""Where a saturated controller step goes (README, "Controller step"): the parts of the twist resolution timed one by
one on the steps of issue 13's benchmark run whose legs saturate.

Runs the ellipse (tracking, T = 2.5 s, N = 20, limits relative to the arm with v_max = 0.5 m/s, as
scripts/bench.py's ``bench_constrained_run``), records the inputs of every feasible step with saturated legs that
follows one (its SNS is warm-started), and then times on those same inputs, median over the steps of the median of
``--repeat`` calls: the whole resolution warm-started (as the controller runs it) and cold (``warm=None``), the SNS
alone both ways with its passes, and the parts around it. Run with numpy's OpenBLAS unthrottled and single-threaded:

    env -u OPENBLAS_CORETYPE -u OPENBLAS_L2_SIZE OPENBLAS_NUM_THREADS=1 python scripts/profile_step.py
"""
import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from octo_ros.control import ArmController, ControllerConfig, LegLimits  # noqa: E402
from octo_ros.control import controller as controller_module  # noqa: E402
from octo_ros.control.dls import damped_solve  # noqa: E402
from octo_ros.control.resolution import _limit_reason, apply_twists, predicted_tip, resolve_twist  # noqa: E402
from octo_ros.control.saturation import rate_bounds, saturate_in_null_space  # noqa: E402
from octo_ros.kinematics import ArmModel  # noqa: E402
from octo_ros.kinematics.jacobian import lever_arms, stack_blocks  # noqa: E402
from octo_ros.sim import ArmSimulator  # noqa: E402
from octo_ros.trajectories import get_trajectory  # noqa: E402


def bench_arm(n):
    """The arm of scripts/bench.py (alpha = 0.95^(19 / (N - 1)) beyond 30 segments)."""
    alpha = 0.95 if n <= 30 else 0.95 ** (19.0 / (n - 1))
    return ArmModel.from_preset("paper", segments=n, alpha=alpha)


def record(n=20, v_max=0.5, duration=2.5):
    """The resolve_twist arguments of the warm-started saturated steps of the run: list of (args, kwargs)."""
    arm = bench_arm(n)
    lim = LegLimits.for_arm(arm, v_max=v_max)
    cfg = ControllerConfig(mode="tracking", dt=1e-3, duration=duration, limits=lim)
    ctrl = ArmController(arm, get_trajectory("ellipse"), cfg)
    sim = ArmSimulator(arm, cfg.dt, limits=lim)
    steps = []

    def recording(*args, **kwargs):
        res = resolve_twist(*args, **kwargs)
        if kwargs.get("warm") is not None and res.saturated and res.feasible:
            steps.append((args, kwargs))
        return res

    controller_module.resolve_twist = recording
    try:
        while True:
            out = ctrl.step(sim.t, sim.G_T[-1], sim.local_T)
            if out.done or out.stopped or sim.t > 20.0:
                break
            sim.command(sim.t + sim.dt, out.leg_setpoints, out.leg_rates)
            sim.step_command()
    finally:
        controller_module.resolve_twist = resolve_twist
    return arm, steps


def per_step_median(steps, make, repeat):
    """Median over the steps of the median time of ``repeat`` calls of make(args, kwargs)(), microseconds."""
    meds = []
    for args, kwargs in steps:
        fn = make(args, kwargs)
        fn()
        times = []
        for _ in range(repeat):
            t0 = time.perf_counter()
            fn()
            times.append(time.perf_counter() - t0)
        meds.append(np.median(times))
    return 1e6 * float(np.median(meds))


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--repeat", type=int, default=20, help="calls per step and part (default 20)")
    args = ap.parse_args(argv)
    arm, steps = record()
    if not steps:
        print("no warm-started saturated step in the run")
        return 1

    def sns_parts(a, k):
        _, local_T, G_T, legs, v, dt, limits, gain = a[:8]
        M = arm.segment_inverse_jacobian(local_T)
        q0 = limits.band_rates(legs, gain)
        xi0 = np.einsum("nki,nk->ni", M, q0) if np.any(q0) else None
        lo, hi = rate_bounds(limits, legs, dt)
        return lever_arms(G_T), M, v, lo, hi, xi0

    def sns(warm):
        def make(a, k):
            p = sns_parts(a, k)
            return lambda: saturate_in_null_space(*p, warm=k["warm"] if warm else None)
        return make

    passes = {w: [] for w in (True, False)}
    for a, k in steps:
        for w in passes:
            passes[w].append(sns(w)(a, k)().iterations)

    def prediction(a, k):
        local_T, G_T = a[1], a[2]
        tw = resolve_twist(*a, **k).twists
        return lambda: predicted_tip(G_T[0], apply_twists(local_T, tw, a[5]))

    def exact_check(a, k):
        local_T, legs, dt, limits = a[1], a[3], a[5], a[6]
        tw = resolve_twist(*a, **k).twists

        def fn():
            legs_next = arm.leg_lengths(apply_twists(local_T, tw, dt))
            return _limit_reason(limits, legs, legs_next, (legs_next - legs) / dt)
        return fn

    rows = [
        ("whole resolution, warm-started (as run)", lambda a, k: lambda: resolve_twist(*a, **k)),
        ("whole resolution, cold (warm=None)", lambda a, k: lambda: resolve_twist(*a, **dict(k, warm=None))),
        ("SNS, warm-started", sns(True)),
        ("SNS, cold", sns(False)),
        ("lever arms + minimum-norm solve", lambda a, k: lambda: damped_solve(stack_blocks(lever_arms(a[2])), a[4])),
        ("M_i + bounds", lambda a, k: lambda: (arm.segment_inverse_jacobian(a[1]), rate_bounds(a[6], a[3], a[5]))),
        ("second-order prediction (predicted chain)", prediction),
        ("exact check (poses, leg lengths, limits)", exact_check),
    ]
    print(f"{len(steps)} warm-started saturated steps of the v_max = 0.5 m/s ellipse run, N = {arm.N}; SNS passes "
          f"per step: warm {np.mean(passes[True]):.2f}, cold {np.mean(passes[False]):.2f} (median over the steps "
          f"of the median of {args.repeat} calls)")
    for name, make in rows:
        print(f"  {name:<44} {per_step_median(steps, make, args.repeat):8.1f} us")
    return 0


if __name__ == "__main__":
    sys.exit(main())
