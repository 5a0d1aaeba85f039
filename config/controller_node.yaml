# The controller node's own parameters (octo_ros/nodes/controller.py), in ROS 2 parameter-file format:
#   python -m octo_ros.nodes.controller --ros-args --params-file config/arm.yaml --params-file config/controller.yaml \
#       --params-file config/limits.yaml --params-file config/controller_node.yaml
# Its arm.*, controller.* and limits.* come from config/arm.yaml, controller.yaml and limits.yaml. What it does
# when a segment is lost, tip_vision falls silent or a target is out of reach within the leg limits (README,
# "Faults and limits"), and how it meets latency in real time (README, "Real time"). scripts/launch_arm.py reads
# this file too. The section is /** (every node; only the controller declares these names; stamp_tolerance, which
# the controller shares with the segments, tip_vision and the simulator, is in config/segment.yaml). tip_max_age
# is not listed: the launcher sets it for a late, slow or lossy camera unless it is given.
/**:
  ros__parameters:
    on_segment_loss: "hold"  # What to do while a segment is lost (a gap in the chain): hold (the whole arm still) or continue (track with the segments still heard, the lost one held). (one of: hold, continue)
    tip_timeout: 1.0  # Hold the arm when a state's tip pose has not come this long after its chain (tip_vision silent), wall s. (>= 0.01)
    chain_timeout: 1.0  # Listen to segment N-1's chain when segment N's has not come this long while tip poses keep coming; use it (gap at N) once it has been ahead this long, wall s. (>= 0.01)
    stuck_time: 0.5  # Report a target as unreachable within the leg limits when the steps have been scaled by the limits this long without the tip error falling by 1 %, sim s. (>= 0)
    command_horizon: 10  # Set-points per leg command (trajectory_msgs/JointTrajectory points, one tick apart): the first for the tick the command acts over, the others the step's twists continued along their trend, so that the arm runs on through up to this many ticks minus one of late or lost commands. ([1, 20])
    tip_filter_tau: 0.0  # Time constant of the low-pass filter on the base frame the camera's tip poses give (Eq. 15 at their stamps), sim s: > 0 averages a noisy camera out (a fixed base); 0 uses each measurement as it is. Only with tip_max_age > 0. ([0, 60])
    tracking_start_margin: 3  # Real time with latency_compensation: ticks the tracking reference waits at its start point once the tip is there. The commands of the wait hold the start and then carry the first tracking step, so that a first tracking command up to this many ticks late costs nothing (the reference leaves at full speed, the commands before it are at rest: one that late left the arm a tick of the reference behind). 0: no wait; lock-step never waits. ([0, 50])
    latency_compensation: true  # Step the controller on the arm predicted at the tick its command will act (the measured latency and the commands in flight: a Smith predictor, octo_ros.control.latency); false: every command is computed for the state it answers. Lock-step has no latency, so this changes nothing there.
    progress_file: ""  # Where the controller keeps its progress (the waypoint, the tracking phase's time, done: octo_ros.control.progress), JSON; a controller started again with the same file resumes there instead of starting its task over ("": none; the launcher gives one per run). [read-only]
    progress_period: 0.1  # Sim s between two writes of an unchanged progress (a change is written at once). (>= 0.001)
