"""An animation of a run: the arm's plates and legs in 3-D over time, written as a GIF (and an MP4).

- :func:`arm_frames`: the frames of a run from its recorded snapshots (RunLog's ``(t, G_T, radii)``
  every 0.05 s of simulated time), evenly subsampled to at most ``max_frames``: the arm's frame poses,
  the plate radii, the legs in the world frame (Eq. 3's joint points a_k, b_k), the segments near the
  fold, the held and lost segments, the tip error and the controller status.
- :func:`write_animation`: the frames drawn with matplotlib (Agg, no pyplot) and written by matplotlib's
  animation writers: ``PillowWriter`` for the GIF, ``FFMpegWriter`` for the MP4 when ffmpeg is on the PATH.

Each frame shows the plates (circles in the x-y plane of each frame F_i), the six legs of every segment,
the backbone, the reference curve (dashed red), the tip's trace so far, the tip and its target, the time,
the tip error (also as a curve over the run with the current instant marked), and the marks: segments
near the fold in orange, held segments in purple, lost segments in red.

What does not change (axes, ticks, legend, reference curve, error curve) is drawn once; each frame restores
it (Agg's ``restore_region``) and draws the arm, the trace and the values over it, and every frame of the
GIF is mapped onto the first frame's palette: about 15-25 ms a frame on this project's machine.

The frame count depends only on the number of snapshots (``min(snapshots, max_frames)``, first and last
included), so a run replayed from its bag, whose snapshots are the live run's, gives the live run's count.
The GIF lasts ``frames / fps`` s: at most MAX_FRAMES / FPS = 4 s whatever the run's length.
"""

from __future__ import annotations

import os
import shutil
from contextlib import ExitStack
from dataclasses import dataclass
from pathlib import Path
from typing import Optional, Sequence

import numpy as np
from matplotlib.animation import FFMpegWriter, PillowWriter
from matplotlib.artist import Artist
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.ticker import MaxNLocator
from mpl_toolkits.mplot3d.art3d import Line3DCollection
from PIL import Image

from octo_ros.kinematics.se3 import inv_T
from octo_ros.plots import equal_axes_3d, plate_circles

__all__ = [
    "ANIMATION_SIZE_PX",
    "FPS",
    "MAX_FRAMES",
    "NEAR_FOLD",
    "ArmFrames",
    "arm_frames",
    "frame_indices",
    "write_animation",
]

#: Frames per second of the animation.
FPS = 10
#: Most frames in an animation (a run of any length lasts at most MAX_FRAMES / FPS s).
MAX_FRAMES = 40
#: A segment is near the fold when its height is within this fraction of its fold height h*.
NEAR_FOLD = 0.1
_DPI = 80
_FIGSIZE = (7.0, 5.0)
#: (width, height) of every frame, px.
ANIMATION_SIZE_PX = (int(_FIGSIZE[0] * _DPI), int(_FIGSIZE[1] * _DPI))

_REF_COLOUR = "#d62728"
_TRACE_COLOUR = "#1f77b4"
_LEG_COLOUR = "#4a6fa5"
_PLATE_COLOUR = "#8c8c8c"
_FOLD_COLOUR = "#ff8c00"
_HELD_COLOUR = "#8e44ad"
_LOST_COLOUR = "#e00000"
_TRACE_POINTS = 400


