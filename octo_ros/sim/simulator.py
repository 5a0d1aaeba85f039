"""The simulated arm: moves the legs (the true state) by commanded leg rates or through the position
actuators (:mod:`octo_ros.sim.actuator`), and recovers every pose by forward kinematics each step.

Forward kinematics is warm-started from the pose extrapolated from the last three steps (constant
acceleration, :mod:`octo_ros.sim.warm_start`), so a segment moving through the fold keeps going to the branch it
was heading for instead of snapping back to the nearest one, and one Newton iteration usually suffices.
"""
from typing import NamedTuple

import numpy as np

from octo_ros.kinematics.forward import LEG_TOL, QUICK_HALVINGS, QUICK_SOLVE, UnreachableLegsError
from octo_ros.kinematics.legs import inverse_jacobian
from octo_ros.kinematics.se3 import make_T
from octo_ros.kinematics.so3 import exp_so3
from octo_ros.sim.actuator import PositionActuators, clamp_lengths
from octo_ros.sim.warm_start import SMOOTH_RATIO, PoseHistory, along_motion, extrapolate  # noqa: F401 - part of this module's API


class StepReport(NamedTuple):
    """What the simulator did with a command."""

    speed_clamped: np.ndarray   #: (N, 6) bool, leg rates clamped to v_max
    length_clamped: np.ndarray  #: (N, 6) bool, legs stopped at l_min / l_max
    held: np.ndarray            #: (N,) bool, segments held still (no valid command)


