"""ArmModel: the whole arm of N isovolumetric Gough-Stewart segments, every segment in stacked arrays.

Conventions (DESIGN.md section 2): segment i (1..N) carries frame F_i on its end plate, F_0 is the base
(world); local_T[i-1] = i-1_T_i. Leg lengths are (N, 6) arrays, row i-1 is segment i, so ``legs.ravel()``
is the joint vector Q of Eq. 9. Twists are linear first. Lengths in metres, angles in radians.
"""
import numpy as np

from octo_ros.kinematics import isovolumetric as iso
from octo_ros.kinematics.chain import back_propagate as _back_propagate
from octo_ros.kinematics.chain import chain as _chain
from octo_ros.kinematics.forward import QUICK_SOLVE, UnreachableLegsError, solve_forward
from octo_ros.kinematics.jacobian import angular_blocks, leg_space_blocks, lever_arms, stack_blocks
from octo_ros.kinematics.layout import get_layout
from octo_ros.kinematics.legs import inverse_jacobian, leg_geometry
from octo_ros.kinematics.legs import leg_lengths as _leg_lengths
from octo_ros.kinematics.se3 import make_T

PRESETS = ("paper", "equal_length")

#: alpha of every arm of up to :data:`ALPHA_FOLLOW_FROM` segments (the package's 0.95, not the printed 0.095:
#: DESIGN.md E2), and the per-segment taper whose total the longer arms keep
ALPHA_SMALL_ARM = 0.95
#: the largest N whose default alpha is :data:`ALPHA_SMALL_ARM`; beyond it the default alpha follows N
ALPHA_FOLLOW_FROM = 20
#: the value of ``alpha`` (here and in the ``arm.alpha`` parameter) that means "follow the arm": default_alpha(N)
ALPHA_FOLLOW = 0.0


def default_alpha(segments):
    """The default taper alpha = r_b / r_a of an arm of ``segments`` segments (issue 13, "limits that scale
    with the arm").

    alpha = 0.95 for N <= 20, and alpha = 0.95^(19 / (N - 1)) for N > 20: the last segment's home base radius
    r_0 alpha^(N-1) stays r_0 0.95^19 (0.38 r_0), the total taper of the 20-segment arm, instead of shrinking
    to r_0 0.95^(N-1) (1.5e-45 m tall segments at N = 1000 from the paper preset). Every arm of up to 20
    segments is the one a fixed alpha = 0.95 builds, bit for bit.

    :param segments: N >= 1.
    :return: alpha, in (0, 1].
    """
    n = int(segments)
    if n <= ALPHA_FOLLOW_FROM:
        return ALPHA_SMALL_ARM
    return float(ALPHA_SMALL_ARM ** ((ALPHA_FOLLOW_FROM - 1.0) / (n - 1)))


def resolve_alpha(alpha, segments):
    """The alpha an arm of ``segments`` segments is built with: ``alpha`` itself when in (0, 1], or
    :func:`default_alpha` for ``None`` or :data:`ALPHA_FOLLOW` (0, "follow the arm").

    :param alpha: None, 0 or a value in (0, 1].  :param segments: N >= 1.
    :return: alpha in (0, 1].
    :raises ValueError: one line, for any other value.
    """
    if alpha is None:
        return default_alpha(segments)
    try:
        value = float(alpha)
        if isinstance(alpha, bool):
            raise TypeError
    except (TypeError, ValueError):
        raise ValueError(f"alpha must be in (0, 1] (Eq. 5), or 0 to follow the arm; got {alpha!r}") from None
    if value == ALPHA_FOLLOW:
        return default_alpha(segments)
    if not np.isfinite(value) or value < 0 or value > 1.0:
        raise ValueError(f"alpha must be in (0, 1] (Eq. 5), or 0 to follow the arm; got {value!r}")
    return value


def _positive(name, value):
    value = float(value)
    if not np.isfinite(value) or value <= 0:
        raise ValueError(f"{name} must be a finite number > 0, got {value!r}")
    return value


