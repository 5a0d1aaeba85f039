"""Legs that did not move keep their pose: the simulator's step and a segment's own solve (LEG_TOL).

The poses are segment 6's (paper preset, N = 20) on fetch's approach in a real-time run at 10 ms: flattened to
15 mm (its fold height is 133 mm), moving down, then stopped by the structure at t = 1.41 s. Its legs stayed,
and both the segment node and the simulator, solving from the motion they extrapolated, found another pose with
the same legs, 17 mm away: the chain the controller got was wrong from then on and the run failed (1-3 m rms).
"""
import numpy as np
import pytest

from octo_ros.kinematics import ArmModel
from octo_ros.kinematics.forward import LEG_TOL
from octo_ros.sim import ArmSimulator
from octo_ros.sim.proprioception import Proprioception
from octo_ros.sim.warm_start import PoseHistory

#: the top three rows of its local poses at t = 1.38, 1.40 and 1.41 s (the legs are their inverse kinematics)
ROWS = [
    [0.9686335395095037, -0.008836945329146044, 0.24833641403253823, 0.020525211669148773, -0.008836945329146213,
     0.9975103469907298, 0.06996439125500513, 0.011129549401062548, -0.2483364140325382, -0.06996439125500513,
     0.9661438865002335, 0.018884132457178245],
    [0.961512089977369, -0.010397025228645987, 0.27456584400421397, 0.021234193602460563, -0.010397025228645908,
     0.9971913742902242, 0.07417051238577892, 0.012527881397890411, -0.2745658440042139, -0.0741705123857789,
     0.9587034642675936, 0.016231866985238166],
    [0.9576678048833573, -0.011169743161088902, 0.2876588471220843, 0.021564087507583683, -0.011169743214322972,
     0.9970527594296601, 0.07590146079112026, 0.01326640629243164, -0.2876588471200172, -0.07590146079895423,
     0.9547205643130182, 0.015058518392750044],
]
STAMPS = (1_380_000_000, 1_400_000_000, 1_410_000_000)


@pytest.fixture(scope="module")
def flat():
    one = ArmModel.from_preset("paper", segments=20).subset(5)
    T = np.array([np.vstack([np.reshape(r, (3, 4)), [0.0, 0.0, 0.0, 1.0]]) for r in ROWS])
    return one, T, one.leg_lengths(T)


def test_the_extrapolated_motion_leads_still_legs_to_another_pose(flat):
    """Why the rule exists: from the guess of the motion (one step on, or over the 2-tick gap the next state came
    at), Newton finds a pose of the same legs 17 mm from the one the segment stopped at."""
    one, T, L = flat
    p = Proprioception(one)
    for Tk, Lk, ns in zip(T, L, STAMPS):
        p.push(Tk, Lk, ns)
    for guess in (p.guess(None), p.guess(1_430_000_000)):
        other = one.forward_local(L[2][None], guess=guess[None])[0]
        np.testing.assert_allclose(one.leg_lengths(other[None])[0], L[2], atol=1e-11)
        assert np.abs(other - T[2]).max() > 0.01


def test_a_segment_whose_legs_stayed_keeps_its_pose(flat):
    one, T, L = flat
    p = Proprioception(one)
    for Tk, Lk, ns in zip(T, L, STAMPS):
        p.push(Tk, Lk, ns)
    np.testing.assert_array_equal(p.solve(L[2], 1_430_000_000), T[2])
    np.testing.assert_array_equal(p.solve(L[2] + 0.5 * LEG_TOL), T[2])
    moved = p.solve(L[2] + 1e-6)                     # legs that moved are solved as before
    np.testing.assert_allclose(one.leg_lengths(moved[None])[0], L[2] + 1e-6, atol=1e-11)


@pytest.mark.parametrize("blocked", ["raise", "shorten"])
def test_the_simulated_segment_whose_legs_stayed_keeps_its_pose(flat, blocked):
    """Lock-step's step and the real-time one (``blocked="shorten"``) alike, with a set-point at the legs."""
    one, T, L = flat
    sim = ArmSimulator(one, 0.01)
    sim.history = PoseHistory(T[:1])
    sim.history.push(T[1:2])
    sim.history.push(T[2:3])
    sim.legs = L[2:3].copy()
    sim.command(sim.t + sim.dt, L[2:3], np.zeros((1, 6)))
    sim.step_command(blocked=blocked)
    np.testing.assert_array_equal(sim.local_T[0], T[2])
    np.testing.assert_array_equal(sim.legs, L[2:3])
