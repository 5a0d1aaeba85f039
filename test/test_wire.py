"""Wire codecs of the per-step streams against rclpy's own serialization, and the fast checks against the
full ones (octo_ros.ros.wire, octo_ros.ros.guard, octo_ros.ros.diagnostics)."""
import math

import numpy as np
import pytest

rclpy = pytest.importorskip("rclpy")

from builtin_interfaces.msg import Duration  # noqa: E402
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue  # noqa: E402
from geometry_msgs.msg import PoseStamped, TransformStamped, Vector3Stamped  # noqa: E402
from rclpy.serialization import deserialize_message, serialize_message  # noqa: E402
from rosgraph_msgs.msg import Clock  # noqa: E402
from sensor_msgs.msg import JointState  # noqa: E402
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint  # noqa: E402

from octo_ros.kinematics import exp_so3, make_T  # noqa: E402
from octo_ros.kinematics.quaternion import (  # noqa: E402
    DEFAULT_UNIT_TOL,  # noqa: E402
    matrix_pq,
    pq_matrix,
)
from octo_ros.ros import diagnostics as diag  # noqa: E402
from octo_ros.ros import wire  # noqa: E402
from octo_ros.ros.guard import (  # noqa: E402
    GAP_ROW,
    MAX_COMMAND_POINTS,
    chain_rows_problem,
    leg_values,
    trajectory_values,
)
from octo_ros.ros.wire import (  # noqa: E402
    JointStateLayout,
    JointTrajectoryLayout,
    Status,
    TransformLayout,
    decode_diagnostic_array,
    decode_joint_trajectory,
    decode_pose_stamped,
    decode_trajectory_values,
    decode_vector3_stamped,
    encode_clock,
    encode_diagnostic_array,
    encode_joint_state,
    encode_joint_trajectory,
    encode_pose_stamped,
    encode_transform_stamped,
    encode_vector3_stamped,
    joint_names_blob,
    pose_row_problem,
    pose_stamped_problem,
)

RNG = np.random.default_rng(11)


@pytest.mark.parametrize("names, frame", [(["a"], ""), ([f"seg01_leg{k}" for k in range(1, 7)], ""),
                                          (["ab", "c" * 7, "d" * 3], "frame_"), (["x" * 5] * 2, "odd")])
def test_joint_state_layout_gives_the_bytes_of_the_general_encoder_and_of_rclpy(names, frame):
    """The simulator's per-segment template (one struct.pack) writes the bytes of encode_joint_state, whatever
    the padding the names leave, and rclpy reads them as the message; /clock too."""
    blob = joint_names_blob(names, frame)
    layout = JointStateLayout(blob, len(names))
    for ns in (0, 12_345_678_901, 10**9 - 1):
        pos, vel = RNG.normal(size=len(names)), RNG.normal(size=len(names))
        data = layout.encode(ns, pos.tolist(), vel.tolist())
        assert data == encode_joint_state(ns, blob, pos, vel)
        m = deserialize_message(data, JointState)
        assert (m.header.stamp.sec, m.header.stamp.nanosec) == divmod(ns, 10**9) and m.header.frame_id == frame
        assert list(m.name) == names and list(m.effort) == []
        assert list(m.position) == pos.tolist() and list(m.velocity) == vel.tolist()
    c = deserialize_message(encode_clock(12_000_000_345), Clock)
    assert (c.clock.sec, c.clock.nanosec) == (12, 345)


@pytest.mark.parametrize("frame", ["world", "", "a_frame_of_odd_length"])
def test_pose_and_vector3_stamped_match_rclpy(frame):
    pq = RNG.normal(size=7)
    ns = 3 * 10**9 + 123_456_789
    m = deserialize_message(encode_pose_stamped(ns, frame, pq), PoseStamped)
    assert m.header.frame_id == frame and (m.header.stamp.sec, m.header.stamp.nanosec) == (3, 123_456_789)
    p, q = m.pose.position, m.pose.orientation
    assert (p.x, p.y, p.z, q.x, q.y, q.z, q.w) == tuple(pq)
    assert decode_pose_stamped(serialize_message(m)) == (ns, frame, tuple(pq))
    v = RNG.normal(size=3)
    m = deserialize_message(encode_vector3_stamped(ns, frame, v), Vector3Stamped)
    assert m.header.frame_id == frame and (m.vector.x, m.vector.y, m.vector.z) == tuple(v)
    assert decode_vector3_stamped(serialize_message(m)) == (ns, frame, tuple(v))