class ArmSimulator:
    """The arm's true state, stepped with leg-rate commands (:meth:`step`) or with set-point commands
    through its position actuators (:meth:`command`, :meth:`step_command`).

    :param arm: :class:`~octo_ros.kinematics.ArmModel`.
    :param dt: time step, s.
    :param legs: (N, 6) initial leg lengths, m (default: home).
    :param limits: :class:`~octo_ros.control.LegLimits` the actuators obey (None: unlimited). The
        simulator never goes past them: it clamps and reports.
    :param max_command_age: s, how long the actuators follow a set-point's feed-forward after its stamp
        (default 2 dt; see :class:`~octo_ros.sim.actuator.PositionActuators`).
    :param actuator_mode: "servo" (default) | "feedforward", how the actuators follow a set-point.
    :ivar actuators: the :class:`~octo_ros.sim.actuator.PositionActuators` that :meth:`step_command` uses.
    """

    def __init__(self, arm, dt, legs=None, limits=None, max_command_age=None, actuator_mode="servo"):
        if not np.isfinite(dt) or dt <= 0:
            raise ValueError(f"simulator dt must be a finite number > 0 s, got {dt!r}")
        self.arm = arm
        self.dt = float(dt)
        self.limits = limits
        self.actuators = PositionActuators(arm.N, self.dt, limits, max_command_age, actuator_mode)
        self.reset(legs)

    @property
    def local_T(self):
        """(N, 4, 4) the current local poses i-1_T_i."""
        return self.history.T

    def reset(self, legs=None):
        """Back to t = 0 with the given (default home) legs."""
        arm = self.arm
        self.legs = arm.home_legs() if legs is None else arm.check_legs(legs).copy()
        self.history = PoseHistory(arm.forward_local(self.legs, guess=arm.home_local_T()))   # no motion before t = 0
        self.G_T = arm.chain(self.local_T)
        self.k = 0
        self.t = 0.0
        self.actuators.clear()
        self._blocked_goal = None     # (N, 6) goals of the segments stopped short last step (NaN: the others)
        self._blocked_ticks = np.zeros(self.arm.N, dtype=int)   # consecutive steps each segment stopped short

    def step(self, leg_rates, hold=None):
        """Advance one step: legs += rates dt (clamped to the limits), then forward kinematics.

        :param leg_rates: (N, 6) commanded leg rates, m/s. Non-finite rows hold their segment.
        :param hold: (N,) bool, segments to hold still (e.g. no fresh command).
        :return: a :class:`StepReport`.
        :raises UnreachableLegsError: the commanded legs have no pose; the state is left unchanged.
        """
        arm = self.arm
        rates = np.array(leg_rates, dtype=float, copy=True)
        if rates.shape != (arm.N, 6):
            raise ValueError(f"leg_rates must have shape ({arm.N}, 6), got {rates.shape}")
        held = ~np.all(np.isfinite(rates), axis=1)
        if hold is not None:
            held |= np.asarray(hold, dtype=bool)
        rates[held] = 0.0
        speed = np.zeros_like(rates, dtype=bool)
        length = np.zeros_like(rates, dtype=bool)
        legs = self.legs + rates * self.dt
        if self.limits is not None:
            v = self.limits.v_max
            speed = np.abs(rates) > v
            if np.any(speed):
                legs = self.legs + np.clip(rates, -v, v) * self.dt
            legs, length = clamp_lengths(self.legs, legs, self.limits)
        self._move_to(legs)
        return StepReport(speed, length, held)

    def command(self, stamps, setpoints, rates, segments=None):
        """Give the actuators a set-point command (see :meth:`PositionActuators.command`).

        :param stamps: scalar or (H,) times the set-points are for, s.
        :param setpoints: (N, 6) or (H, N, 6) leg set-points L*, m.  :param rates: same shape, feed-forward, m/s.
        :param segments: (N,) bool or indices of the segments commanded (default all).
        :return: (N,) bool, segments whose command was taken.
        """
        return self.actuators.command(stamps, setpoints, rates, segments)

    def step_command(self, hold=None, extrapolate_guess=True, blocked="raise"):
        """Advance one step through the position actuators, then forward kinematics.

        :param hold: (N,) bool, segments to hold still this step (e.g. unreachable, lost), or None.
        :param extrapolate_guess: warm-start the forward kinematics from the extrapolated motion (default), or
            from the current poses (a retry after a jump: a held or caught-up segment is where it was).
        :param blocked: what legs with no pose do: "raise" (default: UnreachableLegsError, the state left
            unchanged; lock-step, where a run must equal the ROS-free one) or "shorten" (real time: the
            structure stops them, :meth:`_along_chord`; the report's ``blocked`` names those segments).
        :return: an :class:`~octo_ros.sim.actuator.ActuatorReport`.
        :raises UnreachableLegsError: with "raise", the legs have no pose; the state is left unchanged.
        """
        legs, rep = self.actuators.advance(self.t, self.legs, hold)
        guess = None if extrapolate_guess else self.local_T
        if blocked == "raise":
            self._move_to(legs, guess)
            return rep
        if blocked != "shorten":
            raise ValueError(f"blocked must be 'raise' or 'shorten', got {blocked!r}")
        goal = legs
        # a segment stopped short last step that heads for the same goal again (no new command: a held or stale
        # set-point, the ticks a late callback catches up) stops where it stopped: not solved again (a blocked
        # step costs several ms, scripts/bench.py, and a loop catching up on them starved the other nodes)
        again = np.zeros(self.arm.N, dtype=bool)
        was_short = self._blocked_ticks > 0
        if self._blocked_goal is not None:
            again = np.all(goal == self._blocked_goal, axis=1)
            legs = np.where(again[:, None], self.legs, goal)
        local_T, ok = self._quick_solve(legs, guess, retry=~was_short)
        short = again.copy()
        # a segment stopped short last step whose new goal has no pose from where it stopped either (a command
        # computed for where the arm was meant to be) stays where it stopped, but at every RECHORD-th such step,
        # where it walks the chord: a blocked step costs several ms, and one at every tick overran the next
        stay = ~ok & was_short & (self._blocked_ticks % self.RECHORD != 0)
        if stay.any():
            legs = np.where(stay[:, None], self.legs, legs)
            local_T[stay] = self.local_T[stay]
            short |= stay
            ok |= stay
        if not ok.all():
            # legs with no pose from either warm start: the structure stops them on the way (the chord); its
            # poses are solved for the legs it stops at
            legs, local_T[~ok], short_now = self._along_chord(self.legs, legs, ~ok)
            short |= short_now
        self._blocked_ticks = np.where(short, self._blocked_ticks + 1, 0)
        if short.any():
            rep = rep._replace(blocked=short)
            self._blocked_goal = np.where(short[:, None], goal, np.nan)
        else:
            self._blocked_goal = None
        self._store(legs, local_T)
        return rep

    #: a segment stopped short at every step since this many walks the chord toward its goal again (the steps
    #: between it stays where it stopped unless its goal has a pose from there)
    RECHORD = 4

    def _quick_solve(self, legs, guess=None, retry=None):
        """The real-time step's solve: lock-step's warm starts with quick Newton
        (:data:`~octo_ros.kinematics.forward.QUICK_SOLVE`: 10 iterations, a line search of 8 halvings, no least
        squares, a segment whose residual stops falling fast given up), each segment from the first that gives it a
        pose: the extrapolated motion, then the last poses (or ``guess`` alone);
        kept on the pose the motion continues to (:meth:`_nearest`), as in lock-step.

        Legs with no pose cost Newton its whole line search at every iteration (40 iterations of 30 halvings
        were ~0.1 s a tick at N = 20, a stall in a real-time loop), hence the short one. On the five trajectories
        from paper at 10 and 20 ms, lock-step's first solve fails only at the first step of fetch at 20 ms, where
        both take the last poses (``test_actuator.py``: the real-time step keeps lock-step's poses on the five).
        Before, a segment the extrapolation misled went to the chord at once, which near the fold could stop it
        short of reachable legs.

        :param legs: (N, 6) m.  :param guess: (N, 4, 4) the one warm start, or None (the two above).
        :param retry: (N,) bool, the segments tried from their last poses where the first start fails (default
            all; a segment stopped short last step did not move, so its extrapolated pose is its last).
        :return: ((N, 4, 4) poses, rows not solved holding the first warm start; (N,) bool solved).
        """
        quick = QUICK_SOLVE
        predicted = self.history.guess() if guess is None else guess
        if guess is None:
            self._keep_still(legs, predicted)
        local_T, ok = self.arm.forward_local_where(legs, predicted, **quick)
        if guess is None and not ok.all() and (retry is None or np.any(~ok & retry)):
            idx = np.flatnonzero(~ok if retry is None else ~ok & retry)   # these from their last poses
            T, got = self.arm.subset(idx).forward_local_where(legs[idx], self.local_T[idx], **quick)
            local_T[idx[got]] = T[got]
            ok[idx[got]] = True
        if guess is None:
            local_T = self._nearest(legs, local_T, predicted, quick=quick)
        return local_T, ok

    def _keep_still(self, legs, predicted):
        """The segments whose legs did not move (within :data:`~octo_ros.kinematics.forward.LEG_TOL`) start from
        their last poses (rows of the warm start ``predicted``, changed in place), which solve them at once, so
        they keep them. A solve from the extrapolated motion can land on another pose with the same legs (a
        near-flat segment stopped by the structure on fetch's approach, in real time)."""
        still = np.abs(legs - self.legs).max(axis=1) <= LEG_TOL
        predicted[still] = self.local_T[still]

    #: substeps of :meth:`_along_chord`
    CHORD_STEPS = 8

    def _along_chord(self, legs_from, legs_to, mask):
        """How far the legs of the segments in ``mask`` get from ``legs_from`` (a pose's) toward ``legs_to``
        (none, possibly) along the straight line between them: forward kinematics continued in
        :data:`CHORD_STEPS` substeps, each from the last pose found, so that it keeps the branch; a segment
        stops at its last substep with a pose (the structure stops its legs: at the fold the set of leg lengths
        with a pose has an edge). Substeps are quick Newton solves (10 iterations, a short line search, no least
        squares), the last one (the goal itself) with the least-squares fallback, so a reachable goal near the fold
        is reached.

        :return: (legs (N, 6) with the rows of ``mask`` moved as far as they got, (n, 4, 4) their poses,
            (N,) bool segments stopped short of ``legs_to``).
        """
        idx = np.flatnonzero(mask)
        Q, G = legs_from[idx], legs_to[idx]
        T = self.local_T[idx].copy()
        frac = np.zeros(len(idx))
        active = np.ones(len(idx), dtype=bool)
        K = self.CHORD_STEPS
        for k in range(1, K + 1):
            f = k / K
            while np.any(active):
                a = np.flatnonzero(active)
                sub = self.arm.subset(idx[a])
                try:
                    T[a] = sub.forward_local(Q[a] + f * (G[a] - Q[a]), guess=T[a], max_iter=10,
                                             fallback=k == K, max_halvings=30 if k == K else QUICK_HALVINGS)
                except UnreachableLegsError as exc:
                    active[np.isin(self.arm.index[idx], exc.segments)] = False
                    continue
                frac[a] = f
                break
        legs = legs_to.copy()
        legs[idx] = Q + frac[:, None] * (G - Q)
        short = np.zeros(self.arm.N, dtype=bool)
        short[idx[frac < 1.0]] = True
        return legs, T, short

    def _move_to(self, legs, guess=None):
        """Forward kinematics of the new legs (warm start ``guess``, default :func:`extrapolate`), then advance
        the clock."""
        arm = self.arm
        self._blocked_goal = None
        self._blocked_ticks[:] = 0
        if guess is None:
            predicted = self.history.guess()
            self._keep_still(legs, predicted)
            try:
                local_T = arm.forward_local(legs, guess=predicted)
            except UnreachableLegsError:
                # a tiny segment turning about the fold within one step (N = 100 from the paper preset: segments
                # 19 um tall) can leave the constant-acceleration guess outside Newton's basin; its last pose is
                # the other guess the solve has
                try:
                    local_T = arm.forward_local(legs, guess=self.local_T)
                except UnreachableLegsError as exc:
                    local_T = self._across(legs, exc)
            local_T = self._nearest(legs, local_T, predicted)
        else:
            local_T = arm.forward_local(legs, guess=guess)
        self._store(legs, local_T)

    #: rcond of the truncated pseudo-inverse steps that :meth:`_across` tries, largest first
    ACROSS_RCOND = (1e-2, 1e-3, 1e-4)

    def _across(self, legs, exc):
        """Forward kinematics of a step that takes some segments across or along a singular configuration
        (det M_i = 0 on or near the step), where the solves from the extrapolated and the last poses both
        stopped at the edge of the leg map (``exc`` names those segments).

        A very squat segment (N = 100 from the paper preset: 19 um to 1 mm tall, plates 0.03-0.15 m wide) is
        nearly a flat platform, and its legs fix its tilt only to second order (M_i has singular values down to
        1e-5 against 1e3): the new legs are the inverse kinematics of a pose (the controller's prediction,
        reachable by construction) that Newton or least squares from the last poses do not reach, as their first
        step, M_i^-1 dL, tilts the platform hundreds of times too far. The others are solved from their last
        poses, as before; each named segment is then tried from these warm starts in turn, the next only where
        the last failed:

        1. along the chord of its legs (:meth:`_along_chord`: the pose connected to the last one);
        2. :func:`~octo_ros.sim.warm_start.along_motion`: moved on in the direction it was moving, as far as
           its legs say (a step whose speed jumped after a scaled one);
        3. the last pose moved by the truncated pseudo-inverse step pinv(M_i, rcond) dL, which leaves out the
           tilts the legs barely see (:data:`ACROSS_RCOND`).

        :param legs: (N, 6) the new legs, m.  :param exc: the :class:`UnreachableLegsError` of the last solve.
        :return: (N, 4, 4) the local poses.
        :raises UnreachableLegsError: no warm start gives some segment a pose (the last solve's error).
        """
        arm = self.arm
        bad = np.isin(arm.index, exc.segments)
        local_T = np.empty_like(self.local_T)
        good = np.flatnonzero(~bad)
        if len(good):
            local_T[good] = arm.subset(good).forward_local(legs[good], guess=self.local_T[good])
        _, T_bad, short = self._along_chord(self.legs, legs, bad)
        local_T[bad] = T_bad
        idx = np.flatnonzero(short)
        h = self.history
        starts = [lambda sub, i: along_motion(sub, legs[i], h.T_prev2[i], h.T_prev[i], h.T[i])]
        starts += [lambda sub, i, rc=rc: _pinv_step(sub, self.local_T[i], legs[i], rc) for rc in self.ACROSS_RCOND]
        for start in starts:
            if not len(idx):
                break
            sub = arm.subset(idx)
            guess = start(sub, idx)
            try:
                local_T[idx] = sub.forward_local(legs[idx], guess=guess)
                idx = idx[:0]
            except UnreachableLegsError as e:
                exc = e
                ok = ~np.isin(sub.index, e.segments)
                if np.any(ok):
                    j = idx[ok]
                    local_T[j] = arm.subset(j).forward_local(legs[j], guess=guess[ok])
                idx = idx[~ok]
        if len(idx):
            raise exc
        return local_T

    #: a solve whose rotation is farther than this from the extrapolated one (Frobenius norm of R - R_guess, about
    #: sqrt(2) x the angle), and farther than :data:`JUMP_FACTOR` times the extrapolated step's, landed on another
    #: pose with the same legs (:meth:`_nearest`)
    JUMP_ROTATION = 1e-3
    JUMP_FACTOR = 3.0

    #: two solves from different warm starts found the same pose when their rotations differ by less than this
    #: (Frobenius norm) and their positions by less than this times the segment's height: far below a jump's
    #: 1e-3 (:data:`JUMP_ROTATION`), far above the 1e-12 m the solves converge to
    SAME_POSE = 1e-6

    def _nearest(self, legs, local_T, predicted, quick=None):
        """Keep each segment on the pose its motion continues to: where the solve jumped to another pose with the
        same legs, the pose nearest to the extrapolated one among the solves from several warm starts.

        A very squat segment (N = 100 from the paper preset) has nearby poses with equal legs, differing by a tilt
        its legs see only to second order, and Newton from the extrapolated pose can converge to one of them: a
        silent jump of the platform's tilt by 1e-3-1e-2 rad in one step while the controller moved it 1e-5 rad,
        which swings every segment above it (on the ellipse from paper at N = 100, 36 jumps between t = 1.0 and
        1.5 s took the tip 323 mm off the curve). A jump is a rotation farther than :data:`JUMP_ROTATION` from
        the extrapolated one and :data:`JUMP_FACTOR` times farther than the extrapolated step turns (a healthy
        solve is within 1e-8 of it); such a segment is solved again from :func:`_warm_starts` and keeps the
        pose whose rotation is nearest to the extrapolated one, if it is at most half as far as the first solve's
        (a solve that was off the extrapolation only because the motion changed finds the same pose again).

        In real time (``quick``: the quick solve's options) the motion changes whenever a command comes late or
        a segment starts again from a held set-point, and the test above then fires on healthy solves too: there
        a segment whose solve from its last pose (one quick solve) finds the same pose (:data:`SAME_POSE`) keeps
        it, and only the others are searched, with quick solves. Lock-step's search, every warm start solved in
        full, overran tick after tick of a real-time `reach` at 10 ms, where the test fired on most ticks of the
        approach and the overrun fed itself (late commands, a jerkier motion, more tests firing).

        :param legs: (N, 6) the new legs, m.  :param local_T: (N, 4, 4) their solved poses.
        :param predicted: (N, 4, 4) the extrapolated poses (the solve's first warm start).
        :param quick: options of the real-time step's quick solves (:meth:`_quick_solve`), or None (lock-step).
        :return: (N, 4, 4) the poses kept.
        """
        R_g = predicted[:, :3, :3]
        off = np.linalg.norm(local_T[:, :3, :3] - R_g, axis=(1, 2))
        turn = np.linalg.norm(R_g - self.local_T[:, :3, :3], axis=(1, 2))
        idx = np.flatnonzero((off > self.JUMP_ROTATION) & (off > self.JUMP_FACTOR * turn))
        solve = quick or {}
        if len(idx) and quick is not None:
            T, ok = self.arm.subset(idx).forward_local_where(legs[idx], self.local_T[idx], **solve)
            same = ok & (np.linalg.norm(T[:, :3, :3] - local_T[idx, :3, :3], axis=(1, 2)) < self.SAME_POSE) & (
                np.linalg.norm(T[:, :3, 3] - local_T[idx, :3, 3], axis=1) < self.SAME_POSE * self.arm.home_heights[idx])
            idx = idx[~same]
        if not len(idx):
            return local_T
        local_T = local_T.copy()
        sub = self.arm.subset(idx)
        best = 0.5 * off[idx]        # another pose, not the same one again to round-off
        for guess in _warm_starts(sub, legs[idx], self.history, idx, predicted[idx]):
            T, ok = sub.forward_local_where(legs[idx], guess, **solve)
            d = np.where(ok, np.linalg.norm(T[:, :3, :3] - R_g[idx], axis=(1, 2)), np.inf)
            better = d < best
            local_T[idx[better]] = T[better]
            best = np.where(better, d, best)
        return local_T

    def _store(self, legs, local_T):
        """The new state: legs and their poses; the clock advances."""
        arm = self.arm
        self.history.push(local_T)
        self.legs = legs
        self.G_T = arm.chain(local_T)
        self.k += 1
        self.t = self.k * self.dt


