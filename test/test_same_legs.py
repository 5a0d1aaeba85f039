"""The real-time controller where a command's plan and the arm part (octo_ros.control.latency), ROS-free: the later
points follow the twists' trend only where the twists changed smoothly, and the Smith predictor tells apart two
poses with the same legs (a report on the wrong one, an arm that did not follow its command)."""
import numpy as np
import pytest

from octo_ros.control import ArmController, ControllerConfig
from octo_ros.control.latency import (
    TREND_RATIO,
    LatencyCompensator,
    StatePredictor,
    later_points,
    smooth_trend,
)
from octo_ros.control.resolution import apply_twists
from octo_ros.kinematics import ArmModel
from octo_ros.kinematics.se3 import make_T
from octo_ros.kinematics.so3 import exp_so3
from octo_ros.sim import ArmSimulator
from octo_ros.trajectories import get_trajectory

DT = 0.01
S = np.diag([1.0, 1.0, -1.0])


@pytest.fixture(scope="module")
def arm():
    return ArmModel.from_preset("paper", segments=20)


# --------------------------------------------------------------------------- the later points' trend

def test_the_trend_of_smoothly_changing_twists_is_kept_and_a_jump_gives_the_twists_again():
    rng = np.random.default_rng(1)
    xi = rng.normal(size=(4, 6))
    decay = 0.8 * xi                                   # a switching controller's approach at K dt = 0.2
    assert np.array_equal(smooth_trend(decay, xi), decay - xi)
    assert smooth_trend(xi, np.zeros((4, 6))) is None  # a start from rest: the change is the twists
    mixed_prev = xi / 0.9                              # slowing down smoothly ...
    mixed_prev[[1, 3]] = -xi[[1, 3]]                   # ... but two segments turned round
    trend = smooth_trend(xi, mixed_prev)
    assert np.array_equal(trend[[0, 2]], (xi - mixed_prev)[[0, 2]]) and np.abs(trend[[0, 2]]).min() > 0
    assert np.array_equal(trend[[1, 3]], np.zeros((2, 6)))
    # the threshold: TREND_RATIO of the twists, linear and angular parts summed
    prev = xi * (1.0 - 0.99 * TREND_RATIO)
    assert np.array_equal(smooth_trend(xi, prev), xi - prev)
    assert smooth_trend(xi, xi * (1.0 - 1.01 * TREND_RATIO)) is None
    # segments at rest with no change count as smooth, with a zero trend
    still = np.zeros((2, 6))
    assert np.array_equal(smooth_trend(still, still), still)


def test_after_a_waypoint_switch_a_command_s_later_points_apply_its_twists_again(arm):
    """Switching (Eq. 21) at the step where a new waypoint becomes active: the twists jump, and the later points
    drive the arm by them again instead of by (h + 1) times them (the trend of the jump), which a late command had
    the actuators follow (the tip driven off at speed in real time: README, "Real time"). Before the switch they
    follow the trend."""
    ctrl = ArmController(arm, get_trajectory("ellipse"), ControllerConfig(mode="switching", dt=DT))
    comp = LatencyCompensator(ctrl, latency=0, horizon=5)
    sim = ArmSimulator(arm, DT, limits=ctrl.config.limits)
    switched = trended = 0
    last = None
    for _ in range(120):
        cmd = comp.step(sim.t, sim.G_T[-1], sim.local_T)
        out = cmd.output
        if last is not None and out.twists is not None:
            jump = out.waypoint != last.waypoint
            prev = last.twists
            expect = later_points(arm, out.local_T_next, out.leg_setpoints, out.twists,
                                  None if jump else smooth_trend(out.twists, prev), 4, DT, ctrl.config.limits)
            assert np.array_equal(cmd.poses[1:], expect[0])
            if jump:
                switched += 1
                assert smooth_trend(out.twists, prev) is None or np.abs(smooth_trend(out.twists, prev)).max() \
                    < np.abs(out.twists - prev).max()
                again = apply_twists(cmd.poses[1], out.twists, DT)     # point 3 = point 2 moved by the twists
                assert np.abs(cmd.poses[2] - again).max() < 1e-12
            elif smooth_trend(out.twists, prev) is not None:
                trended += 1
        last = out
        sim.command(cmd.stamps, cmd.setpoints, cmd.rates)
        sim.step_command()
    assert switched >= 2 and trended >= 20


