"""The ``simulator`` node: the arm's true state (an :class:`~octo_ros.sim.ArmSimulator`) behind ROS 2 topics.

It owns simulated time: it publishes ``/clock`` and stamps every state it publishes with the state's time
``k dt`` (integer nanoseconds). Per state k it publishes, all with the stamp t_k:

- ``segment_NN/joint_states`` (sensor_msgs/JointState, names ``segNN_leg1..6``): leg lengths (m) as
  position, the leg rates applied to reach this state (m/s) as velocity;
- ``simulator/tip_pose`` (geometry_msgs/PoseStamped in ``world``): the ground-truth tip pose G_T_N;
- ``/diagnostics``: step, sim time, clamped legs, held segments;
- every ``markers_period`` s: ``arm_markers`` (visualization_msgs/MarkerArray: plates, legs, tip).

The reference curve is published once (transient-local) on ``simulator/reference`` (nav_msgs/Path), and
again whenever a new one arrives on ``controller/path``.

Timing modes:

- **lock-step** (default): the simulator advances one step once it holds, from every segment, the
  ``segment_NN/leg_velocity_cmd`` stamped t_k (the command answering the current state); the run is
  deterministic and equals :func:`octo_ros.sim.run`. If the commands do not all arrive within
  ``resend_period`` wall seconds (start-up discovery, a lost message) it publishes state k again; every
  node answers a repeated stamp with its cached answer.
- **real-time** (``realtime: true``): it steps on a timer at 1/dt; a segment whose newest command is older
  than ``max_command_age`` (sim s) is held still and reported on /diagnostics. The clock starts once every
  segment has its first command, the controller's answer to state 0 (the arm waits for it at rest, state 0
  published again every ``first_resend_period``), or after ``realtime_start_wait`` wall s without it (a
  warning naming the silent segments): the first pass through a graph just built takes one or two ticks of 20 ms
  (19 and 39 ms, N = 20, one process), during which the arm used to move on the first command's later points while
  the controller's first answer came late. A tick whose state would be a second one in the graph not yet answered
  (``states_in_flight``) is stepped but not published, for at most ``answer_wait`` ticks in a row (with /clock
  still published; :class:`~octo_ros.sim.realtime.AnswerGate`), so that in a graph slower than a tick no state
  queues behind another.

A segment without a command (lock-step): once the run has started (every segment commanded once), a
segment whose command for the current state has not come ``command_timeout`` wall s after the state was
published is marked *lost*: the state is stepped with it held still (its legs keep their lengths), and it
is held and no longer waited for at every later step, reported on /diagnostics (WARN, ``held``), until a
command for it comes again, from which state on lock-step waits for it again. With every segment lost
(the controller is gone) the simulator steps at real-time pace (one step per dt of wall time, at most
1 kHz), every leg held, so that simulated time goes on as for a real arm and a restarted controller finds
a live state to answer. A healthy lock-step run never reaches the timeout, and stays deterministic.

Bad input: a command that is not six finite velocities named ``segNN_leg1..6``, stamped after the
current state (from the future) or before the newest command of its segment (from the past), and a
reference Path on ``controller/path`` that the controller would refuse (empty, NaN, non-unit quaternion,
fewer than 2 poses, out of reach) are rejected, counted and reported as ``simulator/inputs`` on
/diagnostics (:mod:`octo_ros.ros.guard`); nothing in them reaches the arm. Legs never go past the
limits: a step that would is clamped (:class:`~octo_ros.sim.ArmSimulator`), counted in
``clamped_leg_steps`` and reported WARN (which leg, which limit) in the next report.

One commander (:class:`~octo_ros.policy.CommandOwnership`): leg commands are accepted from one node, the
``commander`` parameter (default: the namespace's ``controller``), as ros2_control lets one controller claim a
command interface. The sender of a command is the node named in its ``header.frame_id`` (the controller writes
its fully qualified name there; rclpy 7.1 hands a subscription no publisher gid, see the README's security
section); a command naming another node, or none, is refused before its stamp is looked at (in lock-step it
changes nothing, not even the stamp bookkeeping), counted, and reported as ``simulator/commands`` on
/diagnostics (WARN, naming the sender; a sender that names nobody is named from the graph: the command topic's
other publishers) once when the refusals start and once (OK, with the count) when they stop.
``ros2 param set /octo/simulator commander controller_b`` hands over at once (the new commander must be
publishing the command topics, else the set is refused): its newest commands, refused a moment before, are
given to the arm in lock-step (no state waits for a resend); it is logged and reported, and the old
commander is refused from then on.

It starts once its own endpoints are matched (``autostart``), or when ``simulator/start``
(std_srvs/Trigger) is called.
"""
from __future__ import annotations

from collections import deque

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PoseStamped
from nav_msgs.msg import Path
from rcl_interfaces.msg import SetParametersResult
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rosgraph_msgs.msg import Clock as ClockMsg
from sensor_msgs.msg import JointState
from std_srvs.srv import Trigger
from trajectory_msgs.msg import JointTrajectory
from visualization_msgs.msg import MarkerArray

