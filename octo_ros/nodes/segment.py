"""A ``segment_NN`` node: one Gough-Stewart segment's proprioception and its link in the nerve cord.

Segment i (NN = i, two digits):

- reads its own leg lengths from ``segment_NN/joint_states`` and computes its local pose i-1_T_i by forward
  kinematics of its one-segment model (``arm.subset(i - 1)``), warm-started from its own last three poses
  extrapolated exactly as :class:`~octo_ros.sim.ArmSimulator` does, so its pose is the simulator's;
- publishes it on ``segment_NN/local_pose`` (geometry_msgs/TransformStamped, frame ``segment_{NN-1}`` or
  ``base``, child ``segment_NN``), which only its two neighbours subscribe to;
- relays the chain: ``segment_NN/chain`` (geometry_msgs/PoseArray) holds the local poses of segments 1..i
  (pose k expressed in frame ``segment_{k-1}``; header frame ``base``). Segment 1 starts it; segment i
  appends its pose to the chain of segment i-1 of the same stamp. The distal end's chain is what the
  controller hears;
- watches its neighbours: one that falls silent (nothing from it, no pose, no chain, no heartbeat, for
  ``silence_timeout`` wall s) or lags (its newest pose more than ``neighbour_timeout`` sim s behind) is
  reported on ``/diagnostics`` by name (checked every ``watch_period`` wall s: with the defaults a dead
  neighbour is reported 0.25-0.30 s after its last message; one never heard yet only after
  ``startup_grace``, as the first messages of a graph coming up may be lost to discovery). While no new
  state comes (the arm paused or stalled), each segment publishes its current local_pose again every two
  watch periods as a heartbeat, so that a silence always means a dead or stuck neighbour;
- bridges a lost segment below it: once segment i-1, heard before (its local_pose or its chain), has been
  silent ``bridge_timeout`` (longer than the report, so that a slow neighbour is reported but not
  bridged), segment i subscribes to the chain of
  segment i-2 (created on demand, destroyed when i-1 is heard again) and relays a chain with a *gap* at
  i-1, a pose whose seven fields are NaN (:data:`~octo_ros.ros.guard.GAP_ROW`: "unknown", never a pose),
  so that the segments above and the controller keep hearing every segment that is alive. The controller
  decides what to do with the gap (its ``on_segment_loss``). Two adjacent silent segments cannot be bridged;
- finds its pose again with help when it has lost it: while its legs get no pose (its states rejected, see below)
  it takes ``segment_NN/pose_hint`` (TransformStamped, the frames of its local_pose), where the controller
  says where it believes a segment missing from the chain is (Eq. 15 from the tip and the other poses, or the pose
  of its last command), as the start of its search (:meth:`~octo_ros.sim.proprioception.Proprioception.hint`); it
  still solves its own legs. Logged when the gap starts (``lost_after`` states without a pose) and when a pose is
  found again, with the count of states without one;
- takes the other pose of its legs when the controller's tip says so: a pose_hint while it has a pose is the
  controller's word that its report was the other pose of the same legs (the fold, its base plane), and it goes
  on from that pose (:meth:`~octo_ros.sim.proprioception.Proprioception.correct`; logged with the count).

A repeated stamp (the simulator resending a state) is answered with the cached pose and chain. Bad input
(:mod:`octo_ros.ros.guard`) is rejected, counted and reported as ``segment_NN/inputs``: joint states that
are not six finite leg lengths named ``segNN_leg1..6`` or whose legs have no pose, chains of the wrong
length or frame or with a NaN or non-unit-quaternion pose, neighbour poses with the wrong frames, NaN or a
non-unit quaternion, and any stamp from the past (older than the newest on its stream) or the future (more
than ``stamp_tolerance`` ahead of the ROS clock). A stamp older than the last one while the ROS clock went
back too means the simulator restarted: the pose history starts over.
"""
from __future__ import annotations

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PoseArray, TransformStamped
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from sensor_msgs.msg import JointState

