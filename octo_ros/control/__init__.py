"""ROS-free control of the arm's tip (Section III), numpy only.

>>> from octo_ros.control import ArmController, ControllerConfig
>>> ctrl = ArmController(arm, get_trajectory("ellipse"), ControllerConfig(mode="switching"))
>>> out = ctrl.step(t, G_T_tip, local_T)     # out.leg_rates: (N, 6) m/s
"""
from octo_ros.control.controller import MODES, ArmController, ControllerConfig, ControlOutput
from octo_ros.control.dls import damped_solve
from octo_ros.control.limits import LegLimits
from octo_ros.control.resolution import (
    RESOLUTIONS,
    Resolution,
    ResolutionError,
    apply_twists,
    resolve_leg_pinv,
    resolve_twist,
)

__all__ = [
    "ArmController", "ControllerConfig", "ControlOutput", "MODES", "RESOLUTIONS", "LegLimits", "Resolution",
    "ResolutionError", "apply_twists", "damped_solve", "resolve_leg_pinv", "resolve_twist",
]