from octo_ros.kinematics.forward import UnreachableLegsError
from octo_ros.kinematics.quaternion import matrix_pq
from octo_ros.policy import CommandOwnership, Condition, FirstCommands, LockStepBarrier, resolve_node_name
from octo_ros.ros import diagnostics as diag
from octo_ros.ros.conversions import leg_joint_names, matrices_to_path
from octo_ros.ros.executor import node_main
from octo_ros.ros.guard import NEW, SAME, InputGuard, StampGate, trajectory_values
from octo_ros.ros.markers import MarkerEncoder, arm_markers
from octo_ros.ros.names import (
    CLOCK,
    CONTROLLER_PATH,
    DIAGNOSTICS,
    MARKERS,
    SIMULATOR_REFERENCE,
    SIMULATOR_TIP,
    WORLD_FRAME,
    segment_name,
    segment_topic,
    step_seconds,
)
from octo_ros.ros.params import QOS_DEPTH_SPEC, STAMP_TOLERANCE_SPEC, ParamSpec, declare
from octo_ros.ros.path import reference_from_path
from octo_ros.ros.qos import latched_qos, record_qos, state_qos
from octo_ros.ros.wire import (
    JointStateLayout,
    encode_clock,
    encode_pose_stamped,
    frame_id_blob,
    header_frame_id,
    joint_names_blob,
)
from octo_ros.sim import ArmSimulator
from octo_ros.sim.realtime import MAX_SKIPPED_PUBLISHED, AnswerGate, RealTimeStats, TickSchedule
from octo_ros.spec.settings import (
    ARM_SPECS,
    COMMANDER_SPEC,
    LIMIT_SPECS,
    TIMING_SPECS,
    arm_from,
    check_home_within_limits,
    leg_limits_from,
)
from octo_ros.trajectories import get_trajectory

__all__ = ["SimulatorNode", "SIMULATOR_SPECS", "arm_markers", "main"]

#: Parameters of the simulator besides ``arm.*`` and ``limits.*`` (octo_ros.spec.settings).
SIMULATOR_SPECS = [
    ParamSpec("trajectory", "ellipse", "Reference curve published on simulator/reference: a builtin name "
              "(line, ellipse, sinusoid, reach, fetch) or a CSV path.", read_only=True),
    ParamSpec("reference_points", 400, "Points of the published reference Path.", min=2, max=100000),
    ParamSpec("time_limit", 0.0, "Stop stepping at this simulated time, s (0: never).", min=0.0),
    ParamSpec("max_command_age", 0.02, "A command's set-point older than this is stale: its segment goes to the "
              "set-point and holds it (a position interface without a new command), sim s.", min=0.0),
    ParamSpec("resend_period", 1.0, "Lock-step: publish the current state again when not all commands "
              "arrived within this long, wall s.", min=0.01),
    ParamSpec("start_match_timeout", 5.0, "On start, wait at most this long for every joint_states, leg command "
              "and tip pose link of this node to be matched before state 0 is published, wall s.", min=0.0),
    ParamSpec("first_resend_period", 0.2, "Lock-step: until the first state is answered, publish it again after "
              "this long (links matched after the start; start-up, not a fault: logged at info), wall s.",
              min=0.01),
    ParamSpec("command_timeout", 1.5, "Lock-step: a segment whose command has not come this long after the "
              "state was published is held still and stepped without (0: wait for ever); real time: the start-up "
              "grace before a segment never commanded is reported as held, wall s.", min=0.0),
    ParamSpec("realtime_start_wait", 2.0, "Real time: the wall-clock schedule starts once every segment has its "
              "first command (the controller's answer to state 0, which the arm waits for at rest), or after this "
              "long (0: at once); state 0 is published again every first_resend_period meanwhile, wall s.", min=0.0),
    ParamSpec("autostart", True, "Start once every joint_states / leg_velocity_cmd / tip_pose endpoint is "
              "matched (false: wait for the simulator/start service).", read_only=True),
    ParamSpec("markers_period", 0.05, "Simulated seconds between arm_markers (0: none).", min=0.0),
    ParamSpec("clock_period", 0.01, "Simulated seconds between /clock messages (0: every step; 0.01: 100 Hz, "
              "ten times gazebo_ros's default rate; every message carries its own stamp).", min=0.0),
    ParamSpec("publish_skipped", False, "Real time: the joint states of the ticks a late callback stepped "
              "before the newest, and of the ticks that waited for an answer (states_in_flight), are published too "
              "(the last 7 at most, after the newest /clock, before the newest state), so that every segment solves "
              "every tick's legs; set it for the segments too (false: the newest state only).", read_only=True),
    ParamSpec("states_in_flight", 1, "Real time: at most this many states published and not yet answered (a leg "
              "command with a newer stamp answers one); a tick beyond them is stepped but its state waits, unpublished "
              "and counted, so that no state queues behind another in a graph that needs more than a tick per state "
              "(two in the split measured worse than one: README, \"One state at a time\").", min=1, max=20,
              read_only=True),
    ParamSpec("publish_on_answer", False, "Real time: a state held for states_in_flight goes out as soon as the "
              "answer comes, stamped with its tick (deferred), instead of the next tick's (README, \"One state at a "
              "time\": near the fold better, on the reach worse).", read_only=True),
    ParamSpec("answer_wait", 3, "Real time: ticks in a row a state may wait for states_in_flight to fall; the next "
              "is published (a timeout: the states before count as lost), and after three timeouts in a row with no "
              "answer every tick is, until one comes (0: every tick published, states_in_flight ignored), ticks.",
              min=0, max=100, read_only=True),
    ParamSpec("diagnostics_period", 0.1, "Simulated seconds between /diagnostics reports (0: every step, as "
              "the launcher's run collector needs; warnings and errors are always sent).", min=0.0),
    COMMANDER_SPEC,
    STAMP_TOLERANCE_SPEC,
    QOS_DEPTH_SPEC,
]

#: Wall seconds without a refused command of a sender before its refusal is reported as ended.
REFUSAL_QUIET = 1.0
#: The node name rmw reports for an endpoint whose node is not discovered yet.
_UNKNOWN_NODE = "_NODE_NAME_UNKNOWN_"


def _segment_names(mask):
    """The segment names (segment_NN) of the True entries of an (N,) mask, as a tuple."""
    return tuple(segment_name(i + 1) for i in np.flatnonzero(mask))


def _shown(names, most=5):
    """At most ``most`` names, comma-separated, with " ..." when there are more."""
    return ", ".join(names[:most]) + (" ..." if len(names) > most else "")


