"""Reference trajectories for the tip of the arm (paper Section IV, Eqs. 26-30, and user CSV files).

A :class:`Trajectory` is a curve p(s) in the world frame (metres) over the parameter s in [0, 1].
The paper writes its five curves in terms of "time" t in [0, 1]; here that variable is the curve
parameter s, and :meth:`Trajectory.at_time` re-times any curve to a tracking duration.

User trajectories come from a CSV file with the columns ``t,x,y,z`` (seconds and metres) or from
arrays (:meth:`Trajectory.from_points`, e.g. a nav_msgs/Path). They are interpolated over
s = (t - t0) / (t_end - t0) by a cubic spline with **not-a-knot** end conditions (scipy's
``CubicSpline`` default): for a smooth curve sampled at spacing h its error is O(h^4) up to and
including the end points, whereas a natural spline forces zero curvature at the ends and is only
O(h^2) there. Three points give the interpolating parabola, two points a straight line. The spline
is C2, so the tracker gets a continuous velocity dp/ds.

Outside [0, 1], s is clipped: the curve holds its end points (and its end tangents in
:meth:`Trajectory.velocity`); :meth:`Trajectory.at_time` reports zero velocity before the start
and after the end.

Every defect of an input raises :class:`TrajectoryError`, whose message is a single line naming the
file (and line) and saying what would be valid.
"""

from __future__ import annotations

import math
import os
from collections.abc import Callable
from pathlib import Path

import numpy as np
from scipy.interpolate import CubicSpline

__all__ = ["BUILTIN_NAMES", "Trajectory", "TrajectoryError", "get_trajectory", "load_csv"]

BUILTIN_NAMES = ("line", "ellipse", "sinusoid", "reach", "fetch")

_REQUIRED = ("t", "x", "y", "z")
_TWO_PI = 2.0 * math.pi
_VALID_CSV = "a header line naming the columns t,x,y,z (any order, extra columns ignored) and at least 2 data rows"


class TrajectoryError(ValueError):
    """A trajectory that cannot be built; str() is one line saying where and what would be valid."""

    def __init__(self, message: str):
        super().__init__(" ".join(str(message).split()))


# --------------------------------------------------------------------------------------------
# The paper's five curves, Eqs. 26-30, and their analytic derivatives with respect to s
# --------------------------------------------------------------------------------------------

def _line(s):
    return np.stack([3.0 * s - 0.5, 3.0 * s + 0.5, s + 6.0], axis=-1)


def _line_d(s):
    one = np.ones_like(s)
    return np.stack([3.0 * one, 3.0 * one, one], axis=-1)


def _ellipse(s):
    a = _TWO_PI * s
    return np.stack([np.cos(a), np.sin(a), 4.0 + np.sin(a)], axis=-1)


def _ellipse_d(s):
    a = _TWO_PI * s
    return _TWO_PI * np.stack([-np.sin(a), np.cos(a), np.cos(a)], axis=-1)


def _sinusoid(s):
    a = _TWO_PI * s
    return np.stack([np.sin(a), -1.0 + 4.0 * s, 5.0 + np.exp(s) * np.sin(a)], axis=-1)


def _sinusoid_d(s):
    a = _TWO_PI * s
    return np.stack(
        [_TWO_PI * np.cos(a), np.full_like(s, 4.0), np.exp(s) * (np.sin(a) + _TWO_PI * np.cos(a))],
        axis=-1,
    )


def _reach(s):
    return np.stack([3.0 * np.exp(s) - 5.0, 0.5 * np.cos(_TWO_PI * s), 1.0 + 6.0 * s], axis=-1)


def _reach_d(s):
    return np.stack([3.0 * np.exp(s), -math.pi * np.sin(_TWO_PI * s), np.full_like(s, 6.0)], axis=-1)


def _fetch(s):
    u = 1.0 - s
    return np.stack([3.0 * np.exp(u) - 2.0, 2.0 * np.cos(_TWO_PI * u), 2.0 + 6.0 * u], axis=-1)


def _fetch_d(s):
    u = 1.0 - s
    return np.stack([-3.0 * np.exp(u), 2.0 * _TWO_PI * np.sin(_TWO_PI * u), np.full_like(s, -6.0)], axis=-1)


_BUILTINS = {
    "line": (_line, _line_d),
    "ellipse": (_ellipse, _ellipse_d),
    "sinusoid": (_sinusoid, _sinusoid_d),
    "reach": (_reach, _reach_d),
    "fetch": (_fetch, _fetch_d),
}


# --------------------------------------------------------------------------------------------
# Trajectory
# --------------------------------------------------------------------------------------------

