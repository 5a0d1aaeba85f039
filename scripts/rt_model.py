#!/usr/bin/env python3
"""The ROS-free model of the real-time loop (octo_ros.sim.delayed): command semantics x commands lost.

The package's controller and simulator, the command computed from state k acting over [t_{k+d}, t_{k+d+1}),
a fraction of commands lost at random; prints the table of DESIGN.md section 7 (rms of the tip error in time,
unreachable-leg steps) and, with --json, writes every run's summary. With ``--drop-after-switch K ...``
(switching) the columns lose instead the K commands after each waypoint switch, from the step after it
(:class:`~octo_ros.sim.delayed.DropAfterSwitch`), for the set-point rows with prediction; with ``--burst K ...``
the columns lose K commands in a row in every 37 steps after regulation (a stall of the graph's process,
:class:`~octo_ros.sim.delayed.LostBursts`), for the same rows.

    python scripts/rt_model.py                       # dt = 10 ms, ellipse, tracking, N = 20, d = 1
    python scripts/rt_model.py --delay 2 --json runs/rt_model.json
    python scripts/rt_model.py --controller switching --drop-after-switch 1 2 3
    python scripts/rt_model.py --burst 0 4 6 9
"""
import argparse
import json
import os
import sys

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from octo_ros.control import ArmController, ControllerConfig  # noqa: E402
from octo_ros.kinematics import ArmModel  # noqa: E402
from octo_ros.sim.delayed import DropAfterSwitch, LostBursts, run_delayed  # noqa: E402
from octo_ros.trajectories import BUILTIN_NAMES, get_trajectory  # noqa: E402

#: (label, run_delayed keywords); delay is added from the command line except for lock-step
ROWS = [
    ("lock-step (no latency)", dict(delay=0)),
    ("bare rates, re-applied when none came", dict(semantics="rates", predict=False)),
    ("set-points, no prediction", dict(semantics="setpoints", predict=False)),
    ("rates, controller predicts the state at t_a", dict(semantics="rates", predict=True)),
    ("set-points, controller predicts (H = 1)", dict(semantics="setpoints", predict=True, horizon=1)),
    ("set-points, controller predicts (H = 2)", dict(semantics="setpoints", predict=True, horizon=2)),
    ("set-points, controller predicts (H = 3)", dict(semantics="setpoints", predict=True, horizon=3)),
    ("set-points, controller predicts (H = 5)", dict(semantics="setpoints", predict=True, horizon=5)),
    ("set-points, controller predicts (H = 10)", dict(semantics="setpoints", predict=True, horizon=10)),
    ("set-points, controller predicts (H = 20)", dict(semantics="setpoints", predict=True, horizon=20)),
    ("set-points, feed-forward actuators, predicts (H = 1)",
     dict(semantics="setpoints", predict=True, horizon=1, actuator_mode="feedforward")),
]


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--trajectory", default="ellipse", choices=BUILTIN_NAMES)
    ap.add_argument("--controller", default="tracking", choices=("tracking", "switching"))
    ap.add_argument("--segments", type=int, default=20)
    ap.add_argument("--preset", default="paper", choices=("paper", "equal_length"))
    ap.add_argument("--dt", type=float, default=0.01, help="tick, s (default 0.01)")
    ap.add_argument("--duration", type=float, default=5.0, help="tracking duration T, s (default 5)")
    ap.add_argument("--delay", type=int, default=1, help="ticks d between a state and its command (default 1)")
    ap.add_argument("--loss", type=float, nargs="+", default=[0.0, 0.05], help="fractions of commands lost")
    ap.add_argument("--seeds", type=int, default=1, help="loss seeds averaged per cell (default 1)")
    ap.add_argument("--drop-after-switch", type=int, nargs="+", metavar="K",
                    help="switching: lose the K commands after each waypoint switch (columns), not at random")
    ap.add_argument("--burst", type=int, nargs="+", metavar="K",
                    help="lose K commands in a row in every 37 steps after regulation (columns), not at random")
    ap.add_argument("--time-limit", type=float, default=30.0)
    ap.add_argument("--json", metavar="FILE", help="write every run's summary")
    args = ap.parse_args(argv)
    if args.drop_after_switch is not None and (args.controller != "switching" or min(args.drop_after_switch) < 0):
        ap.error("--drop-after-switch takes whole numbers >= 0 and --controller switching")
    if args.burst is not None and (args.drop_after_switch is not None or not all(0 <= k <= 37 for k in args.burst)):
        ap.error("--burst takes whole numbers in [0, 37], and not with --drop-after-switch")
    drops = args.drop_after_switch
    bursts = args.burst

    arm = ArmModel.from_preset(args.preset, segments=args.segments)
    cfg = dict(mode=args.controller, dt=args.dt, duration=args.duration)
    metric = "rmse_time_m" if args.controller == "tracking" else "rmse_curve_m"
    print(f"N = {arm.N}, {args.preset}, {args.trajectory}, {args.controller}, dt = {1e3 * args.dt:g} ms, "
          f"d = {args.delay} tick(s); cells: {metric} [max error] (unreachable-leg steps)")
    columns = drops if drops is not None else bursts if bursts is not None else args.loss
    what = ("{} lost after each switch" if drops is not None else "{} lost in a row" if bursts is not None
            else None)
    head = f"{'command semantics':55s}" + "".join(
        f"{f'{100 * x:g} % lost' if what is None else what.format(x):>32s}" for x in columns)
    print(head)
    print("-" * len(head))
    records = []
    rows = ROWS if what is None else [(label, kw) for label, kw in ROWS
                                        if kw.get("semantics") == "setpoints" and kw.get("predict")
                                        and "actuator_mode" not in kw]
    for label, kw in rows:
        kw = dict(kw)
        kw.setdefault("delay", args.delay)
        cells = []
        for column in columns:
            loss = column if what is None else 0.0
            if kw["delay"] == 0 and loss > 0:
                cells.append(f"{'—':>32s}")
                continue
            vals, worst, unreach = [], 0.0, 0
            for seed in range(args.seeds if loss > 0 else 1):
                ctrl = ArmController(arm, get_trajectory(args.trajectory), ControllerConfig(**cfg))
                drop = (DropAfterSwitch(column) if drops is not None else LostBursts(column) if bursts is not None
                        else None)
                res = run_delayed(arm, ctrl, loss=loss, seed=seed, time_limit=args.time_limit, drop=drop,
                                  info={"trajectory": args.trajectory, "row": label}, **kw)
                s = res.summary
                records.append(s)
                vals.append(s[metric] if s[metric] is not None else float("nan"))
                worst = max(worst, s["max_error_m"] or 0.0)
                unreach += s["unreachable_steps"]
                if not res.converged:
                    label_note = f" [{res.stop_reason[:40]}]"
                    case = f"loss {loss:g}, seed {seed}" if what is None else what.format(column)
                    print(f"  note: {label}, {case}: not converged{label_note}")
            mean = sum(vals) / len(vals)
            cells.append(f"{f'{1e3 * mean:.4g} mm [{1e3 * worst:.3g}] ({unreach})':>32s}")
        print(f"{label:55s}" + "".join(cells))
    if args.json:
        os.makedirs(os.path.dirname(os.path.abspath(args.json)), exist_ok=True)
        with open(args.json, "w") as f:
            json.dump([{k: v for k, v in r.items() if k != "dwell"} for r in records], f, indent=1)
        print(f"wrote {args.json}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