def test_diagnostic_array_matches_rclpy_and_round_trips_exact_floats():
    values = {"step": 12, "tip_error_m": 0.1 + 0.2, "status": "tracking", "lost": ["segment_03"],
              "dwell_new": [{"waypoint": 2, "t": 0.123}], "flag": True, "text": "unicode µm ok"}
    st = diag.status("controller", "controller", diag.WARN, "holding: x", values)
    data = diag.array(5_000_000, st, diag.status("simulator", "simulator", diag.OK, "", {}))
    m = deserialize_message(data, DiagnosticArray)
    assert (m.header.stamp.sec, m.header.stamp.nanosec) == (0, 5_000_000) and len(m.status) == 2
    s0 = m.status[0]
    assert (s0.level, s0.name, s0.message, s0.hardware_id) == (DiagnosticStatus.WARN, "controller", "holding: x",
                                                                "controller")
    assert diag.values_of(s0) == diag.values_of(st) and float(diag.values_of(s0)["tip_error_m"]) == 0.1 + 0.2
    ns, got = decode_diagnostic_array(serialize_message(m))
    assert ns == 5_000_000 and got[0] == st and got[1].values == () and diag.level_name(got[0].level) == "WARN"
    # an rclpy-built array decodes the same
    ref = DiagnosticArray(status=[DiagnosticStatus(level=DiagnosticStatus.ERROR, name="a", message="b", hardware_id="c",
                                                   values=[KeyValue(key="k", value="v")])])
    assert decode_diagnostic_array(serialize_message(ref))[1] == [Status(2, "a", "b", "c", (("k", "v"),))]
    empty = deserialize_message(encode_diagnostic_array(0, []), DiagnosticArray)
    assert empty.status == [] and empty.header.frame_id == ""


def test_transform_layout_reads_only_the_expected_frames():
    layout = TransformLayout("segment_04", "segment_05")
    pq = RNG.normal(size=7)
    data = encode_transform_stamped(7_000_000, "segment_04", "segment_05", pq)
    assert layout.read(data) == (7_000_000, tuple(pq))
    m = deserialize_message(data, TransformStamped)
    assert layout.read(serialize_message(m)) == (7_000_000, tuple(pq))   # rclpy's bytes: the same layout
    assert layout.read(encode_transform_stamped(7, "segment_03", "segment_05", pq)) is None
    assert layout.read(encode_transform_stamped(7, "segment_04", "segment_55", pq)) is None
    assert layout.read(data[:-8]) is None and layout.read(b"") is None
    for frame, child in (("segment_04", "segment_05"), ("base", "segment_01"), ("", "x"), ("abc", "")):
        for ns in (0, 12_345_678_901):    # the template writes the general encoder's bytes
            data = encode_transform_stamped(ns, frame, child, pq)
            assert TransformLayout(frame, child).encode(ns, pq.tolist()) == data


