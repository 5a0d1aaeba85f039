"""The paper's figures: PNG files of the expected size with the expected content drawn."""

import struct

import matplotlib.image as mpimg
import numpy as np
import pytest

from octo_ros.plots import SNAPSHOT_SIZE_PX, XYZ_SIZE_PX, plot_snapshots, plot_tip_xyz
from octo_ros.trajectories import get_trajectory


def _png_size(path):
    data = path.read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n"
    assert data[12:16] == b"IHDR"
    return struct.unpack(">II", data[16:24])


def _bent_arm(n, length, bend, twist):
    """Frames of a uniformly bent and twisted straight-start arm, (n+1, 4, 4)."""
    T = np.tile(np.eye(4), (n + 1, 1, 1))
    a, b = bend / n, twist / n
    ry = np.array([[np.cos(a), 0, np.sin(a)], [0, 1, 0], [-np.sin(a), 0, np.cos(a)]])
    rz = np.array([[np.cos(b), -np.sin(b), 0], [np.sin(b), np.cos(b), 0], [0, 0, 1]])
    local = np.eye(4)
    local[:3, :3] = rz @ ry
    local[:3, 3] = [0.0, 0.0, length / n]
    for i in range(1, n + 1):
        T[i] = T[i - 1] @ local
    return T


def _red_pixels(img):
    rgb = img[..., :3]
    return int(np.sum((rgb[..., 0] > 0.7) & (rgb[..., 1] < 0.35) & (rgb[..., 2] < 0.35)))


@pytest.mark.parametrize("with_radii", [True, False])
def test_plot_snapshots_writes_png(tmp_path, with_radii):
    n, s = 20, 5
    snaps = np.stack([_bent_arm(n, 5.0 - 0.5 * k / (s - 1), 1.5 * k / (s - 1), 0.6 * k / (s - 1)) for k in range(s)])
    radii = np.tile(0.25 * 0.95 ** np.arange(n + 1), (s, 1)) if with_radii else None
    tr = get_trajectory("ellipse")
    out = plot_snapshots(tmp_path / "sub" / "snap.png", snaps, tr.dense(500), tr.waypoints(21), radii,
                         title="ellipse")
    assert out.exists() and out.stat().st_size > 20_000
    assert _png_size(out) == SNAPSHOT_SIZE_PX
    img = mpimg.imread(out)
    assert img.shape[:2] == (SNAPSHOT_SIZE_PX[1], SNAPSHOT_SIZE_PX[0])
    assert _red_pixels(img) > 200  # the dashed red reference and its labels are drawn
    assert np.std(img[..., :3]) > 0.05  # not a blank canvas


def test_plot_snapshots_single_snapshot_no_waypoints(tmp_path):
    tr = get_trajectory("reach")
    out = plot_snapshots(tmp_path / "one.png", _bent_arm(10, 5.0, 0.0, 0.0)[None], tr.dense(200), None)
    assert _png_size(out) == SNAPSHOT_SIZE_PX


def test_plot_snapshots_rejects_bad_shapes(tmp_path):
    curve = get_trajectory("line").dense(10)
    with pytest.raises(ValueError, match="G_T_snaps"):
        plot_snapshots(tmp_path / "x.png", np.zeros((3, 4, 4)), curve, None)
    with pytest.raises(ValueError, match="radii"):
        plot_snapshots(tmp_path / "x.png", np.tile(np.eye(4), (2, 3, 1, 1)), curve, None, radii=np.ones((2, 4)))


def test_plot_tip_xyz_writes_png(tmp_path):
    tr = get_trajectory("sinusoid")
    t = np.linspace(0.0, 5.0, 1001)
    desired = np.array([tr.at_time(x, 5.0)[0] for x in t])
    tip = desired + 0.02 * np.sin(4.0 * t)[:, None]
    wt = np.linspace(0.25, 5.0, 21)
    out = plot_tip_xyz(tmp_path / "xyz.png", t, tip, desired, wt, tr.waypoints(21), title="sinusoid")
    assert out.stat().st_size > 20_000
    assert _png_size(out) == XYZ_SIZE_PX
    assert np.std(mpimg.imread(out)[..., :3]) > 0.05


def test_plot_tip_xyz_tip_only(tmp_path):
    t = np.linspace(0.0, 1.0, 50)
    tip = np.stack([t, t**2, 1 + t], axis=1)
    out = plot_tip_xyz(tmp_path / "tip.png", t, tip)
    assert _png_size(out) == XYZ_SIZE_PX
    with pytest.raises(ValueError, match="together"):
        plot_tip_xyz(tmp_path / "bad.png", t, tip, waypoint_t=[0.5])
    with pytest.raises(ValueError, match="tip"):
        plot_tip_xyz(tmp_path / "bad.png", t, tip[:-1])
