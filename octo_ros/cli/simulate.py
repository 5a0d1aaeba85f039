"""``simulate``: the ROS-free closed loop (controller + simulated arm) on one reference trajectory.

    python scripts/simulate.py --trajectory ellipse --controller switching
    python scripts/simulate.py --trajectory my_path.csv --controller tracking --duration 8 --output runs/mine

Prints progress (stderr) and a summary table (stdout), writes summary.json, tip.csv, snapshots.png and
tip_xyz.png (with ``--animate`` also arm.gif, and arm.mp4 when ffmpeg is present), and exits with 0 when
the run converged, 1 when it ended without converging (the stop reason on one line of stderr), 2 for bad
input, 130 when interrupted.
"""

from __future__ import annotations

import sys
from typing import Optional, Sequence

from octo_ros.cli.common import build_parser, finish_run, progress_printer, run_main, settings_from_args
from octo_ros.control import ArmController
from octo_ros.sim import run

PROG = "simulate"
DESCRIPTION = ("Run the octopus arm's tip controller on a reference trajectory in the ROS-free simulation "
               "(octo_ros.sim.run), print the metrics of DESIGN.md section 4 and write the run's files.")


def _simulate(argv: Optional[Sequence[str]]) -> int:
    parser = build_parser(PROG, DESCRIPTION)
    args = parser.parse_args(None if argv is None else list(argv))
    s = settings_from_args(args)
    controller = ArmController(s.arm, s.trajectory, s.controller_config)
    progress = None if s.quiet else progress_printer(sys.stderr)
    try:
        result = run(s.arm, controller, dt=s.dt, time_limit=s.time_limit, progress=progress, info=s.info)
    except ValueError as exc:  # not bad input any more: keep the traceback (run_main reports ValueError as input)
        raise RuntimeError(f"simulation failed: {exc}") from exc
    finally:
        if progress is not None:
            progress.done()
    rc = finish_run(s, result, PROG, animate=args.animate)
    if not s.quiet:
        print(_feasibility_line(result.summary))
    return rc


def _feasibility_line(summary: dict) -> str:
    """One line on the leg limits as constraints: infeasible (scaled) steps, saturated steps, the error over the
    feasible steps."""
    e, m = summary.get("rmse_feasible_m"), summary.get("max_error_feasible_m")
    err = "-" if e is None else f"{1e3 * e:.4g} mm rms, {1e3 * m:.4g} mm max"
    return (f"  feasibility: {summary.get('infeasible_steps', 0)} infeasible steps (task scaled), "
            f"{summary.get('saturated_steps', 0)} with legs saturated; tip error over the feasible steps {err}")


def main(argv: Optional[Sequence[str]] = None) -> int:
    """Entry point (console_scripts ``simulate = octo_ros.cli.simulate:main``): returns the exit status."""
    return run_main(lambda: _simulate(argv), prog=PROG)


if __name__ == "__main__":
    raise SystemExit(main())
