"""The paper's figures (Figs. 3-6) drawn with matplotlib's Agg backend into PNG files.

- :func:`plot_snapshots`: the arm in 3-D at several instants with the reference curve (Figs. 3a-6a).
- :func:`plot_tip_xyz`: x, y, z of the desired and tracked tip over time with the waypoints (Figs. 3b-6c).

Both draw on a matplotlib Figure with its own Agg canvas (no pyplot, no display, no change to the
global backend) and return the path of the written PNG. Figure sizes in pixels are
SNAPSHOT_SIZE_PX and XYZ_SIZE_PX.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.colors import to_rgb
from matplotlib.figure import Figure
from mpl_toolkits.mplot3d.art3d import Line3DCollection

__all__ = ["DPI", "SNAPSHOT_SIZE_PX", "XYZ_SIZE_PX", "equal_axes_3d", "plate_circles", "plot_snapshots", "plot_tip_xyz"]

DPI = 100
_SNAP_FIGSIZE = (8.0, 8.0)
_XYZ_FIGSIZE = (9.0, 8.0)
SNAPSHOT_SIZE_PX = (int(_SNAP_FIGSIZE[0] * DPI), int(_SNAP_FIGSIZE[1] * DPI))  # (width, height)
XYZ_SIZE_PX = (int(_XYZ_FIGSIZE[0] * DPI), int(_XYZ_FIGSIZE[1] * DPI))

_FIRST_COLOUR = "#1f4e9c"  # the arm at the first snapshot
_LAST_COLOUR = "#0b7a3e"  # the arm at the last snapshot
_REF_COLOUR = "#d62728"  # the reference curve: red, dashed, as in the paper
_TIP_COLOUR = "#1f77b4"  # the tracked tip in the x, y, z panels
_WAYPOINT_CMAP = "viridis"
_CIRCLE_POINTS = 40


def _pale(colour, amount: float = 0.7):
    """The colour mixed with white: amount 0 keeps it, 1 gives white."""
    rgb = np.asarray(to_rgb(colour))
    return tuple(rgb + (1.0 - rgb) * amount)


def _snapshot_colour(k: int, count: int):
    if count == 1 or k == 0:
        return _FIRST_COLOUR
    if k == count - 1:
        return _LAST_COLOUR
    frac = k / (count - 1)
    mixed = (1.0 - frac) * np.asarray(to_rgb(_FIRST_COLOUR)) + frac * np.asarray(to_rgb(_LAST_COLOUR))
    return _pale(mixed, 0.65)


def _save(fig, path) -> Path:
    out = Path(os.fspath(path))
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=DPI, format="png")
    return out


def _figure(figsize) -> Figure:
    fig = Figure(figsize=figsize, dpi=DPI)
    FigureCanvasAgg(fig)
    return fig


def equal_axes_3d(ax, pts: np.ndarray) -> None:
    """Cubic limits around all drawn points so that one metre is as long on every axis."""
    lo = pts.min(axis=0)
    hi = pts.max(axis=0)
    centre = 0.5 * (lo + hi)
    half = 0.5 * float(np.max(hi - lo)) * 1.05 + 1e-3
    ax.set_xlim(centre[0] - half, centre[0] + half)
    ax.set_ylim(centre[1] - half, centre[1] + half)
    ax.set_zlim(centre[2] - half, centre[2] + half)
    ax.set_box_aspect((1.0, 1.0, 1.0))


def plate_circles(G_T: np.ndarray, radii: np.ndarray) -> np.ndarray:
    """Circles of the plates, (N+1, _CIRCLE_POINTS, 3): radius r_i in the x-y plane of frame i."""
    th = np.linspace(0.0, 2.0 * np.pi, _CIRCLE_POINTS)
    ring = np.stack([np.cos(th), np.sin(th)], axis=1)  # (P, 2)
    xy = G_T[:, :3, :2]  # (N+1, 3, 2): frame x and y axes in world
    return G_T[:, None, :3, 3] + radii[:, None, None] * np.einsum("pj,nij->npi", ring, xy)


def plot_snapshots(path, G_T_snaps, curve, waypoints=None, radii=None, title: str = "") -> Path:
    """Draw the arm at several instants with the reference curve (the paper's Figs. 3a-6a).

    :param path: The PNG file to write (parent folders are created)
    :param G_T_snaps: The global frame poses at S instants, (S, N+1, 4, 4): frame 0 is the base,
        frame i the end plate of segment i, in the world frame, m
    :param curve: The reference curve, (M, 3), m, drawn as a dashed red line labelled start/end
    :param waypoints: The target points, (m, 3), m, drawn as coloured dots in order, or None
    :param radii: The plate radii, (S, N+1), m, each drawn as a circle in its frame's x-y plane, or None
    :param title: The figure title
    :return: The path of the written PNG (SNAPSHOT_SIZE_PX pixels)

    The backbone joins the frame origins. The first snapshot is drawn in full blue, the last in
    full green, the ones between in paler shades.
    """
    T = np.asarray(G_T_snaps, dtype=float)
    if T.ndim != 4 or T.shape[2:] != (4, 4) or T.shape[0] < 1 or T.shape[1] < 1:
        raise ValueError(f"G_T_snaps must have shape (S, N+1, 4, 4), got {T.shape}")
    c = np.asarray(curve, dtype=float)
    if c.ndim != 2 or c.shape[1] != 3 or c.shape[0] < 2:
        raise ValueError(f"curve must have shape (M, 3) with M >= 2, got {c.shape}")
    r = None
    if radii is not None:
        r = np.asarray(radii, dtype=float)
        if r.shape != T.shape[:2]:
            raise ValueError(f"radii must have shape (S, N+1) = {T.shape[:2]}, got {r.shape}")
    w = None
    if waypoints is not None:
        w = np.asarray(waypoints, dtype=float)
        if w.ndim != 2 or w.shape[1] != 3:
            raise ValueError(f"waypoints must have shape (m, 3), got {w.shape}")

    fig = _figure(_SNAP_FIGSIZE)
    ax = fig.add_subplot(projection="3d")
    S = T.shape[0]
    drawn = [c]
    # Intermediate snapshots first so that the first and last stay on top.
    order = list(range(1, S - 1)) + ([0, S - 1] if S > 1 else [0])
    for k in order:
        colour = _snapshot_colour(k, S)
        full = k in (0, S - 1)
        origins = T[k, :, :3, 3]
        drawn.append(origins)
        label = None
        if full:
            label = "arm, first snapshot" if k == 0 else "arm, last snapshot"
        ax.plot(origins[:, 0], origins[:, 1], origins[:, 2], color=colour,
                lw=2.2 if full else 1.2, marker="o", ms=2.5 if full else 1.5, label=label,
                zorder=3 if full else 2)
        if r is not None:
            rings = plate_circles(T[k], r[k])
            drawn.append(rings.reshape(-1, 3))
            ax.add_collection3d(Line3DCollection(rings, colors=[colour], linewidths=1.0 if full else 0.6,
                                                 alpha=0.9 if full else 0.6))
    ax.plot(c[:, 0], c[:, 1], c[:, 2], ls="--", color=_REF_COLOUR, lw=1.8, label="reference", zorder=4)
    extent = float(np.max(np.ptp(c, axis=0))) or 1.0
    if np.linalg.norm(c[-1] - c[0]) < 0.03 * extent:
        labels = ((c[0], "start = end"),)  # a closed curve: one label, not two on top of each other
    else:
        labels = ((c[0], "start"), (c[-1], "end"))
    for p, text in labels:
        ax.scatter(*p, color=_REF_COLOUR, s=36, depthshade=False, zorder=5)
        ax.text(p[0], p[1], p[2], "   " + text, color=_REF_COLOUR, fontsize=11, fontweight="bold", zorder=6)
    if w is not None and w.shape[0]:
        drawn.append(w)
        ax.scatter(w[:, 0], w[:, 1], w[:, 2], c=np.arange(w.shape[0]), cmap=_WAYPOINT_CMAP, s=22,
                   depthshade=False, edgecolors="k", linewidths=0.4, label="waypoints", zorder=5)
    equal_axes_3d(ax, np.concatenate(drawn, axis=0))
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_zlabel("z [m]")
    ax.legend(loc="upper left", fontsize=9)
    if title:
        ax.set_title(title)
    fig.subplots_adjust(left=0.02, right=0.95, bottom=0.04, top=0.94)
    return _save(fig, path)


def plot_tip_xyz(path, t, tip, desired=None, waypoint_t=None, waypoints=None, title: str = "") -> Path:
    """Draw x, y and z of the desired and tracked tip over time (the paper's Figs. 3b-6c).

    :param path: The PNG file to write (parent folders are created)
    :param t: The sample times, (K,), s
    :param tip: The tracked tip positions, (K, 3), m, drawn solid
    :param desired: The desired positions p_d(t), (K, 3), m, drawn dashed, or None
    :param waypoint_t: The time at which each waypoint was reached, (m',), s, or None
    :param waypoints: The waypoints reached, (m', 3), m, drawn as dots coloured by their order, or None
    :param title: The figure title
    :return: The path of the written PNG (XYZ_SIZE_PX pixels)

    One panel per coordinate, sharing the time axis.
    """
    tt = np.asarray(t, dtype=float).reshape(-1)
    p = np.asarray(tip, dtype=float)
    if p.shape != (tt.shape[0], 3):
        raise ValueError(f"tip must have shape (K, 3) = ({tt.shape[0]}, 3) to match t, got {p.shape}")
    d = None
    if desired is not None:
        d = np.asarray(desired, dtype=float)
        if d.shape != p.shape:
            raise ValueError(f"desired must have the shape of tip {p.shape}, got {d.shape}")
    wt = wp = None
    if (waypoint_t is None) != (waypoints is None):
        raise ValueError("give waypoint_t and waypoints together, or neither")
    if waypoints is not None:
        wt = np.asarray(waypoint_t, dtype=float).reshape(-1)
        wp = np.asarray(waypoints, dtype=float)
        if wp.shape != (wt.shape[0], 3):
            raise ValueError(f"waypoints must have shape (m', 3) = ({wt.shape[0]}, 3) to match waypoint_t, "
                             f"got {wp.shape}")

    fig = _figure(_XYZ_FIGSIZE)
    axes = fig.subplots(3, 1, sharex=True)
    sc = None
    handles = []
    for j, (ax, name) in enumerate(zip(axes, "xyz")):
        if d is not None:
            (hd,) = ax.plot(tt, d[:, j], ls="--", color="k", lw=1.4, label="desired", zorder=3)
        (ht,) = ax.plot(tt, p[:, j], color=_TIP_COLOUR, lw=1.8, label="tracked tip", zorder=2)
        if wp is not None and wp.shape[0]:
            sc = ax.scatter(wt, wp[:, j], c=np.arange(wp.shape[0]), cmap=_WAYPOINT_CMAP, s=30, zorder=4,
                            edgecolors="k", linewidths=0.4, label="waypoint, when reached")
        if j == 0:
            handles = ([hd] if d is not None else []) + [ht] + ([sc] if sc is not None else [])
        ax.set_ylabel(f"{name} [m]")
        ax.grid(True, alpha=0.3)
    axes[-1].set_xlabel("time [s]")
    axes[-1].set_xlim(tt.min() if tt.size else 0.0, tt.max() if tt.size else 1.0)
    fig.subplots_adjust(left=0.09, right=0.86 if sc is not None else 0.97, bottom=0.07,
                        top=0.88 if title else 0.92, hspace=0.12)
    if sc is not None:
        cax = fig.add_axes((0.88, 0.25, 0.02, 0.5))
        cbar = fig.colorbar(sc, cax=cax)
        cbar.set_label("waypoint order")
    fig.legend(handles=handles, loc="upper center", ncol=len(handles), fontsize=10,
               bbox_to_anchor=(0.5, 0.95 if title else 0.99), frameon=False)
    if title:
        fig.suptitle(title, y=0.985)
    return _save(fig, path)


def plot_tip_error_faults(path, t, error, faults, title: str = "") -> Path:
    """Draw the tip error over time with each injected fault shaded, from its application to its end (or to
    the resumption of tracking), and labelled.

    :param path: The PNG file to write (parent folders are created)
    :param t: The sample times, (K,), s
    :param error: The tip error |tip - reference| per sample, (K,), m (drawn in mm, log scale)
    :param faults: The rows of summary.json's ``faults`` (``fault``, ``applied_s``, ``ended_s``,
        ``resumed_s``)
    :param title: The figure title
    :return: The path of the written PNG
    """
    tt = np.asarray(t, dtype=float).reshape(-1)
    e = np.asarray(error, dtype=float).reshape(-1)
    if e.shape != tt.shape:
        raise ValueError(f"error must have the shape of t {tt.shape}, got {e.shape}")
    fig = _figure((9.0, 3.6))
    ax = fig.subplots()
    ax.semilogy(tt, np.maximum(1e3 * e, 1e-6), color=_TIP_COLOUR, lw=1.4, label="tip error")
    end_t = float(tt.max()) if tt.size else 1.0
    for k, f in enumerate(faults):
        a = float(f["applied_s"])
        stops = [x for x in (f.get("resumed_s"), f.get("ended_s")) if x is not None]
        b = max(stops) if stops else end_t
        ax.axvspan(a, max(b, a + 1e-3), color=f"C{(k + 1) % 10}", alpha=0.25, lw=0)
        ax.text(a, 0.97, f["fault"], transform=ax.get_xaxis_transform(), rotation=90, va="top", ha="right",
                fontsize=8)
    ax.set_xlabel("time [s]")
    ax.set_ylabel("tip error [mm]")
    ax.grid(True, which="both", alpha=0.3)
    ax.set_xlim(tt.min() if tt.size else 0.0, end_t)
    if title:
        ax.set_title(title, fontsize=10)
    fig.tight_layout()
    return _save(fig, path)
