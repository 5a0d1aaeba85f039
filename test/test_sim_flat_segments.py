"""The simulator on very squat segments (N = 100 from the paper preset, 19 um to 1 mm tall, plates 0.03-0.15 m
wide): nearly flat platforms whose legs fix their tilt only to second order (issue 13, ``--segments 100``).

Each test is one step of one segment, reproducing a state of ``python scripts/simulate.py --segments 100 --preset
paper --trajectory T``: the last three poses of the segment and the pose the controller predicted for the next
step, whose inverse kinematics is the command. Before the fix the simulator stopped on the fetch at step 314
(segment 4: "unreachable leg lengths ... inconsistent by up to 1.8e-05 mm") and jumped on the ellipse at step 25
(segment 58: the tilt by 3.8e-3 rad where the controller moved it 2e-6 rad).
"""
import numpy as np
import pytest

from octo_ros.kinematics import ArmModel
from octo_ros.kinematics.forward import UnreachableLegsError
from octo_ros.kinematics.se3 import make_T
from octo_ros.kinematics.so3 import exp_so3
from octo_ros.sim.simulator import ArmSimulator
from octo_ros.sim.warm_start import PoseHistory, along_motion, extrapolate

#: the arm of these states: alpha = 0.95 given by the user (the default alpha follows N and makes the N = 100 arm's
#: segments 16-113 mm tall; a fixed 0.95 gives these near-flat ones, which the simulator's fallbacks handle)
ALPHA = 0.95

#: (p, rotation vector) of the segment two steps ago, one step ago, now, and the controller's prediction for
#: the next step; the fetch from paper at N = 100, step 314
FETCH_314 = dict(segment=4, poses=[
    [-3.7973089277995475e-05, 4.696476628464049e-05, 6.780955816559527e-05, -0.0021013273609335695,
     0.006504440299679856, -6.0649484796810945e-06],
    [-4.614475520319853e-05, 4.430621721860148e-05, 5.689703374232161e-05, -0.002100872114817204,
     0.006502648095891549, -5.969887011084133e-06],
    [-5.3581799276008023e-05, 4.1886199319227354e-05, 4.6963213297987614e-05, -0.0021004572161591236,
     0.006501015991341541, -5.8834881635886735e-06],
    [-8.264162829050512e-05, 3.242935863076507e-05, 8.172518605636173e-06, -0.0020987784846040166,
     0.006494444092465396, -5.541277948408997e-06],
])
#: the same for the ellipse from paper at N = 100, step 25
ELLIPSE_25 = dict(segment=58, poses=[
    [0.0002144762848703382, 2.9448182732743314e-10, 0.0004001035984115222, -6.07136236435465e-09,
     0.0017728291082906153, -2.3573069296641856e-10],
    [0.0002157789892998498, 2.733671430513539e-10, 0.0002836627074445362, -6.075422953013334e-09,
     0.001809292846171586, -2.4228125463300506e-10],
    [0.00021744177709219102, 2.4672434702614316e-10, 0.00013699624764513632, -6.0807619047788e-09,
     0.0018570020230409842, -2.508664277619963e-10],
    [0.00021825162914789164, 2.2788187223786947e-10, 2.8668794666271416e-05, -6.0886950060507306e-09,
     0.0018916002981391705, -2.568459428062811e-10],
])


def _poses(rows):
    rows = np.asarray(rows, dtype=float)
    return make_T(exp_so3(rows[:, 3:]), rows[:, :3])[:, None]      # (4, 1, 4, 4): one segment each


def _one_step(case):
    """A one-segment simulator in the state of ``case`` and the commanded legs: (sim, legs (1, 6), predicted
    pose (1, 4, 4), its three last poses)."""
    seg = ArmModel.from_preset("paper", 100, alpha=ALPHA).subset(case["segment"] - 1)
    T_prev2, T_prev, T, T_next = _poses(case["poses"])
    sim = ArmSimulator(seg, 1e-3)
    sim.history = PoseHistory(T_prev2)
    sim.history.push(T_prev)
    sim.history.push(T)
    sim.legs = seg.leg_lengths(T)
    sim.G_T = seg.chain(T)
    return sim, seg.leg_lengths(T_next), T_next, (T_prev2, T_prev, T)


def test_a_step_across_a_singular_configuration_reaches_the_commanded_pose():
    sim, legs, T_next, (T_prev2, T_prev, T) = _one_step(FETCH_314)
    seg = sim.arm
    # the reproduction: the step crosses det M = 0, and the solves from the last and the extrapolated poses stop
    # at the edge between
    M0, M1 = seg.segment_inverse_jacobian(T), seg.segment_inverse_jacobian(T_next)
    assert np.linalg.det(M0[0]) * np.linalg.det(M1[0]) < 0
    for guess in (T, extrapolate(T_prev2, T_prev, T)):
        with pytest.raises(UnreachableLegsError):
            seg.forward_local(legs, guess=guess)
    sim.step((legs - sim.legs) / sim.dt)
    assert np.abs(seg.leg_lengths(sim.local_T) - legs).max() <= 1e-12
    assert np.abs(sim.local_T - T_next).max() <= 1e-9            # the pose the controller commanded
    assert sim.k == 1


def test_along_motion_follows_the_direction_of_the_last_step():
    # a segment moving at a constant twist whose last two steps were 1/4 of the next one (a scaled step before)
    seg = ArmModel.from_preset("paper", 100, alpha=ALPHA).subset([3, 57])
    _, _, T, _ = _poses(FETCH_314["poses"])
    _, _, T2, _ = _poses(ELLIPSE_25["poses"])
    T = np.concatenate([T, T2])
    xi = np.array([[-7.4e-6, -2.4e-6, -9.9e-6, 4.2e-7, -1.6e-6, 8.7e-8],
                   [1.7e-6, -2.5e-10, -1.2e-4, -5.0e-12, 4.0e-5, -8.0e-12]])

    def moved(T, k):
        return make_T(exp_so3(k * xi[:, 3:]) @ T[:, :3, :3], T[:, :3, 3] + k * xi[:, :3])

    T_prev, T_prev2 = moved(T, -1.0), moved(T, -2.0)
    goal = moved(T, 4.0)
    guess = along_motion(seg, seg.leg_lengths(goal), T_prev2, T_prev, T)
    assert np.abs(guess - goal).max() <= 1e-12
    # the forward map of the guess's legs solves from it at once
    assert np.abs(seg.forward_local(seg.leg_lengths(goal), guess=guess) - goal).max() <= 1e-12


def test_a_jump_to_another_pose_with_the_same_legs_is_not_taken():
    sim, legs, T_next, (T_prev2, T_prev, T) = _one_step(ELLIPSE_25)
    seg = sim.arm
    # the reproduction: Newton from the extrapolated pose converges to a pose with the same legs, tilted 3.8e-3
    # away from the one the controller moved the segment to
    jumped = seg.forward_local(legs, guess=extrapolate(T_prev2, T_prev, T))
    assert np.abs(seg.leg_lengths(jumped) - legs).max() <= 1e-12
    assert np.linalg.norm(jumped[0, :3, :3] - T_next[0, :3, :3]) > 1e-3
    sim.step((legs - sim.legs) / sim.dt)
    assert np.abs(seg.leg_lengths(sim.local_T) - legs).max() <= 1e-12
    assert np.abs(sim.local_T - T_next).max() <= 1e-9
