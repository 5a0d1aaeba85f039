# Every segment_NN node (octo_ros/nodes/segment.py), in ROS 2 parameter-file format:
#   python -m octo_ros.nodes.segment --ros-args --params-file config/arm.yaml --params-file config/segment.yaml \
#       -p index:=5
# The index (1..N) is given per node (-p index:=NN); arm.* comes from config/arm.yaml. The section applies
# to every node (/**): only segments declare these names but stamp_tolerance, which every node that checks
# stamps shares (tip_vision, the controller, the simulator in real time; declared once, octo_ros/ros/params.py)
# and reads from here. scripts/launch_arm.py reads this file too. Its realtime (read-only: solve the pose as the
# simulator's real-time step does) is the simulator's, from config/controller.yaml; the launcher's --realtime sets it.
/**:
  ros__parameters:
    neighbour_timeout: 0.05  # A neighbour whose newest pose is this far behind our own state is reported as lagging, sim s. (>= 0)
    silence_timeout: 0.25  # A neighbour not heard from (pose, heartbeat or chain) for this long is reported as silent, wall s. (>= 0.01)
    bridge_timeout: 0.5  # The segment below silent this long: relay the chain with a gap there (bridging it), wall s. (>= 0.01)
    startup_grace: 3.0  # A neighbour never heard yet is reported only after this long since our first state (start-up discovery; it is never bridged), wall s. (>= 0)
    watch_period: 0.05  # Period of the neighbour watch, wall s. (>= 0.01)
    pose_file: ""  # Where the segment keeps its last pose (JSON, written when it changes side of the fold and every second); started again with the same file, its first pose is solved from there instead of from home, so that it lands on the side of the fold it was on ("": none; the launcher gives one per segment and run). [read-only]
    lost_after: 5  # States in a row whose legs get no pose before this segment counts itself lost: its chain then goes on with a gap at it (the controller holds or continues, its on_segment_loss, and tells it where it believes it is, on its pose_hint); the states before get no chain, as late ones (the commands in flight cover them). ([1, 1000])
    stamp_tolerance: 0.5  # A message stamped more than this ahead of the ROS clock is rejected as from the future (keep it above the simulator's clock_period), sim s. (>= 0)
