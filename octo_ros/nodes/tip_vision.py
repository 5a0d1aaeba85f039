"""The ``tip_vision`` node: the camera that measures the tip pose (the paper's assumption 3).

It subscribes ``simulator/tip_pose`` (ground truth) and publishes ``tip_vision/tip_pose`` (PoseStamped in
``world``, stamped with the time the image was taken). All effects are off by default, so the measurement
is the ground truth:

- ``noise_position`` (m) / ``noise_orientation`` (rad): zero-mean Gaussian noise of that standard deviation
  on each position coordinate / on the rotation vector (applied on the left, R' = exp([n]) R), drawn from a
  numpy Generator seeded with ``seed``;
- ``rate`` (Hz): one measurement per 1/rate s of simulated time (0: one per ground-truth pose);
- ``latency`` (s): a measurement is published once simulated time has passed its stamp + latency; the
  simulated time is that of the newest ground-truth pose, so the delay is deterministic in lock-step;
- ``dropout`` (probability): a measurement is lost with this probability.

A ground-truth pose that is malformed (NaN, non-unit quaternion, not in ``world``) or stamped from the
past or the future (:mod:`octo_ros.ros.guard`) is rejected, counted and reported as
``tip_vision/inputs`` on /diagnostics; no measurement is made from it.
"""
from __future__ import annotations

from collections import deque

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PoseStamped
from rclpy.node import Node

from octo_ros.kinematics import exp_so3
from octo_ros.kinematics.quaternion import matrix_pq, pq_matrix
from octo_ros.ros.executor import default_use_sim_time, node_main
from octo_ros.ros.guard import NEW, RESTART, SAME, InputGuard, StampGate, pose_stamped_values
from octo_ros.ros.names import DIAGNOSTICS, SIMULATOR_TIP, VISION_TIP, WORLD_FRAME
from octo_ros.ros.params import QOS_DEPTH_SPEC, STAMP_TOLERANCE_SPEC, ParamSpec, declare
from octo_ros.ros.qos import record_qos, state_qos
from octo_ros.ros.wire import encode_pose_stamped

__all__ = ["TipVisionNode", "TIP_VISION_SPECS", "main"]

TIP_VISION_SPECS = [
    ParamSpec("noise_position", 0.0, "Standard deviation of the position noise per axis, m.", min=0.0),
    ParamSpec("noise_orientation", 0.0, "Standard deviation of the orientation noise per axis of the rotation "
              "vector, rad.", min=0.0),
    ParamSpec("seed", 0, "Seed of the noise and dropout generator.", min=0),
    ParamSpec("rate", 0.0, "Measurements per simulated second, Hz (0: one per ground-truth pose).", min=0.0),
    ParamSpec("latency", 0.0, "Delay between taking and publishing a measurement, sim s.", min=0.0),
    ParamSpec("dropout", 0.0, "Probability that a measurement is lost.", min=0.0, max=1.0),
    STAMP_TOLERANCE_SPEC,
    QOS_DEPTH_SPEC,
]


class TipVisionNode(Node):
    """The tip camera (see the module docstring). :param kwargs: passed to rclpy Node."""

    def __init__(self, **kwargs):
        super().__init__("tip_vision", **kwargs)
        values = declare(self, TIP_VISION_SPECS)
        default_use_sim_time(self)
        self.values = values
        self.rng = np.random.default_rng(int(values["seed"]))
        self.sigma_p = float(values["noise_position"])
        self.sigma_r = float(values["noise_orientation"])
        self.rate = float(values["rate"])
        self.latency_ns = int(round(float(values["latency"]) * 1e9))
        self.dropout = float(values["dropout"])
        qos = state_qos(int(values["qos_depth"]))
        self._pub = self.create_publisher(PoseStamped, VISION_TIP, qos)
        self._sub = self.create_subscription(PoseStamped, SIMULATOR_TIP, self._on_truth, qos, raw=True)
        self._queue = deque()            # (release ns, serialized message) waiting out the latency
        self._last_ns = -1               # newest ground-truth stamp seen
        self._next_sample_ns = None
        self._last_out = None            # (stamp ns, message) last published, for resends
        self._pub_diag = self.create_publisher(DiagnosticArray, DIAGNOSTICS,
                                               record_qos(int(values["qos_depth"])))
        self.guard = InputGuard(self, self._pub_diag, lambda: self._last_ns)
        self._stamps = StampGate(self, float(values["stamp_tolerance"]))

    @property
    def passthrough(self) -> bool:
        """True when no effect is on: each ground-truth pose is forwarded as it is."""
        return not (self.sigma_p or self.sigma_r or self.rate or self.latency_ns or self.dropout)

    def measure(self, ns, pq, data):
        """The serialized measurement of one ground-truth pose (stamp ns, (7,) row, its message ``data``;
        noise applied), or None if dropped."""
        if self.dropout and self.rng.random() < self.dropout:
            return None
        if not (self.sigma_p or self.sigma_r):
            return data
        T = pq_matrix(pq)
        if self.sigma_p:
            T[:3, 3] += self.rng.normal(0.0, self.sigma_p, 3)
        if self.sigma_r:
            T[:3, :3] = exp_so3(self.rng.normal(0.0, self.sigma_r, 3)) @ T[:3, :3]
        return encode_pose_stamped(ns, WORLD_FRAME, matrix_pq(T))

    def _on_truth(self, data):
        """Ground-truth tip pose (serialized PoseStamped)."""
        ns, pq, reason = pose_stamped_values(data, WORLD_FRAME)
        if reason is None:
            verdict = self._stamps.check("truth", ns)
            if verdict == SAME:
                if self._last_out is not None and self._last_out[0] == ns:
                    self._pub.publish(self._last_out[1])     # the simulator resent this state
                return
            if verdict == RESTART:
                self._queue.clear()                          # the simulator restarted
                self._next_sample_ns = None
            elif verdict != NEW:
                reason = verdict
        if reason is not None:
            self.guard.reject(self._sub.topic_name, reason)
            return
        self._last_ns = ns
        if self.passthrough:
            self._publish(ns, data)      # the very message: the measurement is the ground truth
            return
        take = True
        if self.rate > 0:
            if self._next_sample_ns is None or ns >= self._next_sample_ns:
                self._next_sample_ns = ns + int(round(1e9 / self.rate))
            else:
                take = False
        if take:
            out = self.measure(ns, pq, data)
            if out is not None:
                self._queue.append((ns + self.latency_ns, out))
        while self._queue and self._queue[0][0] <= ns:
            self._publish(ns, self._queue.popleft()[1])

    def _publish(self, ns, out):
        self._last_out = (ns, out)
        self._pub.publish(out)


def main(args=None):
    """``python -m octo_ros.nodes.tip_vision [--executor events|single] --ros-args ...``"""
    return node_main(lambda context: TipVisionNode(context=context), args, prog="tip_vision",
                     description="Tip pose camera (noise, rate, latency, dropout).")


if __name__ == "__main__":
    raise SystemExit(main())