class SimulatorNode(Node):
    """The simulated arm as a node (see the module docstring).

    :param kwargs: passed to rclpy Node (context, namespace, parameter_overrides, ...).
    """

    def __init__(self, **kwargs):
        super().__init__("simulator", **kwargs)
        values = declare(self, list(ARM_SPECS) + list(TIMING_SPECS) + list(LIMIT_SPECS) + SIMULATOR_SPECS)
        self.values = values
        self.arm = arm_from(values)
        self.limits = leg_limits_from(values)
        try:
            check_home_within_limits(self.arm, self.limits)
        except ValueError as exc:
            raise ValueError(f"{self.get_fully_qualified_name()}: {exc}") from None
        self.dt = float(values["dt"])
        self.dt_ns = int(round(self.dt * 1e9))
        self.realtime = bool(values["realtime"])
        self._publish_skipped = bool(values["publish_skipped"])
        self.sim = ArmSimulator(self.arm, self.dt, limits=self.limits,
                                max_command_age=float(values["max_command_age"]))
        self.trajectory = get_trajectory(values["trajectory"])
        N = self.arm.N
        depth = int(values["qos_depth"])
        qos = state_qos(depth)
        self._pub_clock = self.create_publisher(ClockMsg, CLOCK, qos)
        self._pub_joint = [self.create_publisher(JointState, segment_topic(i, "joint_states"), qos)
                           for i in range(1, N + 1)]
        self._pub_tip = self.create_publisher(PoseStamped, SIMULATOR_TIP, record_qos(depth))
        self._pub_markers = self.create_publisher(MarkerArray, MARKERS, state_qos(10))
        self._markers = MarkerEncoder(self.arm)      # the arm_markers message, encoded in tens of us
        if not self._markers.fast:
            self.get_logger().info("arm_markers: this serializer's layout is not plain CDR; markers are built "
                                   "as messages (about 2 ms each at N = 20)")
        self._pub_ref = self.create_publisher(Path, SIMULATOR_REFERENCE, latched_qos())
        self._pub_diag = self.create_publisher(DiagnosticArray, DIAGNOSTICS, record_qos(depth))
        self._names = [leg_joint_names(i) for i in range(1, N + 1)]
        self._joint_layouts = [JointStateLayout(joint_names_blob(n), 6) for n in self._names]
        try:
            self.ownership = CommandOwnership(values["commander"], self.get_namespace(), quiet_after=REFUSAL_QUIET)
        except ValueError as exc:
            raise ValueError(f"{self.get_fully_qualified_name()}: parameter commander: {exc}") from None
        self._set_commander_bytes()
        self._publishers_seen = {}          # command topic -> (publisher count, node names): names unnamed senders
        self._last_refused = {}             # sender -> {segment: its newest refused command} (for a hand-over)
        self._subs = [self.create_subscription(JointTrajectory, segment_topic(i, "leg_velocity_cmd"),
                                               lambda data, i=i: self._on_command(i, data), qos, raw=True)
                      for i in range(1, N + 1)]
        self._sub_path = self.create_subscription(Path, CONTROLLER_PATH, self._on_path, state_qos(10))
        self._srv = self.create_service(Trigger, "simulator/start", self._on_start)
        self.barrier = LockStepBarrier(N)   # lock-step: the commands answering the current state, lost segments
        self._pending = {}                  # real time: segment index -> newest command not yet given to the actuators
        self._rates = np.zeros((N, 6))      # rates that produced the current state (velocity of joint_states)
        self.clamped = 0
        self.unreachable_steps = 0      # real time: steps at which some legs had no pose (stopped short)
        self._last_report = None
        self.started = False
        self.failed = ""
        self._held_prev = ()
        # real time: ticks, late ticks, command ages, and which ticks publish (rt.answers, an AnswerGate)
        self.rt = RealTimeStats(N, self.dt, answers=AnswerGate(int(values["answer_wait"]),
                                                               int(values["states_in_flight"]),
                                                               release=bool(values["publish_on_answer"])))
        self._unpublished = deque(maxlen=MAX_SKIPPED_PUBLISHED)   # real time, publish_skipped: states unpublished
        self._schedule = None                         # real time: the wall-clock tick schedule
        self._first_wait = None                       # real time: policy.FirstCommands while the clock waits
        self._first_timer = None
        self._rt_wall0 = None
        self._held_cond = Condition()                 # real time: segments stale or never commanded
        self._late_cond = Condition(hysteresis=10)    # real time: skipped ticks
        self._blocked_cond = Condition(hysteresis=10)  # real time: legs stopped short (no pose beyond)
        self._rt_armed = False                        # real time: every segment commanded once
        self._next_markers = 0.0
        self._next_clock = 0.0
        self._next_diag = 0.0
        self._steady = Clock(clock_type=ClockType.STEADY_TIME)
        self._state_wall = None
        self._sent_wall = None
        self._start_wall = None
        self._match_timer = None
        self._matched_cmd = (0, 0)             # leg command publishers, joint_states subscribers matched (last look)
        self._pace_wait_until = None           # paced: steady ns until which a commander that joined is waited for
        self._resends = 0
        self._limit_logged = False
        self.guard = InputGuard(self, self._pub_diag, lambda: self.state_ns)
        # commands: older than the newest of their segment = from the past, after the state = from the future
        # (real time: up to stamp_tolerance ahead, for a controller that predicts when its command acts)
        self._stamps = StampGate(self, float(values["stamp_tolerance"]) if self.realtime else 0.0,
                                 now_ns=lambda: self.state_ns)
        self._pace = None                      # lock-step, every segment lost: real-time pacing timer
        self._clamp_note = ""                  # clamping since the last report ("" if none)
        self._publish_reference(self.trajectory.dense(int(values["reference_points"])))
        if values["autostart"]:
            self._gate = self.create_timer(0.02, self._check_gate, clock=self._steady)
        self._watchdog = None
        if not self.realtime:
            periods = [float(values["resend_period"]), float(values["first_resend_period"])] + [
                float(values["command_timeout"])] * (
                float(values["command_timeout"]) > 0)
            self._watchdog = self.create_timer(max(0.01, 0.25 * min(periods)), self._check_resend,
                                               clock=self._steady)
        self._own_timer = self.create_timer(0.25, self._watch_refusals, clock=self._steady)
        self.add_on_set_parameters_callback(self._check_commander)
        self.add_post_set_parameters_callback(self._apply_commander)
        wait = "waiting for the graph" if values["autostart"] else "waiting for simulator/start"
        self.get_logger().info(f"{N} segments ({self.arm.preset}, alpha = {self.arm.alpha:.6g}), dt = {self.dt:g} s, "
                               f"{'real-time' if self.realtime else 'lock-step'}, commands from "
                               f"{self.ownership.commander}; {wait}")

    # ------------------------------------------------------------------ start
    @property
    def state_ns(self) -> int:
        """Stamp of the current state, ns."""
        return self.sim.k * self.dt_ns

    def _check_gate(self):
        if self.started:
            self._gate.cancel()
            return
        if self.graph_ready():
            self._gate.cancel()
            self.start()

    def _on_start(self, request, response):
        response.success = self.start()
        response.message = f"started at t = {self.sim.t:g} s" if response.success else (
            self.failed or "already started")
        return response

    def graph_ready(self) -> bool:
        """Whether this node's own links are matched (not only discovered): every joint_states publisher to a
        subscription, every leg command subscription to a publisher, the tip pose to a subscription. A message
        sent before its reader is matched is never delivered; discovery seen elsewhere (the collector's) does
        not mean these pairs are matched yet (measured: across processes the first state was lost on 2 runs in
        4 and the run waited a resend period, or for ever)."""
        return (all(p.get_subscription_count() >= 1 for p in self._pub_joint)
                and all(s.get_publisher_count() >= 1 for s in self._subs)
                and self._pub_tip.get_subscription_count() >= 1)

    def start(self) -> bool:
        """Publish state 0 (lock-step) / start the step timer (real-time) once :meth:`graph_ready` (polled
        every 10 ms, at most ``start_match_timeout``). False if already started."""
        if self.started:
            return False
        self.started = True
        self._start_wall = self._steady.now()
        if self.graph_ready():
            self._go()
        else:
            self._match_timer = self.create_timer(0.01, self._check_matched, clock=self._steady)
        return True

    def _check_matched(self):
        waited = (self._steady.now() - self._start_wall).nanoseconds * 1e-9
        matched = self.graph_ready()
        if matched or waited >= float(self.values["start_match_timeout"]):
            self.destroy_timer(self._match_timer)
            self._match_timer = None
            if not matched:
                self.get_logger().warning(f"starting with links not yet matched after {waited:.2f} s")
            self._go()

    def _go(self):
        self.get_logger().info(f"starting at t = {self.sim.t:g} s")
        self.publish_state()
        if self.realtime:
            self.rt.answers.sent()        # the first commands answer it
            # the arm waits at rest for its first commands, and its clock starts then (policy.FirstCommands)
            first = FirstCommands(self.arm.N, float(self.values["realtime_start_wait"]),
                                  self._steady.now().nanoseconds)
            if first.due(first.start_ns) == "start":
                self._run_clock()
                return
            self._first_wait = first
            self._first_timer = self.create_timer(float(self.values["first_resend_period"]), self._wait_first,
                                                  clock=self._steady)

    def _wait_first(self):
        """Real time, before the clock runs: publish state 0 again (links matched late), or start without the
        segments still silent once ``realtime_start_wait`` has passed."""
        first = self._first_wait
        if first is None:
            return
        now = self._steady.now().nanoseconds
        if first.due(now) == "resend":
            self.publish_state(resend=True)
            return
        missing = [segment_name(i + 1) for i in first.missing()]
        self.get_logger().warning(f"no first command from {_shown(missing)} after {first.waited_s(now):.2f} s: the "
                                  "real-time clock starts without them")
        self._run_clock()

    def _run_clock(self):
        """Start the real-time schedule: tick 0, the state published, is now."""
        first = self._first_wait
        if first is not None:
            self._first_wait = None
            self.destroy_timer(self._first_timer)
            self._first_timer = None
            self.get_logger().info(f"first commands after {1e3 * first.waited_s(self._steady.now().nanoseconds):.0f} "
                                   "ms: the real-time clock starts")
        now = self._steady.now().nanoseconds
        self._schedule = TickSchedule(self.dt, now)
        self._rt_wall0 = now
        self._timer = self.create_timer(self.dt, self._on_tick, clock=self._steady)

    # ------------------------------------------------------------------ state
    def publish_state(self, resend=False):
        """Publish the current state k: /clock, joint_states of every segment, tip pose, diagnostics,
        markers (as due)."""
        sim = self.sim
        ns = self.state_ns
        t = sim.t
        if resend or self.clock_due(t):
            self._pub_clock.publish(encode_clock(ns))
        self._publish_joints(ns, sim.legs.tolist(), self._rates.tolist())
        self._pub_tip.publish(encode_pose_stamped(ns, WORLD_FRAME, matrix_pq(sim.G_T[-1])))
        if not resend:
            limit = float(self.values["time_limit"])
            # the state at the time limit is the last one: its report carries the run's final figures
            self._report(t, ns, force=limit > 0 and t >= limit - 1e-12)
            mp = float(self.values["markers_period"])
            if mp > 0 and t >= self._next_markers - 1e-12:
                self._next_markers = t + mp
                self._pub_markers.publish(self._markers.encode(sim.G_T, sim.local_T, ns))
        self._sent_wall = self._steady.now()       # last publication (resends included)
        if not resend:
            self._state_wall = self._sent_wall      # first publication of this state

    def clock_due(self, t):
        period = float(self.values["clock_period"])
        if period <= 0 or t >= self._next_clock - 1e-12:
            self._next_clock = t + period
            return True
        return False

    def _report(self, t, ns, level=diag.OK, message=None, extra=None, force=False):
        period = float(self.values["diagnostics_period"])
        if level == diag.OK and period > 0 and t < self._next_diag - 1e-12 and not force:
            return
        self._next_diag = t + period
        if level == diag.OK and self._clamp_note:
            level, message = diag.WARN, f"step {self.sim.k}: legs clamped to the limits: {self._clamp_note}"
        elif level == diag.OK and self._held_prev:
            level = diag.WARN
            message = f"step {self.sim.k}: holding {_shown(self._held_prev)} (no command)"
        self._clamp_note = ""
        values = {"step": self.sim.k, "sim_time_s": float(t), "mode": "realtime" if self.realtime else "lockstep",
                  "clamped_leg_steps": int(self.clamped), "held": list(self._held_prev)}
        if self.realtime and self._rt_wall0 is not None:
            wall = (self._steady.now().nanoseconds - self._rt_wall0) * 1e-9
            values.update({f"rt_{k}": v for k, v in self.rt.summary(self.sim.t, wall).items()})
            values["rt_unreachable_steps"] = int(self.unreachable_steps)
        values.update(extra or {})
        st = diag.status("simulator", "simulator", level, message or f"step {self.sim.k}", values)
        self._pub_diag.publish(diag.array(ns, st))

    def _advance(self, hold=None):
        """One step of the arm through its position actuators (:meth:`~octo_ros.sim.ArmSimulator.step_command`)
        and the bookkeeping; returns False (and reports) when it cannot step.

        Legs no pose can reach (a set-point from a publisher other than the controller, or a leg past the fold
        after a clamp) stop the simulator in lock-step, where the run must equal the ROS-free one; in real time
        those segments' legs move toward their goal only as far as poses go (``blocked="shorten"``), the
        condition is reported when it starts and when it ends, and the arm goes on (should even that fail, the
        segments are held still this step).
        """
        if self.failed:
            return False
        if self._at_limit():
            limit = float(self.values["time_limit"])
            if not self._limit_logged:
                self._limit_logged = True
                self.get_logger().info(f"time limit {limit:g} s reached; holding the arm")
            return False
        legs_before = self.sim.legs
        try:
            # real time: legs with no pose (a segment catching up after late commands, near the fold) stop where
            # the structure stops them (ArmSimulator.step_command "shorten"), reported as blocked
            rep = self.sim.step_command(hold=hold, blocked="shorten" if self.realtime else "raise")
        except UnreachableLegsError as exc:
            mask = np.zeros(self.arm.N, dtype=bool)
            mask[np.asarray(exc.segments) - 1] = True
            if self.realtime and not (hold is not None and np.all(np.asarray(hold)[mask])):
                self.unreachable_steps += 1
                self.get_logger().warning(f"step {self.sim.k}: {exc}; holding those segments",
                                          throttle_duration_sec=1.0)
                self._report(self.sim.t, self.state_ns, diag.WARN, f"step {self.sim.k}: simulator: {exc}",
                             {"stop_segment": int(exc.segments[0])})
                return self._advance(mask if hold is None else (np.asarray(hold) | mask))
            self.failed = f"simulator: {exc}"
            self.get_logger().error(f"step {self.sim.k}: {exc}; the simulator stops")
            self._report(self.sim.t, self.state_ns, diag.ERROR, self.failed,
                         {"stop_segment": int(exc.segments[0])})
            return False
        n = int(rep.speed_clamped.sum() + rep.length_clamped.sum())
        if n:
            self.clamped += n
            self._clamp_note = self._clamp_text(rep, n)
        if self.realtime:
            self.rt.add_step(rep.age, rep.stale, rep.held)
            self.unreachable_steps += int(rep.blocked.any())
            self._last_report = rep
        self._rates = (self.sim.legs - legs_before) / self.dt     # what the legs really did, m/s
        return True

    def _clamp_text(self, rep, n):
        """One line on the legs a step clamped: how many, the first one and its limit."""
        lim = self.limits
        if rep.length_clamped.any():
            s, k = np.argwhere(rep.length_clamped)[0]
            which = f"l_max = {lim.l_max:g} m" if self.sim.legs[s, k] >= lim.l_max else f"l_min = {lim.l_min:g} m"
        else:
            s, k = np.argwhere(rep.speed_clamped)[0]
            which = f"v_max = {lim.v_max:g} m/s"
        legs = int((rep.speed_clamped | rep.length_clamped).sum())
        return f"{legs} leg(s) this step, first segment {s + 1} leg {k + 1} at {which}"

    # ------------------------------------------------------------------ lock-step
    def _on_command(self, i, data):
        """A leg command of segment i (serialized trajectory_msgs/JointTrajectory): H set-points with their
        feed-forward rates, point h for header.stamp + time_from_start_h (m, m/s)."""
        ns, times_ns, pos, vel, reason = trajectory_values(data, self._cmd_blobs[i - 1], self._names[i - 1])
        if reason is None and not data.startswith(self._claim, 12):
            # not the commander's name after the stamp (or another encoding): who sent it?
            sender = self._sender_of(i, data)
            if sender != self.ownership.commander:
                self._refuse(i, sender, data)
                return
        if reason is None:
            verdict = self._stamps.check(i, ns)
            if verdict not in (NEW, SAME):
                reason = verdict
        if reason is not None:
            self.guard.reject(self._subs[i - 1].topic_name, reason)
            return
        # real time: an answer lets the state held at its tick go out (publish_on_answer: deferred); a second
        # answer for the same tick counts too, though its command repeats the first's stamp and is not taken
        if self.realtime and self.rt.answers.answered(i, ns):
            self._publish_newest()
        if verdict == SAME:
            return                      # a repeat answer (resend)
        command = ([step_seconds(int(s), self.dt) for s in times_ns], pos, vel)
        if self.realtime:
            self._pending[i - 1] = command
            if self._first_wait is not None and self._first_wait.offer(i - 1):
                self._run_clock()       # every segment has its first command: the arm's clock starts
            return
        if not self.started:
            return
        if self.barrier.lost[i - 1]:
            self._rejoin(i)
        if ns != self.state_ns:
            return                      # an answer to an earlier state
        if self.barrier.offer(i - 1, command):
            self._step_lockstep()

    # ------------------------------------------------------------------ the commander
    def _set_commander_bytes(self):
        """The commander's name as it follows the stamp of its commands, and its per-segment decode blobs."""
        who = self.ownership.commander
        self._claim = frame_id_blob(who)
        self._cmd_blobs = [joint_names_blob(n, who) for n in self._names]

    def _publisher_names(self, topic):
        """Fully qualified names of the nodes publishing ``topic``; the graph is asked again only when the
        topic's publisher count changed."""
        n = self.count_publishers(topic)
        seen = self._publishers_seen.get(topic)
        if seen is None or seen[0] != n:
            infos = self.get_publishers_info_by_topic(topic)
            names = [f"{e.node_namespace.rstrip('/')}/{e.node_name}" for e in infos]
            seen = (n, names)
            if not any(e.node_name == _UNKNOWN_NODE for e in infos):   # else ask again: names come after endpoints
                self._publishers_seen[topic] = seen
        return seen[1]

    def _sender_of(self, i, data):
        """The node that sent a command of segment ``i``: the name in its header.frame_id; for a command that
        names nobody, the other publishers of the topic (graph) as one text."""
        try:
            name = header_frame_id(data, JointTrajectory)
        except Exception:  # noqa: BLE001 - an undecodable header names nobody
            name = ""
        if name:
            return name
        others = self.ownership.others(self._publisher_names(self._subs[i - 1].topic_name))
        which = ("publisher unknown" if not others else others[0] if len(others) == 1
                 else f"one of {', '.join(others)}")
        return f"a sender that names no node ({which})"

    def _refuse(self, i, sender, data):
        """A command of segment ``i`` from ``sender`` (not the commander): counted; reported when the refusals
        of that sender start. The newest one per segment is kept (a few senders at most): a hand-over to that
        sender gives it to the arm at once, as the new commander's answer to the current state may have come
        (and been refused) just before."""
        keep = self._last_refused.setdefault(sender, {})
        keep[i] = data
        if len(self._last_refused) > 8:
            self._last_refused.pop(next(iter(self._last_refused)))
        topic = self._subs[i - 1].topic_name
        event = self.ownership.refuse(sender, topic, self._steady.now().nanoseconds * 1e-9)
        if event is not None:
            text = event.text(self.ownership.commander)
            self.get_logger().warning(f"t = {self.sim.t:g} s: {text}")
            self._report_commands(diag.WARN, f"step {self.sim.k}: {text}", sender)

    def _watch_refusals(self):
        """Every 0.25 wall s: the senders refused but silent for REFUSAL_QUIET s are reported as ended."""
        for event in self.ownership.expire(self._steady.now().nanoseconds * 1e-9):
            text = event.text(self.ownership.commander)
            self.get_logger().info(f"t = {self.sim.t:g} s: {text}")
            self._report_commands(diag.OK, f"step {self.sim.k}: {text}", event.sender)

    def _report_commands(self, level, message, sender=""):
        own = self.ownership
        st = diag.status("simulator/commands", "simulator", level, message, {
            "step": self.sim.k, "commander": own.commander, "sender": sender,
            "refused": int(own.refused.get(sender, 0)), "refused_total": int(own.total),
            "refusing": own.refusing})
        self._pub_diag.publish(diag.array(self.state_ns, st))

    def _check_commander(self, params):
        """On-set: a new commander must be a node name and must be publishing every command topic."""
        for p in params:
            if p.name != "commander":
                continue
            try:
                new = resolve_node_name(p.value, self.get_namespace())
            except ValueError as exc:
                return SetParametersResult(successful=False, reason=f"parameter commander: {exc}")
            if new != self.ownership.commander:
                silent = [sub.topic_name for sub in self._subs if new not in self._publisher_names(sub.topic_name)]
                if silent:
                    return SetParametersResult(successful=False, reason=(
                        f"parameter commander: {new} does not publish {silent[0]}"
                        f"{f' (nor {len(silent) - 1} other command topics)' if len(silent) > 1 else ''}; "
                        "start it first"))
        return SetParametersResult(successful=True)

    def _apply_commander(self, params):
        """Post-set: hand over to the new commander at once, logged and reported. Lock-step: its newest refused
        commands are offered to the barrier (an answer to the current state may have come, and been refused, just
        before the set); real time: its next command, a tick later, is taken (an old one is not replayed)."""
        for p in params:
            if p.name != "commander":
                continue
            old, new = self.ownership.hand_over(p.value)
            if old == new:
                continue
            self._set_commander_bytes()
            self._stamps.forget()            # the new commander's stream of stamps starts now
            text = f"step {self.sim.k}: commander handed over from {old} to {new}; {old} is refused from now on"
            self.get_logger().info(f"t = {self.sim.t:g} s: {text}")
            self._report_commands(diag.OK, text, new)
            replay = self._last_refused.pop(new, {})
            if not self.realtime:
                for i, data in sorted(replay.items()):
                    self._on_command(i, data)    # the current state's answers are among them, if they came

    def _give(self, commands):
        """Hand commands to the actuators, one call per distinct set of point times (usually one for all).

        :param commands: {segment index (0-based): (times (H,) s, set-points (H, 6) m, rates (H, 6) m/s)}.
        """
        groups = {}
        for i, (times, pos, vel) in commands.items():
            groups.setdefault(tuple(times), []).append((i, pos, vel))
        N = self.arm.N
        for times, rows in groups.items():
            H = len(times)
            L = np.zeros((H, N, 6))
            V = np.zeros((H, N, 6))
            idx = [r[0] for r in rows]
            L[:, idx] = np.stack([r[1] for r in rows], axis=1)
            V[:, idx] = np.stack([r[2] for r in rows], axis=1)
            self.sim.command(np.asarray(times), L, V, segments=idx)

    def _step_lockstep(self):
        """Lock-step: every segment not lost holds its command for the current state: advance."""
        commands, hold = self.barrier.take()
        self._give({i: c for i, c in enumerate(commands) if c is not None})
        if self._advance(hold=hold):
            self.publish_state()

    def _held_names(self):
        return _segment_names(self.barrier.lost)

    def _rejoin(self, i):
        """A command for lost segment ``i`` came: lock-step waits for it again from now on."""
        self.barrier.rejoin(i - 1)
        self._held_prev = self._held_names()
        self.get_logger().info(f"t = {self.sim.t:g} s: segment_{i:02d} commanded again; lock-step waits for it")
        self._report(self.sim.t, self.state_ns, diag.OK, f"segment_{i:02d} commanded again", {})
        if self._pace is not None:
            self.destroy_timer(self._pace)
            self._pace = None
            self._pace_wait_until = None

    def _mark_lost(self, waited):
        """Lock-step: the segments still without a command for the current state are held from now on."""
        newly = self.barrier.mark_missing_lost()
        held = self._held_names()
        self._held_prev = held
        names = _segment_names(newly)
        text = (f"t = {self.sim.t:g} s: no command from {_shown(names)} "
                f"for {waited:.2f} s; holding {len(held)} segment(s) still and stepping without them")
        self.get_logger().warning(text)
        self._report(self.sim.t, self.state_ns, diag.WARN, f"holding {len(held)} segment(s): no command for "
                     f"{float(self.values['command_timeout']):g} s", {})
        if self.barrier.lost.all():
            if self._pace is None:
                self._pace = self.create_timer(max(self.dt, 1e-3), self._on_pace, clock=self._steady)
                self._pace_wait_until = None
        elif self.barrier.ready():
            self._step_lockstep()

    def _on_pace(self):
        """Lock-step with every segment lost: one step per dt of wall time, every leg held."""
        if not self.barrier.lost.all():
            self.destroy_timer(self._pace)
            self._pace = None
            return
        if self._pace_wait_until is not None:
            if self._steady.now().nanoseconds < self._pace_wait_until:
                return                  # a commander joined: lock-step waits for it, up to command_timeout
            self._pace_wait_until = None
        self.barrier.skip()
        if self._advance(hold=self.barrier.lost.copy()):
            self.publish_state()

    def _at_limit(self):
        """Whether the arm is at its time limit (``time_limit`` > 0): no more steps."""
        limit = float(self.values["time_limit"])
        return limit > 0 and self.sim.t >= limit - 1e-12

    def _check_resend(self):
        if not self.started or self.failed or self._state_wall is None or self._at_limit():
            return
        now = self._steady.now()
        waited = (now - self._state_wall).nanoseconds * 1e-9
        since = (now - self._sent_wall).nanoseconds * 1e-9
        first = self.sim.k == 0 and not self.barrier.armed      # start-up: links still matching
        matched = (sum(sub.get_publisher_count() for sub in self._subs),
                   sum(pub.get_subscription_count() for pub in self._pub_joint))
        joined = [what for what, now, before in zip(("a leg command publisher", "a joint_states subscriber"), matched,
                                                    self._matched_cmd) if now > before]
        self._matched_cmd = matched
        if joined and self._pace is not None and self._pace_wait_until is None:
            # every segment lost and paced, and a controller (or a segment) started again: stop pacing and wait for
            # it as lock-step does, so that it answers the state the arm is at instead of a backlog of paced states
            # that go by while it starts (its reference would run ahead of the held arm)
            self._pace_wait_until = self._steady.now().nanoseconds + int(float(self.values["command_timeout"]) * 1e9)
            self._resends += 1
            self.get_logger().info(f"t = {self.sim.t:g} s: {' and '.join(joined)} joined; lock-step waits for it "
                                   "and publishes the state again")
            self.publish_state(resend=True)
            return
        if joined and not first and waited >= 0.05:
            # a node matched while the state waits (a controller or a segment started again): it has not heard the
            # state, so publish it again now rather than after resend_period
            self._resends += 1
            self.get_logger().info(f"t = {self.sim.t:g} s: {' and '.join(joined)} joined; publishing the state "
                                   "again")
            self.publish_state(resend=True)
            return
        verdict = self.barrier.overdue(waited, since, float(self.values["command_timeout"]),
                                       float(self.values["first_resend_period" if first else "resend_period"]))
        if verdict == "lose":
            self._mark_lost(waited)
        elif verdict == "resend":
            missing = [segment_name(i + 1) for i in self.barrier.missing()]
            self._resends += 1
            text = (f"t = {self.sim.t:g} s: no command yet from {_shown(missing)} after {waited:.2f} s; publishing the "
                    "state again")
            if first:
                self.get_logger().info(text + " (start-up)", throttle_duration_sec=5.0)
            else:
                self.get_logger().warning(text, throttle_duration_sec=5.0)
            self.publish_state(resend=True)

    # ------------------------------------------------------------------ real-time
    def _on_tick(self):
        """Real time: step every tick due on the wall clock (:class:`~octo_ros.sim.realtime.TickSchedule`); the
        ticks a late callback missed are simulated but not published (skipped, counted), so the loop never
        accumulates lag. Commands received since the last tick go to the actuators first.

        At the time limit the loop is over: its last state went out with the run's final figures, and the ticks
        after it are neither counted nor published (before, every tick published that state again and counted as
        late or skipped, and a run whose record waited at the limit reported 720 ticks, 70 % late, for 60)."""
        if self._at_limit():
            return
        steps, skipped, late = self._schedule.due(self._steady.now().nanoseconds)
        if steps == 0 or self.failed:
            return
        if self._pending:
            self._give(self._pending)
            self._pending = {}
        self.rt.add_slots(steps, skipped, late)
        t0 = self.sim.t
        # (stamp ns, legs, rates) of the ticks stepped before the newest and not published (skipped, or waiting for
        # an answer at an earlier tick), the last MAX_SKIPPED_PUBLISHED of them
        unpublished = self._unpublished
        if self.rt.answers.holding and self._publish_skipped:
            # the state held at the tick before is never published now: the segments still get its legs
            unpublished.append((self.state_ns, self.sim.legs.tolist(), self._rates.tolist()))
        for n in range(steps):
            if not self._advance():
                break
            if n < steps - 1 and self._publish_skipped:
                unpublished.append((self.state_ns, self.sim.legs.tolist(), self._rates.tolist()))
        rep = self._last_report
        if rep is not None:
            self._watch_realtime(t0, rep, skipped)
        if self._at_limit():
            self.rt.answers.sent()          # the last state goes out whatever is in flight
        elif not self.rt.answers.publish():
            # the graph has not answered the last state published: this one is held until the answer comes
            # (_on_command) or the next tick replaces it (sim.AnswerGate); the clock goes on
            if self.clock_due(self.sim.t):
                self._pub_clock.publish(encode_clock(self.state_ns))
            return
        self._publish_newest()

    def _publish_newest(self):
        """Real time: the newest state, after the unpublished ones before it (``publish_skipped``)."""
        if self._unpublished:
            self._publish_skipped_states(self._unpublished)
            self._unpublished.clear()
        self.publish_state()

    def _publish_skipped_states(self, states):
        """The joint states of ticks stepped unpublished, oldest first, after the newest state's /clock: a segment
        solves their legs in order, as the simulator stepped them, and publishes only the newest (the states
        behind the ROS clock it takes as such, :meth:`SegmentNode._on_joint`). Across a fold crossing
        or a flat pass within those ticks the legs alone do not tell the simulator's pose from its mirror: a
        segment that solved only the newest state's legs could take the other one (README, "Real time")."""
        self.clock_due(self.sim.t)                 # the newest state's /clock goes first, whatever clock_period
        self._pub_clock.publish(encode_clock(self.state_ns))
        for ns, legs, rates in states:
            self._publish_joints(ns, legs, rates)

    def _publish_joints(self, ns, legs, rates):
        """The N segments' joint states stamped ``ns`` (``legs``, ``rates``: N lists of 6 floats)."""
        for pub, layout, q, v in zip(self._pub_joint, self._joint_layouts, legs, rates):
            pub.publish(layout.encode(ns, q, v))

    def _watch_realtime(self, t, rep, skipped):
        """Log the real-time conditions when they start and when they end (:class:`~octo_ros.policy.Condition`):
        segments stale or never commanded (once every segment has been commanded), and skipped ticks."""
        if not self._rt_armed:
            # start-up: the first commands are on their way; segments never commanded count as held only once
            # every segment had a command, or after command_timeout of simulated time
            grace = float(self.values["command_timeout"])
            self._rt_armed = bool(self.sim.actuators.commanded.all()) or (grace > 0 and t >= grace)
            if not self._rt_armed:
                return
        names = _segment_names(rep.stale | rep.held)
        self._held_prev = names
        what = f"{len(names)} segment(s) without a fresh command: {_shown(names)}" if names else ""
        self._speak(self._held_cond.update(bool(names), t, what), t, "holding segments (stale or no command)",
                    report=f"holding {len(names)} segment(s): stale or missing command")
        blocked = _segment_names(rep.blocked)
        what = f"{_shown(blocked)}; {self.unreachable_steps} step(s) so far" if blocked else ""
        self._speak(self._blocked_cond.update(bool(blocked), t, what), t,
                    "legs with no pose, stopped short of their set-points (near the fold)",
                    report=f"legs of {_shown(blocked)} have no pose: stopped short of their set-points")
        what = f"{self.rt.skipped} tick(s) skipped, {self.rt.late} late, of {self.rt.ticks} so far" if skipped else ""
        self._speak(self._late_cond.update(skipped > 0, t, what), t,
                    "skipped ticks (a cycle overran dt; the arm moved on unpublished)", ended="skipped ticks")

    def _speak(self, event, t, title, report=None, ended=None):
        """A real-time condition's change (:class:`~octo_ros.policy.ConditionEvent`, or None: nothing to say): its
        start as a warning (and ``report`` on /diagnostics), its end as an info line (titled ``ended``, default
        ``title``)."""
        if event is None:
            return
        if event.kind == "started":
            self.get_logger().warning(event.text(title))
            if report:
                self._report(t, self.state_ns, diag.WARN, report, {})
        else:
            self.get_logger().info(event.text(ended or title))

    def _publish_reference(self, points):
        T = np.broadcast_to(np.eye(4), (len(points), 4, 4)).copy()
        T[:, :3, 3] = points
        self._pub_ref.publish(matrices_to_path(T, self.state_ns, WORLD_FRAME))

    def _on_path(self, msg):
        """A new reference (nav_msgs/Path): published densely sampled on simulator/reference once the
        controller's checks pass (:func:`~octo_ros.ros.path.reference_from_path`)."""
        try:
            traj = reference_from_path(msg, self.arm, self.limits.l_max)
        except ValueError as exc:
            self.guard.reject(self._sub_path.topic_name, str(exc))
            return
        self._publish_reference(traj.dense(int(self.values["reference_points"])))


def main(args=None):
    """``python -m octo_ros.nodes.simulator [--executor events|single] --ros-args ...``"""
    return node_main(lambda context: SimulatorNode(context=context), args, prog="simulator",
                     description="Simulated octopus arm (ground truth, /clock owner).")


if __name__ == "__main__":
    raise SystemExit(main())
