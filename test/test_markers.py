"""The arm's RViz markers: the fast CDR encoder equals the message built field by field."""
import numpy as np
import pytest
from rclpy.serialization import deserialize_message, serialize_message
from visualization_msgs.msg import MarkerArray

from octo_ros.control import ArmController, ControllerConfig
from octo_ros.kinematics import ArmModel
from octo_ros.ros.markers import MarkerEncoder, arm_markers
from octo_ros.sim import ArmSimulator
from octo_ros.trajectories import get_trajectory


def _bent_state(N, steps=40):
    arm = ArmModel.from_preset("paper", segments=N)
    ctrl = ArmController(arm, get_trajectory("ellipse"), ControllerConfig(mode="tracking", dt=0.01))
    sim = ArmSimulator(arm, 0.01)
    for _ in range(steps):
        sim.step(ctrl.step(sim.t, sim.G_T[-1], sim.local_T).leg_rates)
    return arm, sim


@pytest.mark.parametrize("N", [1, 5, 20])
def test_encoded_markers_are_the_message(N):
    arm, sim = _bent_state(N)
    enc = MarkerEncoder(arm)
    assert enc.fast
    for stamp in (0, 1_234_567_891, 7_000_000_000):
        ref = arm_markers(arm, sim.G_T, sim.local_T, stamp)
        data = enc.encode(sim.G_T, sim.local_T, stamp)
        got = deserialize_message(data, MarkerArray)
        # every field exactly as rclpy's own serialization gives it (colours are float32; padding aside)
        assert got == deserialize_message(serialize_message(ref), MarkerArray)
        assert len(data) == len(serialize_message(ref))
        assert len(got.markers) == N + 3
        assert got.markers[0].header.stamp.sec == stamp // 1_000_000_000
        assert got.markers[-1].header.stamp.nanosec == stamp % 1_000_000_000
        tip = got.markers[-1].pose.position
        np.testing.assert_allclose([tip.x, tip.y, tip.z], sim.G_T[-1, :3, 3], atol=0)


def test_encoder_does_not_keep_state_between_calls():
    arm, sim = _bent_state(3)
    enc = MarkerEncoder(arm)
    home = arm.home_local_T()
    first = enc.encode(arm.chain(home), home, 5)
    enc.encode(sim.G_T, sim.local_T, 6)
    assert deserialize_message(enc.encode(arm.chain(home), home, 5), MarkerArray) == \
        deserialize_message(first, MarkerArray)