from octo_ros.kinematics.forward import UnreachableLegsError
from octo_ros.kinematics.quaternion import DEFAULT_UNIT_TOL, matrix_pq, pq_matrix
from octo_ros.ros import diagnostics as diag
from octo_ros.ros.conversions import leg_joint_names
from octo_ros.ros.executor import default_use_sim_time, node_main
from octo_ros.ros.guard import GAP_ROW, NEW, RESTART, SAME, InputGuard, StampGate, check_chain_payload, leg_values
from octo_ros.ros.names import BASE_FRAME, DIAGNOSTICS, segment_frame, segment_name, segment_topic
from octo_ros.ros.params import QOS_DEPTH_SPEC, STAMP_TOLERANCE_SPEC, ParamSpec, declare
from octo_ros.ros.qos import record_qos, state_qos
from octo_ros.ros.wire import (
    TransformLayout,
    chain_append,
    decode_transform_stamped,
    encode_pose_array,
    joint_names_blob,
    pose_row_problem,
)
from octo_ros.sim.proprioception import PoseMemory, Proprioception
from octo_ros.sim.realtime import MAX_SKIPPED_PUBLISHED
from octo_ros.spec.settings import ARM_SPECS, arm_from

__all__ = ["SegmentNode", "SEGMENT_SPECS", "main"]

#: Parameters of a segment besides ``arm.*`` (octo_ros.spec.settings).
SEGMENT_SPECS = [
    ParamSpec("index", 1, "Number i of this segment, 1..N (segment 1 sits on the base).", min=1, max=100000,
              read_only=True),
    ParamSpec("neighbour_timeout", 0.05, "A neighbour whose newest pose is this far behind our own state is "
              "reported as lagging, sim s.", min=0.0),
    ParamSpec("silence_timeout", 0.25, "A neighbour not heard from (pose, heartbeat or chain) for this long is "
              "reported as silent, wall s.", min=0.01),
    ParamSpec("bridge_timeout", 0.5, "The segment below silent this long: relay the chain with a gap there "
              "(bridging it), wall s.", min=0.01),
    ParamSpec("startup_grace", 3.0, "A neighbour never heard yet is reported only after this long since our "
              "first state (start-up discovery; it is never bridged), wall s.", min=0.0),
    ParamSpec("watch_period", 0.05, "Period of the neighbour watch, wall s.", min=0.01),
    ParamSpec("pose_file", "", "Where the segment keeps its last pose (JSON, written when it changes side of the "
              "fold and every second); started again with the same file, its first pose is solved from there instead "
              "of from home, so that it lands on the side of the fold it was on (\"\": none; the launcher gives "
              "one per segment and run).", read_only=True),
    ParamSpec("realtime", False, "The simulator steps in real time: solve the pose as its real-time step does "
              "(quick solves, from the extrapolated motion and then from the last pose), so that near the fold, "
              "where two poses have the same legs, the segment takes the simulator's; false: as lock-step's step.",
              read_only=True),
    ParamSpec("publish_skipped", False, "Real time, with the simulator's publish_skipped (set both, e.g. in a /** "
              "section): hold up to 8 joint states and solve those behind the ROS clock (the ticks a late simulator "
              "callback stepped) without publishing them, so that the next solve starts a tick back.", read_only=True),
    ParamSpec("lost_after", 5, "States in a row whose legs get no pose before this segment counts itself lost: its "
              "chain then goes on with a gap at it (the controller holds or continues, its on_segment_loss, and tells "
              "it where it believes it is, on its pose_hint); the states before get no chain, as late ones (the "
              "commands in flight cover them).", min=1, max=1000),
    STAMP_TOLERANCE_SPEC,
    QOS_DEPTH_SPEC,
]


