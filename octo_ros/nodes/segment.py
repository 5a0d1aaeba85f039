"""A ``segment_NN`` node: one Gough-Stewart segment's proprioception and its link in the nerve cord.

Segment i (NN = i, two digits):

- reads its own leg lengths from ``segment_NN/joint_states`` and computes its local pose i-1_T_i by forward
  kinematics of its one-segment model (``arm.subset(i - 1)``), warm-started from its own last two poses
  extrapolated exactly as :class:`~octo_ros.sim.ArmSimulator` does, so its pose is the simulator's;
- publishes it on ``segment_NN/local_pose`` (geometry_msgs/TransformStamped, frame ``segment_{NN-1}`` or
  ``base``, child ``segment_NN``), which only its two neighbours subscribe to;
- relays the chain: ``segment_NN/chain`` (geometry_msgs/PoseArray) holds the local poses of segments 1..i
  (pose k expressed in frame ``segment_{k-1}``; header frame ``base``). Segment 1 starts it; segment i
  appends its pose to the chain of segment i-1 of the same stamp. The distal end's chain is what the
  controller hears;
- watches its neighbours: one that falls silent (nothing for ``silence_timeout`` wall s while this segment
  still gets its joint states) or lags (its newest pose more than ``neighbour_timeout`` sim s behind) is
  reported on ``/diagnostics`` by name.

A repeated stamp (the simulator resending a state) is answered with the cached pose and chain; an older
stamp than the last one means the simulator restarted, and the pose history starts over.
"""
from __future__ import annotations

from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PoseArray, TransformStamped
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from sensor_msgs.msg import JointState

from ..kinematics.forward import UnreachableLegsError
from ..settings import ARM_SPECS, arm_from
from ..sim import extrapolate
from . import (
    BASE_FRAME,
    DIAGNOSTICS,
    chain_append,
    chain_header,
    decode_leg_values,
    decode_transform_stamped,
    default_use_sim_time,
    encode_pose_array,
    encode_transform_stamped,
    joint_names_blob,
    matrix_pq,
    node_main,
    segment_frame,
    segment_name,
    segment_topic,
    state_qos,
)
from . import diagnostics as diag
from .conversions import leg_joint_names
from .params import ParamSpec, declare

__all__ = ["SegmentNode", "SEGMENT_SPECS", "main"]

#: Parameters of a segment besides ``arm.*`` (octo_ros.settings).
SEGMENT_SPECS = [
    ParamSpec("index", 1, "Number i of this segment, 1..N (segment 1 sits on the base).", min=1, max=100000,
              read_only=True),
    ParamSpec("neighbour_timeout", 0.05, "A neighbour whose newest pose is this far behind our own state is "
              "reported as lagging, sim s.", min=0.0),
    ParamSpec("silence_timeout", 2.0, "A neighbour not heard from for this long while our own joint states "
              "keep coming is reported as silent, wall s.", min=0.01),
    ParamSpec("watch_period", 0.5, "Period of the neighbour watch, wall s.", min=0.01),
    ParamSpec("qos_depth", 100, "Depth of every reliable keep-last stream.", min=2, max=100000, read_only=True),
]


