"""Tests of octo_ros.ros.conversions (message <-> array converters and validators)."""

import math

import numpy as np
import pytest

pytest.importorskip("rclpy")
from builtin_interfaces.msg import Time  # noqa: E402
from geometry_msgs.msg import Pose, PoseArray, Quaternion, TransformStamped  # noqa: E402
from nav_msgs.msg import Path  # noqa: E402
from rclpy.time import Time as RclpyTime  # noqa: E402
from sensor_msgs.msg import JointState  # noqa: E402

from octo_ros.ros import conversions as cv  # noqa: E402


def random_transforms(n, seed=0):
    rng = np.random.default_rng(seed)
    q = rng.normal(size=(n, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    from octo_ros.kinematics.quaternion import quaternion_to_rotation

    T = np.zeros((n, 4, 4))
    T[:, :3, :3] = quaternion_to_rotation(q)
    T[:, :3, 3] = rng.normal(size=(n, 3))
    T[:, 3, 3] = 1.0
    return T


# --------------------------------------------------------------------------- stamps


@pytest.mark.parametrize("ns", [0, 1, 999_999_999, 1_000_000_000, 1_234_567_890_123, -1, -1_500_000_000])
def test_ns_round_trip_is_exact(ns):
    t = cv.ns_to_time(ns)
    assert 0 <= t.nanosec < 1_000_000_000
    assert cv.time_to_ns(t) == ns


def test_seconds_conversions():
    t = cv.seconds_to_time(12.000000001)
    assert (t.sec, t.nanosec) == (12, 1)
    assert cv.time_to_seconds(Time(sec=3, nanosec=500_000_000)) == 3.5
    assert cv.time_to_ns(cv.seconds_to_time(-0.25)) == -250_000_000
    with pytest.raises(ValueError, match="not finite"):
        cv.seconds_to_time(math.nan)
    with pytest.raises(ValueError, match="int32"):
        cv.ns_to_time(2**31 * 1_000_000_000)


def test_stamp_to_ns_accepts_all_stamp_kinds():
    assert cv.stamp_to_ns(5) == 5
    assert cv.stamp_to_ns(Time(sec=1, nanosec=2)) == 1_000_000_002
    assert cv.stamp_to_ns(RclpyTime(seconds=2, nanoseconds=3)) == 2_000_000_003
    with pytest.raises(TypeError):
        cv.stamp_to_ns(1.5)


def test_check_stamp():
    now = 10 * 10**9
    assert cv.check_stamp(cv.ns_to_time(now), now) is None
    assert cv.check_stamp(cv.ns_to_time(now - 10**8), now, max_age_s=0.2) is None
    reason = cv.check_stamp(cv.ns_to_time(now - 10**9), now, max_age_s=0.5)
    assert reason == "stamp is 1.000000 s in the past (max age 0.5 s)"
    reason = cv.check_stamp(cv.ns_to_time(now + 2 * 10**9), RclpyTime(nanoseconds=now), max_future_s=0.1)
    assert reason == "stamp is 2.000000 s in the future (max 0.1 s)"
    assert "nanosec" in cv.check_stamp(Time(sec=1, nanosec=1_500_000_000), now)


# --------------------------------------------------------------------------- transforms and poses


def test_transform_stamped_round_trip():
    T = random_transforms(1)[0]
    msg = cv.matrix_to_transform_stamped(T, 1_500_000_000, "segment_01", "segment_02")
    assert isinstance(msg, TransformStamped)
    assert (msg.header.frame_id, msg.child_frame_id) == ("segment_01", "segment_02")
    assert (msg.header.stamp.sec, msg.header.stamp.nanosec) == (1, 500_000_000)
    assert msg.transform.rotation.w >= 0
    np.testing.assert_allclose(cv.transform_stamped_to_matrix(msg), T, atol=1e-14)
    assert cv.check_transform_stamped(msg, "segment_01", "segment_02") is None
    assert cv.check_transform_stamped(msg, "base") == "frame_id 'segment_01', expected 'base'"
    assert cv.check_transform_stamped(msg, child_frame_id="x") == "child_frame_id 'segment_02', expected 'x'"


def test_pose_and_pose_stamped_round_trip():
    T = random_transforms(1, seed=3)[0]
    np.testing.assert_allclose(cv.pose_to_matrix(cv.matrix_to_pose(T)), T, atol=1e-14)
    ps = cv.matrix_to_pose_stamped(T, Time(sec=4), "world")
    assert ps.header.frame_id == "world"
    np.testing.assert_allclose(cv.pose_stamped_to_matrix(ps), T, atol=1e-14)
    assert cv.check_pose_stamped(ps, "world") is None
    assert cv.check_pose_stamped(ps, "base") is not None


def test_pose_array_round_trip_and_empty():
    Ts = random_transforms(20, seed=4)
    msg = cv.matrices_to_pose_array(Ts, 7, "base")
    assert len(msg.poses) == 20 and msg.header.frame_id == "base"
    np.testing.assert_allclose(cv.pose_array_to_matrices(msg), Ts, atol=1e-14)
    assert cv.check_pose_array(msg, expected_len=20, frame_id="base") is None
    assert cv.check_pose_array(msg, expected_len=19) == "20 poses, expected 19"
    empty = cv.matrices_to_pose_array(np.zeros((0, 4, 4)), 0, "base")
    assert cv.pose_array_to_matrices(empty).shape == (0, 4, 4)


def test_path_round_trip_with_stamps_and_empty_path():
    Ts = random_transforms(5, seed=5)
    stamps = [i * 10**8 for i in range(5)]
    path = cv.matrices_to_path(Ts, 0, "world", stamps=stamps)
    assert isinstance(path, Path) and all(p.header.frame_id == "world" for p in path.poses)
    np.testing.assert_allclose(cv.path_to_matrices(path), Ts, atol=1e-14)
    np.testing.assert_array_equal(cv.path_stamps_ns(path), stamps)
    assert cv.check_path(path, frame_id="world") is None
    assert cv.check_path(Path()) == "empty Path"
    with pytest.raises(ValueError, match="empty Path"):
        cv.path_to_matrices(Path())
    with pytest.raises(ValueError, match="stamps"):
        cv.matrices_to_path(Ts, 0, "world", stamps=stamps[:2])


def test_vector3_stamped():
    msg = cv.vector_to_vector3_stamped(np.array([1.0, -2.0, 3.0]), 0, "world")
    np.testing.assert_array_equal(cv.vector3_stamped_to_vector(msg), [1.0, -2.0, 3.0])
    msg.vector.y = math.inf
    with pytest.raises(ValueError, match="NaN or inf"):
        cv.vector3_stamped_to_vector(msg)


def test_malformed_poses_give_one_line_reasons():
    pose = Pose()
    pose.orientation = Quaternion(x=0.0, y=0.0, z=0.0, w=1.1)
    assert cv.check_pose(pose) == "non-unit quaternion, |q| = 1.1 (tolerance 1e-06)"
    with pytest.raises(ValueError, match="non-unit"):
        cv.pose_to_matrix(pose)
    pose.orientation.w = 1.0
    pose.position.x = math.nan
    assert "position" in cv.check_pose(pose) and "NaN" in cv.check_pose(pose)
    arr = PoseArray(poses=[Pose(), pose])
    assert cv.check_pose_array(arr).startswith("pose 1: position")
    with pytest.raises(ValueError, match="pose 1 holds NaN"):
        cv.pose_array_to_matrices(arr)
    arr.poses[1] = Pose(orientation=Quaternion(w=2.0))
    with pytest.raises(ValueError, match="pose 1: non-unit"):
        cv.pose_array_to_matrices(arr)
    path = Path(poses=[cv.matrix_to_pose_stamped(np.eye(4), 0, "world")])
    path.poses[0].pose.orientation.w = 0.5
    assert cv.check_path(path).startswith("pose 0: non-unit")


def test_matrix_inputs_are_checked():
    with pytest.raises(ValueError, match=r"\(4, 4\)"):
        cv.matrix_to_pose(np.eye(3))
    T = np.eye(4)
    T[0, 3] = math.inf
    with pytest.raises(ValueError, match="NaN or inf"):
        cv.matrix_to_transform(T)
    with pytest.raises(ValueError, match=r"\(N, 4, 4\)"):
        cv.matrices_to_pose_array(np.eye(4), 0, "base")


# --------------------------------------------------------------------------- joint states


def test_leg_joint_names():
    assert cv.leg_joint_names(3) == [f"seg03_leg{k}" for k in range(1, 7)]
    assert cv.leg_joint_names(120)[0] == "seg120_leg1"
    with pytest.raises(ValueError):
        cv.leg_joint_names(0)


def test_joint_state_round_trip():
    lengths = np.linspace(0.3, 0.35, 6)
    rates = np.linspace(-0.01, 0.01, 6)
    msg = cv.legs_to_joint_state(7, Time(sec=2), lengths, rates)
    assert isinstance(msg, JointState) and list(msg.name) == cv.leg_joint_names(7)
    assert len(msg.effort) == 0
    got_l, got_r = cv.joint_state_to_legs(msg, 7, require_velocity=True)
    np.testing.assert_array_equal(got_l, lengths)
    np.testing.assert_array_equal(got_r, rates)
    cmd = cv.legs_to_joint_state(7, 0, rates=rates)
    assert len(cmd.position) == 0
    got_l, got_r = cv.joint_state_to_legs(cmd, 7, require_position=False, require_velocity=True)
    assert got_l is None
    np.testing.assert_array_equal(got_r, rates)


def test_joint_state_validation_reasons():
    good = cv.legs_to_joint_state(2, 0, np.full(6, 0.3), np.zeros(6))
    assert cv.check_joint_state(good, 2) is None
    assert cv.check_joint_state(good, 3) == "joint name 1 is 'seg02_leg1', expected 'seg03_leg1'"
    five = JointState(name=cv.leg_joint_names(2)[:5], position=[0.3] * 5)
    assert cv.check_joint_state(five, 2) == "5 joint names, expected 6 legs (seg02_leg1..seg02_leg6)"
    short = JointState(name=cv.leg_joint_names(2), position=[0.3] * 5)
    assert cv.check_joint_state(short, 2) == "5 position values, expected 6 legs"
    swapped = JointState(name=cv.leg_joint_names(2)[::-1], position=[0.3] * 6)
    assert cv.check_joint_state(swapped, 2).startswith("joint name 1 is 'seg02_leg6'")
    nan = JointState(name=cv.leg_joint_names(2), position=[0.3] * 5 + [math.nan])
    assert cv.check_joint_state(nan, 2) == "position holds NaN or inf"
    no_vel = JointState(name=cv.leg_joint_names(2), position=[0.3] * 6)
    assert cv.check_joint_state(no_vel, 2, require_velocity=True) == "0 velocity values, expected 6 legs"
    with pytest.raises(ValueError, match="0 position values"):
        cv.joint_state_to_legs(JointState(name=cv.leg_joint_names(2)), 2)
    with pytest.raises(ValueError, match="shape"):
        cv.legs_to_joint_state(2, 0, np.zeros(5))
    with pytest.raises(ValueError, match="NaN or inf"):
        cv.legs_to_joint_state(2, 0, rates=np.full(6, math.nan))
