# Every segment_NN node (octo_ros/nodes/segment.py), in ROS 2 parameter-file format:
#   python -m octo_ros.nodes.segment --ros-args --params-file config/arm.yaml --params-file config/segment.yaml \
#       -p index:=5
# The index (1..N) is given per node (-p index:=NN); arm.* comes from config/arm.yaml. The section applies
# to every node (/**): only segments declare these names. scripts/launch_arm.py reads this file too.
/**:
  ros__parameters:
    neighbour_timeout: 0.05  # A neighbour whose newest pose is this far behind our own state is reported as lagging, sim s. (>= 0)
    silence_timeout: 2.0  # A neighbour not heard from for this long while our own joint states keep coming is reported as silent, wall s. (>= 0.01)
    watch_period: 0.5  # Period of the neighbour watch, wall s. (>= 0.01)