# --------------------------------------------------------------------------- two poses with the same legs

def _mirror(T):
    """The pose mirrored through its base plane: p_z -> -p_z, R -> S R S (the same legs)."""
    return make_T(S @ T[:3, :3] @ S, S @ T[:3, 3])


def _flat_arm(arm):
    """Local poses with segment 2 pressed to 3 mm above its base plane, its platform shifted and tilted."""
    T = arm.home_local_T()
    c, s = np.cos(0.2), np.sin(0.2)
    R = np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])
    T[1] = make_T(R, np.array([0.06, 0.02, 0.003]))
    return T


def test_a_pose_and_its_mirror_through_the_base_plane_have_the_same_legs(arm):
    T = _flat_arm(arm)
    M = T.copy()
    M[1] = _mirror(T[1])
    assert np.abs(M[1, :3, 3] - T[1, :3, 3]).max() == pytest.approx(0.006)
    assert np.abs(arm.leg_lengths(M) - arm.leg_lengths(T)).max() < 1e-15
    # forward kinematics of those legs finds the one its guess lies near
    legs = arm.leg_lengths(T)
    assert np.abs(arm.forward_local(legs, guess=T) - T).max() < 1e-12
    assert np.abs(arm.forward_local(legs, guess=M) - M).max() < 1e-12


def _commanded(arm, pred, T_k, T_next, k):
    """Remember the commands for ticks k (the arm put at ``T_k``) and k + 1 (at ``T_next``)."""
    pred.remember(k, T_k, T_k, arm.leg_lengths(T_k), np.zeros((arm.N, 6)))
    pred.remember(k + 1, T_k, T_next, arm.leg_lengths(T_next), np.zeros((arm.N, 6)))


def _moved(T, dz=-2e-4):
    """Every segment's pose moved a little: segment 2 further down toward its base plane."""
    out = T.copy()
    out[:, 2, 3] += dz
    return out


def test_a_report_on_the_mirror_of_the_commanded_pose_is_taken_for_the_commanded_pose(arm):
    """The arm is where the command put it (segment 2 3 mm above its base plane) and the tip says so; segment 2's
    node reports the mirror image (the same legs). The base frame recovered through that report jumps, the command's
    pose brings it back: the prediction is the command's, the base and tip those of the true arm."""
    pred = StatePredictor(arm, DT)
    true_k = _flat_arm(arm)
    tip_k = arm.chain(true_k)[-1]
    # a state before, reported right, sets the base frame
    _commanded(arm, pred, true_k, true_k, 4)
    pred.predict(4 * DT, true_k, tip_k, 5 * DT)
    nxt = _moved(true_k)
    _commanded(arm, pred, true_k, nxt, 5)
    report = true_k.copy()
    report[1] = _mirror(true_k[1])
    p = pred.predict(5 * DT, report, tip_k, 6 * DT)
    assert pred.corrected == 1 and pred.followed == 0
    assert np.abs(p.local_T - nxt).max() < 1e-12
    assert np.abs(p.G_T_tip - arm.chain(nxt)[-1]).max() < 1e-9     # the base frame of the true arm
    # the same report at the first prediction (no base frame of an earlier state to compare with): the tip through
    # it puts the base off the arm's mount, and the mirror brings it back (StatePredictor._unfold)
    fresh = StatePredictor(arm, DT)
    _commanded(arm, fresh, true_k, nxt, 5)
    p = fresh.predict(5 * DT, report, tip_k, 6 * DT)
    assert fresh.corrected == 1 and fresh.followed == 0
    assert np.abs(p.local_T - nxt).max() < 1e-9


