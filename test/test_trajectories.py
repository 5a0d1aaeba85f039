"""Reference trajectories: the paper's Eqs. 26-30, their derivatives, CSV files and their defects."""

import math

import numpy as np
import pytest

from octo_ros.trajectories import BUILTIN_NAMES, Trajectory, TrajectoryError, get_trajectory, load_csv

E = math.e
SQ3_2 = math.sqrt(3.0) / 2.0

# (name, s, expected position) written out by hand from Eqs. 26-30 of the paper.
HAND_VALUES = [
    ("line", 0.0, [-0.5, 0.5, 6.0]),
    ("line", 0.5, [1.0, 2.0, 6.5]),
    ("line", 1.0, [2.5, 3.5, 7.0]),
    ("ellipse", 0.0, [1.0, 0.0, 4.0]),
    ("ellipse", 0.25, [0.0, 1.0, 5.0]),
    ("ellipse", 0.5, [-1.0, 0.0, 4.0]),
    ("ellipse", 0.75, [0.0, -1.0, 3.0]),
    ("ellipse", 1.0 / 6.0, [0.5, SQ3_2, 4.0 + SQ3_2]),
    ("sinusoid", 0.0, [0.0, -1.0, 5.0]),
    ("sinusoid", 0.25, [1.0, 0.0, 5.0 + math.exp(0.25)]),
    ("sinusoid", 0.75, [-1.0, 2.0, 5.0 - math.exp(0.75)]),
    ("sinusoid", 1.0, [0.0, 3.0, 5.0]),
    ("reach", 0.0, [-2.0, 0.5, 1.0]),
    ("reach", 0.5, [3.0 * math.exp(0.5) - 5.0, -0.5, 4.0]),
    ("reach", 1.0, [3.0 * E - 5.0, 0.5, 7.0]),
    ("fetch", 0.0, [3.0 * E - 2.0, 2.0, 8.0]),
    ("fetch", 0.25, [3.0 * math.exp(0.75) - 2.0, 0.0, 6.5]),
    ("fetch", 0.5, [3.0 * math.exp(0.5) - 2.0, -2.0, 5.0]),
    ("fetch", 1.0, [1.0, 2.0, 2.0]),
]


def test_builtin_names_are_the_papers_five():
    assert BUILTIN_NAMES == ("line", "ellipse", "sinusoid", "reach", "fetch")
    for name in BUILTIN_NAMES:
        assert get_trajectory(name).name == name


@pytest.mark.parametrize("name, s, expected", HAND_VALUES)
def test_builtins_match_equations_26_to_30(name, s, expected):
    p = get_trajectory(name).position(s)
    assert p.shape == (3,)
    np.testing.assert_allclose(p, expected, rtol=0, atol=1e-12)


def test_fetch_is_reach_like_curve_run_backwards():
    # Eq. 30 evaluates its formula at 1 - s: check it against the formula at u = 1 - s directly.
    s = np.linspace(0.0, 1.0, 11)
    u = 1.0 - s
    expected = np.stack([3 * np.exp(u) - 2, 2 * np.cos(2 * np.pi * u), 2 + 6 * u], axis=1)
    np.testing.assert_allclose(get_trajectory("fetch").position(s), expected, atol=1e-12)


@pytest.mark.parametrize("name", BUILTIN_NAMES)
def test_array_shapes(name):
    tr = get_trajectory(name)
    s = np.linspace(0.0, 1.0, 7)
    assert tr.position(s).shape == (7, 3)
    assert tr.velocity(s).shape == (7, 3)
    assert tr.velocity(0.3).shape == (3,)
    np.testing.assert_allclose(tr.position(s)[3], tr.position(s[3]), atol=0)


@pytest.mark.parametrize("name", BUILTIN_NAMES)
def test_velocity_matches_central_differences(name):
    tr = get_trajectory(name)
    s = np.linspace(0.02, 0.98, 25)
    h = 1e-5
    fd = (tr.position(s + h) - tr.position(s - h)) / (2 * h)
    v = tr.velocity(s)
    # Central-difference truncation is h^2 |p'''| / 6 ~ 4e-9, round-off ~ 1e-16 * 8 / h ~ 1e-10.
    rel = np.linalg.norm(fd - v, axis=1) / np.linalg.norm(v, axis=1)
    assert rel.max() < 1e-6


