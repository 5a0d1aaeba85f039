"""One segment's proprioception: its local pose from its own six legs, warm-started as the simulator does.

A segment node solves the forward kinematics of its one segment once per state. The math is the
simulator's (:meth:`~octo_ros.kinematics.ArmModel.forward_local` from the :func:`~.warm_start.extrapolate`
of the last three poses), so that the segment's pose is the simulator's to the solver's tolerance, but on
(4, 4) arrays of one segment, through the unbatched Newton fast path
(:func:`~octo_ros.kinematics.forward_single.solve_pose`, on floats), without the batched validation and
wrapping (``scripts/bench.py``, "one segment's FK": 52 us a state against the general call's 61 us). Where the
fast path hands over (a step to shorten, no convergence in a few iterations), the general solver runs from
the same guess, with its line search, least-squares fallback and
:class:`~octo_ros.kinematics.forward.UnreachableLegsError`; where that fails too, the solve walks the chord from
the last legs (:meth:`Proprioception._along_chord`), as the simulator does for legs near the fold.
"""
import json
import math
import os
from pathlib import Path

import numpy as np

from octo_ros.kinematics.forward import LEG_TOL, QUICK_HALVINGS, QUICK_ITER, QUICK_SOLVE, UnreachableLegsError
from octo_ros.kinematics.forward_single import _amax, join_pose, layout_rows, solve_pose, split_pose

from .warm_start import _extrapolate_one, extrapolate_timed, gap_ratio

__all__ = ["PATIENT_SOLVE", "PoseMemory", "Proprioception"]

#: the last search of a lost segment (:meth:`Proprioception._recover`): Newton's 40 iterations with the quick solve's
#: line search and no least squares, not given up on slow convergence (the quick solve's ``slow_ratio``)
PATIENT_SOLVE = dict(fallback=False, max_iter=40, max_halvings=QUICK_HALVINGS)