def test_an_arm_that_kept_the_other_pose_of_the_commanded_legs_is_predicted_from_its_measurement(arm):
    """The command put segment 2 at the mirror of where the arm is (the arm, with the command's legs, stayed on its
    side); the report is right and the tip agrees with it. The prediction follows the arm: the next command's legs
    on the measured side, not the commanded pose; the other segments are the command's."""
    pred = StatePredictor(arm, DT)
    true_k = _flat_arm(arm)
    tip_k = arm.chain(true_k)[-1]
    commanded = true_k.copy()
    commanded[1] = _mirror(true_k[1])
    _commanded(arm, pred, true_k, true_k, 4)
    pred.predict(4 * DT, true_k, tip_k, 5 * DT)
    nxt = _moved(commanded)                      # the commanded motion, on the commanded side
    _commanded(arm, pred, commanded, nxt, 5)
    p = pred.predict(5 * DT, true_k, tip_k, 6 * DT)
    assert pred.followed == 1 and pred.corrected == 0
    want = nxt.copy()
    want[1] = _mirror(nxt[1])                    # the next legs, on the side the arm is on
    assert np.abs(p.local_T - want).max() < 1e-9
    assert np.abs(arm.leg_lengths(p.local_T) - arm.leg_lengths(nxt)).max() < 1e-12
    base = tip_k @ np.linalg.inv(arm.chain(true_k)[-1])
    assert np.abs(p.G_T_tip - base @ arm.chain(want)[-1]).max() < 1e-9


def test_a_report_that_differs_from_the_command_by_its_legs_is_left_alone(arm):
    """A segment that is not where the command for its tick put it and does not have that command's legs (a late
    command, a leg the structure stopped) is neither replaced nor predicted from its measurement: the command's
    pose, as before."""
    pred = StatePredictor(arm, DT)
    true_k = _flat_arm(arm)
    tip_k = arm.chain(true_k)[-1]
    _commanded(arm, pred, true_k, true_k, 4)
    pred.predict(4 * DT, true_k, tip_k, 5 * DT)
    commanded = _moved(true_k, dz=5e-4)
    nxt = _moved(commanded)
    _commanded(arm, pred, commanded, nxt, 5)
    p = pred.predict(5 * DT, true_k, tip_k, 6 * DT)
    assert pred.followed == 0 and pred.corrected == 0
    assert np.array_equal(p.local_T, nxt)


# --------------------------------------------------------------------------- a report and its command on the wrong pose

def _straight(h, w):
    """A straight segment of height ``h`` (m) turned by the rotation vector ``w`` (rad)."""
    R = exp_so3(np.array([w], dtype=float))[0]
    return make_T(R, R[:, 2] * h)


def _near_fold(arm):
    """Local poses with segment 1 4 mm below its fold and segment 2 4 mm above, both tilted by 0.02 rad."""
    hs = arm.fold_height()
    T = arm.home_local_T()
    T[0] = _straight(hs[0] - 0.004, [0.02, 0.0, 0.0])
    T[1] = _straight(hs[1] + 0.004, [-0.02, 0.0, 0.0])
    return T


def test_the_other_pose_across_the_fold_has_the_same_legs_and_leads_back(arm):
    T = _near_fold(arm)
    hs = arm.fold_height()
    O, found = arm.across_fold(T)
    assert found[:2].all()
    assert np.abs(arm.leg_lengths(O) - arm.leg_lengths(T)).max() < 1e-12
    h = arm.heights(O)
    assert h[0] > hs[0] and h[1] < hs[1]                    # each on the other side of its fold
    assert np.abs(O[:2, :3, 3] - T[:2, :3, 3]).max() > 5e-3
    back, again = arm.across_fold(O)
    assert again[:2].all() and np.abs(back[:2] - T[:2]).max() < 1e-9
    assert np.array_equal(O[~found], T[~found])             # no other pose found: the pose given


def test_a_pose_reflected_through_its_base_plane_keeps_its_legs(arm):
    T = _flat_arm(arm)
    M = arm.reflected(T)
    assert np.abs(M[1] - _mirror(T[1])).max() < 1e-17
    assert np.abs(arm.leg_lengths(M) - arm.leg_lengths(T)).max() < 1e-15
    assert np.allclose(np.linalg.det(M[:, :3, :3]), 1.0)
    assert np.array_equal(arm.reflected(M), T)


def _wrong_report(arm, true_k, report, commanded, tip_k=None):
    """One prediction from ``report`` at tick 5, the commands for ticks 5 (to ``commanded``) and 6 (on from there);
    the tip of ``true_k`` unless given. :return: (predictor, prediction, the command's poses for tick 6)."""
    pred = StatePredictor(arm, DT)
    nxt = _moved(commanded, dz=1e-4)
    _commanded(arm, pred, commanded, nxt, 5)
    tip_k = arm.chain(true_k)[-1] if tip_k is None else tip_k
    return pred, pred.predict(5 * DT, report, tip_k, 6 * DT), nxt


