# Real time: the ticks a late simulator callback steps reach the segments too (README, "Real time"), e.g.
#   python scripts/launch_arm.py --realtime --controller tracking --dt 0.01 --config config/examples/publish_skipped.yaml
# The simulator publishes the joint states of up to 7 ticks it stepped before the newest (after the newest /clock);
# each segment holds up to 8 joint states, solves those behind the ROS clock in order and publishes the newest.
# Both declare the parameter: this /** section sets it for every node. Off by default (measured: README).
/**:
  ros__parameters:
    publish_skipped: true