def test_pose_checks_word_their_reasons():
    good = (0.1, 0.2, 0.3, 0.0, 0.0, math.sin(0.2), math.cos(0.2))
    assert pose_row_problem(good, DEFAULT_UNIT_TOL) is None
    cases = [((np.inf, 0, 0, 0, 0, 0, 1), "position (inf, 0.0, 0.0) holds NaN or inf"),
             ((0, 0, 0, np.nan, 0, 0, 1), "quaternion (nan, 0.0, 0.0, 1.0) holds NaN or inf"),
             ((0, 0, 0, 0.1, 0, 0, 1), "non-unit quaternion, |q| = 1.00498756 (tolerance 1e-06)")]
    for pq, expected in cases:
        assert pose_row_problem(pq, DEFAULT_UNIT_TOL) == expected
        frame, got = decode_pose_stamped(encode_pose_stamped(0, "world", pq))[1:]
        assert pose_stamped_problem(frame, got, "world", DEFAULT_UNIT_TOL) == expected   # through the wire
    near = (0, 0, 0, 0, 0, 0, 1.0 + 5e-7)
    assert pose_row_problem(near, DEFAULT_UNIT_TOL) is None
    assert pose_row_problem(near, 1e-8) == "non-unit quaternion, |q| = 1.0000005 (tolerance 1e-08)"
    assert pose_stamped_problem("map", good, "world", DEFAULT_UNIT_TOL) == "frame_id 'map', expected 'world'"
    assert pose_stamped_problem("world", good, "world", DEFAULT_UNIT_TOL) is None


def test_pq_matrix_inverts_matrix_pq():
    for _ in range(200):
        T = make_T(exp_so3(RNG.normal(size=3) * RNG.choice([1e-4, 1.0, 3.1])), RNG.normal(size=3))
        assert np.abs(pq_matrix(matrix_pq(T)) - T).max() <= 1e-15


def test_chain_check_fast_path_agrees_with_the_row_by_row_check():
    """Every-row-good chains take the fast accept; anything else gets the row-by-row reason."""
    rows = np.array([matrix_pq(make_T(exp_so3(RNG.normal(size=3)), RNG.normal(size=3))) for _ in range(6)])
    assert chain_rows_problem(rows) is None
    assert chain_rows_problem(np.empty((0, 7))) is None
    gap = rows.copy()
    gap[2] = GAP_ROW
    assert chain_rows_problem(gap) is None                            # a gap is not an error
    bad = rows.copy()
    bad[3, 1] = np.nan
    assert chain_rows_problem(bad) == "pose of segment 4 holds NaN or inf"
    bad = rows.copy()
    bad[4, 0] = np.inf
    assert chain_rows_problem(bad) == "pose of segment 5 holds NaN or inf"
    off = rows.copy()
    off[1, 3:] *= 1.0 + 3.0 * DEFAULT_UNIT_TOL
    assert chain_rows_problem(off).startswith("pose of segment 2: non-unit quaternion")
    edge = rows.copy()
    edge[0, 3:] *= 1.0 + 0.75 * DEFAULT_UNIT_TOL                     # within tol, outside the fast bound
    assert chain_rows_problem(edge) is None
    huge = rows.copy()
    huge[:, 0] = 1e308                                                # a sum would overflow: still finite rows
    assert chain_rows_problem(huge) is None


def test_pq_to_matrices_equals_the_quaternion_formula_and_checks_its_rows():
    from octo_ros.kinematics.quaternion import pq_to_matrices, quaternion_to_rotation

    pq = RNG.normal(size=(20, 7))
    pq[:, 3:] /= np.linalg.norm(pq[:, 3:], axis=1, keepdims=True)
    T = pq_to_matrices(pq)
    assert np.abs(T[:, :3, :3] - quaternion_to_rotation(pq[:, 3:])).max() <= 1e-15
    assert np.array_equal(T[:, :3, 3], pq[:, :3]) and np.array_equal(T[:, 3], np.tile([0, 0, 0, 1.0], (20, 1)))
    assert pq_to_matrices(np.empty((0, 7))).shape == (0, 4, 4)
    bad = pq.copy()
    bad[5, 2] = np.nan
    with pytest.raises(ValueError, match="pose 5 holds NaN or inf"):
        pq_to_matrices(bad)
    bad = pq.copy()
    bad[7, 3:] *= 1.1
    with pytest.raises(ValueError, match="pose 7: non-unit quaternion"):
        pq_to_matrices(bad)


# --------------------------------------------------------------------------- leg command trajectories

NAMES = [f"seg02_leg{i}" for i in range(1, 7)]
BLOB = joint_names_blob(NAMES)
STEP = 50_000_000