def _pinv_step(model, local_T, legs, rcond):
    """The poses ``local_T`` moved by the truncated pseudo-inverse step xi = pinv(M, rcond) (legs - L(local_T)):
    Newton's first step without the directions the legs barely see (singular values below rcond sigma_max).

    :param model: :class:`~octo_ros.kinematics.ArmModel` of the n segments.  :param local_T: (n, 4, 4).
    :param legs: (n, 6) target leg lengths, m.  :param rcond: relative cut-off of the singular values.
    :return: (n, 4, 4) the moved poses.
    """
    geom = model.geometry(local_T)
    xi = np.einsum("nij,nj->ni", np.linalg.pinv(inverse_jacobian(geom), rcond=rcond), legs - geom.l)
    return make_T(exp_so3(xi[:, 3:]) @ local_T[:, :3, :3], local_T[:, :3, 3] + xi[:, :3])


def _warm_starts(model, legs, history, idx, predicted):
    """The warm starts :meth:`ArmSimulator._nearest` tries: :func:`~octo_ros.sim.warm_start.along_motion`, the
    last poses, and the truncated pseudo-inverse steps (:func:`_pinv_step`, rcond 1e-2 .. 1e-5) from the last and
    from the extrapolated poses.

    :param model: the n segments' model.  :param legs: (n, 6), m.  :param history: the arm's :class:`PoseHistory`.
    :param idx: (n,) their 0-based positions in the arm.  :param predicted: (n, 4, 4) their extrapolated poses.
    :return: iterator of (n, 4, 4) warm starts.
    """
    last = history.T[idx]
    yield along_motion(model, legs, history.T_prev2[idx], history.T_prev[idx], last)
    yield last
    for start in (last, predicted):
        for rcond in (1e-2, 1e-3, 1e-4, 1e-5):
            yield _pinv_step(model, start, legs, rcond)
