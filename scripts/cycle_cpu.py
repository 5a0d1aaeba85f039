#!/usr/bin/env python3
"""CPU time per lock-step cycle of the node graph in one process: two launcher runs of different length
(``--controller tracking --dt 0.01``, default 2 s and 6 s), the difference of their CPU times (user + system,
every thread) over the difference of their steps, so that start-up cancels out.

    env -u OPENBLAS_CORETYPE -u OPENBLAS_L2_SIZE python scripts/cycle_cpu.py [--segments 20] [ROOT]

ROOT: the checkout whose scripts/launch_arm.py runs (default this one), e.g. an older worktree to compare.
"""
import argparse
import json
import resource
import subprocess
import sys
import tempfile
from pathlib import Path


def _run(root, segments, duration):
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    with tempfile.TemporaryDirectory() as d:
        subprocess.run([sys.executable, str(Path(root) / "scripts" / "launch_arm.py"), "--segments", str(segments),
                        "--controller", "tracking", "--duration", str(duration), "--dt", "0.01", "--quiet",
                        "--output", d], check=True, stdout=subprocess.DEVNULL)
        steps = json.loads((Path(d) / "summary.json").read_text())["steps"]
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    return after.ru_utime + after.ru_stime - before.ru_utime - before.ru_stime, steps


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("root", nargs="?", default=str(Path(__file__).resolve().parents[1]))
    ap.add_argument("--segments", type=int, default=20)
    args = ap.parse_args(argv)
    (c1, k1), (c2, k2) = _run(args.root, args.segments, 2.0), _run(args.root, args.segments, 6.0)
    print(f"CPU per lock-step cycle: {1e3 * (c2 - c1) / (k2 - k1):.2f} ms (N = {args.segments}; {k1} and {k2} steps, "
          f"{c1:.1f} and {c2:.1f} s CPU)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