def _trajectory_msg(stamp_ns, names, positions, velocities, times_ns):
    m = JointTrajectory(joint_names=list(names))
    m.header.stamp.sec, m.header.stamp.nanosec = divmod(stamp_ns, 1_000_000_000)
    for i, t in enumerate(times_ns):
        sec, nanosec = divmod(int(t), 1_000_000_000)
        m.points.append(JointTrajectoryPoint(
            positions=[float(x) for x in positions[i]],
            velocities=[] if velocities is None else [float(x) for x in velocities[i]],
            time_from_start=Duration(sec=sec, nanosec=nanosec)))
    return m


def _same_but_padding(ours: bytes, ref: bytes, msg_type):
    """rclpy's bytes start with ours, but for the alignment padding, which fastcdr leaves uninitialised:
    every differing byte of ours can be changed without rclpy reading a different message. (rclpy's
    buffer is its size estimate, longer than the message by a few junk bytes per point.)"""
    assert len(ours) <= len(ref)
    m = deserialize_message(ours, msg_type)
    for i in (i for i in range(len(ours)) if ours[i] != ref[i]):
        flipped = bytearray(ours)
        flipped[i] ^= 0xFF
        try:
            same = deserialize_message(bytes(flipped), msg_type) == m
        except Exception:  # noqa: BLE001 - a count or length byte: not padding
            same = False
        assert same, f"byte {i} differs and is not padding"


@pytest.mark.parametrize("names, frame, h", [([f"seg01_leg{k}" for k in range(1, 7)], "/octo/controller", 5),
                                             (["a"], "", 1), (["ab", "c" * 7, "d" * 3], "odd", 3)])
def test_joint_trajectory_layout_gives_the_bytes_of_the_general_encoder_and_of_rclpy(names, frame, h):
    """The controller's per-segment command template (one struct.pack) writes the bytes of encode_joint_trajectory,
    whatever the padding the names and the sender leave, and rclpy reads them as the message."""
    blob = joint_names_blob(names, frame)
    layout = JointTrajectoryLayout(blob, h, len(names), STEP)
    for ns in (0, 12_345_678_901, 10**9 - 1):
        pos, vel = RNG.normal(size=(h, len(names))), RNG.normal(size=(h, len(names)))
        data = layout.encode(ns, pos.tolist(), vel.tolist())
        assert data == encode_joint_trajectory(ns, blob, pos, vel, STEP)
        m = deserialize_message(data, JointTrajectory)
        assert (m.header.stamp.sec, m.header.stamp.nanosec) == divmod(ns, 10**9) and m.header.frame_id == frame
        assert list(m.joint_names) == names and len(m.points) == h
        for i, p in enumerate(m.points):
            assert list(p.positions) == pos[i].tolist() and list(p.velocities) == vel[i].tolist()
            assert p.time_from_start.sec * 10**9 + p.time_from_start.nanosec == (i + 1) * STEP


@pytest.mark.parametrize("h", [1, 3])
@pytest.mark.parametrize("with_vel", [True, False])
def test_joint_trajectory_matches_rclpy(h, with_vel):
    pos = RNG.normal(size=(h, 6))
    vel = RNG.normal(size=(h, 6)) if with_vel else None
    stamp = 7 * 10**9 + 450_000_001
    times = np.arange(1, h + 1, dtype=np.int64) * STEP
    ours = encode_joint_trajectory(stamp, BLOB, pos, vel, STEP)
    ref_msg = _trajectory_msg(stamp, NAMES, pos, vel, times)
    ref = serialize_message(ref_msg)
    _same_but_padding(ours, ref, JointTrajectory)
    # rclpy reads ours
    m = deserialize_message(ours, JointTrajectory)
    assert m == ref_msg and m.header.frame_id == "" and list(m.joint_names) == NAMES
    assert all(len(p.accelerations) == 0 and len(p.effort) == 0 for p in m.points)
    # ours reads both
    for data in (ours, ref):
        ns, names, t, p, v = decode_joint_trajectory(data)
        assert ns == stamp and names == NAMES and t.dtype == np.int64 and np.array_equal(t, times)
        assert np.array_equal(np.array(p), pos)
        assert np.array_equal(np.array(v), vel) if with_vel else all(len(x) == 0 for x in v)
        ns, t, p, v = decode_trajectory_values(data, BLOB, NAMES)
        assert ns == stamp and np.array_equal(t, times) and p.shape == (h, 6) and np.array_equal(p, pos)
        assert np.array_equal(v, vel) if with_vel else v.shape == (h, 0)
        ns, t, p, v, why = trajectory_values(data, BLOB, NAMES)
        assert why is None and ns == stamp and np.array_equal(t, stamp + times) and np.array_equal(p, pos)
        assert np.array_equal(v, vel if with_vel else np.zeros((h, 6)))