class Proprioception:
    """The local pose i-1_T_i of one segment from its leg lengths (Eq. 3 and 7 inverted by Newton).

    :param model: the one-segment :class:`~octo_ros.kinematics.ArmModel` (``arm.subset(i - 1)``).
    :param realtime: the simulator steps in real time: solve as its real-time step does (:meth:`solve`).
    """

    def __init__(self, model, realtime=False):
        if model.N != 1:
            raise ValueError(f"Proprioception is for one segment, got a model of {model.N}")
        self.model = model
        self.realtime = bool(realtime)
        self._home = model.home_local_T()[0]
        self._c = float(model.c[0])
        self._alpha = float(model.alpha)
        self._layout = layout_rows(model.A_hat, model.B_hat)      # the joint layouts as solve_pose takes them
        self._fold = float(model.fold_height()[0])
        # the home pose pressed to a third of the fold height, above and below the base plane: starts of the last
        # search of a lost segment (_recover), for legs of a squashed, sheared segment
        self._squashed = []
        for z in (self._fold / 3.0, -self._fold / 3.0):
            T = self._home.copy()
            T[2, 3] = z
            self._squashed.append(T)
        self.hints = 0                   # pose hints received while lost (:meth:`hint`)
        self.from_hint = 0               # poses found with a hint (its fast path, or a search that had one)
        self.corrections = 0             # motions replaced by the controller's word (:meth:`correct`)
        self.reset()

    #: substeps of the chord fallback (:meth:`_along_chord`), as the simulator's ``ArmSimulator.CHORD_STEPS``
    CHORD_STEPS = 8

    def reset(self):
        """Forget the motion: the next solve starts from the home pose, as at t = 0."""
        self.T = self.T_prev = self.T_prev2 = None
        self.failures = 0                # states since the last pose kept that got none (0: not lost)
        self._lost = None                # the error of the first of them
        self.stamps = None               # (t_prev2, t_prev, t) of the three poses kept, or None (not given)
        self.legs = None                 # the legs of the last pose kept (for the chord fallback)
        self._kept_legs = (None, None, None)   # the legs of the three poses kept, as ``stamps`` (for correct)
        self._start = None
        self._hint = None                # (4, 4) where the controller believes this lost segment is (hint)

    def start_from(self, T):
        """The next solve (the first after a reset) starts from the pose ``T`` ((4, 4)) instead of home: a
        segment started again while the arm is bent, whose legs then have a pose on each side of the fold
        (DESIGN.md), takes the one on the side it was on."""
        self._start = np.array(T, dtype=float)

    def hint(self, T):
        """Where this segment is believed to be while it is lost: the controller's estimate ((4, 4) local pose; Eq. 15
        from the tip and the other segments' poses, or the pose of its last command: :meth:`~octo_ros.policy.
        SegmentLossPolicy.estimates`). Ignored unless the segment is lost (its last solve found no pose); from then
        on every state tries Newton's fast path from it, and a search (:meth:`_recover`) starts there first and
        keeps the pose nearest to it. Forgotten once a pose is found.

        Why: six legs do not lead back to their pose from any start. A segment lost in a sheared, squashed shape
        (legs with 8-10 poses) can find none from its own history, home or the pressed home; with the whole arm
        held while it is missing (``on_segment_loss: hold``) its legs never change, and the run stalled until the
        stall watch ended it. The estimate is a start, not a pose: the segment still solves its own legs.

        :return: whether it was taken (the segment is lost).
        """
        if not self.failures:
            return False
        self._hint = np.array(T, dtype=float)
        self.hints += 1
        return True

    def correct(self, T, t=None):
        """The controller's word that our pose at the state ``t`` was ``T``, another pose of the same legs (its tip
        through our report put the arm's base off its mount, and ``T`` brought it back:
        :meth:`~octo_ros.control.latency.StatePredictor._unfold`). Taken where we are not lost, ``t`` is one of
        the three states we keep, and ``T`` has our legs at that state (to 1e-6 m; a pose hint sent while we were
        missing from the chain, the controller's estimate, has not, and is ignored): our newest legs are solved
        again from ``T`` (quick Newton), and where that finds another pose than ours, it replaces our motion (the
        three poses kept, so the next guess starts there, unmoved).

        Why: near the fold, or pressed through its base plane, a segment whose node missed ticks can take the other
        pose of its legs and keep it, since each state's guess is the one before moved on; the controller corrects
        its report at every state, but the node's chain stays wrong, and where several segments are wrong at once
        the tip cannot tell which (a real-time reach, one process per node, dt = 20 ms: segments 1, 2 and 4, then
        nine, and the run lost).

        :param T: (4, 4) local pose.  :param t: its state's stamp (as given to :meth:`push`), or None (the newest).
        :return: whether our motion was replaced.
        """
        if self.failures or self.T is None or self.legs is None:
            return False
        T = np.asarray(T, dtype=float)
        newest = None if self.stamps is None else self.stamps[2]
        if t is None or newest is None:
            at = self.legs
        elif t in self.stamps:
            at = self._kept_legs[2 - self.stamps[::-1].index(t)]
        else:
            return False                 # not one of the states we kept (newer, or older than our last three)
        if T.shape != (4, 4) or not np.all(np.isfinite(T)):
            return False
        if at is None or not _amax(self.model.leg_lengths(T[None])[0] - at) <= self.SAME_LEGS:
            return False                 # not our legs at that state: a lost segment's estimate, not this word
        try:
            new = self.model.forward_local(self.legs[None], guess=T[None], **QUICK_SOLVE)[0]
        except (UnreachableLegsError, ValueError):
            return False
        if _amax((new[:3, 3] - self.T[:3, 3]).ravel()) <= LEG_TOL * 1e3:
            return False                 # ours already
        self.T = self.T_prev = self.T_prev2 = new
        self._kept_legs = (self.legs,) * 3
        if self.stamps is not None:
            self.stamps = (newest, newest, newest)
        self.corrections += 1
        return True

    #: a corrected pose (:meth:`correct`) has our legs to this much at its state, m
    SAME_LEGS = 1e-6

    def guess(self, t=None):
        """(4, 4) the warm start of the next solve: the extrapolated motion (to the stamp ``t`` where the poses
        kept have stamps: :func:`~.warm_start.extrapolate_timed`), or the home pose at first."""
        if self.T is None:
            return self._home if self._start is None else self._start
        if t is None or self.stamps is None:
            return _extrapolate_one(self.T_prev2, self.T_prev, self.T)
        return extrapolate_timed(self.T_prev2, self.T_prev, self.T, self.stamps, t)

    def solve(self, legs, t=None):
        """The local pose of the six leg lengths ``legs`` (not yet kept: see :meth:`push`).

        The warm starts are the simulator's (so that near the fold, where two poses have the same legs, the segment
        takes the simulator's): the extrapolated motion, Newton's fast path, then the general solve from the same
        guess. In real time (``realtime``) as the simulator's real-time step: the fast path gives up where Newton
        converges slowly (``slow_ratio``), and the general solve is quick, from the guess and then from the last
        pose.

        :param legs: (6,) leg lengths, m, finite and > 0.
        :param t: the state's stamp (as given to :meth:`push`), or None: the warm start is one step on.
        :return: (4, 4) local pose i-1_T_i.
        :raises UnreachableLegsError: no pose reproduces the legs (naming the segment and the shortfall).
        :raises ValueError: legs not finite or not > 0.
        """
        legs = np.asarray(legs, dtype=float)
        v = legs.tolist() if legs.shape == (6,) else None
        total = sum(v) if v is not None else math.nan    # not finite if any leg is NaN or inf
        if v is None or not (min(v) > 0.0 and total - total == 0.0):
            return self.model.forward_local(legs.reshape(1, 6), guess=self.guess(t)[None])[0]   # its error
        if self.legs is not None and self.T is not None and _amax(legs - self.legs) <= LEG_TOL:
            # legs that did not move: the last pose solves them (a segment the structure stopped, held, or whose
            # command is stale); Newton from the extrapolated motion could land on another pose with the same
            # legs (a near-flat segment of fetch's approach in real time at 10 ms: 17 mm off, and the chain with it)
            return self.T.copy()
        G = self.guess(t)
        T = self._fast(legs, G)
        if T is not None:
            return T
        if self.failures:
            return self._while_lost(legs, G)
        m = self.model
        try:
            if (self.realtime and self.T is not None) or self._irregular(t):
                return self._quick(legs, G)
            return m.forward_local(legs[None], guess=G[None])[0]
        except UnreachableLegsError as exc:
            if self.T is None or self.legs is None:
                raise
            try:
                return self._along_chord(legs)
            except UnreachableLegsError:
                self.failures, self._lost = 1, exc
                raise exc from None

    def _fast(self, legs, G):
        """Newton's fast path (:func:`~octo_ros.kinematics.forward_single.solve_pose`, on floats) from ``G``:
        the (4, 4) pose, or None where it hands over (in real time also where it converges slowly, as the quick
        solve of the simulator's real-time step gives up there)."""
        fast = solve_pose(legs.tolist(), *split_pose(G), self._c, self._alpha, *self._layout,
                          slow_ratio=QUICK_SOLVE["slow_ratio"] if self.realtime else None)
        return None if fast is None else join_pose(fast[0], fast[1])

    #: a segment lost (its last solve found no pose) searches afresh (:meth:`_recover`) at its next state and at
    #: every this many states after; the states between try only the fast path from the guess and the last pose
    RECOVER_EVERY = 5
    #: the patient starts of a search (:meth:`_recover`) are tried at the first search of a loss and every this many
    #: searches after (at its states 2, 20, 40, ...)
    PATIENT_EVERY = 4

    def _while_lost(self, legs, G):
        """A state after one whose legs got no pose: the poses kept no longer describe the legs (the arm moved on
        while this segment rejected its states), so the solves from them and the chord from their legs are not
        tried again (each costs several ticks where it fails, at every state). Newton's fast path from the last
        pose, then, at the first such state and every :data:`RECOVER_EVERY` after, :meth:`_recover`.

        :raises UnreachableLegsError: still no pose (the first failure's error).
        """
        self.failures += 1
        T = self._fast(legs, self.T)
        if T is None and self._hint is not None:
            T = self._fast(legs, self._hint)
            self.from_hint += T is not None
        if T is not None:
            return T
        f = self.failures
        if f == 2 or f % self.RECOVER_EVERY == 0:
            return self._recover(legs, G, patient=f == 2 or f % (self.RECOVER_EVERY * self.PATIENT_EVERY) == 0)
        raise self._lost.with_traceback(None)

    def _recover(self, legs, G, patient=True):
        """A pose for legs the segment's history does not lead to: quick solves (as :meth:`_quick`) from the
        guess ``G``, the last pose, the home pose and the two mirrored across the fold (height 2 h* - h, DESIGN.md:
        a pair of poses with the same legs straddles it), keeping the pose nearest to ``G``. Where none gives a
        pose, with ``patient`` (the first search of a loss and every :data:`PATIENT_EVERY` after), a patient Newton
        (:data:`PATIENT_SOLVE`: 40 iterations, not given up on slow convergence; 2 ms a start where it fails,
        against 35-43 ms for the general solve's 30 halvings and least squares) from the last pose, from home and
        from home pressed to a third of the fold height above and below the base plane (a search that finds
        nothing costs 13 ms with them, every fifth state of a lost segment: hence not at every search).

        Before, a segment that once found no pose (legs the simulator's structure stopped at the edge of the
        reachable set, then jerky real-time states) rejected every later state for good: a real-time run's
        segment_07 for 30 s, until the run was called stalled. The quick solves alone still left one so: a segment
        6 of a switching `reach` at 10 ms, sheared 0.18 m sideways and 22 mm tall, whose held legs (the whole arm
        held while it was missing) have a pose Newton finds from home in 20 iterations and no quick solve does; a
        segment 7 of another such run, 13-55 mm tall, has legs whose poses Newton finds only from the pressed home
        (nor the general solve from home).

        :param patient: also the patient starts (:meth:`_while_lost` says when).
        :raises UnreachableLegsError: no start gives a pose (the first failure's error).
        """
        hint = self._hint
        first = () if hint is None else (hint,)          # the controller's estimate leads every list of starts
        found = []
        for start in first + (G, self.T, self._home, self._mirrored(self.T), self._mirrored(self._home)):
            try:
                found.append(self.model.forward_local(legs[None], guess=start[None], **QUICK_SOLVE)[0])
            except UnreachableLegsError:
                continue
        if not found and patient:
            for start in first + (self.T, self._home, *self._squashed):
                try:
                    found.append(self.model.forward_local(legs[None], guess=start[None], **PATIENT_SOLVE)[0])
                except UnreachableLegsError:
                    continue
        if not found:
            raise self._lost.with_traceback(None)
        near = G if hint is None else hint
        best = min(found, key=lambda T: float(np.abs(T - near).sum()))
        if hint is not None:
            self.from_hint += 1
        return best

    def _mirrored(self, T):
        """(4, 4) the pose ``T`` with its height mirrored across the fold height h* (2 h* - h, at least h* / 2)."""
        out = T.copy()
        out[2, 3] = max(2.0 * self._fold - T[2, 3], 0.5 * self._fold)
        return out

    def _irregular(self, t):
        """Whether the state of stamp ``t`` follows the poses kept by another gap than theirs, up to
        :data:`~.warm_start.MAX_GAP_RATIO` times theirs (real time: ticks the simulator stepped unpublished, states
        this segment missed): where :func:`~.warm_start.gap_ratio`, the guess's own rule, extrapolates over another
        gap. False in lock-step, and after a longer gap (the segment frozen: the full solve)."""
        return t is not None and self.stamps is not None and gap_ratio(self.stamps, t) not in (None, 1.0)

    def _quick(self, legs, G):
        """The solve after an irregular gap, where the fast path failed: quick Newton (as the simulator's real-time
        step: :data:`~octo_ros.kinematics.forward.QUICK_ITER` iterations, a line search of
        :data:`~octo_ros.kinematics.forward.QUICK_HALVINGS`, no least squares) from the extrapolated pose ``G``,
        then from the last pose. The full solve's 40 iterations of 30 halvings and its least squares cost several
        ticks where the legs have no pose from ``G``: on a real-time `reach` at 10 ms such solves took most of the
        process's time once ticks were skipped, and skipped more.

        :raises UnreachableLegsError: neither start gives a pose (the caller walks the chord).
        """
        try:
            return self.model.forward_local(legs[None], guess=G[None], **QUICK_SOLVE)[0]
        except UnreachableLegsError:
            return self.model.forward_local(legs[None], guess=self.T[None], **QUICK_SOLVE)[0]

    def _along_chord(self, legs):
        """The pose of ``legs`` reached from the last pose along the straight line from its legs (the simulator's
        fallback, ``ArmSimulator._along_chord``, for one segment): where the extrapolated motion is no warm start
        (a jerky step in real time, legs the structure stopped short near the fold), each substep starts from
        the pose of the one before, so the solve keeps the branch the segment is on; the last substep, the legs
        themselves, with the least-squares fallback.

        :raises UnreachableLegsError: no pose along the way (the error of the substep that failed).
        """
        m = self.model
        T, L0 = self.T, self.legs
        K = self.CHORD_STEPS
        for k in range(1, K + 1):
            target = legs if k == K else L0 + (k / K) * (legs - L0)
            T = m.forward_local(target[None], guess=T[None], max_iter=QUICK_ITER if k < K else 40, fallback=k == K,
                                max_halvings=QUICK_HALVINGS if k < K else 30)[0]
        return T

    def push(self, T, legs=None, t=None):
        """Keep the pose of a new state ((4, 4)), its legs ((6,), for the chord fallback) and its stamp ``t`` (any
        unit, e.g. ns; None: the states are a step apart); the first counts as the two before it (no motion
        before)."""
        if self.T is None:
            self.T = self.T_prev = self.T_prev2 = T
            self.stamps = None if t is None else (t, t, t)
        else:
            self.T_prev2, self.T_prev, self.T = self.T_prev, self.T, T
            self.stamps = None if t is None or self.stamps is None else (self.stamps[1], self.stamps[2], t)
        self.legs = None if legs is None else np.array(legs, dtype=float)
        k = self._kept_legs
        self._kept_legs = (self.legs,) * 3 if k[2] is None else (k[1], k[2], self.legs)
        self.failures, self._lost, self._hint = 0, None, None


