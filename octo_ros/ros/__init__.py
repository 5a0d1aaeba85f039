"""The ROS adapters the nodes share: names and QoS of the graph, wire codecs (CDR) of the per-cycle streams,
message <-> array conversions, input checks (guard), /diagnostics, the controller's typed report, node
parameters, executors, and the run record rebuilt from the graph's messages.

This layer imports rclpy and the message packages, and the ROS-free core below it; never the nodes, the
launcher, recording or the command line above it.
"""