def test_waypoints_and_dense():
    tr = get_trajectory("line")
    w = tr.waypoints(21)
    assert w.shape == (21, 3)
    np.testing.assert_allclose(w[0], [-0.5, 0.5, 6.0])
    np.testing.assert_allclose(w[-1], [2.5, 3.5, 7.0])
    np.testing.assert_allclose(w[10], [1.0, 2.0, 6.5], atol=1e-12)
    # The line's waypoints are equally spaced by |(3, 3, 1)| / 20.
    np.testing.assert_allclose(np.linalg.norm(np.diff(w, axis=0), axis=1), math.sqrt(19) / 20, rtol=1e-12)
    d = tr.dense()
    assert d.shape == (4001, 3)
    assert tr.dense(5).shape == (5, 3)
    for bad in (1, 0, 2.5, True):
        with pytest.raises(TrajectoryError, match="integer >= 2"):
            tr.waypoints(bad)


def test_at_time_retimes_and_stops_outside():
    tr = get_trajectory("ellipse")
    T = 8.0
    p, v = tr.at_time(2.0, T)  # s = 0.25
    np.testing.assert_allclose(p, [0.0, 1.0, 5.0], atol=1e-12)
    np.testing.assert_allclose(v, tr.velocity(0.25) / T, atol=1e-15)
    np.testing.assert_allclose(v, [-2 * np.pi / T, 0.0, 0.0], atol=1e-12)
    p0, v0 = tr.at_time(-1.0, T)
    np.testing.assert_allclose(p0, tr.position(0.0))
    np.testing.assert_array_equal(v0, np.zeros(3))
    p1, v1 = tr.at_time(T + 3.0, T)
    np.testing.assert_allclose(p1, tr.position(1.0))
    np.testing.assert_array_equal(v1, np.zeros(3))
    # At the interval ends the velocity is the curve's own.
    np.testing.assert_allclose(tr.at_time(0.0, T)[1], tr.velocity(0.0) / T)
    np.testing.assert_allclose(tr.at_time(T, T)[1], tr.velocity(1.0) / T)
    # Time derivative of p_d(t) equals the reported velocity.
    t, h = 3.3, 1e-6
    fd = (tr.at_time(t + h, T)[0] - tr.at_time(t - h, T)[0]) / (2 * h)
    np.testing.assert_allclose(fd, tr.at_time(t, T)[1], rtol=1e-6)
    with pytest.raises(TrajectoryError, match="duration"):
        tr.at_time(1.0, 0.0)


def test_unknown_name_lists_valid_names():
    with pytest.raises(TrajectoryError) as exc:
        get_trajectory("circle")
    msg = str(exc.value)
    assert "\n" not in msg
    assert "circle" in msg
    for name in BUILTIN_NAMES:
        assert name in msg
    assert ".csv" in msg
    assert isinstance(exc.value, ValueError)


# ---------------------------------------------------------------------------- CSV files


def _write_ellipse_csv(path, rows=200, duration=7.0, t0=2.0):
    tr = get_trajectory("ellipse")
    t = t0 + np.linspace(0.0, duration, rows)
    xyz = tr.position((t - t0) / duration)
    lines = ["t,x,y,z"] + [",".join(repr(float(v)) for v in row) for row in np.column_stack([t, xyz])]
    path.write_text("\n".join(lines) + "\n")
    return path


def test_csv_round_trip_of_the_ellipse(tmp_path):
    path = _write_ellipse_csv(tmp_path / "my_ellipse.csv")
    tr = get_trajectory(str(path))
    assert tr.name == "my_ellipse"
    assert tr.native_duration == pytest.approx(7.0)
    ref = get_trajectory("ellipse")
    s = np.linspace(0.0, 1.0, 20001)
    # Tolerance: a cubic spline through samples spaced h = 1/199 has error about
    # (5/384) h^4 max|p''''| = 0.013 * 6.4e-10 * (2 pi)^4 = 1.3e-8 m in the interior, a few times more
    # next to the not-a-knot ends; 1e-6 m leaves a wide margin while any error in the
    # parametrisation (one sample of shift is h |p'| ~ 0.04 m) fails by four orders of magnitude.
    err = np.linalg.norm(tr.position(s) - ref.position(s), axis=1)
    assert err.max() < 1e-6
    # The velocity of the spline is one order less accurate (~h^3 |p''''|): 1e-4 m per unit s of ~8.9.
    verr = np.linalg.norm(tr.velocity(s) - ref.velocity(s), axis=1)
    assert verr.max() < 1e-4
    # Sample points are reproduced exactly (interpolation).
    np.testing.assert_allclose(tr.position(np.linspace(0, 1, 200)), ref.waypoints(200), atol=1e-12)


