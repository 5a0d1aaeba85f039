"""Latency compensation: predict the arm at the time a command will act (a Smith predictor).

In real time the command computed from the state at t_k reaches the actuators d ticks later and acts over
[t_a, t_a + dt), t_a = t_k + d dt. The controller therefore steps on the arm *predicted* at t_a, with t_a as
its reference time, so the command is for the interval it will actually act over.

Prediction (:class:`StatePredictor`). Every command names the pose it drives each segment to, pose (+) xi dt
(:attr:`~octo_ros.control.ControlOutput.local_T_next`, whose inverse kinematics are the set-points), from the
pose it was computed from, keyed by the tick it acts up to. The actuators execute the commands in flight, so
the arm at t_a is the arm measured at t_k moved by the moves of the commands acting in (t_k, t_a]:
p_a = p_k + sum (p_to - p_from), R_a = prod (R_to R_from^T) R_k per segment (the Smith predictor: the
measurement plus the model's response to what is in flight). Taking instead the pose predicted for t_a
corrected by the error at t_k against the pose predicted for t_k counts an error twice: with d = 1 the
prediction error then obeys e_{k+2} = e_{k+1} - e_k, on the unit circle, and near the fold it grew
1.6x per tick in this package's loop. The prediction never runs forward kinematics: its poses are the
commanded twists applied to the pose, so a segment at the fold stays on the branch it is heading for; a
forward kinematics of predicted legs from the current pose can land on the other branch (DESIGN.md
section 7: 4.2 mm rms and 47 mm max instead of 0.135 mm). The tip is predicted from the predicted local
poses and the base frame recovered from the measured tip (Eq. 15), G_T_0 = G_T_tip,k (chain(local_T_k))^-1.

Stability of the loop with delay (:func:`delay_gain_bound`). The discrete tip error with gain K, step dt
and a command acting d ticks late obeys e_{k+1} = e_k - K dt e_{k-d}, characteristic polynomial
z^(d+1) - z^d + K dt = 0. All roots lie inside the unit circle iff

    K dt < 2 sin(pi / (2 (2 d + 1)))        (d = 0: 2;  1: 1;  2: 0.618;  3: 0.445;  4: 0.347)

(the root leaves the circle at z = exp(i pi/(2d+1))). With the prediction on (and right) the controller
sees no delay and the bound is the undelayed K dt < 2 (ControllerConfig asks K dt < 1, where the loop does
not overshoot). The package runs K = 20 1/s at dt = 10 ms, K dt = 0.2: with the prediction on it is 10x
inside the bound; without it the loop stays stable up to d = 7 ticks (70 ms, :func:`max_stable_delay`),
but a stable delayed loop still lags the reference by d ticks of its motion, which prediction removes.

Latency itself is measured in ticks from stamps (:class:`LatencyEstimator`): the tick a command was computed
for and the tick the actuators first applied it.
"""
import itertools
import math
from typing import NamedTuple

import numpy as np

from octo_ros.kinematics.forward import QUICK_SOLVE, UnreachableLegsError
from octo_ros.kinematics.legs import leg_lengths
from octo_ros.kinematics.se3 import inv_T, make_T, prefix_products
from octo_ros.kinematics.so3 import exp_so3, log_so3

# --------------------------------------------------------------------------- stability bound

def delay_gain_bound(d):
    """Largest stable K dt of the delayed loop e_{k+1} = e_k - K dt e_{k-d}: 2 sin(pi / (2 (2 d + 1))).

    :param d: delay, whole ticks >= 0.
    :return: the bound on K dt (dimensionless); the loop is stable for 0 < K dt < bound.
    """
    d = int(d)
    if d < 0:
        raise ValueError(f"delay must be >= 0 ticks, got {d}")
    return 2.0 * math.sin(math.pi / (2.0 * (2 * d + 1)))


def delay_loop_roots(gain_dt, d):
    """Roots of the characteristic polynomial z^(d+1) - z^d + K dt of the delayed loop.

    :param gain_dt: K dt.  :param d: delay, ticks.
    :return: (d + 1,) complex roots; the loop is stable iff all have modulus < 1.
    """
    c = np.zeros(int(d) + 2)
    c[0] += 1.0
    c[1] -= 1.0
    c[-1] += gain_dt
    return np.roots(c)


def max_stable_delay(gain_dt, d_max=1000):
    """Largest delay d (ticks) for which the loop with gain K dt stays stable (-1 if none).

    :param gain_dt: K dt > 0.  :param d_max: search limit, ticks.
    :return: int d.
    """
    d = -1
    while d + 1 <= d_max and gain_dt < delay_gain_bound(d + 1):
        d += 1
    return d


# --------------------------------------------------------------------------- latency estimate

