"""octo_ros: an octopus-inspired hyper-redundant arm of 6-DoF Gough-Stewart platforms.

The math lives in ROS-free subpackages (:mod:`octo_ros.kinematics`, :mod:`octo_ros.control`,
:mod:`octo_ros.sim`); :mod:`octo_ros.nodes` holds thin rclpy wrappers.
"""

__version__ = "0.1.0"