def test_trajectory_fast_path_does_not_use_rclpy(monkeypatch):
    def no_rclpy(*_):
        raise AssertionError("rclpy deserializer called")

    monkeypatch.setattr(wire, "_deserialize", no_rclpy)
    pos, vel = RNG.normal(size=(3, 6)), RNG.normal(size=(3, 6))
    data = encode_joint_trajectory(10**9, BLOB, pos, vel, STEP)
    ns, t, p, v = decode_trajectory_values(data, BLOB, NAMES)
    assert ns == 10**9 and np.array_equal(p, pos) and np.array_equal(v, vel)
    assert trajectory_values(data, BLOB, NAMES)[4] is None
    calls = []
    monkeypatch.setattr(wire, "decode_joint_trajectory", lambda d: calls.append(d))
    monkeypatch.setattr(wire, "_read_points", lambda d, o: calls.append(d))
    for d in (data, encode_joint_trajectory(10**9, BLOB, pos[:1], None, STEP),
              serialize_message(_trajectory_msg(10**9, NAMES, pos, vel, [1, 2, 3]))):   # rclpy's: other padding
        ns, t, p, v = decode_trajectory_values(d, BLOB, NAMES)
        assert ns == 10**9 and np.array_equal(p, pos[:len(p)])
    assert calls == []                                       # one struct unpack, not decoded in full


def test_trajectory_of_other_names_or_encoding_is_decoded_in_full(monkeypatch):
    pos = RNG.normal(size=(2, 6))
    other = [f"seg03_leg{i}" for i in range(1, 7)]
    data = encode_joint_trajectory(0, joint_names_blob(other), pos, None, STEP)
    assert decode_trajectory_values(data, BLOB, NAMES) is None
    assert decode_joint_trajectory(data)[1] == other
    # a payload that is not plain little-endian CDR (another writer) goes through rclpy's deserializer
    m = _trajectory_msg(5, NAMES, pos, pos, [STEP, 2 * STEP])
    plain = decode_joint_trajectory(serialize_message(m))
    with monkeypatch.context() as mp:
        mp.setattr(wire, "_plain_cdr", lambda _: False)
        full = decode_joint_trajectory(serialize_message(m))
        assert decode_trajectory_values(serialize_message(m), BLOB, NAMES)[0] == 5
        assert decode_trajectory_values(data, BLOB, NAMES) is None
    assert full[:2] == plain[:2] and np.array_equal(full[2], plain[2]) and full[2].dtype == np.int64
    assert all(np.array_equal(a, b) for a, b in zip(full[3] + full[4], plain[3] + plain[4]))
    # accelerations or effort: not the usual layout, read field by field
    m.points[0].accelerations = [1.0] * 6
    m.points[1].effort = [2.0] * 3
    ns, t, p, v = decode_trajectory_values(serialize_message(m), BLOB, NAMES)
    assert ns == 5 and np.array_equal(t, [STEP, 2 * STEP]) and np.array_equal(p, pos) and np.array_equal(v, pos)
    # ragged points: a list of arrays, not an (H, k) array
    m.points[1].positions = [1.0] * 5
    ns, t, p, v = decode_trajectory_values(serialize_message(m), BLOB, NAMES)
    assert isinstance(p, list) and [len(x) for x in p] == [6, 5] and v.shape == (2, 6)


