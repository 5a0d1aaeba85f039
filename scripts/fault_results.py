#!/usr/bin/env python3
"""Issue 12's fault targets, run as a user runs them: ``launch_arm.py`` with ``--fault`` at N = 20 (paper preset,
ellipse, tracking, T = 6 s, dt = 10 ms, lock-step), in one process and with ``--processes``, one run per case:

- segment_05 killed (SIGKILL in ``--processes``, destroyed in one process) under ``--on-segment-loss hold`` and
  ``continue``, then respawned;
- segment_05 frozen for 2 s (SIGSTOP / SIGCONT; off the executor in one process), ``continue``;
- the controller killed, then respawned (it resumes from its progress file);
- tip_vision killed, then respawned.

For each: converged, the first report on /diagnostics naming the node (who, wall s after the fault; the launcher's
own line for an exit), the tip error while the fault lasted and in the second after tracking resumed (mm), how far
the tip travelled meanwhile (mm: a held arm stands still), when tracking resumed (wall s after the fault), and
whether the record is complete (summary.json, tip.csv with every recorded step).

    python scripts/fault_results.py [--segments 20] [--mode in-process|processes] [--json FILE]
"""
import argparse
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]

def cases(segments):
    """[(name, launcher arguments)]: the segment is segment_05 (the last one of a shorter arm)."""
    seg = f"segment_{min(5, segments):02d}"
    return [
        (f"{seg} killed, hold", ["--on-segment-loss", "hold", "--fault", f"kill:{seg}@2.0"]),
        (f"{seg} killed, continue", ["--on-segment-loss", "continue", "--fault", f"kill:{seg}@2.0"]),
        (f"{seg} frozen 2 s, continue", ["--on-segment-loss", "continue", "--fault", f"freeze:{seg}@2.0+2.0"]),
        ("controller killed", ["--fault", "kill:controller@2.0"]),
        ("tip_vision killed", ["--fault", "kill:tip_vision@2.0"]),
    ]


MODES = {"in-process": [], "processes": ["--processes"]}


def run_case(segments, mode, args, duration=6.0):
    """One launcher run; returns the row of figures (see the module docstring)."""
    with tempfile.TemporaryDirectory(prefix="octo_faults_") as d:
        out = Path(d) / "run"
        cmd = [sys.executable, str(REPO / "scripts" / "launch_arm.py"), "--segments", str(segments), "--controller",
               "tracking", "--duration", str(duration), "--dt", "0.01", "--quiet", "--output", str(out),
               *MODES[mode], *args]
        p = subprocess.run(cmd, capture_output=True, text=True, timeout=600, env=dict(os.environ))
        summary_path = out / "summary.json"
        if not summary_path.is_file():
            return {"error": (p.stderr.strip().splitlines() or ["no output"])[-1][:200]}
        s = json.loads(summary_path.read_text())
        tip = np.loadtxt(out / "tip.csv", delimiter=",", skiprows=1, ndmin=2)
    (f,) = s["faults"]
    t = tip[:, 0]
    stop = f["resumed_s"] if f["resumed_s"] is not None else t[-1]
    during = (t >= f["applied_s"]) & (t <= stop)
    path = tip[during, 1:4]
    travel = float(np.linalg.norm(np.diff(path, axis=0), axis=1).sum()) if len(path) > 1 else 0.0
    first = f["detected"][0] if f["detected"] else None
    return {"converged": s["converged"], "stop_reason": s["stop_reason"],
            "first_report": None if first is None else f"{first['by']} {first['after_s']:.2f} s",
            "reports": [f"{d['by']} {d['after_s']:.2f} s" for d in f["detected"]],
            "tip_error_during_mm": f["tip_error_during_mm"], "tip_error_after_mm": f["tip_error_after_mm"],
            "tip_travel_during_mm": round(1e3 * travel, 3), "resumed_after_s": f["resumed_after_s"],
            "record_complete": bool(s["steps"] > 0 and len(t) == s["steps"] + 1),   # every step and state 0
            "steps": s["steps"], "rmse_time_mm": None if s["rmse_time_m"] is None else 1e3 * s["rmse_time_m"]}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--segments", type=int, default=20, help="N (default 20)")
    ap.add_argument("--mode", choices=sorted(MODES), action="append", help="only this mode (repeatable)")
    ap.add_argument("--json", help="write the rows to this JSON file")
    a = ap.parse_args(argv)
    rows = []
    print(f"| mode | fault (N = {a.segments}) | converged | first report | tip error during / after (mm) | "
          "tip travel during (mm) | resumed after (wall s) | record complete |")
    print("|---|---|---|---|---|---|---|---|")
    for mode in a.mode or list(MODES):
        for name, args in cases(a.segments):
            r = run_case(a.segments, mode, args)
            r.update(mode=mode, case=name)
            rows.append(r)
            if "error" in r:
                print(f"| {mode} | {name} | failed: {r['error']} | | | | | |")
                continue
            conv = "yes" if r["converged"] else f"no ({r['stop_reason'][:60]})"
            print(f"| {mode} | {name} | {conv} | {r['first_report']} | {r['tip_error_during_mm']} / "
                  f"{r['tip_error_after_mm']} | {r['tip_travel_during_mm']:.1f} | {r['resumed_after_s']} | "
                  f"{'yes' if r['record_complete'] else 'no'} |",
                  flush=True)
    if a.json:
        Path(a.json).write_text(json.dumps(rows, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
