"""The animation of a run (octo_ros.animation, --animate): a valid GIF with the stated frames, drawn from the
real kinematics (legs of Eq. 3's lengths, the fold of the isovolumetric model), the marks where they belong."""

import re
import shutil

import numpy as np
import pytest
from PIL import Image

from octo_ros.animation import (
    ANIMATION_SIZE_PX,
    FPS,
    MAX_FRAMES,
    NEAR_FOLD,
    arm_frames,
    frame_indices,
    write_animation,
)
from octo_ros.cli.simulate import main as simulate_main
from octo_ros.kinematics import ArmModel
from octo_ros.sim import plate_radii
from octo_ros.trajectories import get_trajectory

RUN = ["--segments", "4", "--dt", "0.01", "--time-limit", "0.3"]


def _gif_frames(path):
    """(format, frame count, per-frame duration ms, the frames as RGB arrays) read by Pillow."""
    with Image.open(path) as im:
        fmt, n, duration = im.format, im.n_frames, im.info.get("duration")
        frames = []
        for k in range(n):
            im.seek(k)
            frames.append(np.asarray(im.convert("RGB")))
    return fmt, n, duration, frames


def test_simulate_animate_writes_a_gif_with_the_stated_frames(tmp_path, capsys):
    out = tmp_path / "run"
    rc = simulate_main([*RUN, "--output", str(out), "--animate"])
    assert rc in (0, 1)  # 1: not converged within 0.3 s
    printed = capsys.readouterr().out
    m = re.search(r"animation (\S+arm\.gif).*: (\d+) frames, written in ([0-9.]+) s", printed)
    assert m, printed
    gif = out / "arm.gif"
    assert m.group(1) == str(gif) and gif.is_file()
    fmt, n, duration, frames = _gif_frames(gif)
    assert fmt == "GIF"
    # 0.3 s at dt = 0.01: snapshots every 0.05 s (t = 0, 0.05, ..., 0.3) -> 7 frames, all kept
    assert n == int(m.group(2)) == 7
    assert duration == 1000 // FPS
    assert frames[0].shape == (ANIMATION_SIZE_PX[1], ANIMATION_SIZE_PX[0], 3)
    assert np.count_nonzero(np.any(frames[0] != frames[-1], axis=-1)) > 500  # the arm moved, the time changed
    assert not (out / "arm.mp4").exists() or shutil.which("ffmpeg")


def test_animate_needs_an_output_directory(capsys):
    rc = simulate_main([*RUN, "--no-output", "--animate"])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1 and err[0].startswith("simulate: error: argument --animate"), err


def test_frame_indices_subsample_evenly_first_and_last_kept():
    assert list(frame_indices(5)) == [0, 1, 2, 3, 4]
    idx = frame_indices(1001)
    assert len(idx) == MAX_FRAMES and idx[0] == 0 and idx[-1] == 1000
    assert np.all(np.diff(idx) > 0) and np.ptp(np.diff(idx)) <= 1  # evenly spread
    with pytest.raises(ValueError):
        frame_indices(10, 1)


def _run_like(arm, steps, dt=0.01, snapshot_every=5):
    """A recorded run of an arm bending by rotating every segment's end plate a little more each step:
    snapshots (t, G_T, radii), t, tip, target, status, as RunLog keeps them."""
    home = arm.home_local_T()
    snaps, tips = [], []
    t = np.arange(steps) * dt
    for k in range(steps):
        a = 0.4 * k / max(steps - 1, 1) / arm.N
        local = home.copy()
        local[:, :3, :3] = np.array([[np.cos(a), 0, np.sin(a)], [0, 1, 0], [-np.sin(a), 0, np.cos(a)]])
        G = arm.chain(local)
        tips.append(G[-1, :3, 3])
        if k % snapshot_every == 0 or k == steps - 1:
            snaps.append((t[k], G, plate_radii(arm, local)))
    tip = np.array(tips)
    target = tip + np.array([0.01, 0.0, 0.0])
    return snaps, t, tip, target, ["tracking"] * steps


