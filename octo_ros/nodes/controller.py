"""The ``controller`` node: the tip controller (:class:`~octo_ros.control.ArmController`) behind ROS 2 topics.

It hears only the distal end of the nerve cord and the camera (the paper's assumptions 1-3):

- ``segment_NN/chain`` of the last segment N (geometry_msgs/PoseArray: the N local poses i-1_T_i);
- ``tip_vision/tip_pose`` (geometry_msgs/PoseStamped in ``world``: the measured tip pose G_T_N).

It never subscribes to a segment's local_pose. For each state (a chain and a tip pose of the same stamp)
it runs Eq. 15 (back-propagation from the tip) and the chosen controller, and publishes, stamped with
that state:

- ``segment_NN/leg_velocity_cmd`` for every segment (sensor_msgs/JointState, rates in velocity, m/s);
- ``controller/target`` (PoseStamped: the reference point of the step), ``controller/tip_error``
  (Vector3Stamped: p_tip - target, m);
- ``/diagnostics``: status, waypoint, condition number, damping, step scale, limit, stop reason and
  segment, the waypoints reached (``dwell_new``, JSON), the base error of Eq. 15.

A new reference arrives as nav_msgs/Path on ``controller/path``: the positions become a
:meth:`~octo_ros.trajectories.Trajectory.from_points` curve, over the header stamps when they strictly
increase, else over uniform spacing; the controller starts over on it.

After ``done`` or ``stopped`` it keeps answering every state with zero rates (the arm is held).
With ``tip_max_age`` > 0 it does not wait for the tip pose of the chain's stamp but uses the newest one
at most that old (for a camera with rate or latency).

Faults (wall-clock timeouts, as in lock-step the simulated time waits for the controller):

- **a lost segment**: a segment that falls silent is bridged by the one above it, which relays the chain
  with a gap there (all-NaN pose, :mod:`octo_ros.nodes.segment`). The controller never commands a segment
  it cannot hear (the simulator then holds it still, see its ``command_timeout``), and by
  ``on_segment_loss``: ``hold`` (default) answers every state with zero rates for the segments it hears, the
  whole arm held, until the chain is whole again; ``continue`` keeps tracking with the others: the lost
  segment's legs are held, so its pose is fixed, recovered once, when it is first missed, by Eq. 15 from the
  tip pose and the other N-1 poses when it is the only gap (else its last pose heard), and the tip task is
  shared by the other segments (``locked`` in :meth:`~octo_ros.control.ArmController.step`). The last
  segment N has no segment above it: when its chain stays away ``chain_timeout`` while tip poses keep
  coming, the controller listens to segment N-1's chain too, and uses it with a gap at N once N-1's chain has
  been ahead of N's for ``chain_timeout``. When the gap closes the lost segment is commanded again. Under either
  policy every segment missing from the chain is told where the controller believes it is, on
  ``segment_NN/pose_hint`` (TransformStamped, the frames of its local_pose; :meth:`~octo_ros.policy.
  SegmentLossPolicy.estimates`): a segment whose legs got no pose (it passes the chain on with a gap at itself)
  searches from there.
- **tip_vision silent**: once tip poses have come, a state whose chain came but no tip pose within
  ``tip_timeout`` is answered by holding the arm (zero rates), reported, and so is every later state until
  a tip pose comes again; tracking then resumes from the next state. (Before the first tip pose the
  controller waits, as the first messages of a graph coming up may be lost to discovery.)
- **target out of reach within the leg limits**: steps scaled by the limits for ``stuck_time`` sim s
  without the tip error falling by 1 % are reported (``unreachable``, WARN); the controller keeps trying.
- **a step other than controller.dt**: the controller integrates its law with ``controller.dt``; nodes
  started by hand with a simulator ``dt`` that differs step at another period. Once the closest two states
  it answered in its first :data:`DT_CHECK_STATES` were not ``controller.dt`` apart, it says so (one
  warning, ``dt_problem`` in every later report, WARN) and goes on.

Its leg commands carry its fully qualified node name in ``header.frame_id``: the simulator accepts commands
from one commander only (its ``commander`` parameter, :mod:`octo_ros.policy.commander`). Every
``COMMAND_TOPICS_CHECK`` wall s the controller counts the publishers of its command topics (graph); when
another node publishes there too it says so, naming it (a warning and ``<node>/commands`` on /diagnostics,
WARN), and again (OK) when it is gone.

A controller that is not the commander *stands by*, as a ros2_control controller that cannot claim its
interfaces stays inactive: it keeps answering every state with its commands (refused by the simulator, but
ready: a hand-over takes effect from its next command), and publishes no ``controller/target``,
``controller/tip_error`` or ``controller`` report, so that observers (the launcher's run record) hear the
commander's only. It knows the commander from the ``commander`` parameter it shares with the simulator at
start-up (default ``controller``: a controller started under another name stands by), and then, while another
node publishes on its command topics or it stands by, from the simulator's own parameter
(``simulator/get_parameters``, asked every ``COMMAND_TOPICS_CHECK`` s; a hand-over reaches it within that).

Bad input (:mod:`octo_ros.ros.guard`): a chain of the wrong length or frame, with a NaN (other than a
gap) or a non-unit quaternion, a tip pose with NaN, a non-unit quaternion or another frame than ``world``,
a stamp from the past (older than the newest on its stream) or the future (``stamp_tolerance`` ahead of
the ROS clock), and a Path that :func:`reference_from_path` refuses are rejected, counted and reported as
``controller/inputs`` on /diagnostics; none of them moves the arm.
"""
from __future__ import annotations

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PoseArray, PoseStamped, TransformStamped, Vector3Stamped
from nav_msgs.msg import Path
from rcl_interfaces.msg import ParameterType
from rcl_interfaces.srv import GetParameters
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rosgraph_msgs.msg import Clock as ClockMsg
from trajectory_msgs.msg import JointTrajectory

