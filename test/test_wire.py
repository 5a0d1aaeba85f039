"""Wire codecs of the per-step streams against rclpy's own serialization, and the fast checks against the
full ones (octo_ros.ros.wire, octo_ros.ros.guard, octo_ros.ros.diagnostics)."""
import math

import numpy as np
import pytest

rclpy = pytest.importorskip("rclpy")

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue  # noqa: E402
from geometry_msgs.msg import PoseStamped, TransformStamped, Vector3Stamped  # noqa: E402
from rclpy.serialization import deserialize_message, serialize_message  # noqa: E402

from octo_ros.kinematics import exp_so3, make_T  # noqa: E402
from octo_ros.kinematics.quaternion import (  # noqa: E402
    DEFAULT_UNIT_TOL,  # noqa: E402
    matrix_pq,
    pq_matrix,
)
from octo_ros.ros import diagnostics as diag  # noqa: E402
from octo_ros.ros.guard import GAP_ROW, chain_rows_problem  # noqa: E402
from octo_ros.ros.wire import (  # noqa: E402
    Status,
    TransformLayout,
    decode_diagnostic_array,
    decode_pose_stamped,
    decode_vector3_stamped,
    encode_diagnostic_array,
    encode_pose_stamped,
    encode_transform_stamped,
    encode_vector3_stamped,
    pose_row_problem,
    pose_stamped_problem,
)

RNG = np.random.default_rng(11)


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