@dataclass
class ArmFrames:
    """The frames of an animation (F frames of an arm of N segments).

    :ivar t: (F,) simulated time of each frame, s.
    :ivar G_T: (F, N+1, 4, 4) global poses of the base and every end plate, m.
    :ivar radii: (F, N+1) plate radii, m.
    :ivar legs: (F, N, 6, 2, 3) end points (base joint a_k, platform joint b_k) of every leg in the world, m.
    :ivar near_fold: (F, N) bool, the segment's height within NEAR_FOLD of its fold height.
    :ivar held: (F, N) bool, the segment held still (no command, or the controller holding the arm).
    :ivar lost: (F, N) bool, the segment missing from the chain (its node silent).
    :ivar tip_error: (F,) |p_tip - target| at the frame's control step, m.
    :ivar status: (F,) the controller's status at that step.
    :ivar step: (F,) index of the frame's control step in the run's per-step arrays.
    :ivar trace_t: (K,) time of every control step, s.  :ivar trace_tip: (K, 3) the tip at every step, m.
    :ivar trace_target: (K, 3) the reference point of every step, m.
    """

    t: np.ndarray
    G_T: np.ndarray
    radii: np.ndarray
    legs: np.ndarray
    near_fold: np.ndarray
    held: np.ndarray
    lost: np.ndarray
    tip_error: np.ndarray
    status: list
    step: np.ndarray
    trace_t: np.ndarray
    trace_tip: np.ndarray
    trace_target: np.ndarray

    @property
    def count(self) -> int:
        """Number of frames F."""
        return len(self.t)


def frame_indices(n: int, max_frames: int = MAX_FRAMES) -> np.ndarray:
    """Indices of at most ``max_frames`` items spread evenly over range(n), first and last included.

    :param n: number of snapshots.  :param max_frames: most frames (>= 2).
    :return: (F,) increasing int indices, F = min(n, max_frames).
    """
    if max_frames < 2:
        raise ValueError(f"max_frames must be >= 2, got {max_frames}")
    if n <= max_frames:
        return np.arange(n)
    return np.round(np.linspace(0, n - 1, max_frames)).astype(int)


def _at_steps(marks_t, marks, t, N):
    """(F, N) bool: for each frame time the newest mark row at or before it (False before the first)."""
    out = np.zeros((len(t), N), dtype=bool)
    if marks_t is None or len(marks_t) == 0:
        return out
    mt = np.asarray(marks_t, dtype=float)
    m = np.asarray(marks, dtype=bool).reshape(len(mt), N)
    k = np.searchsorted(mt, np.asarray(t) + 1e-9, side="right") - 1
    ok = k >= 0
    out[ok] = m[k[ok]]
    return out


