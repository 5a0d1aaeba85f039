"""Names of the node graph (DESIGN.md section 3): namespace, frames, topics, and the stamp <-> step-time rule.

Every topic name is relative to the graph's namespace (``/octo`` by default) except ``/clock`` and
``/diagnostics``.
"""
from __future__ import annotations

__all__ = [
    "DEFAULT_NAMESPACE", "EXECUTORS", "WORLD_FRAME", "BASE_FRAME", "SIMULATOR_TIP", "SIMULATOR_REFERENCE", "MARKERS",
    "VISION_TIP",
    "CONTROLLER_TARGET", "CONTROLLER_ERROR", "CONTROLLER_PATH", "DIAGNOSTICS", "CLOCK", "segment_name",
    "segment_topic", "segment_frame", "step_seconds",
]

#: Executors the launcher and the standalone nodes can spin on (octo_ros.ros.executor).
EXECUTORS = ("events", "single")
#: Namespace of the graph when none is given.
DEFAULT_NAMESPACE = "/octo"
#: Frame of the world (ground truth, tip measurement, targets, markers).
WORLD_FRAME = "world"
#: Frame of the arm's base F_0 (the parent of segment_01).
BASE_FRAME = "base"

SIMULATOR_TIP = "simulator/tip_pose"
SIMULATOR_REFERENCE = "simulator/reference"
MARKERS = "arm_markers"
VISION_TIP = "tip_vision/tip_pose"
CONTROLLER_TARGET = "controller/target"
CONTROLLER_ERROR = "controller/tip_error"
CONTROLLER_PATH = "controller/path"
DIAGNOSTICS = "/diagnostics"
CLOCK = "/clock"


def segment_name(i: int) -> str:
    """Node name of segment ``i`` (1-based): ``segment_05``."""
    return f"segment_{int(i):02d}"


def segment_topic(i: int, leaf: str) -> str:
    """Relative topic ``segment_NN/<leaf>`` of segment ``i`` (leaf: joint_states, local_pose, chain,
    leg_velocity_cmd)."""
    return f"{segment_name(i)}/{leaf}"


def segment_frame(i: int) -> str:
    """Frame of the end plate of segment ``i`` (``segment_NN``); ``base`` for i = 0."""
    return BASE_FRAME if i == 0 else segment_name(i)


def step_seconds(ns: int, dt: float) -> float:
    """Simulated time of a stamp, s: ``k * dt`` when the stamp is step k of period ``dt`` (to 1 ns), the
    nanoseconds as seconds otherwise.

    The simulator's time is ``k * dt`` (ArmSimulator.t) and travels as integer nanoseconds; recovering
    ``k * dt`` exactly (not ``ns * 1e-9``) keeps a lock-step run bit-equal to the ROS-free loop.
    """
    k = round(ns * 1e-9 / dt)
    t = k * dt
    return t if abs(t * 1e9 - ns) <= 1.0 else ns * 1e-9


