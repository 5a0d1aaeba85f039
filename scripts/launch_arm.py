#!/usr/bin/env python3
"""Run the closed loop through the ROS 2 node graph from a clean clone, without installing: see
octo_ros/cli/launch_arm.py.

    python scripts/launch_arm.py                      # 20 segments, ellipse, switching, nodes in-process
    python scripts/launch_arm.py --processes          # one OS process per node over DDS
"""
import os
import sys

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

if __name__ == "__main__":
    from octo_ros.launch import child  # noqa: E402

    child.prestart(sys.argv[1:])         # --processes: the node processes' fork server imports meanwhile

from octo_ros.cli.launch_arm import main  # noqa: E402

if __name__ == "__main__":
    raise SystemExit(main())
