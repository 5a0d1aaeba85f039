#!/usr/bin/env python3
"""Rebuild a recorded run's summary.json, tip.csv, snapshots.png and tip_xyz.png from its bag alone.

    python scripts/replay_plot.py runs/ellipse.bag [--output DIR] [--animate] [--quiet]

BAG is the directory written by ``launch_arm.py --record DIR`` (or its .mcap file), complete or cut
short by a killed recorder. The files are those of ``scripts/simulate.py``; for a lock-step run they
equal the live run's (wall time aside). ``--animate`` also writes arm.gif (and arm.mp4 when ffmpeg is
present), with the live run's frames and the held and lost segments read from the bag's /diagnostics.
Bad input: one line on stderr, exit status 2.
"""

import argparse
import os
import sys

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))


class _Parser(argparse.ArgumentParser):
    def error(self, message):
        self.exit(2, f"{self.prog}: error: {' '.join(message.split())}\n")


def main(argv=None) -> int:
    from octo_ros.cli.common import animation_line, print_summary
    from octo_ros.recording.replay import replay_bag

    p = _Parser(prog="replay_plot", description=__doc__.splitlines()[0])
    p.add_argument("bag", metavar="BAG", help="bag directory (launch_arm.py --record DIR) or .mcap file")
    p.add_argument("--output", metavar="DIR", help="directory for the files (default: BAG_replay beside the bag)")
    p.add_argument("--animate", action="store_true",
                   help="also write arm.gif (and arm.mp4 when ffmpeg is on the PATH): the arm in 3-D over the run")
    p.add_argument("--quiet", action="store_true", help="print nothing but errors")
    args = p.parse_args(argv)
    if args.output and os.path.exists(args.output) and not os.path.isdir(args.output):
        raise ValueError(f"argument --output: '{args.output}' exists and is not a directory")
    rep = replay_bag(args.bag, args.output, animate=args.animate)
    if not args.quiet:
        b = rep.bag
        state = "complete" if b.complete else "cut short (recorder killed): read up to its last flushed chunk"
        print(f"bag {b.path}: {state}, {b.message_count} messages on {len(b.types)} topics")
        print_summary(rep.result.summary, sys.stdout)
        print(
            f"files in {os.path.dirname(str(rep.outputs['summary']))}: "
            + ", ".join(os.path.basename(str(v)) for v in rep.outputs.values())
        )
        if rep.animation is not None:
            print(animation_line(rep.animation, None))
    return 0


if __name__ == "__main__":
    from octo_ros.cli.common import run_main

    raise SystemExit(run_main(main, prog="replay_plot"))