#: States whose pose a segment keeps, to extend a chain that arrives after the next state (real time).
RECENT_STATES = 16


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
        # our FK, warm-started from our last three poses (in real time as the simulator's real-time step solves)
        self.proprioception = Proprioception(self.model, realtime=bool(values["realtime"]))
        self._memory = None
        if str(values["pose_file"]).strip():
            self._memory = PoseMemory(values["pose_file"], float(self.model.fold_height()[0]))
        self.names = leg_joint_names(i)
        self._blob = joint_names_blob(self.names)
        depth = int(values["qos_depth"])
        qos = state_qos(depth)
        self._pose_layout = TransformLayout(segment_frame(i - 1), segment_frame(i))   # our local_pose's template
        self._pub_pose = self.create_publisher(TransformStamped, segment_topic(i, "local_pose"), qos)
        self._pub_chain = self.create_publisher(PoseArray, segment_topic(i, "chain"), record_qos(depth))
        self._pub_diag = self.create_publisher(DiagnosticArray, DIAGNOSTICS, record_qos(depth))
        # real time with publish_skipped: the ticks a late simulator callback stepped come with the newest state;
        # the reader holds them all, solves them in order and publishes the newest (_behind_clock)
        self._catch_up = bool(values["realtime"]) and bool(values["publish_skipped"])
        joint_qos = state_qos(max(depth, MAX_SKIPPED_PUBLISHED + 1)) if self._catch_up else qos
        self._sub_joint = self.create_subscription(JointState, segment_topic(i, "joint_states"), self._on_joint,
                                                   joint_qos, raw=True)
        self._neighbours = [j for j in (i - 1, i + 1) if 1 <= j <= arm.N]
        self._nb_layout = {j: TransformLayout(segment_frame(j - 1), segment_frame(j)) for j in self._neighbours}
        self._sub_nb = [self.create_subscription(TransformStamped, segment_topic(j, "local_pose"),
                                                 lambda data, j=j: self._on_neighbour(j, data), qos, raw=True)
                        for j in self._neighbours]
        self._sub_chain = None
        if i > 1:
            self._sub_chain = self.create_subscription(PoseArray, segment_topic(i - 1, "chain"), self._on_chain,
                                                       qos, raw=True)
        # the resolved names, for rejections (rclpy's topic_name asks rcl each time: ~2 us, twice a state)
        self._joint_topic = self._sub_joint.topic_name
        self._chain_topic = "" if self._sub_chain is None else self._sub_chain.topic_name
        self.guard = InputGuard(self, self._pub_diag, lambda: self.stamp_ns)
        self._stamps = StampGate(self, float(values["stamp_tolerance"]))
        self._lost_after = int(values["lost_after"])
        self._hint_topic = segment_topic(i, "pose_hint")
        # our pose_hint: where the controller believes we are while our legs have no pose (lost), and its word that
        # our pose is the other one of our legs (Proprioception.correct); no message while neither happens
        self._sub_hint = self.create_subscription(TransformStamped, self._hint_topic, self._on_hint, state_qos(2),
                                                  raw=True)
        self._bypass = None              # subscription to segment_{i-2}/chain while segment i-1 is silent
        self._bypass_pending = {}        # stamp ns -> chain of segment i-2 not used yet
        self.relaying = False            # bridging a silent segment i-1 (chains carry a gap there)
        self.reset()
        kept = self._memory.load() if self._memory is not None else None
        if kept is not None:             # started again during a run: solve the first pose from where we were
            self.proprioception.start_from(kept)
            self.get_logger().info(f"first pose solved from the one kept in {self._memory.path} (height "
                                   f"{kept[2, 3]:.4f} m)")
        self._nb_ns = {j: -1 for j in self._neighbours}        # newest stamp heard from each neighbour
        self._nb_heard = {j: False for j in self._neighbours}  # heard during this watch period
        self._nb_quiet = {j: 0 for j in self._neighbours}      # watch periods without a word
        self._nb_ever = {j: False for j in self._neighbours}   # heard at least once
        self._reported = ()
        self._published = False          # a local_pose went out during this watch period
        self._idle = 0                   # watch periods without one
        self._watch = self.create_timer(float(values["watch_period"]), self._watch_tick,
                                        clock=Clock(clock_type=ClockType.STEADY_TIME))

    # ------------------------------------------------------------------ proprioception
    def reset(self):
        """Forget the pose history (the next joint state is treated as the first one)."""
        self.proprioception.reset()      # our last three poses: the warm start, as the simulator's
        self.stamp_ns = -1               # stamp of the current pose
        self.pq = None                   # (7,) current pose as it travels: position, quaternion (x, y, z, w)
        self._pose_bytes = None          # local_pose published for the current stamp (serialized)
        self._chain_bytes = None         # chain published for the current stamp (serialized)
        self._pending = {}               # stamp ns -> chain of segment i-1 not used yet
        self._recent = {}                # stamp ns -> our pose (7,) of the last RECENT_STATES states
        self._unsolved = {}              # stamp ns -> True: states whose legs got no pose, their chain not yet here

    def _on_joint(self, data):
        """Own joint state (serialized JointState): FK of the six leg lengths, then local_pose and chain."""
        ns, legs, reason = leg_values(data, self._blob, self.names, "position")
        previous = self._stamps.newest.get("joint")
        if reason is None:
            verdict = self._stamps.check("joint", ns)
            if verdict not in (NEW, SAME, RESTART):
                reason = verdict
        if reason is not None:
            self.guard.reject(self._joint_topic, reason)
            return
        if verdict == SAME:
            if ns == self.stamp_ns:
                # the simulator resent this state: answer again with the cached pose and chain
                if self._pose_bytes is not None:
                    self._pub_pose.publish(self._pose_bytes)
                    self._published = True
                if self._chain_bytes is not None:
                    self._pub_chain.publish(self._chain_bytes)
            return
        if verdict == RESTART:
            self.get_logger().info(f"joint state stamped {ns * 1e-9:g} s is older than the last one "
                                   f"({self.stamp_ns * 1e-9:g} s) and the clock went back: the simulator "
                                   "restarted; starting over")
            self.reset()
            self._stamps.forget()
            self._stamps.newest["joint"] = ns
            self._nb_ns = {j: -1 for j in self._neighbours}
        prop = self.proprioception
        lost_for, hinted = prop.failures, prop.from_hint
        try:
            T = prop.solve(legs, ns)
        except (UnreachableLegsError, ValueError) as exc:
            if previous is None:
                self._stamps.forget("joint")
            else:
                self._stamps.newest["joint"] = previous
            self.guard.reject(self._joint_topic, f"t = {ns * 1e-9:g} s: leg lengths have no pose: {exc}")
            if isinstance(exc, UnreachableLegsError):
                self._unsolved_state(ns)
            return
        if lost_for >= self._lost_after:        # the end of the loss _unsolved_state announced
            how = " from the controller's pose hint" if prop.from_hint > hinted else ""
            self.get_logger().info(f"t = {ns * 1e-9:g} s: pose found again{how} after {lost_for} state(s) without "
                                   f"one (height {T[2, 3]:.4f} m); the chain carries our pose again")
        prop.push(T, legs, ns)   # the first state counts as unmoved before it, as ArmSimulator.reset
        if self._behind_clock(ns):
            # a tick the real-time simulator stepped unpublished (simulator publish_skipped): its legs are solved
            # for the warm start of the next, the newest state (already on the clock) is the one published
            return
        if self._memory is not None:
            try:
                self._memory.update(ns * 1e-9, T)
            except OSError as exc:
                self.get_logger().error(f"pose cannot be kept in {self._memory.path}: {exc.strerror}; started "
                                        "again, this segment will solve its first pose from home")
                self._memory = None
        self.stamp_ns = ns
        self.pq = matrix_pq(T)
        self._recent[ns] = self.pq
        if len(self._recent) > RECENT_STATES:
            del self._recent[min(self._recent)]
        self._pose_bytes = self._pose_layout.encode(ns, self.pq.tolist())
        self._pub_pose.publish(self._pose_bytes)
        self._published = True
        self._chain_bytes = None
        if self.index == 1:
            self._publish_chain(None)
        else:
            below = self._pending.pop(ns, None)
            for old in [s for s in self._pending if s < ns]:
                del self._pending[old]
            bypass = self._bypass_pending.pop(ns, None)
            for old in [s for s in self._bypass_pending if s < ns]:
                del self._bypass_pending[old]
            if below is not None:
                self._publish_chain(below)
            elif self.relaying and (bypass is not None or self.index == 2):
                self._publish_gapped(bypass)

    def _unsolved_state(self, ns):
        """Our legs of the state ``ns`` got no pose: we listen to our pose_hint until a pose is found, and from the
        ``lost_after``-th such state in a row the chain goes on up the arm with a gap at us (GAP_ROW), so that the
        controller hears that this segment is lost (its ``on_segment_loss``) and tells us where it believes we are.
        A state or a few without a pose get no chain, as late states: the later points of the commands in flight
        cover them (a gap would hold the whole arm at once, with ``hold``).

        Before, a segment that found no pose for its legs published no chain, and its heartbeat (its last local_pose
        again) kept it from counting as silent, so the segment above never bridged it: the chain stopped there, the
        controller heard no state at all, and the run stalled until the stall watch (four one-process switching
        `reach` runs at 10 ms: segments 1, 4 and 15 rejected their legs for 30 s).
        """
        failures = self.proprioception.failures
        if failures < self._lost_after or self._behind_clock(ns):
            return                       # not lost yet (answered as a late state), or a tick stepped unpublished
        if failures == self._lost_after:
            self.get_logger().warning(f"t = {ns * 1e-9:g} s: no pose for our legs for {failures} states in a row: "
                                      "passing the chain on with a gap here until one is found (pose_hint heard)")
        if self.index == 1:
            self._pub_chain.publish(encode_pose_array(ns, BASE_FRAME, GAP_ROW[None]))
            return
        below = self._pending.pop(ns, None)
        if below is not None:
            self._pub_chain.publish(chain_append(below, GAP_ROW))
            return
        self._unsolved[ns] = True        # the chain from below is still on its way (_on_chain)
        while len(self._unsolved) > RECENT_STATES:
            del self._unsolved[min(self._unsolved)]

    def _behind_clock(self, ns):
        """Real time on simulated time, with ``publish_skipped``: whether state ``ns`` is older than the ROS clock,
        i.e. one of the ticks a late simulator callback stepped before the newest, whose /clock came first. Never
        in lock-step, nor on system time."""
        if not self._catch_up:
            return False
        clock = self.get_clock()
        return clock.ros_time_is_active and ns < clock.now().nanoseconds

    # ------------------------------------------------------------------ the chain
    def _check_chain(self, data, key, count, topic):
        """Stamp of a valid serialized chain of ``count`` poses, or None (rejected and counted)."""
        ns, _, _, reason = check_chain_payload(data, count, self._stamps, key)
        if reason is not None:
            self.guard.reject(topic, reason)
            return None
        return ns

    def _on_chain(self, data):
        """Chain of segment i-1 (serialized PoseArray of i-1 local poses)."""
        ns = self._check_chain(data, "chain", self.index - 1, self._chain_topic)
        if ns is None:
            return
        j = self.index - 1                 # its chain is word from segment i-1 too
        if ns > self._nb_ns[j]:
            self._nb_ns[j] = ns
        self._nb_heard[j] = self._nb_ever[j] = True
        if self._unsolved.pop(ns, None):
            self._pub_chain.publish(chain_append(data, GAP_ROW))   # a state our legs got no pose for: a gap at us
            return
        if ns > self.stamp_ns and len(self._pending) > 100:
            return                      # our joint states stopped: keep no more
        if ns == self.stamp_ns:
            if self._chain_bytes is None:
                self._publish_chain(data)
            else:
                self._pub_chain.publish(self._chain_bytes)       # a resend travelling up the arm
        elif ns > self.stamp_ns:
            self._pending[ns] = data                             # our own joint state is still on its way
        elif ns in self._recent:
            # real time: the chain of a state we are past already (the next state's joint state overtook it on
            # its way up the arm): extend it with our pose of that state all the same, so that it still reaches
            # the controller, stamped with the state it describes
            self._pub_chain.publish(chain_append(data, self._recent[ns]))

    def _publish_chain(self, below):
        """Append our pose to the chain from below (None for segment 1: start the chain) and publish it."""
        if below is None:
            self._chain_bytes = encode_pose_array(self.stamp_ns, BASE_FRAME, self.pq[None, :])
        else:
            self._chain_bytes = chain_append(below, self.pq)
        self._pub_chain.publish(self._chain_bytes)

    # ------------------------------------------------------------------ bridging a silent segment below
    def _publish_gapped(self, bypass):
        """Publish the chain of segment i-2 (``bypass``; None when i-1 is segment 1) + a gap + our pose."""
        if bypass is None:
            self._chain_bytes = encode_pose_array(self.stamp_ns, BASE_FRAME, np.vstack([GAP_ROW, self.pq]))
        else:
            self._chain_bytes = chain_append(chain_append(bypass, GAP_ROW), self.pq)
        self._pub_chain.publish(self._chain_bytes)

    def _on_bypass(self, data):
        """Chain of segment i-2 (heard only while segment i-1 is silent)."""
        ns = self._check_chain(data, "bypass", self.index - 2, self._bypass.topic_name if self._bypass else "")
        if ns is None or not self.relaying:
            return
        if ns == self.stamp_ns and self.pq is not None:
            if self._chain_bytes is None:
                self._publish_gapped(data)
            else:
                self._pub_chain.publish(self._chain_bytes)
        elif ns > self.stamp_ns and len(self._bypass_pending) <= 100:
            self._bypass_pending[ns] = data

    def _set_relay(self, on):
        """Start / stop bridging the silent segment i-1 (see the module docstring)."""
        if on == self.relaying or self.index == 1:
            return
        self.relaying = on
        below = segment_name(self.index - 1)
        if on:
            self.get_logger().warning(f"{below} is silent: relaying the chain with a gap at {below}")
            if self.index > 2:
                self._bypass = self.create_subscription(PoseArray, segment_topic(self.index - 2, "chain"),
                                                        self._on_bypass, state_qos(int(self.values["qos_depth"])),
                                                        raw=True)
            if self.index == 2 and self.pq is not None and self._chain_bytes is None:
                self._publish_gapped(None)
        else:
            self.get_logger().info(f"{below} is heard again: relaying its chain")
            if self._bypass is not None:
                self.destroy_subscription(self._bypass)
                self._bypass = None
            self._bypass_pending.clear()
            self._stamps.forget("bypass")

    def _on_hint(self, data):
        """Our pose_hint (serialized TransformStamped), checked: while our legs have no pose, where the controller
        believes we are, a start of our search (:meth:`~octo_ros.sim.proprioception.Proprioception.hint`); else its
        word that our pose at that state was the other one of our legs
        (:meth:`~octo_ros.sim.proprioception.Proprioception.correct`), logged where it replaces ours."""
        ns, x, reason = read_local_pose(self._pose_layout, self.index, data)   # the frames of our local_pose
        if reason is not None:
            self.guard.reject(self._sub_hint.topic_name, reason)
            return
        prop = self.proprioception
        if prop.failures:
            prop.hint(pq_matrix(x))
            return
        before = None if prop.T is None else float(prop.T[2, 3])
        if prop.correct(pq_matrix(x), ns):
            self.get_logger().info(f"t = {ns * 1e-9:g} s: the controller's tip puts us on the other pose of our legs "
                                   f"(height {before:.4f} m -> {prop.T[2, 3]:.4f} m); going on from it "
                                   f"({prop.corrections} so far)")

    # ------------------------------------------------------------------ neighbours
    def _on_neighbour(self, j, data):
        """local_pose of neighbour j (serialized TransformStamped): checked, then only its stamp is used."""
        ns, _, reason = read_local_pose(self._nb_layout[j], j, data)
        if reason is None:
            verdict = self._stamps.check(("local_pose", j), ns)
            if verdict not in (NEW, SAME, RESTART):
                reason = verdict
        if reason is not None:
            self.guard.reject(self._sub_nb[self._neighbours.index(j)].topic_name, reason)
            return
        if ns > self._nb_ns[j] or verdict == RESTART:
            self._nb_ns[j] = ns
        self._nb_heard[j] = True
        self._nb_ever[j] = True

    def _watch_tick(self):
        """Every watch_period: count the periods each neighbour stayed quiet, bridge a silent segment below,
        and send a heartbeat (our local_pose again) when we published nothing for two periods."""
        if self.stamp_ns >= 0:
            for j in self._neighbours:
                self._nb_quiet[j] = 0 if self._nb_heard[j] else self._nb_quiet[j] + 1
        for j in self._neighbours:
            self._nb_heard[j] = False
        if self._pose_bytes is not None:
            self._idle = 0 if self._published else self._idle + 1
            if self._idle >= 2:
                self._pub_pose.publish(self._pose_bytes)
                self._idle = 0
        self._published = False
        self._check_neighbours()

    def neighbour_report(self):
        """Problems with the neighbours: list of (neighbour index, "silent" | "lagging", one-line text); empty
        if all is well.

        A neighbour is silent when nothing came from it (local_pose, heartbeat, chain) for ``silence_timeout``
        wall s (counted in watch periods; ``startup_grace`` while it was never heard); it lags when its newest
        pose is more than ``neighbour_timeout`` sim s behind our own state.
        """
        problems = []
        if self.stamp_ns < 0:
            return problems              # the arm has not started
        lag_ns = int(round(float(self.values["neighbour_timeout"]) * 1e9))
        for j in self._neighbours:
            quiet = self._quiet(j)
            if quiet >= self._limit(j, "silence_timeout") - 1e-9:
                since = "never heard" if self._nb_ns[j] < 0 else f"silent for {quiet:.1f} s"
                problems.append((j, "silent", f"{segment_name(j)} {since}"))
            elif self._nb_ns[j] >= 0 and self.stamp_ns - self._nb_ns[j] > lag_ns:
                lag = (self.stamp_ns - self._nb_ns[j]) * 1e-9
                problems.append((j, "lagging", f"{segment_name(j)} lags by {lag:.3f} s"))
        return problems

    def _quiet(self, j):
        """Wall seconds neighbour j has been quiet while behind us (in watch periods)."""
        return self._nb_quiet[j] * float(self.values["watch_period"])

    def _limit(self, j, name):
        """The timeout ``name`` (wall s) for neighbour j: at least startup_grace while it was never heard."""
        value = float(self.values[name])
        return value if self._nb_ever[j] else max(value, float(self.values["startup_grace"]))

    def _check_neighbours(self):
        problems = self.neighbour_report()
        below = self.index - 1
        if below >= 1:
            self._set_relay(self.stamp_ns >= 0 and self._nb_ever[below]
                            and self._quiet(below) >= float(self.values["bridge_timeout"]) - 1e-9)
        key = tuple((j, kind) for j, kind, _ in problems)
        if key == self._reported:
            return
        self._reported = key
        name = self.get_name()
        gap = segment_name(self.index - 1) if self.relaying else ""
        if problems:
            text = "; ".join(t for _, _, t in problems) + (f"; relaying the chain with a gap at {gap}" if gap else "")
            self.get_logger().warning(f"neighbour trouble: {text}")
            silent = [segment_name(j) for j, k, _ in problems if k == "silent"]
            lagging = [segment_name(j) for j, k, _ in problems if k == "lagging"]
            st = diag.status(name, name, diag.WARN, text, {"silent": silent, "lagging": lagging, "gap": gap})
        else:
            st = diag.status(name, name, diag.OK, "neighbours OK", {"silent": [], "lagging": [], "gap": ""})
        self._pub_diag.publish(diag.array(max(self.stamp_ns, 0), st))


def read_local_pose(layout, j, data):
    """A serialized TransformStamped that should be segment ``j``'s local pose (frames ``segment_{j-1}`` ->
    ``segment_j``): a neighbour's local_pose, or the pose_hint of segment j.

    :param layout: the :class:`~octo_ros.ros.wire.TransformLayout` of those frames (the usual message, read without
        decoding).
    :return: (stamp ns or None, the seven numbers px, py, pz, qx, qy, qz, qw, or None, None or a one-line reason to
        reject it: undecodable, other frames, NaN or a non-unit quaternion).
    """
    got = layout.read(data)
    if got is not None:
        ns, x = got
    else:
        try:
            ns, frame, child, pq = decode_transform_stamped(data)
        except Exception:  # noqa: BLE001 - an undecodable payload is a rejected message, never a crash
            return None, None, "undecodable TransformStamped payload"
        x = pq.tolist()
        if child != segment_frame(j) or frame != segment_frame(j - 1):
            return ns, x, f"frames {frame!r} -> {child!r}, expected {segment_frame(j - 1)!r} -> {segment_frame(j)!r}"
    return ns, x, pose_row_problem(x, DEFAULT_UNIT_TOL)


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
