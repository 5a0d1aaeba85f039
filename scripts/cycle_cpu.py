#!/usr/bin/env python3
"""CPU time per lock-step cycle of the node graph in one process: two launcher runs of different length
(``--controller tracking --dt 0.01``, default 2 s and 6 s), the difference of their CPU times (user + system,
every thread) over the difference of their steps, so that start-up cancels out.

    env -u OPENBLAS_CORETYPE -u OPENBLAS_L2_SIZE python scripts/cycle_cpu.py [--segments 20] [ROOT]
    env -u OPENBLAS_CORETYPE -u OPENBLAS_L2_SIZE python scripts/cycle_cpu.py --against OTHER [--rounds 8] [ROOT]

ROOT: the checkout whose scripts/launch_arm.py runs (default this one). ``--against OTHER``: the same figure for
ROOT and for the checkout OTHER measured side by side, their runs started together (each on its own ROS domain,
one core each of the 2), ``--rounds`` times: the machine's slow spells then fall on both, and the ratio of the
two is steadier than figures taken one after the other (on this machine back-to-back runs of one checkout
differ by up to 2x). Prints each round and the median ratio ROOT / OTHER.
"""
import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path


def _start(root, segments, duration, out, domain):
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    return subprocess.Popen([sys.executable, str(Path(root) / "scripts" / "launch_arm.py"), "--segments",
                             str(segments), "--controller", "tracking", "--duration", str(duration), "--dt", "0.01",
                             "--quiet", "--output", out], stdout=subprocess.DEVNULL, env=env)


def _runs(roots, segments, duration, domains):
    """Launcher runs of every root at once: [(CPU s, steps)] in the order of ``roots``."""
    with tempfile.TemporaryDirectory() as d:
        outs = [str(Path(d) / f"run{k}") for k in range(len(roots))]
        started = [_start(r, segments, duration, o, dom) for r, o, dom in zip(roots, outs, domains)]
        procs = {p.pid: k for k, p in enumerate(started)}
        cpu = {}
        while procs:
            pid, status, usage = os.wait4(-1, 0)
            if pid in procs:
                k = procs.pop(pid)
                if os.waitstatus_to_exitcode(status) != 0:
                    for p in started:            # the other run is of no use alone
                        if p.pid in procs:
                            p.kill()
                            p.wait()
                    raise SystemExit(f"cycle_cpu: the run of {roots[k]} failed (exit code "
                                     f"{os.waitstatus_to_exitcode(status)}): python {roots[k]}/scripts/launch_arm.py")
                cpu[k] = usage.ru_utime + usage.ru_stime
        return [(cpu[k], json.loads((Path(outs[k]) / "summary.json").read_text())["steps"])
                for k in range(len(roots))]


def cycle_ms(roots, segments, domains):
    """CPU ms per lock-step cycle of each root (runs of 2 s and 6 s, each pair started together)."""
    short, long_ = _runs(roots, segments, 2.0, domains), _runs(roots, segments, 6.0, domains)
    return [1e3 * (c2 - c1) / (k2 - k1) for (c1, k1), (c2, k2) in zip(short, long_)], short, long_


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("root", nargs="?", default=str(Path(__file__).resolve().parents[1]))
    ap.add_argument("--segments", type=int, default=20)
    ap.add_argument("--against", metavar="OTHER", help="a second checkout, measured side by side with ROOT")
    ap.add_argument("--rounds", type=int, default=8, help="side-by-side rounds with --against (default 8)")
    args = ap.parse_args(argv)
    domain = int(os.environ.get("ROS_DOMAIN_ID", "0") or 0)
    if args.against is None:
        (ms,), (s1,), (s2,) = cycle_ms([args.root], args.segments, [domain])
        print(f"CPU per lock-step cycle: {ms:.2f} ms (N = {args.segments}; {s1[1]} and {s2[1]} steps, "
              f"{s1[0]:.1f} and {s2[0]:.1f} s CPU)")
        return 0
    ratios = []
    for r in range(1, args.rounds + 1):
        (a, b), _, _ = cycle_ms([args.root, args.against], args.segments, [domain, (domain + 1) % 233])
        ratios.append(a / b)
        print(f"round {r}: {a:.2f} ms against {b:.2f} ms (ratio {a / b:.3f})", flush=True)
    print(f"CPU per lock-step cycle, {args.root} / {args.against}: median ratio {statistics.median(ratios):.3f} "
          f"over {len(ratios)} rounds (N = {args.segments}; min {min(ratios):.3f}, max {max(ratios):.3f})")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
