"""Imported by the node processes' fork server (:mod:`octo_ros.launch.child`): every node module, and the C type
support of every message type the nodes use, loaded once so that no forked node loads them again."""
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PoseArray, PoseStamped, TransformStamped
from nav_msgs.msg import Path
from rcl_interfaces.msg import ParameterEvent
from rclpy.type_support import check_for_type_support
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_srvs.srv import Trigger
from trajectory_msgs.msg import JointTrajectory
from visualization_msgs.msg import MarkerArray

import octo_ros.nodes.controller  # noqa: F401
import octo_ros.nodes.segment  # noqa: F401
import octo_ros.nodes.simulator  # noqa: F401
import octo_ros.nodes.tip_vision  # noqa: F401

for _t in (DiagnosticArray, PoseArray, PoseStamped, TransformStamped, Path, ParameterEvent, Clock, JointState, Trigger,
           JointTrajectory, MarkerArray):
    check_for_type_support(_t)
