#!/usr/bin/env python3
"""The default run's animation: what it costs against the run, and the README's frame (docs/arm_frame.png).

    python scripts/animate_results.py                      # the ROS-free default run (scripts/simulate.py)
    python scripts/animate_results.py --graph              # the launcher's default run (scripts/launch_arm.py)
    python scripts/animate_results.py --graph --frame docs/arm_frame.png

Runs the default run (ellipse, switching, N = 20, dt = 1 ms; extra run options after ``--``), writes its
files and arm.gif into ``--output``, and prints the run's wall time, the time spent on the animation (frames
built and GIF written) and its share of the run's wall time, the frames and the GIF's size. With
``--frame PNG`` it also saves one frame of the GIF (``--frame-index``, default the middle one) as a PNG.
Time figures depend on the machine's load; run it on a quiet machine.
"""

import argparse
import os
import sys
import time

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))


def main(argv=None) -> int:
    from PIL import Image

    from octo_ros.cli.common import build_parser, settings_from_args
    from octo_ros.outputs import write_animation_of, write_outputs

    p = argparse.ArgumentParser(prog="animate_results", description=__doc__.splitlines()[0])
    p.add_argument("--graph", action="store_true", help="run through the node graph (launch_arm.py's default run)")
    p.add_argument("--output", default=None, help="directory for the run's files (default runs/animation[-graph])")
    p.add_argument("--frame", metavar="PNG", help="also save one frame of arm.gif as this PNG")
    p.add_argument("--frame-index", type=int, default=None, help="which frame (default: the middle one)")
    args, run_args = p.parse_known_args(argv)
    run_args = [a for a in run_args if a != "--"]
    out = args.output or ("runs/animation-graph" if args.graph else "runs/animation")
    s = settings_from_args(build_parser("animate_results", "").parse_args([*run_args, "--output", out, "--quiet"]))
    if args.graph:
        from octo_ros.launch import GraphOptions, run_graph

        result = run_graph(s, GraphOptions(quiet=True))
    else:
        from octo_ros.control import ArmController
        from octo_ros.sim import run

        result = run(s.arm, ArmController(s.arm, s.trajectory, s.controller_config), dt=s.dt,
                     time_limit=s.time_limit, info=s.info)
    write_outputs(s, result, out)
    t0 = time.perf_counter()
    anim = write_animation_of(s, result, os.path.join(out, "arm.gif"))
    spent = time.perf_counter() - t0
    wall = float(result.summary["wall_time_s"])
    size = os.path.getsize(anim["gif"])
    kind = "node graph, lock-step, in-process" if args.graph else "ROS-free"
    print(f"run ({kind}): {result.summary['steps']} steps, {result.summary['sim_time_s']:.3f} s simulated, "
          f"{wall:.2f} s wall")
    print(f"animation {anim['gif']}: {anim['frames']} frames, {size / 1e6:.2f} MB, written in {spent:.2f} s "
          f"= {100.0 * spent / wall:.1f} % of the run's wall time")
    if args.frame:
        with Image.open(anim["gif"]) as im:
            k = im.n_frames // 2 if args.frame_index is None else args.frame_index
            if not 0 <= k < im.n_frames:
                raise ValueError(f"argument --frame-index: {k} is not in 0..{im.n_frames - 1}")
            im.seek(k)
            os.makedirs(os.path.dirname(os.path.abspath(args.frame)), exist_ok=True)
            im.convert("RGB").save(args.frame, optimize=True)
        print(f"frame {k + 1}/{anim['frames']} of {anim['gif']} -> {args.frame} ({os.path.getsize(args.frame)} bytes)")
    return 0


if __name__ == "__main__":
    from octo_ros.cli.common import run_main

    raise SystemExit(run_main(main, prog="animate_results"))
