"""Tests of octo_ros.ros.conversions: stamps, leg joint names, poses and Paths out, the checks of a Path in."""

import math

import numpy as np
import pytest

pytest.importorskip("rclpy")
from builtin_interfaces.msg import Time  # noqa: E402
from geometry_msgs.msg import Pose, PoseStamped, Quaternion  # noqa: E402
from nav_msgs.msg import Path  # noqa: E402
from rclpy.time import Time as RclpyTime  # noqa: E402

from octo_ros.kinematics.quaternion import quaternion_to_rotation  # noqa: E402
from octo_ros.ros import conversions as cv  # noqa: E402


def random_transforms(n, seed=0):
    rng = np.random.default_rng(seed)
    q = rng.normal(size=(n, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    T = np.zeros((n, 4, 4))
    T[:, :3, :3] = quaternion_to_rotation(q)
    T[:, :3, 3] = rng.normal(size=(n, 3))
    T[:, 3, 3] = 1.0
    return T


def pose_matrix(pose: Pose) -> np.ndarray:
    """The transform a Pose's fields describe (read back independently of the converter)."""
    p, q = pose.position, pose.orientation
    T = np.eye(4)
    T[:3, :3] = quaternion_to_rotation([q.x, q.y, q.z, q.w])
    T[:3, 3] = (p.x, p.y, p.z)
    return T


def test_public_names():
    assert sorted(cv.__all__) == sorted([
        "LEGS_PER_SEGMENT", "StampLike", "time_to_ns", "ns_to_time", "leg_joint_names", "matrix_to_pose",
        "matrices_to_path", "path_stamps_ns", "check_quaternion", "check_pose", "check_path"])
    assert all(hasattr(cv, name) for name in cv.__all__)


# --------------------------------------------------------------------------- stamps


@pytest.mark.parametrize("ns", [0, 1, 999_999_999, 1_000_000_000, 1_234_567_890_123, -1, -1_500_000_000,
                                (2**31 - 1) * 10**9 + 999_999_999, -(2**31) * 10**9])
def test_ns_round_trip_is_exact(ns):
    t = cv.ns_to_time(ns)
    assert isinstance(t, Time)
    assert 0 <= t.nanosec < 1_000_000_000
    assert cv.time_to_ns(t) == ns


def test_time_round_trip_is_exact():
    for sec, nanosec in [(0, 0), (12, 1), (-3, 999_999_999), (2**31 - 1, 999_999_999), (-(2**31), 0)]:
        t = cv.ns_to_time(cv.time_to_ns(Time(sec=sec, nanosec=nanosec)))
        assert (t.sec, t.nanosec) == (sec, nanosec)
    assert cv.time_to_ns(Time(sec=1, nanosec=2)) == 1_000_000_002
    assert cv.ns_to_time(np.int64(-1)).sec == -1     # numpy integers too


def test_ns_to_time_rejects_stamps_beyond_int32_seconds():
    for ns in (2**31 * 10**9, -(2**31) * 10**9 - 1):
        with pytest.raises(ValueError, match="int32") as info:
            cv.ns_to_time(ns)
        assert "\n" not in str(info.value) and str(ns) in str(info.value)


# --------------------------------------------------------------------------- names


def test_leg_joint_names():
    assert cv.LEGS_PER_SEGMENT == 6
    assert cv.leg_joint_names(3) == [f"seg03_leg{k}" for k in range(1, 7)]
    assert cv.leg_joint_names(np.int64(12)) == [f"seg12_leg{k}" for k in range(1, 7)]
    assert cv.leg_joint_names(120)[0] == "seg120_leg1"
    for bad in (0, -1, True, 1.0, "1", None):
        with pytest.raises(ValueError, match="segment index") as info:
            cv.leg_joint_names(bad)
        assert "\n" not in str(info.value)


# --------------------------------------------------------------------------- poses


def test_matrix_to_pose_against_its_fields():
    for T in random_transforms(50, seed=3):
        pose = cv.matrix_to_pose(T)
        assert isinstance(pose, Pose) and pose.orientation.w >= 0.0
        np.testing.assert_allclose(pose_matrix(pose), T, atol=1e-14)
        assert cv.check_pose(pose) is None
    pose = cv.matrix_to_pose(np.eye(4))
    assert (pose.orientation.x, pose.orientation.y, pose.orientation.z, pose.orientation.w) == (0, 0, 0, 1)


def test_matrix_to_pose_rejects_bad_matrices():
    with pytest.raises(ValueError, match=r"\(4, 4\)"):
        cv.matrix_to_pose(np.eye(3))
    T = np.eye(4)
    T[0, 3] = math.inf
    with pytest.raises(ValueError, match="NaN or inf"):
        cv.matrix_to_pose(T)


def test_matrices_to_path_against_its_fields():
    Ts = random_transforms(7, seed=5)
    path = cv.matrices_to_path(Ts, 1_500_000_000, "world")
    assert isinstance(path, Path) and len(path.poses) == 7
    assert path.header.frame_id == "world"
    assert (path.header.stamp.sec, path.header.stamp.nanosec) == (1, 500_000_000)
    for T, ps in zip(Ts, path.poses):
        assert isinstance(ps, PoseStamped) and ps.header.frame_id == "world"
        assert ps.pose.orientation.w >= 0.0
        np.testing.assert_allclose(pose_matrix(ps.pose), T, atol=1e-14)
    np.testing.assert_array_equal(cv.path_stamps_ns(path), [1_500_000_000] * 7)
    assert cv.check_path(path, frame_id="world") is None


def test_matrices_to_path_per_pose_stamps():
    Ts = random_transforms(5, seed=6)
    stamps = [0, 10**8, Time(sec=1, nanosec=7), RclpyTime(nanoseconds=3 * 10**9 + 1), np.int64(4 * 10**9)]
    path = cv.matrices_to_path(Ts, RclpyTime(seconds=2), "world", stamps=stamps)
    assert cv.time_to_ns(path.header.stamp) == 2 * 10**9
    ns = cv.path_stamps_ns(path)
    assert ns.dtype == np.int64 and ns.shape == (5,)
    np.testing.assert_array_equal(ns, [0, 10**8, 10**9 + 7, 3 * 10**9 + 1, 4 * 10**9])
    with pytest.raises(ValueError, match="2 stamps for 5 poses"):
        cv.matrices_to_path(Ts, 0, "world", stamps=stamps[:2])
    with pytest.raises(TypeError, match="not a stamp"):
        cv.matrices_to_path(Ts, 0.5, "world")


def test_matrices_to_path_stamps_are_not_shared():
    """Each PoseStamped owns its Time: changing one stamp leaves the others and the Path's alone."""
    path = cv.matrices_to_path(random_transforms(3), 5, "world")
    path.poses[0].header.stamp.sec = 9
    assert [p.header.stamp.sec for p in path.poses[1:]] == [0, 0] and path.header.stamp.sec == 0


def test_matrices_to_path_rejects_bad_matrices():
    with pytest.raises(ValueError, match=r"\(N, 4, 4\)"):
        cv.matrices_to_path(np.eye(4), 0, "world")
    Ts = random_transforms(3)
    Ts[1, 2, 3] = math.nan
    with pytest.raises(ValueError, match="NaN or inf"):
        cv.matrices_to_path(Ts, 0, "world")
    assert cv.matrices_to_path(np.zeros((0, 4, 4)), 0, "world").poses == []


def test_path_stamps_ns_reads_the_header_stamps():
    path = Path(poses=[PoseStamped(), PoseStamped(), PoseStamped()])
    path.poses[1].header.stamp = Time(sec=-1, nanosec=5)
    path.poses[2].header.stamp = Time(sec=2**31 - 1, nanosec=999_999_999)
    np.testing.assert_array_equal(cv.path_stamps_ns(path), [0, -10**9 + 5, (2**31 - 1) * 10**9 + 999_999_999])
    assert cv.path_stamps_ns(Path()).shape == (0,)


# --------------------------------------------------------------------------- checks


def one_line(reason):
    assert isinstance(reason, str) and reason and "\n" not in reason
    return reason


def test_check_quaternion_and_check_pose():
    assert cv.check_quaternion(Quaternion()) is None       # (0, 0, 0, 1)
    assert one_line(cv.check_quaternion(Quaternion(w=1.1))) == "non-unit quaternion, |q| = 1.1 (tolerance 1e-06)"
    assert cv.check_quaternion(Quaternion(w=1.0 + 5e-7)) is None
    assert cv.check_quaternion(Quaternion(w=1.0 + 5e-7), tol=1e-8).startswith("non-unit")
    assert "NaN or inf" in one_line(cv.check_quaternion(Quaternion(x=math.nan)))
    pose = Pose()
    assert cv.check_pose(pose) is None
    pose.position.y = math.inf
    assert one_line(cv.check_pose(pose)) == "position (0.0, inf, 0.0) holds NaN or inf"
    pose.position.y = 0.0
    pose.orientation.z = math.nan
    assert one_line(cv.check_pose(pose)).startswith("quaternion (0.0, 0.0, nan, 1.0) holds NaN")


def test_check_path_reasons_are_one_line_naming_the_pose():
    path = cv.matrices_to_path(random_transforms(4, seed=8), 0, "world")
    assert cv.check_path(path) is None and cv.check_path(path, "world") is None
    assert one_line(cv.check_path(Path())) == "empty Path"
    assert one_line(cv.check_path(path, "base")) == "frame_id 'world', expected 'base'"
    path.poses[2].pose.position.x = math.nan
    assert one_line(cv.check_path(path)) == "pose 2: position (nan, {}, {}) holds NaN or inf".format(
        path.poses[2].pose.position.y, path.poses[2].pose.position.z)
    path.poses[2].pose.position.x = 0.0
    path.poses[3].pose.orientation.w += 0.5
    reason = one_line(cv.check_path(path))
    assert reason.startswith("pose 3: non-unit quaternion, |q| = ") and reason.endswith("(tolerance 1e-06)")
    assert cv.check_path(path, tol=1.0) is None
    path.poses[1].pose.orientation = Quaternion(x=math.inf, w=1.0)
    assert one_line(cv.check_path(path)).startswith("pose 1: quaternion (inf, ")   # the first bad pose