def test_a_report_on_the_other_side_of_the_fold_that_its_command_agrees_with_is_told_by_the_tip(arm):
    """Segment 1 is below its fold; its node (that missed the ticks where it crossed) reports the other pose of its
    legs above, and the command for the tick, computed from the reports before, put it there too: the test against
    the command has nothing to find. The tip through the report puts the base 6 mm off the mount; the other pose
    brings it back: the segment is predicted from it, on its side, with the next command's legs."""
    true_k = _near_fold(arm)
    report = true_k.copy()
    report[0] = arm.across_fold(true_k)[0][0]
    pred, p, nxt = _wrong_report(arm, true_k, report, report)
    assert pred.corrected == 1 and pred.followed == 0
    assert arm.heights(p.local_T)[0] < arm.fold_height()[0]
    assert np.abs(arm.leg_lengths(p.local_T) - arm.leg_lengths(nxt)).max() < 1e-12
    assert np.array_equal(p.local_T[1:], nxt[1:])
    assert np.abs(p.G_T_tip - arm.chain(p.local_T)[-1]).max() < 1e-9       # the base on its mount


def test_two_reports_on_the_wrong_sides_are_taken_together(arm):
    """Segments 1 and 2 both on the other pose of their legs: the base is 6.3 mm off, and 10.9-11.1 mm with
    either one taken alone; the pair brings it back."""
    true_k = _near_fold(arm)
    report = true_k.copy()
    report[:2] = arm.across_fold(true_k)[0][:2]
    pred, p, nxt = _wrong_report(arm, true_k, report, report)
    assert pred.corrected == 2
    h, hs = arm.heights(p.local_T), arm.fold_height()
    assert h[0] < hs[0] and h[1] > hs[1]
    assert np.abs(arm.leg_lengths(p.local_T) - arm.leg_lengths(nxt)).max() < 1e-12


#: segment 2 of a real-time reach (one process per node, dt = 20 ms), squashed 7.8 mm above its base plane, and the
#: pose of the same legs its node reported, 0.55 mm above it: neither its mirror nor across the fold (pq, m)
_SQUASHED = [0.005138655382875759, -0.0012846638457214654, 0.007844648194250136,
             0.0031689176919365027, 0.012675670767714092, 0.0, 0.9999146390223769]
_SQUASHED_REPORT = [0.009321388830398632, -0.001857787765984039, 0.0005517091792786527,
                    0.057886227110188856, -0.05170582325297882, 0.0, 0.996983296024903]


def _pq_pose(pq):
    q = np.array(pq[3:]) / np.linalg.norm(pq[3:])
    x, y, z, w = q
    R = np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                  [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                  [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])
    return make_T(R, np.array(pq[:3]))


def test_a_squashed_segment_on_a_third_pose_of_its_legs_is_told_by_its_command_and_the_tip(arm):
    true_k = arm.home_local_T()
    true_k[1] = _pq_pose(_SQUASHED)
    legs = arm.subset(1).leg_lengths(true_k[1:2])
    report = true_k.copy()
    report[1] = arm.subset(1).forward_local(legs, guess=_pq_pose(_SQUASHED_REPORT)[None])[0]
    assert np.abs(report[1, :3, 3] - true_k[1, :3, 3]).max() > 5e-3
    for other in (arm.reflected(report)[1], arm.across_fold(report)[0][1]):
        assert np.abs(other - true_k[1]).max() > 1e-3      # neither of the two named other poses
    pred, p, nxt = _wrong_report(arm, true_k, report, true_k)
    assert pred.corrected == 1 and pred.followed == 0
    assert np.abs(p.local_T - nxt).max() < 1e-9


def test_a_tip_a_little_off_takes_no_report_for_its_other_pose(arm):
    """Every report right, the tip 1.4 mm off (0.8 mm on each axis, a noisy camera): the base is off the mount by
    more than UNFOLD_ERROR, but no other pose of the near-fold segments brings it within half of that."""
    true_k = _near_fold(arm)
    tip_k = arm.chain(true_k)[-1].copy()
    tip_k[:3, 3] += 8e-4
    pred, p, nxt = _wrong_report(arm, true_k, true_k, true_k, tip_k)
    assert pred.corrected == 0 and pred.followed == 0
    assert np.array_equal(p.local_T, nxt)