def test_frames_follow_the_kinematics():
    """The legs drawn have the lengths Eq. 3 gives for the pose; the near-fold marks are the segments whose
    height is within NEAR_FOLD of h* (paper preset, N = 20, at home: segments 5 and 6 are within 10 %, segment 6
    sits on the fold)."""
    arm = ArmModel.from_preset("paper", segments=20)
    snaps, t, tip, target, status = _run_like(arm, 21)
    fr = arm_frames(arm, snaps, t, tip, target, status)
    assert fr.count == len(snaps) == 5
    G = np.stack([s[1] for s in snaps])
    local = np.linalg.inv(G[:, :-1]) @ G[:, 1:]
    drawn = np.linalg.norm(fr.legs[..., 1, :] - fr.legs[..., 0, :], axis=-1)      # (F, N, 6)
    expected = np.stack([arm.leg_lengths(L) for L in local])
    assert np.allclose(drawn, expected, atol=1e-12, rtol=0)
    h = np.stack([arm.heights(L) for L in local])
    assert np.array_equal(fr.near_fold, np.abs(h / arm.fold_height() - 1.0) <= NEAR_FOLD)
    assert [int(i) + 1 for i in np.flatnonzero(fr.near_fold[0])] == [5, 6]
    assert np.allclose(fr.tip_error, 0.01) and np.array_equal(fr.t, [s[0] for s in snaps])
    assert not fr.held.any() and not fr.lost.any()


def test_held_and_lost_marks():
    """Marks hold from their report until the next; 'holding' holds every segment; lost wins over held."""
    arm = ArmModel.from_preset("paper", segments=4)
    snaps, t, tip, target, status = _run_like(arm, 21)        # frames at t = 0, 0.05, 0.1, 0.15, 0.2
    status[20] = "holding"
    held = np.array([[False, True, False, False], [False, False, False, False]])
    lost = np.array([[False, False, False, False], [False, False, True, False]])
    fr = arm_frames(arm, snaps, t, tip, target, status, marks=(np.array([0.05, 0.12]), held, lost))
    assert not fr.held[0].any() and not fr.lost[0].any()                       # before the first report
    assert list(fr.held[1]) == list(fr.held[2]) == [False, True, False, False]
    assert list(fr.lost[3]) == [False, False, True, False] and not fr.held[3].any()
    assert list(fr.held[4]) == [True, True, False, True] and list(fr.lost[4]) == [False, False, True, False]


def test_a_lost_segment_is_drawn_red(tmp_path):
    arm = ArmModel.from_preset("paper", segments=4)
    snaps, t, tip, target, status = _run_like(arm, 6)
    curve = get_trajectory("ellipse").dense(200)
    none = np.zeros((1, 4), dtype=bool)
    every = np.ones((1, 4), dtype=bool)
    red = []
    for lost in (none, every):
        fr = arm_frames(arm, snaps, t, tip, target, status, marks=(np.array([0.0]), none, lost))
        out = write_animation(tmp_path / f"lost{int(lost.any())}.gif", fr, curve, mp4=False)
        rgb = _gif_frames(out["gif"])[3][-1].astype(int)
        red.append(int(np.sum((rgb[..., 0] > 200) & (rgb[..., 1] < 60) & (rgb[..., 2] < 60))))
    assert red[1] > red[0] + 200, red


def test_a_long_run_lasts_a_few_seconds(tmp_path):
    """More snapshots than MAX_FRAMES: MAX_FRAMES frames, MAX_FRAMES / FPS seconds, first and last instants kept."""
    arm = ArmModel.from_preset("paper", segments=3)
    snaps, t, tip, target, status = _run_like(arm, 301)          # 61 snapshots over 3 s
    fr = arm_frames(arm, snaps, t, tip, target, status)
    assert fr.count == MAX_FRAMES and fr.t[0] == 0.0 and fr.t[-1] == pytest.approx(3.0)
    out = write_animation(tmp_path / "long.gif", fr, get_trajectory("ellipse").dense(200), title="long", mp4=False)
    fmt, n, duration, _ = _gif_frames(out["gif"])
    assert fmt == "GIF" and n == MAX_FRAMES and n * duration == 1000 * MAX_FRAMES // FPS
    assert out["gif"].stat().st_size < 5e6


def test_write_animation_refuses_bad_input(tmp_path):
    arm = ArmModel.from_preset("paper", segments=3)
    snaps, t, tip, target, status = _run_like(arm, 6)
    fr = arm_frames(arm, snaps, t, tip, target, status)
    with pytest.raises(ValueError, match="curve"):
        write_animation(tmp_path / "x.gif", fr, np.zeros((1, 3)))
    if shutil.which("ffmpeg") is None:
        with pytest.raises(ValueError, match="ffmpeg"):
            write_animation(tmp_path / "x.gif", fr, get_trajectory("line").dense(20), mp4=True)
    with pytest.raises(ValueError, match="no snapshot"):
        arm_frames(arm, [], t, tip, target, status)
    with pytest.raises(ValueError, match="N = 4"):
        arm_frames(ArmModel.from_preset("paper", segments=4), snaps, t, tip, target, status)