def test_csv_column_order_extra_columns_and_whitespace(tmp_path):
    path = tmp_path / "messy.csv"
    path.write_text(" z , note, x ,t, y\n\n 1.0, a, 0.0 , 0.0, 0.0\n2.0 ,b,1.0, 2.0,0.5 \n  \n3.0,c,2.0,4.0,1.0\n")
    tr = load_csv(path)
    assert tr.name == "messy"
    np.testing.assert_allclose(tr.position(0.0), [0.0, 0.0, 1.0])
    np.testing.assert_allclose(tr.position(0.5), [1.0, 0.5, 2.0])
    np.testing.assert_allclose(tr.position(1.0), [2.0, 1.0, 3.0])
    # Three collinear points equally spaced in t: the spline is the straight line.
    np.testing.assert_allclose(tr.position(0.25), [0.5, 0.25, 1.5], atol=1e-12)
    np.testing.assert_allclose(tr.velocity(0.7), [2.0, 1.0, 2.0], atol=1e-12)
    p, v = tr.at_time(1.0, 4.0)
    np.testing.assert_allclose(p, [0.5, 0.25, 1.5], atol=1e-12)
    np.testing.assert_allclose(v, [0.5, 0.25, 0.5], atol=1e-12)


def test_csv_two_points_is_linear(tmp_path):
    path = tmp_path / "two.csv"
    path.write_text("t,x,y,z\n0,0,0,1\n10,1,2,3\n")
    tr = load_csv(path)
    np.testing.assert_allclose(tr.position(0.3), [0.3, 0.6, 1.6])
    np.testing.assert_allclose(tr.velocity(np.array([0.0, 0.9])), [[1, 2, 2], [1, 2, 2]])


def test_csv_hash_header_as_written_by_numpy_savetxt(tmp_path):
    path = tmp_path / "saved.csv"
    data = np.array([[0, 0, 0, 0], [1, 1, 0, 0], [2, 1, 1, 0], [3, 0, 1, 1.0]])
    np.savetxt(path, data, delimiter=",", header="t,x,y,z")
    tr = load_csv(path)
    np.testing.assert_allclose(tr.waypoints(4), data[:, 1:], atol=1e-12)


def _csv_error(path) -> str:
    with pytest.raises(TrajectoryError) as exc:
        get_trajectory(str(path))
    msg = str(exc.value)
    assert "\n" not in msg, msg
    assert str(path) in msg, msg
    return msg


def test_csv_missing_file(tmp_path):
    msg = _csv_error(tmp_path / "nowhere.csv")
    assert "not found" in msg and "t,x,y,z" in msg


def test_csv_empty_file(tmp_path):
    path = tmp_path / "empty.csv"
    path.write_text("")
    msg = _csv_error(path)
    assert "empty" in msg and "t,x,y,z" in msg
    path.write_text("\n  \n")
    assert "empty" in _csv_error(path)


def test_csv_no_header(tmp_path):
    path = tmp_path / "noheader.csv"
    path.write_text("0,0,0,0\n1,1,1,1\n")
    msg = _csv_error(path)
    assert f"{path}:1" in msg and "header" in msg and "t,x,y,z" in msg


def test_csv_header_missing_a_column(tmp_path):
    path = tmp_path / "noz.csv"
    path.write_text("t,x,y\n0,0,0\n1,1,1\n")
    msg = _csv_error(path)
    assert f"{path}:1" in msg and "lacks column(s) z" in msg
    path.write_text("\ntime,x,y,z\n0,0,0,0\n1,1,1,1\n")
    msg = _csv_error(path)
    assert f"{path}:2" in msg and "lacks column(s) t" in msg