class ActTicks:
    """The tick each command acts from in real time, t_a = t_k + d dt, never before the last command's.

    d is the whole ticks from the state t_k to the arm's time now plus a tenth of a tick for the command's way
    (rounded down: the state the simulator will have published when the command gets there). The arm's time now
    is an estimate (the controller node extrapolates the simulator's /clock on the wall clock), and it can step
    back by a tick when a newer /clock arrives; a command stamped before the last one is from the past to the
    simulator, which refuses it with a warning (a one-process reach run at 10 ms). Such a step acts from the last
    command's tick instead: the simulator takes it as that command again and keeps the first.

    :param dt_ns: the tick, ns.
    """

    def __init__(self, dt_ns):
        self.dt_ns = int(dt_ns)
        self.reset()

    def reset(self):
        """Forget the last command (a restarted simulator: its clock went back)."""
        self.last_ns = -1

    def act_ns(self, ns, now_ns):
        """(t_a ns, d ticks of the estimate) for the state stamped ``ns``, with the arm's time ``now_ns`` (ns)."""
        d = max(0, (now_ns + self.dt_ns // 10 - ns) // self.dt_ns)
        act = max(ns + d * self.dt_ns, self.last_ns)
        self.last_ns = act
        return act, int(d)


class LatencyEstimator:
    """Command latency in whole ticks, from stamps: a running quantile over the last ``window`` samples.

    :param dt: tick, s.
    :param window: number of samples kept.
    :param quantile: in [0, 1]; 0.5 (median) ignores a minority of late or early outliers, higher values
        follow the slow tail.
    :param initial: estimate (ticks) before any sample.
    :param max_ticks: largest estimate (ticks); larger samples count as this.
    """

    def __init__(self, dt, window=50, quantile=0.5, initial=0, max_ticks=50):
        if not np.isfinite(dt) or dt <= 0:
            raise ValueError(f"dt must be a finite number > 0 s, got {dt!r}")
        if not 0.0 <= quantile <= 1.0:
            raise ValueError(f"quantile must be in [0, 1], got {quantile!r}")
        self.dt = float(dt)
        self.window = int(window)
        self.quantile = float(quantile)
        self.initial = int(initial)
        self.max_ticks = int(max_ticks)
        self.samples = []

    def add(self, t_computed, t_applied):
        """One sample: the command computed for (stamped with) the state at ``t_computed`` was first applied by
        the actuators over the step starting at ``t_applied``.

        :param t_computed: s.  :param t_applied: s.
        :return: the sample, ticks (rounded; negative samples are refused with ValueError).
        """
        d = int(round((float(t_applied) - float(t_computed)) / self.dt))
        if d < 0:
            raise ValueError(f"a command cannot act before its state: t_applied {t_applied} < t_computed {t_computed}")
        self.samples.append(min(d, self.max_ticks))
        del self.samples[:-self.window]
        return d

    @property
    def ticks(self):
        """The latency estimate d, whole ticks (``initial`` before any sample)."""
        if not self.samples:
            return self.initial
        # numpy.quantile's linear interpolation on the sorted whole-tick samples, in plain Python (a tenth of its
        # call cost, read at every state's report)
        s = sorted(self.samples)
        at = self.quantile * (len(s) - 1)
        lo = int(at)
        x = s[lo] if lo + 1 >= len(s) else s[lo] + (at - lo) * (s[lo + 1] - s[lo])
        return int(math.ceil(x - 1e-9))

    @property
    def seconds(self):
        """The estimate in seconds, d dt."""
        return self.ticks * self.dt


# --------------------------------------------------------------------------- prediction

def apply_displacements(local_T, moves):
    """Local poses moved by a sequence of per-segment displacements, each the motion from one pose to another.

    A move (T_from, T_to) moves segment i by p += p_to - p_from, R <- R_to R_from^T R (the motion of
    :func:`~octo_ros.control.apply_twists`: a twist xi dt is the move (T, T (+) xi dt)).

    :param local_T: (N, 4, 4) poses.  :param moves: iterable of ((N, 4, 4) T_from, (N, 4, 4) T_to).
    :return: (N, 4, 4) moved poses.
    """
    p = local_T[:, :3, 3].copy()
    R = local_T[:, :3, :3].copy()
    for T_from, T_to in moves:
        p += T_to[:, :3, 3] - T_from[:, :3, 3]
        R = T_to[:, :3, :3] @ (np.swapaxes(T_from[:, :3, :3], 1, 2) @ R)
    # back onto SO(3): one Newton step of the polar decomposition, X (3 I - X^T X) / 2. Without it the
    # round-off of R_to R_from^T compounds through the predictions the next commands are computed from
    # (it doubled every tick on a squat segment, and forward kinematics keeps a guess's skew)
    R = 1.5 * R - 0.5 * (R @ (np.swapaxes(R, 1, 2) @ R))
    return make_T(R, p)


#: a segment measured farther than this (m, its origin) from the pose the command for its tick put it at, with that
#: command's legs (within :data:`SAME_LEGS`, m), has the other pose of those legs (:meth:`StatePredictor._reconcile`)
OTHER_POSE = 1e-4
SAME_LEGS = 1e-9

#: the base frame recovered at two states may differ by this much (m: its origin, plus its turn times the arm's
#: length) before a report is taken for the other pose of its legs (:meth:`StatePredictor._reconcile`)
BASE_JUMP = 1e-4

#: a base frame recovered from the tip (Eq. 15) this far from the arm's mount (m, as :data:`BASE_JUMP` measures)
#: makes the segments within :data:`FOLD_BAND` h* of their fold or of their base plane candidates for a report on
#: another pose of their legs (:meth:`StatePredictor._unfold`); other poses are taken only where they bring the base
#: back within this distance
UNFOLD_ERROR = 1e-3
FOLD_BAND = 0.2
#: at most this many segments are taken for another pose at one state (:meth:`StatePredictor._unfold`; two where more
#: than 12 other poses are tried, one where more than 40, so that the picks stay a few hundred, ~2 ms)
UNFOLD_AT_ONCE = 3


def _base_error(G_T_0, length):
    """How far the base frame(s) recovered from the tip lie from the arm's mount, at the arm's scale: |p| + L0 * angle
    of R, m (as :meth:`StatePredictor._jump`), for the correction ``G_T_tip (chain)^-1`` of Eq. 15, the identity when
    the chain and the tip agree.

    :param G_T_0: (..., 4, 4).  :param length: L0, m.  :return: (...) m.
    """
    R = G_T_0[..., :3, :3]
    cos = np.clip((np.trace(R, axis1=-2, axis2=-1) - 1.0) / 2.0, -1.0, 1.0)
    return np.linalg.norm(G_T_0[..., :3, 3], axis=-1) + length * np.arccos(cos)


def _base_error_one(G_T_0, length):
    """:func:`_base_error` of one (4, 4) frame, on floats (a fifth of the array version's cost, at every state)."""
    (r00, _, _, x), (_, r11, _, y), (_, _, r22, z) = G_T_0[:3].tolist()
    cos = min(1.0, max(-1.0, (r00 + r11 + r22 - 1.0) / 2.0))
    return math.sqrt(x * x + y * y + z * z) + length * math.acos(cos)


class Prediction(NamedTuple):
    """The arm predicted at the time a command acts."""

    local_T: np.ndarray   #: (N, 4, 4) predicted local poses at t_a
    G_T_tip: np.ndarray   #: (4, 4) predicted tip pose at t_a
    tick: int             #: t_a / dt
    in_flight: int        #: number of ticks in (t_k, t_a] that a command in flight drives


class StatePredictor:
    """The Smith predictor's model of the arm: the measured state moved by its own commands in flight.

    Each command sent is remembered, keyed by the tick it acts up to, as its set-points and feed-forward and as
    the move it makes: from the pose it was computed from to the pose it drives the segment to (pose (+) xi dt,
    whose inverse kinematics are its set-points). The arm at t_a is predicted tick by tick from the arm
    measured at t_k: the legs as the actuators move them (``actuators``: "setpoints", the position actuators
    of :mod:`octo_ros.sim.actuator` reach an on-time set-point; "rates", legs += rates dt within v_max; or
    any model given as ``legs_after``), and each pose by
    forward kinematics warm-started from the previous pose moved by the command's move
    (:func:`apply_displacements`), as a segment finds its pose from its warm start. Where those legs have no
    pose the move itself is the prediction. With "setpoints" the legs end each tick on its set-points
    wherever they started, so the arm is at the pose the last command in flight drives it to: that pose is
    the prediction, with no forward kinematics (it is what they would find, to their tolerance).

    Where a report and the command for its tick are two poses with the same legs (the mirror through the base
    plane, the two sides of the fold), the tip decides which the arm has (:meth:`_reconcile`): a report that
    puts the base elsewhere is taken for the command's pose, one that agrees with the tip is kept and the
    segment predicted from it (the arm did not follow its command across the fold).

    Anchoring every prediction on the measurement carries an error measured at t_k (a lost or clamped
    command) once. Taking instead the pose predicted for t_a corrected by the error at t_k against the pose
    predicted for t_k counts it twice: with d = 1 the prediction error then obeys e_{k+2} = e_{k+1} - e_k, on
    the unit circle, and grew 1.6x per tick in the package's loop. Predicting by the moves alone (no forward
    kinematics) leaves the legs the actuators integrate; forward kinematics from the moved pose finds the
    pose those legs have, on the branch the segment is heading for.

    :param arm: :class:`~octo_ros.kinematics.ArmModel`.
    :param dt: tick, s.
    :param limits: :class:`~octo_ros.control.LegLimits` the actuators obey, or None.
    :param actuators: "setpoints" | "rates", how the legs follow a command.
    :param legs_after: callable(tick, legs, setpoints, rates) -> legs at ``tick`` from ``legs`` at tick - 1
        under a command delivered on time (replaces ``actuators``; e.g. a
        :class:`~octo_ros.sim.actuator.PositionActuators` emulation, which lives a layer above).
    """

    def __init__(self, arm, dt, limits=None, actuators="setpoints", legs_after=None):
        if actuators not in ("setpoints", "rates"):
            raise ValueError(f"actuators must be 'setpoints' or 'rates', got {actuators!r}")
        self.arm = arm
        self.dt = float(dt)
        self.limits = limits
        self.actuators = actuators
        self.legs_after = legs_after
        # counts of the run (not forgotten by reset): segment-states whose report, the other pose of its command's
        # legs, became the command's, and that kept it and were predicted from the report (:meth:`_reconcile`)
        self.corrected = 0
        self.followed = 0
        self.reset()

    def reset(self):
        """Forget every command (and the last base frame)."""
        self._base = None   # the base frame recovered at the last prediction (Eq. 15)
        #: {0-based segment: (4, 4) pose} the reports of the last prediction taken for another pose of their legs
        #: (:meth:`_reconcile`): what the controller tells those segments (their pose_hint)
        self.taken = {}
        self.sent = {}   # tick -> (from (N, 4, 4), to (N, 4, 4), setpoints (N, 6), rates (N, 6))

    def tick_of(self, t):
        """The tick number of a time, round(t / dt)."""
        return int(round(float(t) / self.dt))

    def remember(self, tick, local_T_from, local_T_to, setpoints, rates):
        """A command was sent that acts over the tick ending at ``tick`` (replacing an older one for it).

        :param tick: int.  :param local_T_from: (N, 4, 4) pose it was computed from (at tick - 1).
        :param local_T_to: (N, 4, 4) pose it drives the arm to.  :param setpoints: (N, 6) its set-points, m.
        :param rates: (N, 6) its feed-forward, m/s.
        """
        self.sent[int(tick)] = tuple(np.array(x, dtype=float) for x in (local_T_from, local_T_to, setpoints, rates))

    def _legs_after(self, tick, legs, setpoints, rates):
        """Legs at ``tick`` from ``legs`` at tick - 1 under a command delivered on time."""
        if self.legs_after is not None:
            return self.legs_after(tick, legs, setpoints, rates)
        if self.actuators == "setpoints":
            return setpoints      # the position actuators reach an on-time set-point within v_max
        lim = self.limits
        nxt = legs + (rates if lim is None else np.clip(rates, -lim.v_max, lim.v_max)) * self.dt
        if lim is not None:       # a leg moving past a length limit stops there (ArmSimulator.step)
            nxt = lim.clamp_lengths(legs, nxt)[0]
        return nxt

    def predict(self, t_k, local_T_k, G_T_tip_k, t_a, then=None):
        """The arm at t_a >= t_k from the state measured at t_k and the commands in flight.

        :param t_k: time of the measurement, s.  :param local_T_k: (N, 4, 4) measured local poses.
        :param G_T_tip_k: (4, 4) measured tip pose.  :param t_a: time the next command will act from, s.
        :param then: a later time t_b >= t_a, s, or None: the arm there as well, from the same measurement (a
            measurement is reconciled with its command once: :meth:`_reconcile` keeps count, and the command for
            t_k is forgotten once it is in a measurement).
        :return: a :class:`Prediction` (the measurement itself when no command in flight acts before t_a); with
            ``then``, the pair (at t_a, at t_b).
        """
        k, a = self.tick_of(t_k), self.tick_of(t_a)
        wanted = [a] if then is None else [a, self.tick_of(then)]
        if a < k or wanted[-1] < a:
            raise ValueError(f"need t_k <= t_a <= then, got t_k = {t_k}, t_a = {t_a}, then = {then}")
        at_k = self.sent.get(k)
        for j in [j for j in self.sent if j <= k]:
            del self.sent[j]      # already in the measurement
        local_T_k = np.asarray(local_T_k, dtype=float)
        G_T_tip_k = np.asarray(G_T_tip_k, dtype=float)
        ticks = sorted(j for j in self.sent if j <= wanted[-1])
        preds = []
        local_T_k, G_T_0, other = self._reconcile(local_T_k, G_T_tip_k, at_k)
        if not ticks:
            preds = [Prediction(local_T_k.copy(), G_T_tip_k.copy(), w, 0) for w in wanted]
            return preds[0] if then is None else tuple(preds)
        arm = self.arm
        if self.legs_after is None and self.actuators == "setpoints":
            # the legs reach each on-time set-point wherever they start, and the set-points are the inverse
            # kinematics of the pose the command drives the arm to: the arm is at that pose of the last tick
            # (what forward kinematics of the set-points from the moved pose finds, to its tolerance)
            for w in wanted:
                before = [j for j in ticks if j <= w]
                if not before:
                    preds.append(Prediction(local_T_k.copy(), G_T_tip_k.copy(), w, 0))
                    continue
                T = self.sent[before[-1]][1].copy()
                if len(other):
                    T[other] = self._from_measured(other, local_T_k, before)
                preds.append(Prediction(T, G_T_0 @ arm.chain(T)[-1], w, len(before)))
            return preds[0] if then is None else tuple(preds)
        T = local_T_k
        legs = arm.leg_lengths(T)
        done = 0
        for w in wanted:
            for j in ticks[done:]:
                if j > w:
                    break
                T_from, T_to, setpoints, rates = self.sent[j]
                guess = apply_displacements(T, ((T_from, T_to),))
                legs = self._legs_after(j, legs, setpoints, rates)
                try:
                    T = arm.forward_local(legs, guess=guess)
                except UnreachableLegsError:
                    T, legs = guess, arm.leg_lengths(guess)
                done += 1
            preds.append(Prediction(T, G_T_0 @ arm.chain(T)[-1], w, done))
        return preds[0] if then is None else tuple(preds)

    def _reconcile(self, local_T_k, G_T_tip_k, at_k):
        """The reported poses at t_k against the command that set their legs: the base frame recovered from the
        measured tip through the reported chain (Eq. 15), G_T_0 = G_T_tip,k (chain(local_T_k))^-1, and the
        segments whose measured pose is the other pose of the command's legs.

        Six legs do not always fix a pose: the mirror image through the base plane has the same legs, and so do
        two poses on either side of the fold (DESIGN.md). A segment whose legs are those the command for t_k set
        (to :data:`SAME_LEGS`) and whose pose is not the command's (by more than :data:`OTHER_POSE`) is one of:

        - *a report on the wrong pose*: its node, across ticks it never saw in real time, solved its legs onto
          the other pose (a segment pressed to a few mm crossing its base plane, one at the fold height). Then the
          base frame recovered through its report jumps (the base does not move; by more than :data:`BASE_JUMP`
          since the last state) and the command's pose brings it back: the command's pose is taken, one segment
          at a time, the one that brings the base nearest the last one first, while that brings it nearer.
        - *an arm that did not follow the command*: the segment, asked to cross the fold in one step, stayed on
          its side with the command's legs. The report is right and consistent with the tip: it stays, and the
          segment is predicted from it (:meth:`_from_measured`); predicted as the command's pose, the controller's
          arm had left the measured one for good (a real-time switching run of the ellipse, N = 20, dt = 10 ms: a
          segment 135.9 mm tall commanded to 130.8 mm, fold 133.3 mm, for 84 states, every report right; README,
          "Real time").

        Where every report is the command's pose (every step whose command came on time) it costs one comparison.

        :param local_T_k: (N, 4, 4) reported local poses.  :param G_T_tip_k: (4, 4) measured tip pose.
        :param at_k: the command remembered for t_k (pose from, pose to, set-points, rates), or None.
        :return: ((N, 4, 4) local poses, (4, 4) G_T_0, (k,) 0-based indices of the segments to predict from the
            measurement).
        """
        arm = self.arm
        reported = local_T_k
        G_T_0 = G_T_tip_k @ inv_T(arm.chain(local_T_k)[-1])
        other = np.empty(0, dtype=int)
        if at_k is not None:
            far = np.flatnonzero(np.abs(local_T_k[:, :3, 3] - at_k[1][:, :3, 3]).max(axis=1) > OTHER_POSE)
            if len(far):
                legs = arm.leg_lengths(local_T_k)[far]
                other = far[np.abs(legs - at_k[2][far]).max(axis=1) <= SAME_LEGS]
        last = self._base
        if len(other) and last is not None:
            jump = self._jump(G_T_0, last)
            todo = set(other.tolist())
            while todo and jump > BASE_JUMP:
                tries = {}
                for i in todo:
                    T = local_T_k.copy()
                    T[i] = at_k[1][i]
                    base = G_T_tip_k @ inv_T(arm.chain(T)[-1])
                    tries[i] = (self._jump(base, last), T, base)
                i = min(tries, key=lambda j: tries[j][0])
                if tries[i][0] >= jump:
                    break
                jump, local_T_k, G_T_0 = tries[i]
                todo.discard(i)
                self.corrected += 1
            other = np.array(sorted(todo), dtype=int)
        if _base_error_one(G_T_0, arm.length0) > UNFOLD_ERROR:
            local_T_k, G_T_0, unfolded = self._unfold(local_T_k, G_T_tip_k, G_T_0, None if at_k is None else at_k[1])
            self.followed += len(np.setdiff1d(other, unfolded))
            other = np.union1d(other, unfolded).astype(int)
        else:
            self.followed += len(other)
        # taken for their other pose by either test (a new array then): candidates of _unfold at the next state
        if local_T_k is reported:
            self.taken = {}
        else:
            taken = np.flatnonzero(np.abs(local_T_k[:, :3, 3] - reported[:, :3, 3]).max(axis=1) > 0.0)
            self.taken = {i: local_T_k[i].copy() for i in taken.tolist()}
        self._base = G_T_0
        return local_T_k, G_T_0, other

    def _unfold(self, local_T_k, G_T_tip_k, G_T_0, commanded=None):
        """Reports on another pose of their legs that their commands agree with, told by the tip: the arm's base,
        recovered from the measured tip through the reported chain (Eq. 15), lies more than :data:`UNFOLD_ERROR`
        from the arm's mount, and some segments' other poses bring it back within that distance.

        The other poses tried: across the fold (:meth:`~octo_ros.kinematics.ArmModel.across_fold`) for a segment
        within :data:`FOLD_BAND` h* of its fold height, reflected through its base plane
        (:meth:`~octo_ros.kinematics.ArmModel.reflected`) for one within that distance of it, both for a segment
        taken at the last state (its node may have gone on with the other pose beyond the band), and the pose of the
        reported legs nearest to the pose the command for this tick drove the segment to (``commanded``: a squashed,
        sheared segment's legs have more than two poses). Every pick of up to :data:`UNFOLD_AT_ONCE` segments is
        tried at once (one batched chain); the pick that brings the base nearest is taken if it brings it within
        :data:`UNFOLD_ERROR`, else none (a pick that explains only part of the tip is as likely wrong: taking the
        best half-way pick lost a real-time reach). Several segments are needed together where their errors move
        the base in opposite ways (one process per node, the line: segments 1 and 2 13 and 14 mm from their truth,
        the base 21 mm off, 6 mm with either taken alone, 0 with both).

        Why: near the fold the legs move little while the pose moves much, and a segment node that did not see
        every tick cannot tell from its legs which way the arm went across ticks it missed. One process per node at
        dt = 20 ms, the line: segment 1 went 126.4, 130.7, 134.9, 134.0, 130.7 mm (fold 133.3 mm) over ticks
        0.22-0.30 s, its node saw 0.22, 0.26 and 0.30 and took 135.8 mm at 0.30, the other pose of the same legs;
        the controller commanded from that report, so that the test against the command had nothing to find, and the
        two branches went apart: the tip missed its reference by 17 mm at the end of the run. A segment taken is
        predicted from its other pose (:meth:`_from_measured`), and told (:attr:`taken`, the controller's
        pose_hint), so that its node goes on from there.

        :param commanded: (N, 4, 4) the poses the command for this tick drove the segments to, or None.
        :return: ((N, 4, 4) local poses, (4, 4) G_T_0, (k,) 0-based indices of the segments taken).
        """
        arm = self.arm
        h_star = arm.fold_height()
        band = FOLD_BAND * h_star
        sticky = np.zeros(arm.N, dtype=bool)
        sticky[list(self.taken)] = True     # taken at the last state: its node may have gone on beyond the band
        options = []                        # (segment, its other pose)
        near = np.flatnonzero((np.abs(arm.heights(local_T_k) - h_star) <= band) | sticky)
        if len(near):
            other, found = arm.subset(near).across_fold(local_T_k[near])
            options += list(zip(near[found].tolist(), other[found]))
        flat = np.flatnonzero((np.abs(local_T_k[:, 2, 3]) <= band) | sticky)
        if len(flat):
            options += list(zip(flat.tolist(), arm.reflected(local_T_k[flat])))
        if commanded is not None:
            # the pose of the reported legs nearest the one the command for this tick drove to: a squashed, sheared
            # segment's legs have more poses than these two (reach: a segment at z = 7.8 mm reported at 0.6 mm)
            far = np.flatnonzero(np.abs(commanded[:, :3, 3] - local_T_k[:, :3, 3]).max(axis=1) > OTHER_POSE)
            if len(far):
                sub = arm.subset(far)
                T, ok = sub.forward_local_where(sub.leg_lengths(local_T_k[far]), commanded[far], **QUICK_SOLVE)
                moved = ok & (np.abs(T[:, :3, 3] - local_T_k[far, :3, 3]).max(axis=1) > OTHER_POSE)
                options += list(zip(far[moved].tolist(), T[moved]))
        if not options:
            return local_T_k, G_T_0, np.empty(0, dtype=int)
        segment_of = [i for i, _ in options]
        at_once = UNFOLD_AT_ONCE if len(options) <= 12 else min(UNFOLD_AT_ONCE, 2) if len(options) <= 40 else 1
        picks = [pick for n in range(1, at_once + 1)
                 for pick in itertools.combinations(range(len(options)), n)
                 if len({segment_of[j] for j in pick}) == n]
        T = np.broadcast_to(local_T_k, (len(picks),) + local_T_k.shape).copy()
        for c, pick in enumerate(picks):
            for j in pick:
                T[c, options[j][0]] = options[j][1]
        tip = prefix_products(np.moveaxis(T, 1, 0))[-1]     # the chain of every pick at once
        base = G_T_tip_k @ inv_T(arm.G_T_0 @ tip)
        e = _base_error(base, arm.length0)
        c = int(np.argmin(e))
        if not e[c] <= UNFOLD_ERROR:         # no pick explains the tip: none is taken
            return local_T_k, G_T_0, np.empty(0, dtype=int)
        taken = sorted(segment_of[j] for j in picks[c])
        self.corrected += len(taken)
        return T[c], base[c], np.array(taken, dtype=int)

    def _from_measured(self, idx, local_T_k, ticks):
        """The predicted poses of segments ``idx`` that are not where the commands put them: the pose of the last
        command's set-points (the legs reach them) nearest the measured pose moved by the commands' moves since
        (:func:`apply_displacements`), by forward kinematics (quick); that moved pose where those legs have none.

        :param idx: (k,) 0-based segment indices.  :param local_T_k: (N, 4, 4) measured at t_k.
        :param ticks: the ticks in flight, in order.
        :return: (k, 4, 4).
        """
        guess = apply_displacements(local_T_k[idx], [(self.sent[j][0][idx], self.sent[j][1][idx]) for j in ticks])
        try:
            return self.arm.subset(idx).forward_local(self.sent[ticks[-1]][2][idx], guess=guess, **QUICK_SOLVE)
        except UnreachableLegsError:
            return guess

    def _jump(self, A, B):
        """How far two base frames lie apart at the arm's scale: |p_A - p_B| + L0 * angle(R_A R_B^T), m."""
        turn = np.linalg.norm(log_so3(A[:3, :3] @ B[:3, :3].T))
        return float(np.linalg.norm(A[:3, 3] - B[:3, 3]) + self.arm.length0 * turn)


class Command(NamedTuple):
    """A latency-compensated command: H set-points (t*_h, Q*_h, v_h), h = 1..H, and what it was computed from."""

    output: object          #: the :class:`~octo_ros.control.ControlOutput` of the step (reference time t_a)
    t_act: float            #: t_a, the time the command acts from, s
    stamps: np.ndarray      #: (H,) t_a + h dt, the times the set-points are for, s
    setpoints: np.ndarray   #: (H, N, 6) leg set-points Q*_h = IK(pose_h), m
    rates: np.ndarray       #: (H, N, 6) feed-forward rates v_h, m/s (v_1 = the output's leg rates)
    poses: np.ndarray       #: (H, N, 4, 4) poses the set-points are the inverse kinematics of
    prediction: Prediction  #: the arm predicted at t_a the output was computed from


def later_points(arm, local_T_1, legs_1, twists, trend, count, dt, limits=None, moving=None):
    """Points 2 .. count + 1 of a command (:class:`LatencyCompensator`): from the first point's poses, each step
    applies the twists along their trend, xi + h (xi - xi_prev) at point h + 1 (``trend`` None: the twists
    again), until a step would move a leg faster than v_max; from that step on the twists again. With ``moving``,
    only the first ``moving`` of them move; the others hold the last moving one (the reference ends there).

    The same poses and legs, bit for bit, as stepping :func:`~octo_ros.control.resolution.apply_twists` and
    :meth:`~octo_ros.kinematics.ArmModel.leg_lengths` point by point; the rotations of every point and the legs of
    all of them are computed in one batched call each (the horizon is most of a real-time control step's own cost
    besides the resolution).

    :param arm: :class:`~octo_ros.kinematics.ArmModel`.  :param local_T_1: (N, 4, 4) the first point's poses.
    :param legs_1: (N, 6) its set-points, m.  :param twists: (N, 6) the step's twists, linear first.
    :param trend: (N, 6) xi - xi_prev, or None.  :param count: points to add (H - 1).  :param dt: s.
    :param limits: the leg limits (v_max), or None.  :param moving: points that move (0..count), or None (all).
    :return: ((count, N, 4, 4) poses, (count, N, 6) legs).
    """
    N = arm.N
    if moving is not None and moving < count:
        poses, legs = later_points(arm, local_T_1, legs_1, twists, trend, max(int(moving), 0), dt, limits)
        still_T, still_legs = (poses[-1], legs[-1]) if len(poses) else (local_T_1, legs_1)
        return (np.concatenate([poses, np.broadcast_to(still_T, (count - len(poses),) + still_T.shape)]),
                np.concatenate([legs, np.broadcast_to(still_legs, (count - len(legs),) + still_legs.shape)]))
    poses = np.empty((count, N, 4, 4))
    legs = np.empty((count, N, 6))
    if count == 0:
        return poses, legs
    done = 0
    if trend is not None:
        X = np.stack([twists + h * trend for h in range(1, count + 1)])
        _walk(arm, local_T_1, X, dt, poses)
        legs[:] = _stacked_legs(arm, poses)
        if limits is not None:
            step = np.abs(np.diff(np.concatenate([legs_1[None], legs]), axis=0)).max(axis=(1, 2))
            fast = np.flatnonzero(step > limits.v_max * dt)
            done = count if not len(fast) else int(fast[0])    # the trend would outrun the legs: the twists again
        else:
            done = count
    if done < count:
        start = local_T_1 if done == 0 else poses[done - 1]
        X = np.broadcast_to(twists, (count - done,) + twists.shape)
        _walk(arm, start, X, dt, poses[done:])
        legs[done:] = _stacked_legs(arm, poses[done:])
    return poses, legs


#: largest change of a segment's twists from one step to the next, relative to the twists, for which the later
#: points of a command follow their trend (:func:`smooth_trend`); the FK warm start's rule
#: (:data:`octo_ros.sim.warm_start.SMOOTH_RATIO`)
TREND_RATIO = 0.25


#: the most ticks back a step's twists give the later points' trend (:class:`LatencyCompensator`): two when the
#: latency estimate fell by one (no step for the tick before), three when it fell by two
TREND_GAP = 3


def smooth_trend(twists, twists_prev):
    """The trend xi_a - xi_{a-1} of each segment whose twists changed smoothly, 0 (the twists again) elsewhere;
    None where no segment's did.

    A segment counts as smooth when |d v| + |d w| <= :data:`TREND_RATIO` (|v| + |w|), v and w the linear and
    angular parts of its twists (m/s and rad/s summed, as the FK warm start sums metres and radians) and d the
    change since the last step. Where the task jumps (a switching controller's new waypoint, a start from rest,
    a held segment let go) the change is as large as the twists, and the trend would extrapolate the jump: point
    h + 1 would drive the segment by (h + 1) times the new twists. A command that came late right after a
    waypoint switch then drove the tip off at speed (switching, N = 20, dt = 10 ms, one process, the ellipse: the
    tip 0.84 m from its waypoint 60 ms after the switch, 0.46 m before; README, "Real time"). The trend of a smooth
    motion (the reference's curvature, a switching controller's exponential approach at K dt = 0.2) is kept.

    :param twists: (N, 6) this step's twists xi_a, linear first.  :param twists_prev: (N, 6) the last step's.
    :return: (N, 6) the trend, or None.
    """
    twists = np.asarray(twists, dtype=float)
    d = twists - twists_prev
    size = np.linalg.norm(twists[:, :3], axis=1) + np.linalg.norm(twists[:, 3:], axis=1)
    change = np.linalg.norm(d[:, :3], axis=1) + np.linalg.norm(d[:, 3:], axis=1)
    smooth = change <= TREND_RATIO * size
    if not smooth.any():
        return None
    d[~smooth] = 0.0
    return d


def _walk(arm, local_T, X, dt, out):
    """out[h] = apply_twists(out[h - 1], X[h], dt), out[-1] = local_T: the exponentials in one call."""
    E = exp_so3(X[..., 3:] * dt)
    prev = local_T
    for h in range(len(X)):
        np.matmul(E[h], prev[:, :3, :3], out=out[h, :, :3, :3])
        out[h, :, :3, 3] = prev[:, :3, 3] + X[h, :, :3] * dt
        out[h, :, 3] = (0.0, 0.0, 0.0, 1.0)
        prev = out[h]


def _stacked_legs(arm, poses):
    """Leg lengths of (k, N, 4, 4) poses of the arm's N segments in one call: (k, N, 6)."""
    k = len(poses)
    alpha = arm.alpha if np.ndim(arm.alpha) == 0 else np.tile(arm.alpha, k)
    flat = leg_lengths(poses.reshape(-1, 4, 4), np.tile(arm.c, k), alpha, arm.A_hat, arm.B_hat)
    return flat.reshape(k, arm.N, 6)


class LatencyCompensator:
    """An :class:`~octo_ros.control.ArmController` stepped on the arm predicted at the time its command acts.

    Each :meth:`step` predicts the arm at t_a = t_k + latency from the measurement at t_k and the commands in
    flight (:class:`StatePredictor`), steps the controller at the reference time t_a on that prediction, and
    returns the set-points for t_a + dt (and, with ``horizon`` H > 1, for t_a + 2 dt ... t_a + H dt, so that a
    later set-point covers a lost or late command). With latency 0 it is the controller itself (lock-step).

    The later points continue the twists along their own trend: point h + 1 drives the arm by the twists
    xi_a + h (xi_a - xi_b) / (a - b), xi_b those of the newest step for an earlier tick b >= a - :data:`TREND_GAP`
    (kept per tick), for each segment whose twists changed smoothly (:func:`smooth_trend`; else, where no step was
    for those ticks, and where that would move a leg faster than v_max, by xi_a again). Per tick, not the last step:
    when the latency estimate falls by a tick, two steps are for the same tick a (the answer to state k - 1, delayed
    a tick, and the answer to state k) and none for the tick before, and the trend was none for both. Their later
    points applied the twists again, and a tick that then ran on a second point missed by O(dt^2) of the reference's
    acceleration: 0.65-0.77 mm on the ellipse at 20 ms, three times in one two-process run (``python
    scripts/launch_arm.py --realtime --processes split --controller tracking --dt 0.02 --record DIR``, its bag;
    ``test/test_latency.py``). In real time a state whose chain comes too late for
    the next tick is answered for the tick after (``delay_ticks`` 1), and the tick between runs on the previous
    command's second point: with the twists applied again, each such step cost the ellipse's tracking ~0.05 mm
    rms at dt = 20 ms (0.0014, 0.046 and 0.168 mm with 1, 2 and 9 such steps, the first in the approach); the
    trend follows the reference's curvature to O(dt^3).

    :param controller: the :class:`~octo_ros.control.ArmController` (its config.dt is the tick).
    :param latency: ticks d between the state and the start of the interval its command acts over (or a
        :class:`LatencyEstimator`, read at every step).
    :param horizon: H, set-points per command (>= 1).
    :param actuators: "setpoints" | "rates", how the actuators follow a command (:class:`StatePredictor`).
    :param legs_after: the actuators' model for the predictor (:class:`StatePredictor`), or None.
    :param start_margin: M, ticks the tracking reference waits at its start point once the tip is there (real
        time; 0: none, lock-step). The reference leaves its start point at full speed, and the commands before it
        regulate there, their later points at rest: a first tracking command that came after its tick left the
        arm a tick of the reference behind for a state (17.8 mm on the ellipse at 10 ms; one such state is ~0.9 mm
        of a run's rms). With M, the step that finds the tip at the start point at t_a starts the reference at
        t_b = t_a + M dt, and its command holds the start for M points and then carries the first tracking step,
        computed at t_b on the arm predicted there; so does every step for a tick before t_b, from its newer
        state (a step more than H - 1 ticks before t_b holds for all its points). A command up to M ticks late then
        costs nothing.
    """

    def __init__(self, controller, latency=0, horizon=1, actuators="setpoints", legs_after=None, start_margin=0):
        self.controller = controller
        self.dt = float(controller.config.dt)
        self.latency = latency
        self.horizon = int(horizon)
        if self.horizon < 1:
            raise ValueError(f"horizon must be >= 1 set-point, got {horizon!r}")
        self.start_margin = int(start_margin)
        if self.start_margin < 0:
            raise ValueError(f"start_margin must be >= 0 ticks, got {start_margin!r}")
        self.predictor = StatePredictor(controller.arm, self.dt, controller.config.limits, actuators, legs_after)
        self.reset()

    def reset(self):
        """Forget the commands in flight (the controller's own progress is reset by controller.reset())."""
        self.predictor.reset()
        self._twists_at = {}     # tick a -> (N, 6) twists of the newest step for it (the later points' trend)
        self._start_tick = None  # the tick the tracking reference starts at, while steps are for ticks before it

    @property
    def delay(self):
        """Current latency estimate, ticks."""
        lat = self.latency
        return int(lat.ticks) if isinstance(lat, LatencyEstimator) else int(lat)

    def step(self, t, G_T_tip, local_T, locked=None, t_act=None):
        """One control step on the arm predicted at t_a.

        :param t: time of the measurement t_k, s.  :param G_T_tip: (4, 4) measured tip pose.
        :param local_T: (N, 4, 4) measured local poses.
        :param locked: (N,) bool, segments held still, or None.
        :param t_act: t_a, s (default t_k + delay dt).
        :return: a :class:`Command`; set-points of a stopped or done output hold the predicted poses.
        """
        dt = self.dt
        t_a = t + self.delay * dt if t_act is None else float(t_act)
        local_T = np.asarray(local_T, dtype=float)
        if local_T.shape != (self.controller.arm.N, 4, 4) or not np.all(np.isfinite(local_T)) \
                or not np.all(np.isfinite(G_T_tip)):
            out = self.controller.step(t_a, G_T_tip, local_T, locked=locked)   # stops with its reason
            pred = Prediction(local_T, np.asarray(G_T_tip, dtype=float), self.predictor.tick_of(t_a), 0)
            self.predictor.taken = {}
        else:
            a, start = self.predictor.tick_of(t_a), self._start_tick
            if start is not None and a >= start:
                start = self._start_tick = None
            if start is None and self.start_margin and self.controller.phase == "regulating":
                pred, later = self.predictor.predict(t, local_T, G_T_tip, t_a, then=t_a + self.start_margin * dt)
                ctrl = self.controller
                if ctrl.starts_tracking(pred.G_T_tip[:3, 3]) and ctrl.starts_tracking(later.G_T_tip[:3, 3]):
                    start = a + self.start_margin       # the reference waits there (start_margin)
            elif start is not None:                      # a step for a tick of the wait: the start from newer news
                pred, later = self.predictor.predict(t, local_T, G_T_tip, t_a, then=start * dt)
            else:
                pred = self.predictor.predict(t, local_T, G_T_tip, t_a)
            if start is not None:
                self._start_tick = start
                out = self.controller.step(start * dt, later.G_T_tip, later.local_T, locked=locked)
                return self._plan(out, t_a, later, wait=start - a)
            out = self.controller.step(t_a, pred.G_T_tip, pred.local_T, locked=locked)
        return self._plan(out, t_a, pred)

    def _moving_after(self, t_a, count):
        """How many of a command's ``count`` later points move: those for ticks within the tracking reference (a
        tracking step's later points for ticks past its end hold the pose the reference ends at), else all (None).

        The reference stops at its end point at full speed, and the step after it (done) holds; when that answer
        came after its tick, the actuators followed the last tracking command's second point, the motion continued,
        and the arm stayed a tick of the reference past its end (35.6 mm on the ellipse at 20 ms, a two-process
        run's bag: README, "Real time")."""
        left = self.controller.reference_left(t_a)
        if left is None:
            return None
        # point 1 is for t_a + dt, later point h for t_a + (h + 1) dt: it moves while that is within the reference
        return int(min(count, max(0, math.floor(left / self.dt - 1.0 + 1e-6))))

    def _plan(self, out, t_a, pred, wait=0):
        """The command of the step ``out``: H points for t_a + dt ... t_a + H dt. With ``wait`` w > 0 (the start of
        tracking, ``start_margin``), ``out`` is the step at t_b = t_a + w dt on the arm ``pred`` predicted there:
        the first w points hold that pose, the others are the step's (none of them when w >= H)."""
        dt, H, arm = self.dt, self.horizon, self.controller.arm
        a = self.predictor.tick_of(t_a)
        stamps = (a + np.arange(1, H + 1)) * dt
        if out.leg_setpoints is None:
            nan = np.full((H, arm.N, 6), np.nan)
            return Command(out, t_a, stamps, nan, np.zeros_like(nan), np.full((H, arm.N, 4, 4), np.nan), pred)
        w = int(wait)
        if w >= H:                        # the wait outlasts the command: it holds
            still = np.repeat(arm.leg_lengths(pred.local_T)[None], H, axis=0)
            poses = np.repeat(pred.local_T[None], H, axis=0)
            for h in range(H):
                self.predictor.remember(a + h + 1, pred.local_T, pred.local_T, still[h], np.zeros_like(still[h]))
            return Command(out, t_a, stamps, still, np.zeros_like(still), poses, pred)
        b = a + w                         # the tick the step's own motion acts from
        kept = {tick: xi for tick, xi in self._twists_at.items() if b - TREND_GAP <= tick < b}
        trend = None
        if kept and out.twists is not None:
            c = max(kept)                 # the trend per tick from the newest earlier tick with a step
            xi = np.asarray(out.twists, dtype=float)
            trend = smooth_trend(xi, kept[c] if b - c == 1 else xi - (xi - kept[c]) / (b - c))
        self._twists_at = kept
        if out.twists is not None:
            self._twists_at[b] = np.array(out.twists, dtype=float)
        count = H - w - 1
        later, later_legs = later_points(arm, out.local_T_next, out.leg_setpoints, out.twists, trend, count, dt,
                                         self.controller.config.limits, self._moving_after(b * dt, count))
        still = arm.leg_lengths(pred.local_T) if w else None
        poses = [pred.local_T] * w + [out.local_T_next] + list(later)
        setpoints = [still] * w + [out.leg_setpoints] + list(later_legs)
        rates = [np.zeros_like(out.leg_rates)] * w + [out.leg_rates] + [
            (setpoints[h] - setpoints[h - 1]) / dt for h in range(w + 1, H)]
        froms = [pred.local_T] + poses[:-1]
        for h in range(H):
            self.predictor.remember(a + h + 1, froms[h], poses[h], setpoints[h], rates[h])
        return Command(out, t_a, stamps, np.stack(setpoints), np.stack(rates), np.stack(poses), pred)
