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
"""
from __future__ import annotations

import json

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import Point, Pose, PoseArray, PoseStamped, Quaternion, Vector3Stamped
from nav_msgs.msg import Path
from rclpy.node import Node
from sensor_msgs.msg import JointState
from std_msgs.msg import Header

from ..control import ArmController
from ..settings import ARM_SPECS, CONTROLLER_SPECS, LIMIT_SPECS, arm_from, controller_config_from, leg_limits_from
from ..trajectories import Trajectory, TrajectoryError, get_trajectory
from . import (
    CONTROLLER_ERROR,
    CONTROLLER_PATH,
    CONTROLLER_TARGET,
    DIAGNOSTICS,
    VISION_TIP,
    WORLD_FRAME,
    chain_header,
    decode_pose_array,
    default_use_sim_time,
    encode_joint_state,
    joint_names_blob,
    node_main,
    pq_to_matrices,
    segment_topic,
    state_qos,
    step_seconds,
)
from . import diagnostics as diag
from .conversions import (
    check_path,
    check_pose_stamped,
    leg_joint_names,
    ns_to_time,
    path_stamps_ns,
    pose_stamped_to_matrix,
    time_to_ns,
    vector_to_vector3_stamped,
)
from .params import ParamSpec, declare

__all__ = ["ControllerNode", "CONTROLLER_NODE_SPECS", "trajectory_from_path", "main"]

#: Parameters of the controller node besides ``arm.*``, ``controller.*`` and ``limits.*`` (octo_ros.settings).
CONTROLLER_NODE_SPECS = [
    ParamSpec("trajectory", "ellipse", "Reference at start-up: a builtin name (line, ellipse, sinusoid, reach, "
              "fetch) or a CSV path (t,x,y,z); replaced by a Path on controller/path.", read_only=True),
    ParamSpec("tip_max_age", 0.0, "0: wait for the tip pose of the chain's stamp (lock-step); > 0: use the "
              "newest tip pose at most this old, sim s.", min=0.0),
    ParamSpec("diagnostics_period", 0.1, "Simulated seconds between /diagnostics reports (0: every control "
              "step, as the launcher's run collector needs; a status change, a waypoint reached or a stop is "
              "always reported).", min=0.0),
    ParamSpec("qos_depth", 100, "Depth of every reliable keep-last stream.", min=2, max=100000, read_only=True),
]


def trajectory_from_path(msg: Path, name: str = "path") -> Trajectory:
    """The reference of a nav_msgs/Path: positions over the header stamps when they strictly increase,
    else over uniform spacing (s = 0..1).

    :raises ValueError: (one line) an empty or malformed Path, fewer than 2 poses.
    """
    reason = check_path(msg, WORLD_FRAME if msg.header.frame_id else None)
    if reason:
        raise ValueError(f"controller/path: {reason}")
    if len(msg.poses) < 2:
        raise ValueError("controller/path: need at least 2 poses")
    xyz = np.array([[p.pose.position.x, p.pose.position.y, p.pose.position.z] for p in msg.poses])
    ns = path_stamps_ns(msg)
    t = (ns - ns[0]) * 1e-9 if np.all(np.diff(ns) > 0) else np.linspace(0.0, 1.0, len(xyz))
    try:
        return Trajectory.from_points(name, t, xyz)
    except TrajectoryError as exc:
        raise ValueError(f"controller/path: {exc}") from None


class ControllerNode(Node):
    """The tip controller as a node (see the module docstring). :param kwargs: passed to rclpy Node."""

    def __init__(self, **kwargs):
        super().__init__("controller", **kwargs)
        values = declare(self, list(ARM_SPECS) + list(CONTROLLER_SPECS) + list(LIMIT_SPECS) + CONTROLLER_NODE_SPECS)
        default_use_sim_time(self)
        self.values = values
        self.arm = arm_from(values)
        self.config = controller_config_from(values, leg_limits_from(values))
        try:
            trajectory = get_trajectory(values["trajectory"])
        except TrajectoryError as exc:
            raise ValueError(f"{self.get_fully_qualified_name()}: parameter trajectory: {exc}") from None
        self.controller = ArmController(self.arm, trajectory, self.config)
        N = self.arm.N
        self.dt = self.config.dt
        self.max_age_ns = int(round(float(values["tip_max_age"]) * 1e9))
        qos = state_qos(int(values["qos_depth"]))
        self._pub_cmd = [self.create_publisher(JointState, segment_topic(i, "leg_velocity_cmd"), qos)
                         for i in range(1, N + 1)]
        self._pub_target = self.create_publisher(PoseStamped, CONTROLLER_TARGET, qos)
        self._pub_error = self.create_publisher(Vector3Stamped, CONTROLLER_ERROR, qos)
        self._pub_diag = self.create_publisher(DiagnosticArray, DIAGNOSTICS, qos)
        self._sub_chain = self.create_subscription(PoseArray, segment_topic(N, "chain"), self._on_chain, qos,
                                                   raw=True)
        self._blobs = [joint_names_blob(leg_joint_names(i)) for i in range(1, N + 1)]
        self._sub_tip = self.create_subscription(PoseStamped, VISION_TIP, self._on_tip, qos)
        self._sub_path = self.create_subscription(Path, CONTROLLER_PATH, self._on_path, state_qos(10))
        self._chains = {}                # stamp ns -> PoseArray waiting for its tip pose
        self._tips = {}                  # stamp ns -> PoseStamped waiting for its chain
        self._answered_ns = -1           # stamp of the last state answered
        self._answer = None              # the messages of that answer, for resends
        self._dwell_sent = 0
        self._last_status = None
        self._next_diag = 0.0
        self.last_output = None

    # ------------------------------------------------------------------ inputs
    def _on_chain(self, data):
        """The distal chain (serialized PoseArray of the N local poses)."""
        ns, count = chain_header(data)
        if ns == self._answered_ns:
            self._resend()
            return
        if ns < self._answered_ns:
            if ns != 0:
                return                   # an old state
            self._restart("the simulator restarted (chain stamped 0)")
        if count != self.arm.N:
            self.get_logger().warning(f"chain ignored: {count} poses, expected {self.arm.N}",
                                      throttle_duration_sec=1.0)
            return
        self._chains[ns] = data
        self._try(ns)

    def _on_tip(self, msg):
        ns = time_to_ns(msg.header.stamp)
        if ns < self._answered_ns - self.max_age_ns and ns != 0:
            return
        reason = check_pose_stamped(msg, WORLD_FRAME)
        if reason:
            self.get_logger().warning(f"tip pose ignored: {reason}", throttle_duration_sec=1.0)
            return
        self._tips[ns] = msg
        if len(self._tips) > 1000:
            for old in sorted(self._tips)[:-100]:
                del self._tips[old]
        if ns in self._chains:
            self._try(ns)

    def _try(self, ns):
        """Answer the state ``ns`` if its chain and a tip pose are there.

        tip_max_age = 0: the tip pose of the same stamp is needed (lock-step waits for it). tip_max_age > 0:
        the newest tip pose at most that old is used at once; without one the arm is held (zero rates)."""
        chain = self._chains.get(ns)
        if chain is None:
            return
        tip = self._tips.get(ns)
        if tip is None and self.max_age_ns > 0:
            older = [s for s in self._tips if ns - self.max_age_ns <= s <= ns]
            tip = self._tips[max(older)] if older else None
            if tip is None:
                self._forget(ns)
                self.hold(ns, f"no tip pose within tip_max_age = {self.max_age_ns * 1e-9:g} s")
                return
        if tip is None:
            return
        self._forget(ns)
        self.control(ns, chain, tip)

    def _forget(self, ns):
        """Drop the chains up to ``ns`` and the tip poses too old for any later state."""
        for s in [s for s in self._chains if s <= ns]:
            del self._chains[s]
        for s in [s for s in self._tips if s < ns - self.max_age_ns]:
            del self._tips[s]

    def hold(self, ns, why):
        """Answer the state ``ns`` with zero rates (the arm held still) without a control step; reported."""
        zero = np.zeros(6)
        cmds = [encode_joint_state(ns, b, None, zero) for b in self._blobs]
        for pub, msg in zip(self._pub_cmd, cmds):
            pub.publish(msg)
        stamp = ns_to_time(ns)
        last = self.last_output
        tx, ty, tz = (np.asarray(last.target, dtype=float) if last is not None else np.zeros(3)).tolist()
        target = PoseStamped(header=Header(stamp=stamp, frame_id=WORLD_FRAME),
                             pose=Pose(position=Point(x=tx, y=ty, z=tz), orientation=Quaternion(w=1.0)))
        error = vector_to_vector3_stamped(np.zeros(3), stamp, WORLD_FRAME)
        self._pub_target.publish(target)
        self._pub_error.publish(error)
        st = diag.status("controller", "controller", diag.WARN, f"holding: {why}", {
            "step": int(self.controller.k), "sim_time_s": step_seconds(ns, self.dt), "status": "holding",
            "waypoint": int(last.waypoint) if last is not None else -1, "tip_error_m": 0.0, "condition": 0.0,
            "damping": 0.0, "scale": 0.0, "limited_by": "", "reason": "", "segment": 0, "base_error_m": 0.0,
            "dwell_count": len(self.controller.dwell), "dwell_new": []})
        report = diag.array(ns, st)
        self._pub_diag.publish(report)
        self._answered_ns = ns
        self._answer = (cmds, target, error, report)
        if self._last_status != "holding":
            self.get_logger().warning(f"t = {ns * 1e-9:g} s: holding the arm: {why}")
        self._last_status = "holding"

    def _restart(self, why):
        self.get_logger().info(f"{why}; the controller starts over")
        self.controller.reset()
        self._answered_ns = -1
        self._answer = None
        self._dwell_sent = 0
        self._chains.clear()
        self._tips = {s: m for s, m in self._tips.items() if s == 0}
        self._next_diag = 0.0

    def _on_path(self, msg):
        try:
            traj = trajectory_from_path(msg)
        except ValueError as exc:
            self.get_logger().error(f"new reference refused: {exc}")
            return
        self.controller.set_trajectory(traj)
        self._dwell_sent = 0
        self._next_diag = 0.0
        self.get_logger().info(f"new reference: {len(msg.poses)} poses; starting over on it")

    # ------------------------------------------------------------------ control
    def control(self, ns, chain, tip):
        """One control step on the state stamped ``ns`` (chain: serialized PoseArray; tip: PoseStamped):
        ArmController.step, then publish the answer."""
        t = step_seconds(ns, self.dt)
        try:
            local_T = pq_to_matrices(decode_pose_array(chain)[2])
        except ValueError as exc:
            self.get_logger().warning(f"chain ignored: {exc}", throttle_duration_sec=1.0)
            return
        G_T_tip = pose_stamped_to_matrix(tip)
        out = self.controller.step(t, G_T_tip, local_T)
        self.last_output = out
        rates = out.leg_rates
        blobs = self._blobs
        cmds = [encode_joint_state(ns, blobs[i], None, rates[i]) for i in range(self.arm.N)]
        for pub, msg in zip(self._pub_cmd, cmds):
            pub.publish(msg)
        stamp = ns_to_time(ns)
        tx, ty, tz = np.asarray(out.target, dtype=float).tolist()
        target = PoseStamped(header=Header(stamp=stamp, frame_id=WORLD_FRAME),
                             pose=Pose(position=Point(x=tx, y=ty, z=tz), orientation=Quaternion(w=1.0)))
        error = vector_to_vector3_stamped(np.asarray(out.tip_error, dtype=float), stamp, WORLD_FRAME)
        self._pub_target.publish(target)
        self._pub_error.publish(error)
        report = self._report(ns, t, out, G_T_tip, local_T)
        self._answered_ns = ns
        self._answer = (cmds, target, error, report)
        if out.stopped and self._last_status != "stopped":
            self.get_logger().error(f"controller stopped: {out.reason}")
        elif out.done and self._last_status != "done":
            self.get_logger().info(f"t = {t:g} s: trajectory done")
        self._last_status = out.status

    def _resend(self):
        if self._answer is None:
            return
        cmds, target, error, report = self._answer
        for pub, msg in zip(self._pub_cmd, cmds):
            pub.publish(msg)
        self._pub_target.publish(target)
        self._pub_error.publish(error)
        if report is not None:
            self._pub_diag.publish(report)

    def _report(self, ns, t, out, G_T_tip, local_T):
        dwell = self.controller.dwell
        new = dwell[self._dwell_sent:]
        period = float(self.values["diagnostics_period"])
        changed = bool(new) or out.status != self._last_status
        if period > 0 and not changed and t < self._next_diag - 1e-12:
            return None
        self._next_diag = t + period
        self._dwell_sent = len(dwell)
        # Eq. 15 from the measured tip: how far the recovered base frame is from the true one
        G_T_0 = self.arm.back_propagate(G_T_tip, local_T)[0]
        base_err = float(np.linalg.norm(G_T_0[:3, 3] - self.arm.G_T_0[:3, 3]))
        level = diag.ERROR if out.stopped else (diag.WARN if out.limited_by else diag.OK)
        e = float(np.linalg.norm(out.tip_error))
        wp = f", waypoint {out.waypoint + 1}/{len(self.controller.P)}" if out.waypoint >= 0 else ""
        message = out.reason if out.stopped else f"{out.status}{wp}, |e| = {1e3 * e:.3f} mm"
        st = diag.status("controller", "controller", level, message, {
            "step": int(out.step), "sim_time_s": float(t), "status": out.status, "waypoint": int(out.waypoint),
            "tip_error_m": e, "condition": float(out.condition), "damping": float(out.damping),
            "scale": float(out.scale), "limited_by": out.limited_by, "reason": out.reason,
            "segment": int(out.segment), "base_error_m": base_err, "dwell_count": len(dwell),
            "dwell_new": [dict(d) for d in new],
        })
        msg = diag.array(ns, st)
        self._pub_diag.publish(msg)
        return msg


def parse_report(values: dict) -> dict:
    """The controller's /diagnostics key/values (strings) back as Python values (floats exact)."""
    out = dict(values)
    for k in ("step", "waypoint", "segment", "dwell_count"):
        if k in out:
            out[k] = int(out[k])
    for k in ("sim_time_s", "tip_error_m", "condition", "damping", "scale", "base_error_m"):
        if k in out:
            out[k] = float(out[k])
    if "dwell_new" in out:
        out["dwell_new"] = json.loads(out["dwell_new"])
    return out


def main(args=None):
    """``python -m octo_ros.nodes.controller [--executor events|single] --ros-args ...``"""
    return node_main(lambda context: ControllerNode(context=context), args, prog="controller",
                     description="Tip controller of the octopus arm (Eq. 15 + Eq. 17/21 or tracking).")


if __name__ == "__main__":
    raise SystemExit(main())