def arm_frames(arm, snapshots: Sequence, t, tip, target, status, max_frames: int = MAX_FRAMES,
               marks=None) -> ArmFrames:
    """The frames of a run's animation from its snapshots.

    :param arm: the :class:`~octo_ros.kinematics.ArmModel` of the run (fold heights, alpha, joint layout).
    :param snapshots: the run's snapshots, a sequence of ``(t, G_T (N+1, 4, 4), radii (N+1,))``, as
        :class:`octo_ros.sim.RunLog` records them (radii from :func:`octo_ros.sim.plate_radii`).
    :param t: (K,) time of every control step, s.  :param tip: (K, 3) tip, m.  :param target: (K, 3), m.
    :param status: (K,) the controller's status at every step; ``holding`` marks every segment held.
    :param max_frames: most frames; the snapshots are subsampled evenly (first and last kept).
    :param marks: None, or ``(times (M,), held (M, N) bool, lost (M, N) bool)``: per-segment reports
        (e.g. from a bag's /diagnostics), each valid from its time until the next.
    :return: :class:`ArmFrames`.
    :raises ValueError: no snapshot, or shapes that do not match the arm.
    """
    if len(snapshots) == 0:
        raise ValueError("the run has no snapshot to animate")
    idx = frame_indices(len(snapshots), max_frames)
    ft = np.array([snapshots[i][0] for i in idx], dtype=float)
    G = np.stack([np.asarray(snapshots[i][1], dtype=float) for i in idx])
    radii = np.stack([np.asarray(snapshots[i][2], dtype=float) for i in idx])
    N = arm.N
    if G.shape[1:] != (N + 1, 4, 4) or radii.shape[1:] != (N + 1,):
        raise ValueError(f"snapshots must hold (N+1, 4, 4) poses and (N+1,) radii for N = {N}, got "
                         f"{G.shape[1:]} and {radii.shape[1:]}")
    tt = np.asarray(t, dtype=float).reshape(-1)
    tip = np.asarray(tip, dtype=float).reshape(-1, 3)
    target = np.asarray(target, dtype=float).reshape(-1, 3)
    if len(tt) == 0 or tip.shape != (len(tt), 3) or target.shape != tip.shape or len(status) != len(tt):
        raise ValueError(f"t, tip, target and status must have K >= 1 rows each, got {len(tt)}, {tip.shape}, "
                         f"{target.shape}, {len(status)}")
    step = np.clip(np.searchsorted(tt, ft - 1e-9), 0, len(tt) - 1)
    # Eq. 8 read backwards: local poses i-1_T_i = (G_T_{i-1})^-1 G_T_i, their heights against the fold's
    local_T = inv_T(G[:, :-1]) @ G[:, 1:]                                   # (F, N, 4, 4)
    h = np.linalg.norm(local_T[..., :3, 3], axis=-1)                       # (F, N)
    h_star = arm.fold_height()
    near = np.abs(h / h_star - 1.0) <= NEAR_FOLD
    # Eq. 3's joints: a_k = r_a A_hat_k in F_{i-1}, b_k = alpha r_a B_hat_k in F_i; r_a = radii[1:] / alpha
    r_a = radii[:, 1:] / arm.alpha                                          # (F, N)
    a = r_a[..., None, None] * arm.A_hat                                    # (F, N, 6, 3)
    b = (arm.alpha * r_a)[..., None, None] * arm.B_hat
    wa = np.einsum("fnij,fnkj->fnki", G[:, :-1, :3, :3], a) + G[:, :-1, None, :3, 3]
    wb = np.einsum("fnij,fnkj->fnki", G[:, 1:, :3, :3], b) + G[:, 1:, None, :3, 3]
    legs = np.stack([wa, wb], axis=3)                                       # (F, N, 6, 2, 3)
    held_t = lost_t = None
    held_m = lost_m = None
    if marks is not None:
        held_t = lost_t = marks[0]
        held_m, lost_m = marks[1], marks[2]
    held = _at_steps(held_t, held_m, ft, N)
    lost = _at_steps(lost_t, lost_m, ft, N)
    st = [str(status[k]) for k in step]
    held |= np.array([s == "holding" for s in st])[:, None]
    err = np.linalg.norm(tip[step] - target[step], axis=1)
    return ArmFrames(ft, G, radii, legs, near, held & ~lost, lost, err, st, step, tt, tip, target)


class _Background(Artist):
    """The part of the figure that does not change, copied back into the canvas (Agg) before each frame."""

    def __init__(self, region) -> None:
        super().__init__()
        self.region = region
        self.set_zorder(-10)

    def draw(self, renderer) -> None:
        renderer.restore_region(self.region)


class _PaletteGifWriter(PillowWriter):
    """matplotlib's PillowWriter with one palette for every frame: the first frame's (median cut, which the
    legend's colour swatches make hold every mark colour), applied without dithering. Quantizing each frame
    on its own costs ~15 ms a frame; mapping onto a palette ~5 ms, and the colours do not flicker."""

    def setup(self, fig, outfile, dpi=None):
        super().setup(fig, outfile, dpi=dpi)
        self._palette = None

    def grab_frame(self, **savefig_kwargs):
        super().grab_frame(**savefig_kwargs)
        im = self._frames[-1].convert("RGB")
        if self._palette is None:
            self._palette = im.quantize(256)
        self._frames[-1] = im.quantize(palette=self._palette, dither=Image.Dither.NONE)


def _segment_colours(fr: ArmFrames, k: int) -> np.ndarray:
    """(N,) colour per segment at frame k: lost > held > near the fold > normal."""
    c = np.full(fr.near_fold.shape[1], _LEG_COLOUR, dtype=object)
    c[fr.near_fold[k]] = _FOLD_COLOUR
    c[fr.held[k]] = _HELD_COLOUR
    c[fr.lost[k]] = _LOST_COLOUR
    return c


def _names(mask: np.ndarray) -> str:
    idx = np.flatnonzero(mask) + 1
    if len(idx) == 0:
        return "none"
    text = ", ".join(str(i) for i in idx[:8])
    return text + (f" (+{len(idx) - 8})" if len(idx) > 8 else "")


