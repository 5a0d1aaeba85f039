#!/usr/bin/env python3
"""Run the ROS-free closed loop from a clean clone, without installing: see octo_ros/cli/simulate.py.

    python scripts/simulate.py --trajectory ellipse --controller switching
"""
import os
import sys

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from octo_ros.cli.common import run_main  # noqa: E402
from octo_ros.cli.simulate import main  # noqa: E402

if __name__ == "__main__":
    raise SystemExit(run_main(main))
