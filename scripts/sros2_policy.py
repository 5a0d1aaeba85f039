#!/usr/bin/env python3
"""Write the SROS2 policy of the node graph (one enclave per node): see octo_ros/ros/sros2.py.

    python scripts/sros2_policy.py --segments 20 --namespace /octo --output config/sros2/octo_policy.xml
"""
import os
import sys

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from octo_ros.ros.sros2 import main  # noqa: E402

if __name__ == "__main__":
    raise SystemExit(main())