def write_animation(path, frames: ArmFrames, curve, title: str = "", fps: int = FPS, mp4: Optional[bool] = None
                    ) -> dict:
    """Draw the frames and write them as an animated GIF (and an MP4 beside it when ffmpeg is present).

    :param path: the GIF file to write (parent folders are created); the MP4 gets the same name, ``.mp4``.
    :param frames: :class:`ArmFrames` (see :func:`arm_frames`).
    :param curve: the reference curve, (M, 3), m.
    :param title: the title of every frame.
    :param fps: frames per second.
    :param mp4: also write the MP4 (None: when ffmpeg is on the PATH; True without ffmpeg raises).
    :return: ``{"gif": path}`` and ``"mp4": path`` when written.
    :raises ValueError: bad shapes, or ``mp4=True`` without ffmpeg.
    """
    c = np.asarray(curve, dtype=float)
    if c.ndim != 2 or c.shape[1] != 3 or c.shape[0] < 2:
        raise ValueError(f"curve must have shape (M, 3) with M >= 2, got {c.shape}")
    if frames.count < 1:
        raise ValueError("no frame to draw")
    have_ffmpeg = shutil.which("ffmpeg") is not None
    if mp4 is None:
        mp4 = have_ffmpeg
    elif mp4 and not have_ffmpeg:
        raise ValueError("an MP4 needs ffmpeg on the PATH (only the GIF can be written here)")
    gif = Path(os.fspath(path))
    gif.parent.mkdir(parents=True, exist_ok=True)
    outputs = {"gif": gif}
    if mp4:
        outputs["mp4"] = gif.with_suffix(".mp4")

    fig = Figure(figsize=_FIGSIZE, dpi=_DPI)
    FigureCanvasAgg(fig)
    ax = fig.add_axes((0.0, 0.0, 0.66, 0.93), projection="3d")
    ax.computed_zorder = False
    origins = frames.G_T[:, :, :3, 3]
    equal_axes_3d(ax, np.concatenate([c, origins.reshape(-1, 3), frames.trace_tip], axis=0))
    for axis in (ax.xaxis, ax.yaxis, ax.zaxis):
        axis.set_major_locator(MaxNLocator(4))
        axis.set_tick_params(labelsize=7, pad=0)
    ax.set_xlabel("x [m]", fontsize=8, labelpad=-6)
    ax.set_ylabel("y [m]", fontsize=8, labelpad=-6)
    ax.set_zlabel("z [m]", fontsize=8, labelpad=-6)
    (reference,) = ax.plot(c[:, 0], c[:, 1], c[:, 2], ls="--", color=_REF_COLOUR, lw=1.3, zorder=1)
    plates = Line3DCollection(plate_circles(frames.G_T[0], frames.radii[0]), colors=_PLATE_COLOUR,
                              linewidths=0.8, zorder=2)
    legs = Line3DCollection(frames.legs[0].reshape(-1, 2, 3), linewidths=0.9, zorder=3)
    ax.add_collection3d(plates, autolim=False)
    ax.add_collection3d(legs, autolim=False)
    (backbone,) = ax.plot([], [], [], color="k", lw=0.8, zorder=4)
    (trace,) = ax.plot([], [], [], color=_TRACE_COLOUR, lw=1.4, zorder=5)
    (target,) = ax.plot([], [], [], ls="none", marker="x", color=_REF_COLOUR, ms=6, mew=1.5, zorder=6)
    (tip,) = ax.plot([], [], [], ls="none", marker="o", color=_TRACE_COLOUR, ms=5, zorder=7)
    static = [reference]
    if title:
        static.append(fig.text(0.02, 0.965, title, fontsize=9, va="center"))
    static.append(fig.text(0.68, 0.86, "time\ntip error\nstatus\nframe\nnear the fold\nheld\nlost", fontsize=8,
                           va="top", linespacing=1.35))
    info = fig.text(0.80, 0.86, "", fontsize=8, va="top", linespacing=1.35)
    static.append(fig.legend(
        handles=[Line2D([], [], color=_REF_COLOUR, ls="--", label="reference"),
                 Line2D([], [], color=_TRACE_COLOUR, label="tip trace"),
                 Line2D([], [], color=_LEG_COLOUR, label="legs"),
                 Line2D([], [], color=_FOLD_COLOUR, label="near the fold"),
                 Line2D([], [], color=_HELD_COLOUR, label="held segment"),
                 Line2D([], [], color=_LOST_COLOUR, label="lost segment")],
        loc="upper left", bbox_to_anchor=(0.665, 0.56), fontsize=7.5, frameon=False))
    err_ax = fig.add_axes((0.76, 0.09, 0.22, 0.18))
    e_all = np.linalg.norm(frames.trace_tip - frames.trace_target, axis=1)
    static += err_ax.plot(frames.trace_t, 1e3 * np.maximum(e_all, 1e-6), color="k", lw=0.8)
    err_ax.set_yscale("log")
    err_ax.set_xlim(frames.trace_t[0], max(frames.trace_t[-1], frames.trace_t[0] + 1e-6))
    err_ax.set_xlabel("t [s]", fontsize=7, labelpad=1)
    err_ax.set_ylabel("|e| [mm]", fontsize=7, labelpad=1)
    err_ax.tick_params(labelsize=6, pad=1)
    cursor = err_ax.axvline(frames.t[0], color=_REF_COLOUR, lw=1.0)
    dynamic = [plates, legs, backbone, trace, target, tip, info, cursor]

    # What does not change (axes, ticks, labels, legend, reference curve, error curve) is drawn once into a
    # background image; each frame then draws only the arm, the trace and the text over it.
    for a in dynamic:
        a.set_visible(False)
    fig.canvas.draw()
    fig.add_artist(_Background(fig.canvas.copy_from_bbox(fig.bbox)))
    for a in dynamic:
        a.set_visible(True)
    for a in static:
        a.set_visible(False)
    for a in (ax, err_ax):
        a.set_axis_off()
        a.patch.set_visible(False)
    fig.patch.set_visible(False)
    step = max(1, len(frames.trace_t) // _TRACE_POINTS)

    def draw(k: int) -> None:
        plates.set_segments(plate_circles(frames.G_T[k], frames.radii[k]))   # (N+1, P, 3) rings
        legs.set_segments(frames.legs[k].reshape(-1, 2, 3))
        legs.set_color(np.repeat(_segment_colours(frames, k), 6).tolist())
        o = origins[k]
        backbone.set_data_3d(o[:, 0], o[:, 1], o[:, 2])
        s = frames.step[k]
        p = frames.trace_tip[: s + 1][::-1][::step][::-1]       # every step-th point, ending at the current one
        trace.set_data_3d(p[:, 0], p[:, 1], p[:, 2])
        tgt = frames.trace_target[s]
        target.set_data_3d([tgt[0]], [tgt[1]], [tgt[2]])
        tip.set_data_3d([o[-1, 0]], [o[-1, 1]], [o[-1, 2]])
        info.set_text(f"{frames.t[k]:.3f} s\n{1e3 * frames.tip_error[k]:.2f} mm\n{frames.status[k]}\n"
                      f"{k + 1}/{frames.count}\n{_names(frames.near_fold[k])}\n{_names(frames.held[k])}\n"
                      f"{_names(frames.lost[k])}")
        cursor.set_xdata([frames.t[k], frames.t[k]])

    with ExitStack() as stack:
        writers = [_PaletteGifWriter(fps=fps)]
        stack.enter_context(writers[0].saving(fig, gif, _DPI))
        if mp4:
            writers.append(FFMpegWriter(fps=fps, codec="libx264", extra_args=["-pix_fmt", "yuv420p"]))
            stack.enter_context(writers[1].saving(fig, outputs["mp4"], _DPI))
        for k in range(frames.count):
            draw(k)
            for w in writers:
                w.grab_frame()
    return outputs
