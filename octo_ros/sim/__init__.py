"""ROS-free simulation of the arm: the true state (leg lengths) integrated step by step."""
from octo_ros.sim.run import RunLog, RunResult, plate_radii, run, summarize
from octo_ros.sim.simulator import ArmSimulator, StepReport, extrapolate

__all__ = ["ArmSimulator", "StepReport", "extrapolate", "run", "summarize", "RunResult", "RunLog", "plate_radii"]