from octo_ros.control import ArmController
from octo_ros.control.latency import ActTicks, LatencyCompensator, LatencyEstimator
from octo_ros.control.progress import (
    ProgressWriter,
    progress_of,
    read_progress,
    reference_key,
    resume,
    write_progress,
)
from octo_ros.control.tip_fusion import TipFusion
from octo_ros.kinematics.quaternion import matrix_pq, pq_matrix, pq_to_matrices
from octo_ros.policy import ChainBypass, LimitWatch, SegmentLossPolicy, StampPairing, StepCheck, resolve_node_name
from octo_ros.ros import diagnostics as diag
from octo_ros.ros.conversions import leg_joint_names
from octo_ros.ros.executor import default_use_sim_time, node_main
from octo_ros.ros.guard import (
    GAP_ROW,
    MAX_COMMAND_POINTS,
    NEW,
    RESTART,
    SAME,
    InputGuard,
    StampGate,
    check_chain_payload,
    pose_stamped_values,
)
from octo_ros.ros.names import (
    CLOCK,
    CONTROLLER_ERROR,
    CONTROLLER_PATH,
    CONTROLLER_TARGET,
    DIAGNOSTICS,
    VISION_TIP,
    WORLD_FRAME,
    segment_frame,
    segment_name,
    segment_topic,
    step_seconds,
)
from octo_ros.ros.params import QOS_DEPTH_SPEC, STAMP_TOLERANCE_SPEC, ParamSpec, declare
from octo_ros.ros.path import reference_from_path
from octo_ros.ros.qos import record_qos, state_qos
from octo_ros.ros.report import ControllerReport
from octo_ros.ros.wire import (
    JointTrajectoryLayout,
    TransformLayout,
    decode_clock,
    encode_pose_stamped,
    encode_vector3_stamped,
    joint_names_blob,
)
from octo_ros.spec.settings import (
    ARM_SPECS,
    COMMANDER_SPEC,
    CONTROLLER_SPECS,
    LIMIT_SPECS,
    TIMING_SPECS,
    arm_from,
    check_home_within_limits,
    controller_config_from,
    leg_limits_from,
)
from octo_ros.trajectories import TrajectoryError, get_trajectory

__all__ = ["ControllerNode", "CONTROLLER_NODE_SPECS", "DT_CHECK_STATES", "main"]

#: States answered before the controller judges whether they come ``controller.dt`` apart.
DT_CHECK_STATES = 20
#: Wall seconds between two looks at the publishers of the controller's command topics (graph queries).
COMMAND_TOPICS_CHECK = 1.0

#: Parameters of the controller node besides ``arm.*``, ``controller.*`` and ``limits.*`` (octo_ros.spec.settings).
CONTROLLER_NODE_SPECS = [
    ParamSpec("trajectory", "ellipse", "Reference at start-up: a builtin name (line, ellipse, sinusoid, reach, "
              "fetch) or a CSV path (t,x,y,z); replaced by a Path on controller/path.", read_only=True),
    ParamSpec("tip_max_age", 0.0, "0: wait for the tip pose of the chain's stamp (lock-step); > 0: use the "
              "newest tip pose at most this old, sim s; it is carried to the state's stamp through the chain "
              "(octo_ros.control.tip_fusion: Eq. 15 at the camera's stamp, Eq. 8 at the state's).", min=0.0),
    ParamSpec("tip_filter_tau", 0.0, "Time constant of the low-pass filter on the base frame the camera's tip "
              "poses give (Eq. 15 at their stamps), sim s: > 0 averages a noisy camera out (a fixed base); 0 uses "
              "each measurement as it is. Only with tip_max_age > 0.", min=0.0, max=60.0),
    ParamSpec("on_segment_loss", "hold", "What to do while a segment is lost (a gap in the chain): hold (the "
              "whole arm still) or continue (track with the segments still heard, the lost one held).",
              choices=("hold", "continue")),
    ParamSpec("tip_timeout", 1.0, "Hold the arm when a state's tip pose has not come this long after its chain "
              "(tip_vision silent), wall s.", min=0.01),
    ParamSpec("chain_timeout", 1.0, "Listen to segment N-1's chain when segment N's has not come this long "
              "while tip poses keep coming; use it (gap at N) once it has been ahead this long, wall s.",
              min=0.01),
    ParamSpec("stuck_time", 0.5, "Report a target as unreachable within the leg limits when the steps have "
              "been scaled by the limits this long without the tip error falling by 1 %, sim s.", min=0.0),
    STAMP_TOLERANCE_SPEC,
    ParamSpec("command_horizon", 10, "Set-points per leg command (trajectory_msgs/JointTrajectory points, one "
              "tick apart): the first for the tick the command acts over, the others the step's twists continued "
              "along their trend, so that the arm runs on through up to this many ticks minus one of late or lost "
              "commands.", min=1, max=MAX_COMMAND_POINTS),
    ParamSpec("tracking_start_margin", 3, "Real time with latency_compensation: ticks the tracking reference "
              "waits at its start point once the tip is there. The commands of the wait hold the start and then "
              "carry the first tracking step, so that a first tracking command up to this many ticks late costs "
              "nothing (the reference leaves at full speed, the commands before it are at rest: one that late "
              "left the arm a tick of the reference behind). 0: no wait; lock-step never waits.", min=0, max=50),
    ParamSpec("latency_compensation", True, "Step the controller on the arm predicted at the tick its command will "
              "act (the measured latency and the commands in flight: a Smith predictor, "
              "octo_ros.control.latency); false: every command is computed for the state it answers. Lock-step "
              "has no latency, so this changes nothing there."),
    ParamSpec("diagnostics_period", 0.1, "Simulated seconds between /diagnostics reports (0: every control "
              "step, as the launcher's run collector needs; a status change, a waypoint reached or a stop is "
              "always reported).", min=0.0),
    ParamSpec("progress_file", "", "Where the controller keeps its progress (the waypoint, the tracking phase's "
              "time, done: octo_ros.control.progress), JSON; a controller started again with the same file resumes "
              "there instead of starting its task over (\"\": none; the launcher gives one per run).",
              read_only=True),
    ParamSpec("progress_period", 0.1, "Sim s between two writes of an unchanged progress (a change is written at "
              "once).", min=0.001),
    COMMANDER_SPEC,
    QOS_DEPTH_SPEC,
]