class ArmModel:
    """Geometry and kinematics of the arm.

    :param volumes: (N,) segment volumes s_i, m^3 (kept constant by Eq. 7).
    :param home_heights: (N,) heights of the straight home pose, m.
    :param alpha: ratio r_b / r_a of every segment (Eq. 5), in (0, 1].
    :param layout: joint layout, "octahedral" (default, rank 6) or "paper_eq4" (as printed, rank 3).
    :param G_T_0: (4, 4) base pose in the world (default identity: base at the origin, arm along +z).
    :param preset: name of the preset it came from, for reports.
    """

    def __init__(self, volumes, home_heights, alpha=0.95, layout="octahedral", G_T_0=None, preset=None,
                 index=None):
        self.volumes0 = np.asarray(volumes, dtype=float).reshape(-1)
        self.home_heights = np.asarray(home_heights, dtype=float).reshape(-1)
        if len(self.volumes0) == 0 or self.volumes0.shape != self.home_heights.shape:
            raise ValueError("volumes and home_heights must be non-empty arrays of the same length")
        if np.any(~np.isfinite(self.volumes0)) or np.any(self.volumes0 <= 0):
            raise ValueError("segment volumes must be finite and > 0")
        if np.any(~np.isfinite(self.home_heights)) or np.any(self.home_heights <= 0):
            raise ValueError("home heights must be finite and > 0")
        self.alpha = _positive("alpha", alpha)
        if self.alpha > 1.0:
            raise ValueError(f"alpha must be in (0, 1] (Eq. 5), got {self.alpha}")
        self.layout = layout
        self.A_hat, self.B_hat = get_layout(layout)
        self.G_T_0 = np.eye(4) if G_T_0 is None else np.asarray(G_T_0, dtype=float)
        self.preset = preset
        self.c = iso.volume_constant(self.volumes0, self.alpha)
        #: 1-based numbers of these segments in the full arm (differs from 1..N for a subset)
        self.index = np.arange(1, len(self.volumes0) + 1) if index is None else np.asarray(index, dtype=int)

    # ------------------------------------------------------------------ construction
    @classmethod
    def from_preset(cls, preset="paper", segments=20, alpha=ALPHA_FOLLOW, base_radius=0.25, length=5.0,
                    layout="octahedral"):
        """One of the two home presets of DESIGN.md, arm straight along +z from the origin.

        - "paper": equal volumes, heights h_i proportional to alpha^(-2(i-1)) summing to ``length``.
        - "equal_length": h_i = length / N, as in the authors' code; each segment keeps its own volume.

        In both, home base radii are base_radius alpha^(i-1).

        :param preset: "paper" or "equal_length".
        :param segments: N >= 1.
        :param alpha: r_b / r_a, (0, 1] (the package uses 0.95, not the printed 0.095: DESIGN.md E2), or 0 / None
            (default): follow the arm, :func:`default_alpha` (0.95 up to N = 20, 0.95^(19/(N-1)) beyond). A value
            in (0, 1] wins for every N. The model's ``alpha`` is always the resolved value.
        :param base_radius: r_0, m.  :param length: L0, m.
        :return: an :class:`ArmModel`.
        """
        if isinstance(segments, bool) or int(segments) != segments or int(segments) < 1:
            raise ValueError(f"segments must be a whole number >= 1, got {segments!r}")
        n = int(segments)
        alpha = resolve_alpha(alpha, n)
        r0 = _positive("base_radius", base_radius)
        L0 = _positive("length", length)
        i = np.arange(n)
        radii = r0 * alpha ** i
        if preset == "paper":
            w = alpha ** (-2.0 * i)
            heights = L0 * w / w.sum()
        elif preset == "equal_length":
            heights = np.full(n, L0 / n)
        else:
            raise ValueError(f"unknown preset {preset!r}; valid: {', '.join(PRESETS)}")
        volumes = iso.frustum_volume(heights, radii, alpha * radii)
        return cls(volumes, heights, alpha=alpha, layout=layout, preset=preset)

    @classmethod
    def from_yaml(cls, path, **overrides):
        """The arm of a ROS 2 parameter file (``arm.preset``, ``arm.segments``, ...; see config/arm.yaml).

        :param path: YAML file path.  :param overrides: keyword arguments of :meth:`from_preset` that win.
        :return: an :class:`ArmModel`.
        """
        import yaml

        try:
            with open(path) as f:
                doc = yaml.safe_load(f) or {}
        except OSError as exc:
            raise ValueError(f"{path}: cannot read arm parameters: {exc.strerror}") from None
        except yaml.YAMLError as exc:
            raise ValueError(f"{path}: not valid YAML: {str(exc).splitlines()[0]}") from None
        arm = None
        if isinstance(doc, dict):
            for section in doc.values():
                if isinstance(section, dict) and isinstance(section.get("ros__parameters"), dict):
                    arm = section["ros__parameters"].get("arm")
                    if arm is not None:
                        break
            if arm is None:
                arm = doc.get("arm")
        if not isinstance(arm, dict):
            raise ValueError(f"{path}: no 'arm' parameters found (expected /**: ros__parameters: arm: ...)")
        known = {"preset", "segments", "alpha", "base_radius", "length", "layout"}
        unknown = set(arm) - known
        if unknown:
            raise ValueError(f"{path}: unknown arm parameter(s) {', '.join(sorted(unknown))}; valid: "
                             f"{', '.join(sorted(known))}")
        kwargs = {**arm, **{k: v for k, v in overrides.items() if v is not None}}
        return cls.from_preset(**kwargs)

    def subset(self, indices):
        """The model of some segments only (0-based ``indices``), e.g. for one segment node.

        :param indices: int or sequence of 0-based segment positions.
        :return: an :class:`ArmModel` whose ``index`` keeps the original 1-based numbers.
        """
        idx = np.atleast_1d(np.asarray(indices, dtype=int))
        return ArmModel(self.volumes0[idx], self.home_heights[idx], self.alpha, self.layout,
                        preset=self.preset, index=self.index[idx])

    @property
    def N(self):
        """Number of segments."""
        return len(self.volumes0)

    @property
    def length0(self):
        """Initial (home) length L0 of the arm, m."""
        return float(self.home_heights.sum())

    def __repr__(self):
        return (f"ArmModel(preset={self.preset!r}, segments={self.N}, alpha={self.alpha}, "
                f"length={self.length0:.4g} m, layout={self.layout!r})")

    # ------------------------------------------------------------------ validation
    def check_legs(self, legs, name="legs"):
        """Validate leg lengths: shape (N, 6), finite, > 0. Returns them as a float array."""
        legs = np.asarray(legs, dtype=float)
        if legs.shape != (self.N, 6):
            raise ValueError(f"{name} must have shape ({self.N}, 6) (segments x legs), got {legs.shape}")
        if legs.min() > 0.0 and legs.max() < np.inf:     # (a NaN fails the first test)
            return legs
        bad = ~np.isfinite(legs) | (legs <= 0)
        if np.any(bad):
            s, k = np.argwhere(bad)[0]
            raise ValueError(f"{name}: segment {self.index[s]} leg {k + 1} is {legs[s, k]!r}; leg lengths "
                             "must be finite and > 0 m")
        return legs

    def check_local_T(self, local_T, name="local_T"):
        """Validate local poses: shape (N, 4, 4), finite, positive heights."""
        local_T = np.asarray(local_T, dtype=float)
        if local_T.shape != (self.N, 4, 4):
            raise ValueError(f"{name} must have shape ({self.N}, 4, 4), got {local_T.shape}")
        if not np.all(np.isfinite(local_T)):
            raise ValueError(f"{name} contains NaN or infinite values")
        return local_T

    # ------------------------------------------------------------------ geometry
    def home_local_T(self):
        """(N, 4, 4) local poses of the straight home configuration."""
        p = np.zeros((self.N, 3))
        p[:, 2] = self.home_heights
        return make_T(np.broadcast_to(np.eye(3), (self.N, 3, 3)), p)

    def home_legs(self):
        """(N, 6) leg lengths of the home configuration, m."""
        return self.leg_lengths(self.home_local_T())

    def geometry(self, local_T):
        """Joint points, leg vectors and lengths at local poses (a :class:`~.legs.LegGeometry`)."""
        return leg_geometry(local_T, self.c, self.alpha, self.A_hat, self.B_hat)

    def heights(self, local_T):
        """(N,) segment heights ||p_i||, m (the height of Eq. 6)."""
        p = np.asarray(local_T)[:, :3, 3]
        return np.sqrt(np.einsum("ni,ni->n", p, p))

    def radii(self, local_T):
        """(N,) base radii r_a,i of Eq. 7 at the pose, m; end radii are alpha times these."""
        return iso.base_radius(self.heights(local_T), self.c)

    def joint_points(self, local_T):
        """Joint positions: base points a_k in F_{i-1} (N, 6, 3) and platform points b_k in F_i (N, 6, 3), m."""
        r_a = self.radii(local_T)
        return r_a[:, None, None] * self.A_hat, (self.alpha * r_a)[:, None, None] * self.B_hat

    def leg_lengths(self, local_T):
        """Inverse kinematics of every segment (Eq. 3 with Eq. 7): (N, 6) leg lengths, m."""
        return _leg_lengths(local_T, self.c, self.alpha, self.A_hat, self.B_hat)

    def volumes(self, local_T):
        """Segment volumes (Eq. 6) measured from the joint geometry at the pose: (N,), m^3.

        The radii are measured as the mean distance of the joints from their frame's z axis, so this
        checks the geometry the leg lengths were computed from, not just Eq. 7 restated.
        """
        a, b = self.joint_points(local_T)
        r_a = np.linalg.norm(a[..., :2], axis=-1).mean(axis=-1)
        r_b = np.linalg.norm(b[..., :2], axis=-1).mean(axis=-1)
        return iso.frustum_volume(self.heights(local_T), r_a, r_b)

    def fold_height(self, local_T=None):
        """(N,) fold height h*_i (DESIGN.md, the fold), m: segments with height below it are squat.

        h* depends only on the segment's volume and alpha (h*^3 = c (1 - alpha + alpha^2) / 2), so
        ``local_T`` is accepted for symmetry and unused; compare with :meth:`heights` for the branch.
        """
        return iso.fold_height(self.c, self.alpha)

    def branch(self, local_T):
        """(N,) +1 where a segment is on the tall branch (height above the fold), -1 where squat."""
        return np.where(self.heights(local_T) >= self.fold_height(), 1, -1)

    def across_fold(self, local_T):
        """The other pose of each segment's legs, on the far side of the fold (DESIGN.md, the fold).

        Near the fold two poses have the same six legs, one on each branch. Each is found by Newton's quick solve
        (as a segment node solves in real time: :data:`~.forward.QUICK_SOLVE`) of the segment's legs from its
        pose with the height mirrored across the fold, p scaled to the height 2 h* - h (at least h* / 2), the
        rotation kept; a solve that returns to the given pose (to 1e-9 m) or finds none gives no pose.

        :param local_T: (N, 4, 4) local poses i-1_T_i.
        :return: ((N, 4, 4) the other poses, (N,) bool: where one was found; elsewhere the given pose).
        """
        local_T = np.asarray(local_T, dtype=float)
        legs = self.leg_lengths(local_T)
        h = self.heights(local_T)
        h_star = self.fold_height()
        guess = local_T.copy()
        guess[:, :3, 3] *= (np.maximum(2.0 * h_star - h, 0.5 * h_star) / h)[:, None]
        other, solved = self.forward_local_where(legs, guess, **QUICK_SOLVE)
        found = solved & (np.abs(other[:, :3, 3] - local_T[:, :3, 3]).max(axis=1) > 1e-9)
        other[~found] = local_T[~found]
        return other, found

    def reflected(self, local_T):
        """Each segment's pose reflected through its base plane, S T S with S = diag(1, 1, -1, 1): the same six legs.

        The base joints lie in the base plane, so reflecting the moving plate through it keeps every joint-to-joint
        distance and the height ||p|| (hence the radii of Eq. 7); S R S is a rotation. A segment pressed through its
        base plane (a squashed one of `reach`) passes from one to the other.

        :param local_T: (N, 4, 4) local poses i-1_T_i.
        :return: (N, 4, 4).
        """
        out = np.array(local_T, dtype=float)
        out[:, 2, :] *= -1.0
        out[:, :, 2] *= -1.0
        return out

    def straight_height(self, leg_length):
        """(N,) height of each segment on its tall branch when straight with all legs at ``leg_length``.

        Solves l^2 = h^2 + rho^2(h), rho^2 = c (1 - alpha + alpha^2) / h, for h above the fold.

        :param leg_length: leg length, m: one for every segment, or (N,) one per segment.
        :return: (N,) heights, m; NaN where the length is shorter than the fold allows.
        """
        k = self.c * (1.0 - self.alpha + self.alpha ** 2)
        p = -np.asarray(leg_length, dtype=float) ** 2
        # depressed cubic h^3 + p h + k = 0: three real roots when 4 p^3 + 27 k^2 < 0; the largest
        # (trigonometric form, m = 0) is the tall branch
        arg = (3.0 * k / (2.0 * p)) * np.sqrt(-3.0 / p)
        with np.errstate(invalid="ignore"):
            h = 2.0 * np.sqrt(-p / 3.0) * np.cos(np.arccos(arg) / 3.0)
        return np.where(np.abs(arg) <= 1.0, h, np.nan)

    def max_length(self, l_max):
        """Length of the straight arm with every leg at ``l_max`` (m, one for all or (N,) one per segment): no
        tip point farther from the base than this is reachable (a bent segment is shorter than its straight
        height), m."""
        h = self.straight_height(l_max)
        return float(np.nansum(h))

    # ------------------------------------------------------------------ kinematics
    def forward_local(self, legs, guess=None, tol=1e-12, max_iter=40, return_iterations=False, fallback=True,
                      max_halvings=30, slow_ratio=None):
        """Local poses from leg lengths by Newton-Raphson (forward kinematics of every segment).

        :param legs: (N, 6) leg lengths, m.
        :param guess: (N, 4, 4) warm start, e.g. the last poses (default: the home pose). The solve
            converges to the pose nearest to it (a segment has two branches about the fold).
        :param tol: leg-length residual, m.
        :param max_iter: Newton iterations before the least-squares fallback.
        :param return_iterations: also return the number of Newton iterations.
        :param fallback: least squares where Newton does not converge (default); False: raise at once
            (:func:`~.forward.solve_forward`).
        :param max_halvings: line-search halvings before a segment counts as stalled (:func:`~.forward.solve_forward`).
        :param slow_ratio: a segment whose residual falls slower than this counts as stalled (the same; None: never).
        :return: (N, 4, 4) local poses i-1_T_i (and the iteration count).
        :raises UnreachableLegsError: legs that no pose can reach, naming segment, legs and shortfall.
        """
        legs = self.check_legs(legs)
        guess = self.home_local_T() if guess is None else self.check_local_T(guess, "guess")
        p, R, it = solve_forward(legs, guess[:, :3, 3], guess[:, :3, :3], self.c, self.alpha, self.A_hat,
                                 self.B_hat, tol=tol, max_iter=max_iter, index=self.index, fallback=fallback,
                                 max_halvings=max_halvings, slow_ratio=slow_ratio)
        T = make_T(R, p)
        return (T, it) if return_iterations else T

    def forward_local_where(self, legs, guess, **solve):
        """Forward kinematics of every segment that has a pose from ``guess``, the others left out (one batched
        solve, then again without the segments its :class:`~.forward.UnreachableLegsError` names).

        :param legs: (N, 6) leg lengths, m.  :param guess: (N, 4, 4) warm starts.
        :param solve: options of :meth:`forward_local` (e.g. :data:`~.forward.QUICK_SOLVE`).
        :return: ((N, 4, 4) poses, (N,) bool solved); the rows not solved hold the guess.
        """
        T = np.array(guess, dtype=float, copy=True)
        ok = np.ones(len(legs), dtype=bool)
        while np.any(ok):
            i = np.flatnonzero(ok)
            sub = self if len(i) == len(legs) else self.subset(i)
            try:
                T[i] = sub.forward_local(legs[i], guess=guess[i], **solve)
                break
            except UnreachableLegsError as exc:
                ok &= ~np.isin(self.index, exc.segments)
        return T, ok

    def chain(self, local_T):
        """Eq. 8: (N+1, 4, 4) global poses G_T_0 (base) .. G_T_N (tip)."""
        return _chain(local_T, self.G_T_0)

    def back_propagate(self, G_T_tip, local_T):
        """Eq. 15: (N+1, 4, 4) global poses from the tip pose G_T_N down to the base."""
        return _back_propagate(G_T_tip, local_T)

    def segment_inverse_jacobian(self, local_T, frozen_radii=False):
        """(N, 6, 6) M_i with dL_i = M_i xi_i (leg rates from the local twist, linear first)."""
        return inverse_jacobian(self.geometry(local_T), frozen_radii=frozen_radii)

    def segment_jacobian(self, local_T, frozen_radii=False):
        """(N, 6, 6) J_i = M_i^-1 of Eq. 11: local twist from the leg rates."""
        return np.linalg.inv(self.segment_inverse_jacobian(local_T, frozen_radii))

    def lever_arms(self, G_T):
        """(3, 6N) Lambda: tip velocity from the stacked local twists (always well conditioned)."""
        return stack_blocks(lever_arms(G_T))

    def tip_jacobian(self, local_T, frozen_radii=False, G_T=None, angular=False):
        """Exact tip Jacobian d p_tip / d Q (replaces Eq. 13, DESIGN.md E4), radius coupling included.

        :param local_T: (N, 4, 4) local poses.
        :param frozen_radii: use the paper's Eq. 11 (radii held constant) instead of the exact M_i.
        :param G_T: (N+1, 4, 4) global poses if already known (e.g. from :meth:`back_propagate`);
            computed with :meth:`chain` otherwise.
        :param angular: also return the angular rows: a (6, 6N) [J_v; J_w] instead of (3, 6N) J_v.
        :return: (3, 6N) or (6, 6N), columns in the order of Eq. 9.
        """
        G_T = self.chain(local_T) if G_T is None else G_T
        blocks = lever_arms(G_T)
        if angular:
            blocks = np.concatenate([blocks, angular_blocks(G_T)], axis=1)
        M = self.segment_inverse_jacobian(local_T, frozen_radii)
        return stack_blocks(leg_space_blocks(blocks, M))