class SegmentNode(Node):
    """Segment ``index`` of the arm (see the module docstring).

    :param index: 1-based segment number (default: the ``index`` parameter; the node is then named
        ``segment`` unless ``node_name`` is given).
    :param node_name: node name (default ``segment_NN``).
    :param kwargs: passed to rclpy Node (context, namespace, parameter_overrides, ...).
    """

    def __init__(self, index=None, node_name=None, **kwargs):
        if index is not None:
            from rclpy.parameter import Parameter

            overrides = [p for p in kwargs.pop("parameter_overrides", []) or [] if p.name != "index"]
            kwargs["parameter_overrides"] = overrides + [Parameter("index", value=int(index))]
        super().__init__(node_name or (segment_name(index) if index is not None else "segment"), **kwargs)
        values = declare(self, list(ARM_SPECS) + SEGMENT_SPECS)
        default_use_sim_time(self)
        self.values = values
        arm = arm_from(values)
        i = int(values["index"])
        if not 1 <= i <= arm.N:
            raise ValueError(f"{self.get_fully_qualified_name()}: parameter index = {i} is outside 1..{arm.N} "
                             f"(arm.segments = {arm.N})")
        self.index = i
        self.N = arm.N
        self.model = arm.subset(i - 1)
        self.names = leg_joint_names(i)
        self._blob = joint_names_blob(self.names)
        depth = int(values["qos_depth"])
        qos = state_qos(depth)
        self._frame, self._child = segment_frame(i - 1), segment_frame(i)
        self._pub_pose = self.create_publisher(TransformStamped, segment_topic(i, "local_pose"), qos)
        self._pub_chain = self.create_publisher(PoseArray, segment_topic(i, "chain"), qos)
        self._pub_diag = self.create_publisher(DiagnosticArray, DIAGNOSTICS, qos)
        self._sub_joint = self.create_subscription(JointState, segment_topic(i, "joint_states"), self._on_joint,
                                                   qos, raw=True)
        self._neighbours = [j for j in (i - 1, i + 1) if 1 <= j <= arm.N]
        self._sub_nb = [self.create_subscription(TransformStamped, segment_topic(j, "local_pose"),
                                                 lambda data, j=j: self._on_neighbour(j, data), qos, raw=True)
                        for j in self._neighbours]
        self._sub_chain = None
        if i > 1:
            self._sub_chain = self.create_subscription(PoseArray, segment_topic(i - 1, "chain"), self._on_chain,
                                                       qos, raw=True)
        self.reset()
        self._nb_ns = {j: -1 for j in self._neighbours}        # newest stamp heard from each neighbour
        self._nb_heard = {j: False for j in self._neighbours}  # heard during this watch period
        self._nb_quiet = {j: 0 for j in self._neighbours}      # watch periods without a word
        self._own_heard = False
        self._own_started = False
        self._reported = ()
        self._watch = self.create_timer(float(values["watch_period"]), self._watch_tick,
                                        clock=Clock(clock_type=ClockType.STEADY_TIME))

    # ------------------------------------------------------------------ proprioception
    def reset(self):
        """Forget the pose history (the next joint state is treated as the first one)."""
        self.T = None                    # (1, 4, 4) current local pose
        self.T_prev = None               # (1, 4, 4) the one before
        self.stamp_ns = -1               # stamp of the current pose
        self.pq = None                   # (7,) current pose as it travels: position, quaternion (x, y, z, w)
        self._pose_bytes = None          # local_pose published for the current stamp (serialized)
        self._chain_bytes = None         # chain published for the current stamp (serialized)
        self._pending = {}               # stamp ns -> chain of segment i-1 not used yet

    def _on_joint(self, data):
        """Own joint state (serialized JointState): FK of the six leg lengths, then local_pose and chain."""
        got = decode_leg_values(data, self._blob, self.names)
        self._own_heard = True
        if got is None:
            self.get_logger().warning("malformed joint_states ignored (need 6 positions named "
                                      f"{self.names[0]}..{self.names[-1]})", throttle_duration_sec=1.0)
            return
        ns, legs, _ = got
        if ns == self.stamp_ns:
            # the simulator resent this state: answer again with the cached pose and chain
            if self._pose_bytes is not None:
                self._pub_pose.publish(self._pose_bytes)
            if self._chain_bytes is not None:
                self._pub_chain.publish(self._chain_bytes)
            return
        if ns < self.stamp_ns:
            self.get_logger().info(f"joint state stamped {ns * 1e-9:g} s is older than the last one "
                                   f"({self.stamp_ns * 1e-9:g} s): the simulator restarted; starting over")
            self.reset()
        if len(legs) != 6:
            self.get_logger().warning("malformed joint_states ignored (need 6 positions named "
                                      f"{self.names[0]}..{self.names[-1]})", throttle_duration_sec=1.0)
            return
        legs = legs.reshape(1, 6)
        guess = self.model.home_local_T() if self.T is None else extrapolate(self.T_prev, self.T)
        try:
            T = self.model.forward_local(legs, guess=guess)
        except (UnreachableLegsError, ValueError) as exc:
            self.get_logger().error(f"t = {ns * 1e-9:g} s: forward kinematics failed: {exc}",
                                    throttle_duration_sec=1.0)
            self._pub_diag.publish(diag.array(ns, diag.status(self.get_name(), self.get_name(), diag.ERROR,
                                                              f"forward kinematics failed: {exc}", {})))
            return
        # as ArmSimulator.reset: no motion before the first state
        self.T_prev = T if self.T is None else self.T
        self.T = T
        self.stamp_ns = ns
        self.pq = matrix_pq(T[0])
        self._pose_bytes = encode_transform_stamped(ns, self._frame, self._child, self.pq)
        self._pub_pose.publish(self._pose_bytes)
        self._chain_bytes = None
        if self.index == 1:
            self._publish_chain(None)
        else:
            below = self._pending.pop(ns, None)
            for old in [s for s in self._pending if s < ns]:
                del self._pending[old]
            if below is not None:
                self._publish_chain(below)

    # ------------------------------------------------------------------ the chain
    def _on_chain(self, data):
        """Chain of segment i-1 (serialized PoseArray of i-1 local poses)."""
        ns, count = chain_header(data)
        if count != self.index - 1:
            self.get_logger().warning(f"chain from {segment_name(self.index - 1)} has {count} poses, "
                                      f"expected {self.index - 1}; ignored", throttle_duration_sec=1.0)
            return
        if ns == self.stamp_ns:
            if self._chain_bytes is None:
                self._publish_chain(data)
            else:
                self._pub_chain.publish(self._chain_bytes)       # a resend travelling up the arm
        elif ns > self.stamp_ns:
            self._pending[ns] = data                             # our own joint state is still on its way

    def _publish_chain(self, below):
        """Append our pose to the chain from below (None for segment 1: start the chain) and publish it."""
        if below is None:
            self._chain_bytes = encode_pose_array(self.stamp_ns, BASE_FRAME, self.pq[None, :])
        else:
            self._chain_bytes = chain_append(below, self.pq)
        self._pub_chain.publish(self._chain_bytes)

    # ------------------------------------------------------------------ neighbours
    def _on_neighbour(self, j, data):
        ns, frame, child, _ = decode_transform_stamped(data)
        if child != segment_frame(j) or frame != segment_frame(j - 1):
            self.get_logger().warning(f"{segment_name(j)}/local_pose has frames {frame!r} -> {child!r}, expected "
                                      f"{segment_frame(j - 1)!r} -> {segment_frame(j)!r}", throttle_duration_sec=5.0)
        if ns > self._nb_ns[j]:
            self._nb_ns[j] = ns
        self._nb_heard[j] = True

    def _watch_tick(self):
        """Every watch_period: count the periods each neighbour stayed quiet while our own states came."""
        if self._own_heard:
            self._own_started = True
            for j in self._neighbours:
                self._nb_quiet[j] = 0 if self._nb_heard[j] else self._nb_quiet[j] + 1
        self._own_heard = False
        for j in self._neighbours:
            self._nb_heard[j] = False
        self._check_neighbours()

    def neighbour_report(self):
        """Problems with the neighbours: list of (neighbour index, "silent" | "lagging", one-line text); empty
        if all is well.

        A neighbour is silent when no local_pose came from it for ``silence_timeout`` wall s (counted in
        watch periods) while our own joint states kept coming; it lags when its newest pose is more than
        ``neighbour_timeout`` sim s behind our own state.
        """
        problems = []
        if not self._own_started:
            return problems              # the arm has not started
        period = float(self.values["watch_period"])
        silence = float(self.values["silence_timeout"])
        lag_ns = int(round(float(self.values["neighbour_timeout"]) * 1e9))
        for j in self._neighbours:
            quiet = self._nb_quiet[j] * period
            if quiet >= silence:
                since = "never heard" if self._nb_ns[j] < 0 else f"silent for {quiet:.1f} s"
                problems.append((j, "silent", f"{segment_name(j)} {since}"))
            elif self._nb_ns[j] >= 0 and self.stamp_ns - self._nb_ns[j] > lag_ns:
                lag = (self.stamp_ns - self._nb_ns[j]) * 1e-9
                problems.append((j, "lagging", f"{segment_name(j)} lags by {lag:.3f} s"))
        return problems

    def _check_neighbours(self):
        problems = self.neighbour_report()
        key = tuple((j, kind) for j, kind, _ in problems)
        if key == self._reported:
            return
        self._reported = key
        name = self.get_name()
        if problems:
            text = "; ".join(t for _, _, t in problems)
            self.get_logger().warning(f"neighbour trouble: {text}")
            silent = [segment_name(j) for j, k, _ in problems if k == "silent"]
            lagging = [segment_name(j) for j, k, _ in problems if k == "lagging"]
            st = diag.status(name, name, diag.WARN, text, {"silent": silent, "lagging": lagging})
        else:
            st = diag.status(name, name, diag.OK, "neighbours OK", {"silent": [], "lagging": []})
        self._pub_diag.publish(diag.array(max(self.stamp_ns, 0), st))


def main(args=None):
    """``python -m octo_ros.nodes.segment [--executor events|single] --ros-args -p index:=5 ...``"""

    def factory(context):
        # the node is named after its index: read it first with a throwaway node (same args, params files)
        probe = Node("segment", context=context, start_parameter_services=False, enable_rosout=False)
        try:
            index = probe.declare_parameter("index", 1).value
        finally:
            probe.destroy_node()
        if not isinstance(index, int) or index < 1:
            raise ValueError(f"parameter index must be an integer >= 1, got {index!r}")
        return SegmentNode(index, context=context)

    return node_main(factory, args, prog="segment", description="One segment of the octopus arm.")


if __name__ == "__main__":
    raise SystemExit(main())