def test_csv_duplicate_column(tmp_path):
    path = tmp_path / "dup.csv"
    path.write_text("t,x,y,z,x\n0,0,0,0,0\n1,1,1,1,1\n")
    assert "'x' 2 times" in _csv_error(path)


@pytest.mark.parametrize("bad", ["abc", "nan", "inf", "-Infinity", ""])
def test_csv_bad_number(tmp_path, bad):
    path = tmp_path / "badnum.csv"
    path.write_text(f"t,x,y,z\n0,0,0,0\n1,1,{bad},1\n2,2,2,2\n")
    msg = _csv_error(path)
    assert f"{path}:3" in msg and "column 'y'" in msg and "finite number" in msg


def test_csv_bad_number_in_ignored_column_is_fine(tmp_path):
    path = tmp_path / "ignored.csv"
    path.write_text("t,x,y,z,comment\n0,0,0,0,hello\n1,1,1,1,nan\n")
    np.testing.assert_allclose(load_csv(path).position(1.0), [1, 1, 1])


def test_csv_wrong_field_count(tmp_path):
    path = tmp_path / "short.csv"
    path.write_text("t,x,y,z\n0,0,0,0\n1,1,1\n")
    msg = _csv_error(path)
    assert f"{path}:3" in msg and "one value per column" in msg


@pytest.mark.parametrize("t2", ["1.0", "0.5"])
def test_csv_t_not_strictly_ascending(tmp_path, t2):
    path = tmp_path / "order.csv"
    path.write_text(f"t,x,y,z\n0,0,0,0\n1.0,1,1,1\n\n{t2},2,2,2\n3,3,3,3\n")
    msg = _csv_error(path)
    assert f"{path}:5" in msg and "line 3" in msg and "strictly ascending" in msg


def test_csv_fewer_than_two_points(tmp_path):
    path = tmp_path / "one.csv"
    path.write_text("t,x,y,z\n0,1,2,3\n")
    msg = _csv_error(path)
    assert "only 1 data row" in msg and "at least 2" in msg
    path.write_text("t,x,y,z\n")
    assert "only 0 data row" in _csv_error(path)


def test_csv_directory_and_binary(tmp_path):
    d = tmp_path / "folder.csv"
    d.mkdir()
    assert "not a regular file" in _csv_error(d)
    b = tmp_path / "binary.csv"
    b.write_bytes(b"t,x,y,z\n\xff\xfe\x00\n")
    assert "UTF-8" in _csv_error(b)


# ---------------------------------------------------------------------------- from_points


def test_from_points_matches_load_csv(tmp_path):
    path = _write_ellipse_csv(tmp_path / "e.csv", rows=50)
    data = np.loadtxt(path, delimiter=",", skiprows=1)
    a = Trajectory.from_points("path", data[:, 0], data[:, 1:])
    b = load_csv(path)
    s = np.linspace(0, 1, 333)
    np.testing.assert_allclose(a.position(s), b.position(s), atol=1e-15)
    np.testing.assert_allclose(a.velocity(s), b.velocity(s), atol=1e-13)
    assert a.name == "path"


def test_from_points_validation():
    ok_t = [0.0, 1.0, 2.0]
    ok_xyz = np.zeros((3, 3))
    cases = [
        (ok_t, np.zeros((3, 2)), "shape"),
        ([[0.0, 1.0]], np.zeros((2, 3)), "1-D"),
        ([0.0, float("nan"), 2.0], ok_xyz, "point 1, t"),
        (ok_t, [[0, 0, 0], [0, float("inf"), 0], [0, 0, 0]], "point 1, y"),
        ([0.0, 2.0, 1.0], ok_xyz, "point 2: t = 1.0 is not greater than t = 2.0 of point 1"),
        ([0.0], np.zeros((1, 3)), "at least 2 points"),
    ]
    for t, xyz, text in cases:
        with pytest.raises(TrajectoryError) as exc:
            Trajectory.from_points("nav_path", t, xyz)
        msg = str(exc.value)
        assert "nav_path" in msg and text in msg and "\n" not in msg, msg
