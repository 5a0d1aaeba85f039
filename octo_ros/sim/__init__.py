"""ROS-free simulation of the arm: the true state (leg lengths) integrated step by step."""
from .run import RunLog, RunResult, plate_radii, run, summarize
from .simulator import ArmSimulator, StepReport, extrapolate

__all__ = ["ArmSimulator", "StepReport", "extrapolate", "run", "summarize", "RunResult", "RunLog", "plate_radii"]