class PoseMemory:
    """A segment's last pose kept in a small file, for the segment started again (:meth:`Proprioception.start_from`).

    Written when the segment changes side of the fold (its branch) and at least every ``period`` s of simulated
    time, atomically; a file that cannot be read is ignored (the segment then starts from home, as before).

    :param path: the JSON file.  :param fold_height: the segment's fold height h*, m.  :param period: s (> 0).
    """

    def __init__(self, path, fold_height: float, period: float = 1.0):
        self.path = Path(path)
        self.h_star = float(fold_height)
        self.period = float(period)
        self._last = None                # (t, branch) last written

    def load(self):
        """(4, 4) the pose last written, or None (no file, or not a pose file)."""
        try:
            T = np.asarray(json.loads(self.path.read_text())["T"], dtype=float).reshape(4, 4)
        except (OSError, ValueError, KeyError, TypeError):
            return None
        return T if np.all(np.isfinite(T)) else None

    def update(self, t: float, T) -> bool:
        """The pose ``T`` of the state at ``t`` (s): written if its branch changed or ``period`` passed; returns
        whether it was. :raises OSError: the file cannot be written."""
        branch = bool(T[2, 3] >= self.h_star)
        last = self._last
        if last is not None and branch == last[1] and 0.0 <= t - last[0] < self.period:
            return False
        tmp = self.path.with_name(self.path.name + ".tmp")
        tmp.write_text(json.dumps({"t": float(t), "T": np.asarray(T, dtype=float).ravel().tolist()}))
        os.replace(tmp, self.path)
        self._last = (float(t), branch)
        return True
