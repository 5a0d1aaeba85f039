# The tip_vision node (octo_ros/nodes/tip_vision.py), in ROS 2 parameter-file format:
#   python -m octo_ros.nodes.tip_vision --ros-args --params-file config/tip_vision.yaml
# Every effect is off by default: the measurement is the simulator's ground truth. scripts/launch_arm.py
# reads this file too (e.g. noise_position: 0.001 for 1 mm of camera noise per axis). The section is /**
# (every node; only tip_vision declares these names, qos_depth is shared by every node of the graph;
# stamp_tolerance is in config/segment.yaml).
/**:
  ros__parameters:
    noise_position: 0.0  # Standard deviation of the position noise per axis, m. (>= 0)
    noise_orientation: 0.0  # Standard deviation of the orientation noise per axis of the rotation vector, rad. (>= 0)
    seed: 0  # Seed of the noise and dropout generator. (>= 0)
    rate: 0.0  # Measurements per simulated second, Hz (0: one per ground-truth pose). (>= 0)
    latency: 0.0  # Delay between taking and publishing a measurement, sim s. (>= 0)
    dropout: 0.0  # Probability that a measurement is lost. ([0, 1])
    qos_depth: 100  # Depth of every reliable keep-last stream. ([2, 100000]) [read-only]