class _Muted:
    """A publisher stand-in that publishes nothing: the target, error and report of a controller standing by."""

    __slots__ = ()

    def publish(self, msg):
        pass


_MUTED = _Muted()


class ControllerNode(Node):
    """The tip controller as a node (see the module docstring). :param kwargs: passed to rclpy Node."""

    def __init__(self, **kwargs):
        super().__init__("controller", **kwargs)
        values = declare(self, list(ARM_SPECS) + list(TIMING_SPECS) + list(CONTROLLER_SPECS) + list(LIMIT_SPECS)
                         + CONTROLLER_NODE_SPECS)
        default_use_sim_time(self)
        self.values = values
        self.arm = arm_from(values)
        self.config = controller_config_from(values, leg_limits_from(values))
        try:
            check_home_within_limits(self.arm, self.config.limits)
        except ValueError as exc:
            raise ValueError(f"{self.get_fully_qualified_name()}: {exc}") from None
        try:
            trajectory = get_trajectory(values["trajectory"])
        except TrajectoryError as exc:
            raise ValueError(f"{self.get_fully_qualified_name()}: parameter trajectory: {exc}") from None
        self.controller = ArmController(self.arm, trajectory, self.config)
        if bool(values["realtime"]):
            self.controller.pause_gap = float("inf")    # late steps: the actuators moved on (see pause())
        N = self.arm.N
        self.dt = self.config.dt
        self.dt_ns = int(round(self.dt * 1e9))
        self.realtime = bool(values["realtime"])
        self.latency = LatencyEstimator(self.dt, window=50, quantile=0.5)   # measured ticks, for the report
        self._clock_seen = None                  # real time: (newest /clock ns, steady ns it arrived)
        self._delay = 0                          # the last step's d (ticks between its state and t_a)
        self._act_ticks = ActTicks(self.dt_ns)   # real time: t_a of each command, never before the last one
        self.compensator = LatencyCompensator(self.controller, latency=0, horizon=int(values["command_horizon"]))
        self.max_age_ns = int(round(float(values["tip_max_age"]) * 1e9))
        qos = state_qos(int(values["qos_depth"]))
        self._pub_cmd = [self.create_publisher(JointTrajectory, segment_topic(i, "leg_velocity_cmd"), qos)
                         for i in range(1, N + 1)]
        record = record_qos(int(values["qos_depth"]))
        self._pub_target = self.create_publisher(PoseStamped, CONTROLLER_TARGET, record)
        self._pub_error = self.create_publisher(Vector3Stamped, CONTROLLER_ERROR, qos)
        self._pub_diag = self.create_publisher(DiagnosticArray, DIAGNOSTICS, record)
        self._sub_chain = self.create_subscription(PoseArray, segment_topic(N, "chain"), self._on_chain, qos,
                                                   raw=True)
        self._chain_topic = self._sub_chain.topic_name       # for rejections (rclpy asks rcl at every call)
        # the commands name their sender (header.frame_id): the simulator obeys its commander only
        me = self.get_fully_qualified_name()
        self._cmd_layouts = [JointTrajectoryLayout(joint_names_blob(leg_joint_names(i), me),
                                                   int(values["command_horizon"]), 6, self.dt_ns)
                             for i in range(1, N + 1)]
        self._sub_tip = self.create_subscription(PoseStamped, VISION_TIP, self._on_tip, qos, raw=True)
        self._sub_path = self.create_subscription(Path, CONTROLLER_PATH, self._on_path, state_qos(10))
        if self.realtime:   # the simulator's time now, for the tick a command will act at (_act_ns)
            self._sub_clock = self.create_subscription(ClockMsg, CLOCK, self._on_clock, state_qos(2), raw=True)
        self._qos = qos
        self.guard = InputGuard(self, self._pub_diag, lambda: max(self._answered_ns, 0))
        self._stamps = StampGate(self, float(values["stamp_tolerance"]))
        self._steady = Clock(clock_type=ClockType.STEADY_TIME)
        self.loss = SegmentLossPolicy(self.arm.G_T_0, N, self.policy)
        self.pairing = StampPairing(self.max_age_ns)
        # a camera's tip of another stamp than the state's is carried to it through the chain
        self.fusion = TipFusion(float(values["tip_filter_tau"]), keep=8 + self.max_age_ns // max(self.dt_ns, 1))
        self.limit_watch = LimitWatch(float(values["stuck_time"]))
        self.step_check = StepCheck(self.dt, DT_CHECK_STATES)
        self.vision_silent = False
        self.bypass = ChainBypass(float(values["chain_timeout"]))   # segment N silent: N-1's chain with a gap
        self._bypass = None                      # the subscription to segment_{N-1}/chain while bypassing
        self._lost_changed = False
        self._hold_why = ""
        # where the last command drives each segment ((N, 4, 4), kept as sent), where it drove each lost segment when
        # it was lost (its pose hint with several gaps), and the pose_hint publishers, made for a segment when it is
        # first lost (a fault path, as the bypass)
        self._last_poses = None
        self._commanded = np.full((N, 4, 4), np.nan)
        self._pub_hint = {}
        self._watch = self.create_timer(0.05, self._watch_tick, clock=self._steady)
        self._cmd_publishers = None      # (publisher count per command topic, the other publishers' names)
        self._cmd_watch = self.create_timer(COMMAND_TOPICS_CHECK, self._watch_command_topics, clock=self._steady)
        self._answered_ns = -1           # stamp of the last state answered
        self._answer = None              # the messages of that answer, for resends
        self._dwell_sent = 0
        self._last_status = None
        self._next_diag = 0.0
        self.last_output = None
        # not the commander: stand by (see the module docstring)
        self._diag_out = self._pub_diag
        self._observer_pubs = (self._pub_target, self._pub_error, self._pub_diag)
        self._commander_client = self.create_client(GetParameters, "simulator/get_parameters")
        self._commander_query = None
        self.standby = False
        try:
            commander = resolve_node_name(values["commander"], self.get_namespace())
        except ValueError as exc:
            raise ValueError(f"{self.get_fully_qualified_name()}: parameter commander: {exc}") from None
        self._set_standby(commander)
        self._progress_path = str(values["progress_file"]).strip()
        self._progress_writer = ProgressWriter(float(values["progress_period"])) if self._progress_path else None
        self._resume_from = None         # the progress a predecessor wrote, applied at the first control step
        self._task_key = reference_key(self.controller)      # of its task: once, not at every step
        if self._progress_path:
            try:
                self._resume_from = read_progress(self._progress_path)
            except ValueError as exc:
                self.get_logger().warning(f"progress not resumed: {exc}")

    @property
    def policy(self) -> str:
        """``on_segment_loss``: ``hold`` or ``continue`` (may be set at run time)."""
        return str(self.values["on_segment_loss"])

    @property
    def lost(self):
        """(N,) bool: the segments missing from the chain, as last answered."""
        return self.loss.lost

    @property
    def unreachable(self) -> bool:
        """A target out of reach within the leg limits (:class:`~octo_ros.policy.LimitWatch`)."""
        return self.limit_watch.unreachable

    @property
    def dt_problem(self) -> str:
        """The states come at another step than ``dt`` (:class:`~octo_ros.policy.StepCheck`), or ""."""
        return self.step_check.problem

    # ------------------------------------------------------------------ inputs
    def _decode_chain(self, data, key, count, topic):
        """(stamp ns, verdict, pq (count, 7), gaps (count,)) of a valid serialized chain, or None (rejected)."""
        ns, verdict, pq, reason = check_chain_payload(data, count, self._stamps, key)
        if reason is not None:
            self.guard.reject(topic, reason)
            return None
        pq = np.array(pq, dtype=float)   # our own copy (the decoded one is a read-only view of the message)
        return ns, verdict, pq, np.all(np.isnan(pq), axis=1)

    def _on_chain(self, data):
        """The distal chain (serialized PoseArray of the N local poses; a gap: a pose of NaN)."""
        got = self._decode_chain(data, "chain", self.arm.N, self._chain_topic)
        if got is None:
            return
        ns, verdict, pq, gaps = got
        was_silent = self.bypass.silent
        if self.bypass.on_chain(ns, restart=verdict == RESTART):
            self._end_bypass(f"{segment_name(self.arm.N)} is heard again", was_silent)
        if verdict == RESTART:
            self._restart("the simulator restarted (the chain and the clock went back)")
        elif ns == self._answered_ns:
            self._resend()
            return
        elif ns < self._answered_ns:
            return                       # an old state (answered from the bypass already)
        self._store_chain(ns, pq, gaps)

    def _store_chain(self, ns, pq, gaps):
        self.loss.heard(pq, gaps)
        self.pairing.add_chain(ns, (pq, gaps), self._steady.now().nanoseconds)
        self._try(ns)

    def _on_bypass(self, data):
        """segment_{N-1}/chain (heard while segment N's chain stays away): with a gap at N once N is silent."""
        got = self._decode_chain(data, "bypass", self.arm.N - 1, self._bypass.topic_name if self._bypass else "")
        if got is None:
            return
        ns, verdict, pq, gaps = got
        chain = (np.vstack([pq, GAP_ROW]), np.append(gaps, True))
        use = self.bypass.on_bypass_chain(ns, chain, self._steady.now().nanoseconds, self._answered_ns)
        if use is not None:
            self._store_chain(ns, *use)

    def _on_tip(self, data):
        """The measured tip pose (serialized PoseStamped in world), kept as its (7,) row until its chain."""
        ns, pq, reason = pose_stamped_values(data, WORLD_FRAME)
        if reason is None:
            verdict = self._stamps.check("tip", ns)
            if verdict == SAME:
                return
            if verdict not in (NEW, RESTART):
                reason = verdict
        if reason is not None:
            self.guard.reject(self._sub_tip.topic_name, reason)
            return
        self.bypass.on_tip(ns, self._steady.now().nanoseconds, restart=verdict == RESTART)
        if self.vision_silent:
            self.vision_silent = False
            self.get_logger().info(f"t = {ns * 1e-9:g} s: tip poses again; tracking resumes")
        if ns < self._answered_ns - self.max_age_ns and ns != 0:
            return
        if self.max_age_ns > 0:
            self.fusion.add_tip(ns, pq_matrix(pq))
        if self.pairing.add_tip(ns, pq):
            self._try(ns)

    def _try(self, ns):
        """Answer the state ``ns`` if its chain and a tip pose are there (:class:`~octo_ros.policy.StampPairing`:
        lock-step waits for the tip pose of the same stamp; with tip_max_age the newest one that young is used,
        else the arm is held)."""
        got = self.pairing.pair(ns, self.vision_silent)
        if got.kind == "control":
            self.control(ns, got.chain, got.tip, got.tip_ns)
        elif got.kind == "silent":
            self.hold(ns, f"no tip pose for {float(self.values['tip_timeout']):g} s (tip_vision silent)",
                      got.chain[0])
        elif got.kind == "stale" and self.bypass.newest_tip_ns < 0:
            # the camera's first measurement is still on its way (its latency): a start, not a fault
            self.hold(ns, "waiting for the camera's first tip pose", got.chain[0], warn=False)
        elif got.kind == "stale":
            self.hold(ns, f"no tip pose within tip_max_age = {self.max_age_ns * 1e-9:g} s", got.chain[0])

    def _publish_cmds(self, start_ns, setpoints, rates):
        """Publish one leg command per segment heard (the lost ones get none: the simulator holds them):
        trajectory_msgs/JointTrajectory stamped ``start_ns`` (the tick it acts from), point h the set-points
        (H, N, 6) m and feed-forward rates (H, N, 6) m/s for start + (h + 1) dt. Returns [(publisher, message)]
        for resends."""
        layouts = self._cmd_layouts             # every command has command_horizon points (fixed at start)
        pos, vel = setpoints.transpose(1, 0, 2).tolist(), rates.transpose(1, 0, 2).tolist()
        pairs = [(self._pub_cmd[i], layouts[i].encode(start_ns, pos[i], vel[i]))
                 for i in range(self.arm.N) if not self.lost[i]]
        for pub, msg in pairs:
            pub.publish(msg)
        return pairs

    def _on_clock(self, data):
        """Real time: the simulator's /clock (its newest state's time) and when it arrived (steady clock)."""
        self._clock_seen = (decode_clock(data), self._steady.now().nanoseconds)

    def _act_ns(self, ns):
        """The tick the command answering the state ``ns`` will act from, t_a = t_k + d dt.

        Lock-step: ``ns`` itself (the simulator waits for the command). Real time: the simulator's time now,
        extrapolated on the wall clock from its newest /clock after t = 0 (or tip pose) and when that arrived,
        plus a tenth of a tick for the command's way to the simulator, rounded down to a tick: the state the
        simulator will have published when the command gets there, and never before the last command's tick
        (:class:`~octo_ros.control.latency.ActTicks`). The latency d is recorded
        (:class:`~octo_ros.control.latency.LatencyEstimator`) and reported."""
        if not (self.realtime and bool(self.values["latency_compensation"])):
            self._delay = 0
            self.compensator.start_margin = 0
            return ns
        self.compensator.start_margin = int(self.values["tracking_start_margin"])
        now = self.bypass.newest_tip_ns
        if self._clock_seen is not None and self._clock_seen[0] > 0:
            # not from t = 0: the simulator waits there for the first commands before its clock runs (its
            # realtime_start_wait), so the time since that /clock is not the arm's
            stamp, wall = self._clock_seen
            now = max(now, stamp + (self._steady.now().nanoseconds - wall))
        act, d = self._act_ticks.act_ns(ns, now)
        self.latency.add(ns * 1e-9, (ns + d * self.dt_ns) * 1e-9)
        self._delay = int((act - ns) // self.dt_ns)
        return act

    def _hold_setpoints(self, pq):
        """(H, N, 6) set-points holding every segment heard at its measured legs (zeros for the others, which
        get no command). :param pq: (N, 7) the chain's poses, NaN rows at its gaps, or None."""
        H, N = int(self.values["command_horizon"]), self.arm.N
        legs = np.zeros((N, 6))
        if pq is not None:
            known = np.all(np.isfinite(pq), axis=1)
            if known.any():
                T = self.arm.home_local_T()
                T[known] = pq_to_matrices(pq[known])
                legs[known] = self.arm.leg_lengths(T)[known]
        return np.repeat(legs[None], H, axis=0)

    def _lost_names(self):
        return self.loss.lost_names()

    def hold(self, ns, why, pq=None, warn=True):
        """Answer the state ``ns`` by holding the arm (set-points at the legs of the chain ``pq`` (N, 7), zero
        feed-forward) without a control step; reported (logged as a warning when it starts, as info with
        ``warn`` False: the wait for the camera's first measurement)."""
        self.compensator.reset()            # no command of ours is in flight any more: predict from the measurement
        self.controller.pause()             # a timed reference waits while the arm is held
        setpoints = self._hold_setpoints(pq)
        pairs = self._publish_cmds(self._act_ns(ns), setpoints, np.zeros_like(setpoints))
        if pq is not None:                  # the segments heard are held where they were measured
            known = np.all(np.isfinite(pq), axis=1)
            self._last_poses = np.full((self.arm.N, 4, 4), np.nan)
            self._last_poses[known] = pq_to_matrices(pq[known])
        last = self.last_output
        tx, ty, tz = (np.asarray(last.target, dtype=float) if last is not None else np.zeros(3)).tolist()
        target = encode_pose_stamped(ns, WORLD_FRAME, (tx, ty, tz, 0.0, 0.0, 0.0, 1.0))
        error = encode_vector3_stamped(ns, WORLD_FRAME, (0.0, 0.0, 0.0))
        self._pub_target.publish(target)
        self._pub_error.publish(error)
        t = step_seconds(ns, self.dt)
        period = float(self.values["diagnostics_period"])
        report = None
        if (period <= 0 or why != self._hold_why or self._last_status != "holding"
                or t >= self._next_diag - 1e-12):
            self._next_diag = t + period
            rep = ControllerReport(
                step=int(self.controller.k), sim_time_s=t, status="holding",
                waypoint=int(last.waypoint) if last is not None else -1, reason=why,
                dwell_count=len(self.controller.dwell), lost=self._lost_names(), on_segment_loss=self.policy,
                vision_silent=self.vision_silent, unreachable=self.unreachable)
            st = diag.status("controller", "controller", diag.WARN, f"holding: {why}", rep.values())
            report = diag.array(ns, st)
            self._pub_diag.publish(report)
        self._answered_ns = ns
        self._answer = (pairs, target, error, report)
        if self._last_status != "holding" or why != self._hold_why:
            (self.get_logger().warning if warn else self.get_logger().info)(f"t = {ns * 1e-9:g} s: holding the "
                                                                             f"arm: {why}")
        self._last_status = "holding"
        self._hold_why = why

    def _restart(self, why):
        self.get_logger().info(f"{why}; the controller starts over")
        self.controller.reset()
        self.compensator.reset()
        self._act_ticks.reset()
        self._answered_ns = -1
        self._answer = None
        self._dwell_sent = 0
        self.pairing.clear(keep_tip_stamps=(0,))
        self.fusion.reset()
        self._next_diag = 0.0
        self.loss.reset()
        self.limit_watch.reset()
        self.step_check.reset()

    def _check_dt(self, ns):
        """The dt check of the module docstring, on the state ``ns`` about to be answered."""
        if self.step_check.check(ns):
            self._lost_changed = True
            self.get_logger().warning(self.dt_problem)

    def _on_path(self, msg):
        try:
            traj = reference_from_path(msg, self.arm, self.config.limits.l_max if self.config.limits else np.inf)
        except ValueError as exc:
            self.guard.reject(self._sub_path.topic_name, f"new reference refused: {exc}")
            return
        self.controller.set_trajectory(traj)
        self._task_key = reference_key(self.controller)
        self._dwell_sent = 0
        self._next_diag = 0.0
        self.limit_watch.restart_window()
        self.get_logger().info(f"new reference: {len(msg.poses)} poses; starting over on it")

    # ------------------------------------------------------------------ faults
    def _update_lost(self, ns, pq, gaps, G_T_tip):
        """The lost segments of the state ``ns`` (:class:`~octo_ros.policy.SegmentLossPolicy`), logged as they
        change.

        :return: (pq (N, 7) with every lost segment's held pose, "") to go on, or (None, why) to hold.
        """
        self.loss.policy = self.policy
        verdict = self.loss.update(pq, gaps, G_T_tip)
        t = ns * 1e-9
        if verdict.newly.any():
            if self._last_poses is not None:  # they get no command from now on: their legs end on the last one's
                self._commanded[verdict.newly] = self._last_poses[verdict.newly]
            names = [segment_name(i + 1) for i in np.flatnonzero(verdict.newly)]
            self.get_logger().warning(f"t = {t:g} s: {', '.join(names)} lost (a gap in the chain); "
                                      f"on_segment_loss = {self.policy}")
            self._lost_changed = True
        if verdict.back.any():
            names = [segment_name(i + 1) for i in np.flatnonzero(verdict.back)]
            self.get_logger().info(f"t = {t:g} s: {', '.join(names)} heard again; commanding it again")
            self._lost_changed = True
        return verdict.pq, verdict.why

    def _publish_hints(self, ns, pq, gaps, G_T_tip):
        """Tell every segment missing from the chain of the state ``ns`` where it is believed to be
        (``segment_NN/pose_hint``, :meth:`~octo_ros.policy.SegmentLossPolicy.estimates`): a segment that lost its
        pose searches from there (:meth:`~octo_ros.sim.proprioception.Proprioception.hint`)."""
        idx, poses = self.loss.estimates(pq, gaps, G_T_tip, self._commanded)
        for i, T in zip(idx.tolist(), poses):
            self._hint(i, ns, T)

    def _hint(self, i, ns, T):
        """Publish ``segment_{i+1}/pose_hint``: the (4, 4) pose ``T`` for the state ``ns`` (its publisher made on
        first use)."""
        pub = self._pub_hint.get(i)
        if pub is None:
            layout = TransformLayout(segment_frame(i), segment_frame(i + 1))
            pub = self._pub_hint[i] = (self.create_publisher(TransformStamped, segment_topic(i + 1, "pose_hint"),
                                                             self._qos), layout)
        pub[0].publish(pub[1].encode(ns, matrix_pq(T).tolist()))

    @property
    def n_silent(self) -> bool:
        """Segment N counts as silent: segment N-1's chains are used with a gap at N
        (:class:`~octo_ros.policy.ChainBypass`)."""
        return self.bypass.silent

    def _end_bypass(self, why, was_silent):
        """Stop listening to segment_{N-1}/chain (see the module docstring)."""
        if was_silent:
            self.get_logger().info(f"{why}: its chain is used again")
        if self._bypass is not None:
            self.destroy_subscription(self._bypass)
            self._bypass = None
        self._stamps.forget("bypass")

    def _watch_tick(self):
        """Every 0.05 wall s: tip_vision silent (a chain waits for its tip pose), segment N silent."""
        now = self._steady.now().nanoseconds
        if not self.vision_silent and self.bypass.newest_tip_ns >= 0:
            late = self.pairing.overdue(self._answered_ns, now, int(float(self.values["tip_timeout"]) * 1e9))
            if late is not None:
                self.vision_silent = True
                self.get_logger().warning(f"no tip pose for {late[1] * 1e-9:.2f} s after a chain (newest t = "
                                          f"{late[0] * 1e-9:g} s): tip_vision silent, holding the arm")
                self._try(late[0])
        self.bypass.timeout_ns = int(round(float(self.values["chain_timeout"]) * 1e9))
        event = self.bypass.watch(now) if self.arm.N > 1 else None
        N = self.arm.N
        if event is not None and event[0] == "listen":
            self.get_logger().warning(f"no chain from {segment_name(N)} for {event[1]:.2f} s while tip poses come: "
                                      f"listening to {segment_name(N - 1)}/chain too")
            self._bypass = self.create_subscription(PoseArray, segment_topic(N - 1, "chain"), self._on_bypass,
                                                    self._qos, raw=True)
        elif event is not None:
            self.get_logger().warning(f"{segment_name(N)} silent: {segment_name(N - 1)}'s chain has been ahead of "
                                      f"its for {event[1]:.2f} s; using it with a gap at {segment_name(N)}")
            if event[2] is not None and event[2][0] > self._answered_ns:
                self._store_chain(event[2][0], *event[2][1])

    def _watch_command_topics(self):
        """Every COMMAND_TOPICS_CHECK wall s: another node publishing on this controller's command topics is
        said when it appears and when it is gone (the graph is asked for names only when a count changed)."""
        counts = tuple(self.count_publishers(pub.topic_name) for pub in self._pub_cmd)
        if self.standby or (self._cmd_publishers is not None and self._cmd_publishers[1]):
            self._ask_commander()
        if self._cmd_publishers is not None and counts == self._cmd_publishers[0]:
            return
        me = self.get_fully_qualified_name()
        infos = [e for pub, n in zip(self._pub_cmd, counts) if n > 1
                 for e in self.get_publishers_info_by_topic(pub.topic_name)]
        if any(e.node_name == "_NODE_NAME_UNKNOWN_" for e in infos):
            return                       # an endpoint whose node is not discovered yet: look again next time
        others = sorted({f"{e.node_namespace.rstrip('/')}/{e.node_name}" for e in infos} - {me})
        before = self._cmd_publishers[1] if self._cmd_publishers is not None else []
        self._cmd_publishers = (counts, others)
        if others == before:
            return
        topics = sum(n > 1 for n in counts)
        if others:
            text = (f"another node publishes on {topics} of my {len(counts)} command topics "
                    f"(segment_NN/leg_velocity_cmd): {', '.join(others)}; the simulator obeys its commander only")
            self.get_logger().warning(text)
            level = diag.WARN
        else:
            text = f"no other publisher on my command topics any more (before: {', '.join(before)})"
            self.get_logger().info(text)
            level = diag.OK
        self._report_commands(level, text, others)
        if others:
            self._ask_commander()

    def _report_commands(self, level, text, others=None):
        others = self._cmd_publishers[1] if others is None and self._cmd_publishers is not None else others or []
        st = diag.status(f"{self.get_name()}/commands", self.get_name(), level, text,
                         {"others": list(others), "standby": bool(self.standby)})
        self._diag_out.publish(diag.array(max(self._answered_ns, 0), st))

    def _ask_commander(self):
        """Ask the simulator for its ``commander`` (one request at a time; the answer comes to _on_commander)."""
        if self._commander_query is not None and not self._commander_query.done():
            return
        if not self._commander_client.service_is_ready():
            return
        self._commander_query = self._commander_client.call_async(GetParameters.Request(names=["commander"]))
        self._commander_query.add_done_callback(self._on_commander)

    def _on_commander(self, future):
        try:
            values = future.result().values
        except Exception:  # noqa: BLE001 - no answer: ask again at the next check
            return
        if values and values[0].type == ParameterType.PARAMETER_STRING:
            try:
                self._set_standby(resolve_node_name(values[0].string_value, self.get_namespace()))
            except ValueError:
                pass

    def _set_standby(self, commander):
        """Stand by (publish no target, error, report or pose hint) unless ``commander`` (fully qualified) is this
        node."""
        on = commander != self.get_fully_qualified_name()
        if on == self.standby:
            return
        self.standby = on
        self._pub_target, self._pub_error, self._pub_diag = (_MUTED,) * 3 if on else self._observer_pubs
        if on:
            text = (f"standing by: the commander is {commander}; my leg commands are refused, and I publish no "
                    "target, tip error or report until the simulator names me")
            self.get_logger().warning(text)
            self._report_commands(diag.WARN, text)
        else:
            self._lost_changed = True         # the next answer is reported
            self._next_diag = 0.0
            text = "the simulator names me its commander: commanding the arm"
            self.get_logger().info(text)
            self._report_commands(diag.OK, text)

    # ------------------------------------------------------------------ control
    def control(self, ns, chain, tip, tip_ns):
        """One control step on the state stamped ``ns`` (chain: (pq (N, 7), gaps (N,)); tip: its (7,) pose row,
        stamped ``tip_ns``): ArmController.step, then publish the answer.

        A tip pose of an older stamp (a camera with latency or a lower rate, ``tip_max_age`` > 0) is carried to
        ``ns`` through the chain (:class:`~octo_ros.control.tip_fusion.TipFusion`), and so is every tip pose
        when ``tip_filter_tau`` > 0; a chain with a gap uses the tip pose as it came."""
        t = step_seconds(ns, self.dt)
        pq, gaps = chain
        G_T_tip = pq_matrix(tip)
        if self.max_age_ns > 0 and not gaps.any():
            chain_T = pq_to_matrices(pq)
            self.fusion.add_chain(ns, chain_T)
            if tip_ns != ns or self.fusion.tau > 0.0:
                fused = self.fusion.tip(chain_T)
                if fused is not None:
                    G_T_tip = fused
        measured = pq                        # NaN rows at the gaps (the chain's own)
        pq, why = self._update_lost(ns, pq, gaps, G_T_tip)
        if gaps.any() and not self.standby:  # the commander's word only, as its target and report
            self._publish_hints(ns, measured, gaps, G_T_tip)
        if pq is None:
            self.hold(ns, why, measured)
            return
        local_T = pq_to_matrices(pq)
        self._check_dt(ns)
        # the command acts from t_a >= t_k: step on the arm predicted there (lock-step: t_a = t_k, the state itself)
        act_ns = self._act_ns(ns)
        t_a = step_seconds(act_ns, self.dt)
        if self._resume_from is not None:
            self._resume(t_a, G_T_tip)
        cmd = self.compensator.step(t, G_T_tip, local_T, locked=self.lost if self.lost.any() else None, t_act=t_a)
        if not self.standby:
            # a report the tip showed to be the other pose of its legs: its segment is told, and goes on from there
            for i, T in self.compensator.predictor.taken.items():
                self._hint(i, ns, T)
        out = cmd.output
        self.last_output = out
        self._watch_limits(t_a, out)
        if np.all(np.isfinite(cmd.setpoints[:, ~self.lost])):
            pairs = self._publish_cmds(act_ns, cmd.setpoints, cmd.rates)
            self._last_poses = cmd.poses[-1]
        else:                                # a stop on non-finite input: hold at the measured legs
            setpoints = self._hold_setpoints(measured)
            pairs = self._publish_cmds(act_ns, setpoints, np.zeros_like(setpoints))
        # the step's reference, its error and the report are for t_a (the recorded tip of t_a pairs with them)
        tx, ty, tz = np.asarray(out.target, dtype=float).tolist()
        target = encode_pose_stamped(act_ns, WORLD_FRAME, (tx, ty, tz, 0.0, 0.0, 0.0, 1.0))
        error = encode_vector3_stamped(act_ns, WORLD_FRAME, np.asarray(out.tip_error, dtype=float))
        self._pub_target.publish(target)
        self._pub_error.publish(error)
        report = self._report(act_ns, t_a, out, cmd.prediction.G_T_tip, cmd.prediction.local_T)
        self._answered_ns = ns
        self._answer = (pairs, target, error, report)
        if self._progress_writer is not None and not self.standby:
            self._write_progress(t_a)
        if out.stopped and self._last_status != "stopped":
            self.get_logger().error(f"controller stopped: {out.reason}")
        elif out.done and self._last_status != "done":
            self.get_logger().info(f"t = {t:g} s: trajectory done")
        self._last_status = out.status

    def _resume(self, t, G_T_tip):
        """Resume where the progress file says a predecessor was (:func:`~octo_ros.control.progress.resume`)."""
        prog, self._resume_from = self._resume_from, None
        window = 2.0 * float(self.values["progress_period"]) + 10.0 * self.dt
        try:
            text = resume(self.controller, prog, t, G_T_tip[:3, 3], window, self._task_key)
        except ValueError as exc:
            self.get_logger().warning(f"progress not resumed: {exc}; starting the task over")
            return
        self.get_logger().info(f"t = {t:g} s: resuming from {self._progress_path} ({prog.text()} at "
                               f"t = {prog.t:g} s): {text}")

    def _write_progress(self, t):
        prog = progress_of(self.controller, t, self._task_key)
        if self._progress_writer.due(prog):
            try:
                write_progress(self._progress_path, prog)
            except OSError as exc:
                self.get_logger().error(f"progress cannot be written to {self._progress_path}: {exc.strerror}; "
                                        "a controller started again will start its task over")
                self._progress_writer = None

    def _watch_limits(self, t, out):
        """``unreachable``: steps scaled by the leg limits for stuck_time s without |e| falling by 1 %
        (:class:`~octo_ros.policy.LimitWatch`), logged when it begins and when it ends."""
        e = float(np.linalg.norm(out.tip_error))
        event = self.limit_watch.update(t, e, bool(out.limited_by) and not out.stopped and not out.done)
        if event == "ended":
            self._lost_changed = True
            self.get_logger().info(f"t = {t:g} s: the steps are within the leg limits again")
        elif event == "began":
            self._lost_changed = True
            x, y, z = np.asarray(out.target, dtype=float).tolist()
            self.get_logger().warning(
                f"t = {t:g} s: target ({x:.4g}, {y:.4g}, {z:.4g}) m cannot be reached within the leg limits: "
                f"|e| = {1e3 * e:.3f} mm has not fallen for {self.limit_watch.since(t):.3g} s of steps limited by "
                f"{out.limited_by}")

    def _resend(self):
        if self._answer is None:
            return
        pairs, target, error, report = self._answer
        for pub, msg in pairs:
            pub.publish(msg)
        self._pub_target.publish(target)
        self._pub_error.publish(error)
        if report is not None:
            self._pub_diag.publish(report)

    def _report(self, ns, t, out, G_T_tip, local_T):
        dwell = self.controller.dwell
        new = dwell[self._dwell_sent:]
        period = float(self.values["diagnostics_period"])
        changed = bool(new) or out.status != self._last_status or self._lost_changed
        if period > 0 and not changed and t < self._next_diag - 1e-12:
            return None
        self._lost_changed = False
        self._next_diag = t + period
        self._dwell_sent = len(dwell)
        # Eq. 15 from the measured tip: how far the recovered base frame is from the true one
        G_T = self.controller.G_T        # the step's own Eq. 15 poses, when it got that far
        G_T_0 = (self.arm.back_propagate(G_T_tip, local_T) if G_T is None else G_T)[0]
        base_err = float(np.linalg.norm(G_T_0[:3, 3] - self.arm.G_T_0[:3, 3]))
        lost = self._lost_names()
        warn = out.limited_by or lost or self.unreachable or self.dt_problem
        level = diag.ERROR if out.stopped else (diag.WARN if warn else diag.OK)
        e = float(np.linalg.norm(out.tip_error))
        wp = f", waypoint {out.waypoint + 1}/{len(self.controller.P)}" if out.waypoint >= 0 else ""
        message = out.reason if out.stopped else f"{out.status}{wp}, |e| = {1e3 * e:.3f} mm"
        if lost and not out.stopped:
            message += f"; continuing without {', '.join(lost)} (held)"
        if self.unreachable and not out.stopped:
            message += f"; target cannot be reached within the leg limits ({out.limited_by})"
        if self.dt_problem and not out.stopped:
            message += f"; {self.dt_problem}"
        pred = self.compensator.predictor
        rep = ControllerReport(
            step=int(out.step), sim_time_s=float(t), status=out.status, waypoint=int(out.waypoint), tip_error_m=e,
            condition=float(out.condition), damping=float(out.damping), scale=float(out.scale),
            limited_by=out.limited_by, reason=out.reason, segment=int(out.segment), base_error_m=base_err,
            dwell_count=len(dwell), dwell_new=[dict(d) for d in new], lost=lost, on_segment_loss=self.policy,
            lost_residual_m=float(self.loss.residual), vision_silent=self.vision_silent,
            unreachable=self.unreachable, dt_problem=self.dt_problem,
            latency_ticks=int(self.latency.ticks) if self.latency.samples else -1,
            delay_ticks=self._delay, feasible=bool(out.feasible), saturated=int(out.saturated),
            reports_corrected=pred.corrected, followed_other_pose=pred.followed)
        st = diag.status("controller", "controller", level, message, rep.values())
        msg = diag.array(ns, st)
        self._pub_diag.publish(msg)
        return msg


def main(args=None):
    """``python -m octo_ros.nodes.controller [--executor events|single] --ros-args ...``"""
    return node_main(lambda context: ControllerNode(context=context), args, prog="controller",
                     description="Tip controller of the octopus arm (Eq. 15 + Eq. 17/21 or tracking).")


if __name__ == "__main__":
    raise SystemExit(main())