def _traj(pos, vel=None, times=None, names=NAMES, stamp=3 * 10**9):
    pos = np.asarray(pos, dtype=float)
    times = np.arange(1, len(pos) + 1) * STEP if times is None else times
    return serialize_message(_trajectory_msg(stamp, names, pos, vel, times))


def test_trajectory_values_word_their_reasons():
    good = np.full((3, 6), 0.5)
    bad_pos = [list(r) for r in good]
    bad_pos[2] = [0.5] * 5
    nan_pos = good.copy()
    nan_pos[0, 3] = np.nan
    inf_vel = good.copy()
    inf_vel[1, 0] = np.inf
    odd_vel = [[0.0] * 6, [0.0] * 3, [0.0] * 6]
    cases = [
        (b"\x00\x01\x00\x00garbage", "undecodable JointTrajectory payload"),
        (encode_joint_trajectory(0, BLOB, good, good, STEP)[:-8], "undecodable JointTrajectory payload"),
        (encode_joint_trajectory(0, BLOB, good, None, STEP)[:12 + len(BLOB)] + b"\xff\xff\xff\x7f",
         "undecodable JointTrajectory payload"),
        (_traj(good, names=NAMES[:5]), "5 joint names [seg02_leg1, seg02_leg2, seg02_leg3, seg02_leg4, "
                                       "seg02_leg5], expected seg02_leg1..seg02_leg6"),
        (_traj(good, names=[f"seg03_leg{i}" for i in range(1, 7)]),
         "joint names [seg03_leg1, seg03_leg2, seg03_leg3, seg03_leg4, seg03_leg5, seg03_leg6], "
         "expected seg02_leg1..seg02_leg6"),
        (_traj(np.empty((0, 6))), "no points"),
        (_traj(np.zeros((21, 6))), "21 points, more than 20"),
        (serialize_message(_trajectory_msg(0, NAMES, bad_pos, None, [1, 2, 3])),
         "point 2: 5 positions, expected 6 (seg02_leg1..seg02_leg6)"),
        (_traj(nan_pos), "point 0: positions hold NaN or inf"),
        (_traj(good, inf_vel), "point 1: velocities hold NaN or inf"),
        (serialize_message(_trajectory_msg(0, NAMES, good, odd_vel, [1, 2, 3])),
         "point 1: 3 velocities, expected 0 or 6 (seg02_leg1..seg02_leg6)"),
        (_traj(good, times=[0, STEP, 2 * STEP]), "time_from_start must increase from > 0: 0, 0.05, 0.1 s"),
        (_traj(good, times=[STEP, STEP, 2 * STEP]), "time_from_start must increase from > 0: 0.05, 0.05, 0.1 s"),
        (_traj(good, times=[2 * STEP, STEP, 3 * STEP]), "time_from_start must increase from > 0: 0.1, 0.05, 0.15 s"),
    ]
    for data, reason in cases:
        got = trajectory_values(data, BLOB, NAMES)
        assert got[:4] == (None, None, None, None) and got[4] == reason
        assert "\n" not in reason
    assert trajectory_values(_traj(np.zeros((21, 6))), BLOB, NAMES, max_points=21)[4] is None
    # the longest command the controller sends (command_horizon at its upper end) is taken
    assert trajectory_values(_traj(np.zeros((MAX_COMMAND_POINTS, 6))), BLOB, NAMES)[4] is None
    # the JointState check words wrong names the same way
    js = encode_joint_state(0, joint_names_blob(NAMES[:5]), np.zeros(5))
    assert leg_values(js, BLOB, NAMES, "position")[2] == trajectory_values(_traj(good, names=NAMES[:5]), BLOB, NAMES)[4]
    # mixed empty / full velocities: the empty ones are zeros (a set-point-only point)
    mixed = [[0.1] * 6, [], [0.3] * 6]
    ns, t, p, v, why = trajectory_values(serialize_message(_trajectory_msg(10, NAMES, good, mixed, [1, 2, 3])),
                                         BLOB, NAMES)
    assert why is None and np.array_equal(t, [11, 12, 13]) and np.array_equal(v[1], np.zeros(6)) and v[2, 0] == 0.3
