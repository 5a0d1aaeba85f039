"""Policies of the node graph, ROS-free: plain classes the nodes hand their inputs to, tested without rclpy.

- :mod:`.pairing`: the controller pairs each state's chain with its tip pose by stamp.
- :mod:`.segment_loss`: what the controller does while segments are missing from the chain (Eq. 15 recovery).
- :mod:`.bypass`: the controller's bypass of a silent last segment (segment N-1's chain with a gap at N).
- :mod:`.watchdog`: a target out of reach within the leg limits; states at another step than ``dt``.
- :mod:`.barrier`: the simulator's lock-step barrier (one command per segment per state, lost segments).
- :mod:`.first_commands`: when the real-time simulator's clock starts (every segment's first command, or a wait).
- :mod:`.conditions`: a condition reported when it starts and when it ends, with a count, never per step.
- :mod:`.respawn`: the launcher's supervision: respawn a node process that exited, leave it dead, or end the run.
- :mod:`.commander`: the simulator's one commander at a time (the other senders refused, counted, reported).
- :mod:`.startup`: which node processes to start again when the graph's links never come up.
"""
from octo_ros.policy.barrier import LockStepBarrier
from octo_ros.policy.bypass import ChainBypass
from octo_ros.policy.commander import CommandOwnership, RefusalEvent, resolve_node_name
from octo_ros.policy.conditions import Condition, ConditionEvent
from octo_ros.policy.first_commands import FirstCommands
from octo_ros.policy.pairing import Pairing, StampPairing
from octo_ros.policy.respawn import Exit, RespawnPolicy
from octo_ros.policy.segment_loss import LossVerdict, SegmentLossPolicy
from octo_ros.policy.startup import StartupWatch
from octo_ros.policy.watchdog import LimitWatch, StepCheck

__all__ = ["ChainBypass", "CommandOwnership", "RefusalEvent", "resolve_node_name",
           "Condition", "ConditionEvent", "Exit", "FirstCommands", "LockStepBarrier", "Pairing", "StampPairing",
           "LossVerdict", "RespawnPolicy", "SegmentLossPolicy", "LimitWatch", "StartupWatch", "StepCheck"]