class Trajectory:
    """A reference curve p(s), s in [0, 1], in the world frame.

    :param name: A short name ("ellipse", or the stem of a CSV file)
    :param position_fn: Maps an array of s (clipped to [0, 1]) of shape S to positions of shape S + (3,), m
    :param velocity_fn: Maps an array of s of shape S to dp/ds of shape S + (3,), m per unit s
    :param native_duration: The time span t_end - t0 of sampled data, s; None for the analytic curves

    Build one with :func:`get_trajectory`, :func:`load_csv` or :meth:`Trajectory.from_points`.
    """

    def __init__(
        self,
        name: str,
        position_fn: Callable[[np.ndarray], np.ndarray],
        velocity_fn: Callable[[np.ndarray], np.ndarray],
        native_duration: float | None = None,
    ):
        self.name = str(name)
        self._position_fn = position_fn
        self._velocity_fn = velocity_fn
        self.native_duration = native_duration

    def __repr__(self) -> str:
        extra = "" if self.native_duration is None else f", native_duration={self.native_duration:g} s"
        return f"Trajectory({self.name!r}{extra})"

    # -- evaluation ---------------------------------------------------------------------------

    def _s(self, s) -> np.ndarray:
        s = np.asarray(s, dtype=float)
        if not np.all(np.isfinite(s)):
            raise TrajectoryError(f"trajectory '{self.name}': the curve parameter s must be finite numbers in [0, 1]")
        return np.clip(s, 0.0, 1.0)

    def position(self, s) -> np.ndarray:
        """Position on the curve at parameter s.

        :param s: The curve parameter, a float or an array of shape (M,), in [0, 1] (values outside are clipped)
        :return: The position, (3,) for a float or (M, 3) for an array, m, world frame
        """
        return np.asarray(self._position_fn(self._s(s)), dtype=float)

    def velocity(self, s) -> np.ndarray:
        """Derivative of the position with respect to the curve parameter, dp/ds.

        :param s: The curve parameter, a float or an array of shape (M,), in [0, 1] (values outside are clipped)
        :return: dp/ds, (3,) or (M, 3), m per unit s; analytic for the builtins, the spline derivative for data
        """
        return np.asarray(self._velocity_fn(self._s(s)), dtype=float)

    def waypoints(self, m: int) -> np.ndarray:
        """The paper's set P of target points (Eq. 20): the curve at m equally spaced values of s.

        :param m: The number of points, including the start and the end, an integer >= 2
        :return: The waypoints p(linspace(0, 1, m)), (m, 3), m
        """
        m = _count(m, "waypoints(m)", self.name)
        return self.position(np.linspace(0.0, 1.0, m))

    def dense(self, n: int = 4001) -> np.ndarray:
        """A dense sampling of the curve, the reference polyline of the curve-distance metric.

        :param n: The number of samples, an integer >= 2
        :return: p(linspace(0, 1, n)), (n, 3), m
        """
        n = _count(n, "dense(n)", self.name)
        return self.position(np.linspace(0.0, 1.0, n))

    def at_time(self, t, duration: float):
        """Desired position and velocity for tracking the curve over the time interval [0, duration].

        The curve is traversed at constant parameter rate: s = clip(t / duration, 0, 1).

        :param t: The time, s, a float (or an array of shape (K,))
        :param duration: The tracking duration T > 0, s
        :return: (p_d, pdot_d): the position, m, and the velocity dp/ds / T, m/s, each (3,) (or (K, 3));
            the velocity is zero before t = 0 and after t = T
        """
        try:
            duration = float(duration)
        except (TypeError, ValueError):
            duration = float("nan")
        if not (math.isfinite(duration) and duration > 0.0):
            raise TrajectoryError(f"trajectory '{self.name}': duration must be a finite number of seconds > 0")
        t = np.asarray(t, dtype=float)
        if not np.all(np.isfinite(t)):
            raise TrajectoryError(f"trajectory '{self.name}': time t must be finite seconds")
        s = t / duration
        p = self.position(s)
        inside = (s >= 0.0) & (s <= 1.0)
        v = self.velocity(s) / duration * inside[..., None]
        return p, v

    # -- construction from samples --------------------------------------------------------------

    @classmethod
    def from_points(cls, name: str, t, xyz) -> Trajectory:
        """A trajectory through sampled points, interpolated by a not-a-knot cubic spline over s.

        :param name: The name of the trajectory (used in error messages)
        :param t: Sample times, (M,), s, finite and strictly ascending, M >= 2
        :param xyz: Sample positions, (M, 3), m, world frame, finite
        :return: A Trajectory with s = (t - t[0]) / (t[-1] - t[0]); linear for M = 2
        """
        name = str(name)
        try:
            t_arr = np.asarray(t, dtype=float)
            xyz_arr = np.asarray(xyz, dtype=float)
        except (TypeError, ValueError) as exc:
            raise TrajectoryError(f"trajectory '{name}': t and xyz must be numeric arrays ({exc})") from None
        if t_arr.ndim != 1:
            raise TrajectoryError(f"trajectory '{name}': t must be a 1-D array of M times, got shape {t_arr.shape}")
        if xyz_arr.ndim != 2 or xyz_arr.shape[1] != 3 or xyz_arr.shape[0] != t_arr.shape[0]:
            raise TrajectoryError(
                f"trajectory '{name}': xyz must have shape (M, 3) = ({t_arr.shape[0]}, 3) to match t, "
                f"got {xyz_arr.shape}"
            )
        finite = np.isfinite(np.column_stack([t_arr, xyz_arr]))
        if not finite.all():
            i, j = (int(k) for k in np.argwhere(~finite)[0])
            value = float(t_arr[i] if j == 0 else xyz_arr[i, j - 1])
            raise TrajectoryError(
                f"trajectory '{name}': point {i}, {_REQUIRED[j]} = {value!r} is not a finite number; "
                "every t, x, y, z must be finite"
            )
        return _from_samples(
            name, t_arr, xyz_arr, f"trajectory '{name}'",
            lambda i: f"trajectory '{name}', point {i}", lambda i: f"point {i}"
        )


