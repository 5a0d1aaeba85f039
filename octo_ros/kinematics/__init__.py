"""ROS-free kinematics of the octopus arm: numpy only, every segment in stacked arrays.

>>> from octo_ros.kinematics import ArmModel
>>> arm = ArmModel.from_preset("paper", segments=20)
>>> legs = arm.home_legs()                 # (N, 6) leg lengths, m (Eq. 9 order)
>>> local_T = arm.forward_local(legs)      # (N, 4, 4) i-1_T_i
>>> G_T = arm.chain(local_T)               # (N+1, 4, 4) Eq. 8
>>> J_v = arm.tip_jacobian(local_T)        # (3, 6N) exact
"""
from octo_ros.kinematics.arm import PRESETS, ArmModel, default_alpha
from octo_ros.kinematics.forward import UnreachableLegsError
from octo_ros.kinematics.layout import A_HAT, B_HAT_EQ4, B_HAT_OCTAHEDRAL, get_layout
from octo_ros.kinematics.se3 import inv_T, make_T, prefix_products
from octo_ros.kinematics.so3 import exp_so3, log_so3, skew

__all__ = [
    "ArmModel", "PRESETS", "default_alpha", "UnreachableLegsError", "A_HAT", "B_HAT_EQ4", "B_HAT_OCTAHEDRAL",
    "get_layout",
    "inv_T", "make_T", "prefix_products", "exp_so3", "log_so3", "skew",
]
