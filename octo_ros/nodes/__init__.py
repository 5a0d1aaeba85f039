"""The ROS 2 node graph of the arm (DESIGN.md section 3): thin rclpy wrappers around the ROS-free library.

Nodes (namespace ``/octo`` by default; every topic name below is relative to it except ``/clock`` and
``/diagnostics``):

===================  =========================================  ============================================
node                 subscribes                                 publishes
===================  =========================================  ============================================
``simulator``        ``segment_NN/leg_velocity_cmd`` (all N),   ``/clock``, ``segment_NN/joint_states``,
                     ``controller/path``                        ``simulator/tip_pose``, ``simulator/reference``,
                                                                ``arm_markers``, ``/diagnostics``
``segment_NN``       ``segment_NN/joint_states``,               ``segment_NN/local_pose``, ``segment_NN/chain``,
                     ``segment_{NN-1}/local_pose``,             ``/diagnostics``
                     ``segment_{NN+1}/local_pose``,
                     ``segment_{NN-1}/chain`` (and its
                     ``pose_hint`` while it has no pose)
``tip_vision``       ``simulator/tip_pose``                     ``tip_vision/tip_pose``
``controller``       ``segment_{N}/chain``,                     ``segment_NN/leg_velocity_cmd``,
                     ``tip_vision/tip_pose``, ``controller/path``  ``controller/target``, ``controller/tip_error``,
                                                                ``/diagnostics``; ``segment_NN/pose_hint`` to a
                                                                segment missing from the chain
===================  =========================================  ============================================

Each module here is one node and is wiring only: a callback converts a message, checks it, hands it to a
ROS-free object of the core (:mod:`octo_ros.sim`, :mod:`octo_ros.control`, :mod:`octo_ros.policy`) and
publishes what comes back. What the nodes share (names, QoS, wire codecs, input checks, /diagnostics,
parameters, executors) is in :mod:`octo_ros.ros`. Run one alone with ``python -m octo_ros.nodes.X --ros-args ...``.
"""