def _count(value, what: str, name: str) -> int:
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, np.integer)) or value < 2:
        raise TrajectoryError(f"trajectory '{name}': {what} needs an integer >= 2, got {value!r}")
    return int(value)


def _from_samples(
    name: str,
    t: np.ndarray,
    xyz: np.ndarray,
    source: str,
    at: Callable[[int], str],
    where: Callable[[int], str],
) -> Trajectory:
    """Check the count and order of finite samples and build the spline trajectory.

    :param source: Names the input in messages ("file.csv" or "trajectory 'name'")
    :param at: Maps a sample index to a message prefix ("file.csv:7" or "trajectory 'name', point 6")
    :param where: Maps a sample index to its place in the input ("line 7" or "point 6")
    """
    if t.shape[0] < 2:
        raise TrajectoryError(
            f"{source}: only {t.shape[0]} point(s); a trajectory needs at least 2 points with strictly ascending t"
        )
    steps = np.diff(t)
    bad = np.flatnonzero(~(steps > 0.0))
    if bad.size:
        i = int(bad[0]) + 1
        raise TrajectoryError(
            f"{at(i)}: t = {float(t[i])!r} is not greater than t = {float(t[i - 1])!r} of {where(i - 1)}; "
            "t must be strictly ascending"
        )
    t0, t1 = float(t[0]), float(t[-1])
    span = t1 - t0
    s = (t - t0) / span
    s[0], s[-1] = 0.0, 1.0
    if t.shape[0] == 2:
        p0 = xyz[0].copy()
        dp = xyz[1] - xyz[0]

        def position(q):
            return p0 + q[..., None] * dp

        def velocity(q):
            return np.broadcast_to(dp, q.shape + (3,)).copy()
    else:
        spline = CubicSpline(s, xyz, axis=0, bc_type="not-a-knot")
        dspline = spline.derivative()

        def position(q):
            return spline(q)

        def velocity(q):
            return dspline(q)

    return Trajectory(name, position, velocity, native_duration=span)


# --------------------------------------------------------------------------------------------
# CSV files
# --------------------------------------------------------------------------------------------

def load_csv(path) -> Trajectory:
    """Load a user trajectory from a CSV file.

    Format: the first non-blank line is a header naming the columns ``t,x,y,z`` (case-insensitive,
    any order, surrounding whitespace and a leading ``#`` tolerated; other columns are ignored);
    every following non-blank line is a data row with one value per header column. t is in
    seconds and strictly ascending, x, y, z are metres in the world frame; at least 2 rows.

    :param path: The path of the CSV file (str or os.PathLike)
    :return: A Trajectory named after the file stem (see :meth:`Trajectory.from_points` for the interpolation)
    :raises TrajectoryError: on any defect, with the file, the line and what would be valid
    """
    p = Path(os.fspath(path))
    label = str(p)
    if not p.exists():
        raise TrajectoryError(
            f"trajectory file '{label}' not found; give an existing .csv file with {_VALID_CSV}, "
            f"or a builtin name ({', '.join(BUILTIN_NAMES)})"
        )
    if not p.is_file():
        raise TrajectoryError(f"trajectory file '{label}' is not a regular file; give a .csv file with {_VALID_CSV}")
    try:
        text = p.read_text(encoding="utf-8-sig")
    except UnicodeDecodeError as exc:
        raise TrajectoryError(
            f"{label}: not a UTF-8 text file (byte {exc.start}); give a plain-text CSV file with {_VALID_CSV}"
        ) from None
    except OSError as exc:
        raise TrajectoryError(f"trajectory file '{label}' cannot be read ({exc.strerror}); "
                              "check its permissions") from None

    lines = [(n, line.strip()) for n, line in enumerate(text.splitlines(), start=1)]
    lines = [(n, line) for n, line in lines if line]
    if not lines:
        raise TrajectoryError(f"{label}: the file is empty; it needs {_VALID_CSV}")

    header_no, header_line = lines[0]
    names = [c.strip().lower() for c in header_line.lstrip("#").split(",")]
    missing = [c for c in _REQUIRED if c not in names]
    if missing:
        if _looks_numeric(names):
            raise TrajectoryError(
                f"{label}:{header_no}: no header, the first line '{header_line}' is data; "
                "insert a first line naming the columns, e.g. 't,x,y,z'"
            )
        raise TrajectoryError(
            f"{label}:{header_no}: header '{header_line}' lacks column(s) {', '.join(missing)}; "
            "the header must name the columns t,x,y,z (any order, extra columns ignored)"
        )
    for c in _REQUIRED:
        if names.count(c) > 1:
            raise TrajectoryError(
                f"{label}:{header_no}: header '{header_line}' names column '{c}' {names.count(c)} times; "
                "name each of t,x,y,z exactly once"
            )
    idx = [names.index(c) for c in _REQUIRED]
    ncol = len(names)

    rows = lines[1:]
    if len(rows) < 2:
        raise TrajectoryError(
            f"{label}: only {len(rows)} data row(s) after the header on line {header_no}; "
            "a trajectory needs at least 2 rows of t,x,y,z with strictly ascending t"
        )
    data = np.empty((len(rows), 4))
    line_of = []
    for r, (n, line) in enumerate(rows):
        fields = line.split(",")
        if len(fields) != ncol:
            raise TrajectoryError(
                f"{label}:{n}: {len(fields)} comma-separated value(s) but the header on line {header_no} "
                f"has {ncol} column(s) ({header_line}); give one value per column"
            )
        for j, (c, k) in enumerate(zip(_REQUIRED, idx)):
            field = fields[k].strip()
            try:
                value = float(field)
            except ValueError:
                value = None
            if value is None or not math.isfinite(value):
                raise TrajectoryError(
                    f"{label}:{n}: column '{c}' holds '{field}', not a finite number; "
                    "t, x, y, z must be finite decimal numbers (seconds, metres)"
                )
            data[r, j] = value
        line_of.append(n)

    return _from_samples(
        p.stem, data[:, 0], data[:, 1:], label, lambda i: f"{label}:{line_of[i]}", lambda i: f"line {line_of[i]}"
    )


def _looks_numeric(fields) -> bool:
    try:
        [float(f) for f in fields if f]
    except ValueError:
        return False
    return any(fields)


# --------------------------------------------------------------------------------------------
# Lookup
# --------------------------------------------------------------------------------------------

def get_trajectory(name) -> Trajectory:
    """A builtin trajectory by name, or a user trajectory from a CSV file.

    :param name: One of BUILTIN_NAMES ("line", "ellipse", "sinusoid", "reach", "fetch": Eqs. 26-30),
        or a path ending in ".csv" (str or os.PathLike)
    :return: The Trajectory
    :raises TrajectoryError: for an unknown name or a defective CSV file
    """
    if isinstance(name, os.PathLike):
        name = os.fspath(name)
    if not isinstance(name, str):
        raise TrajectoryError(
            f"trajectory must be given as a name or a path, got {type(name).__name__}; "
            f"valid names are {', '.join(BUILTIN_NAMES)}, or a path to a .csv file with columns t,x,y,z"
        )
    key = name.strip()
    if key.lower().endswith(".csv"):
        return load_csv(key)
    if key.lower() in _BUILTINS:
        pos, vel = _BUILTINS[key.lower()]
        return Trajectory(key.lower(), pos, vel)
    raise TrajectoryError(
        f"unknown trajectory '{name}'; valid names are {', '.join(BUILTIN_NAMES)}, "
        "or a path to a .csv file with columns t,x,y,z"
    )
