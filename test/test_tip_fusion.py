"""The tip of a state from a late or slow camera (octo_ros.control.tip_fusion): Eq. 15 at the camera's stamp,
Eq. 8 at the state's, on chains of a real closed-loop run (ROS-free)."""
import numpy as np
import pytest

from octo_ros.cli.common import build_parser, settings_from_args
from octo_ros.control import ArmController
from octo_ros.control.tip_fusion import TipFusion
from octo_ros.kinematics import exp_so3
from octo_ros.sim.simulator import ArmSimulator

DT_NS = 10_000_000


@pytest.fixture(scope="module")
def motion():
    """(arm, [(ns, local_T (N, 4, 4), oMtip (4, 4))]) of 30 steps of the tracked ellipse (N = 6, dt = 10 ms)."""
    s = settings_from_args(build_parser("t", "").parse_args(
        ["--segments", "6", "--controller", "tracking", "--duration", "1", "--dt", "0.01", "--no-output"]))
    ctrl = ArmController(s.arm, s.trajectory, s.controller_config)
    sim = ArmSimulator(s.arm, s.dt, limits=ctrl.config.limits)
    states = []
    for k in range(30):
        states.append((k * DT_NS, sim.local_T.copy(), sim.G_T[-1].copy()))
        out = ctrl.step(sim.t, sim.G_T[-1], sim.local_T)
        sim.command(sim.t + sim.dt, out.leg_setpoints, out.leg_rates)
        sim.step_command()
    moved = np.linalg.norm(states[-1][2][:3, 3] - states[0][2][:3, 3])
    assert moved > 0.05                      # the tip really moves between the stamps used below
    return s.arm, states


def test_a_tip_of_the_same_stamp_is_the_measured_tip(motion):
    _, states = motion
    f = TipFusion()
    ns, local_T, oMtip = states[10]
    assert f.tip(local_T) is None            # no measurement yet
    f.add_chain(ns, local_T)
    f.add_tip(ns, oMtip)
    assert np.abs(f.tip(local_T) - oMtip).max() <= 1e-12
    assert f.updates == 1 and f.base_ns == ns


def test_a_late_tip_is_carried_to_the_state_through_the_chain(motion):
    """A measurement 5 ticks old (the camera's latency and rate) gives the tip of the newer state exactly,
    where the old tip itself is centimetres away."""
    arm, states = motion
    f = TipFusion(keep=16)
    for ns, local_T, _ in states[:20]:
        f.add_chain(ns, local_T)
    ns_c, _, oMtip_c = states[14]
    f.add_tip(ns_c, oMtip_c)
    ns_k, local_k, oMtip_k = states[19]
    got = f.tip(local_k)
    assert np.abs(got - oMtip_k).max() <= 1e-9
    assert np.linalg.norm(oMtip_c[:3, 3] - oMtip_k[:3, 3]) > 0.01
    assert np.abs(f.oMbase - arm.G_T_0).max() <= 1e-9       # Eq. 15 at the camera's stamp: the true base


def test_a_tip_before_its_chain_waits_for_it_and_an_older_one_changes_nothing(motion):
    _, states = motion
    f = TipFusion()
    ns, local_T, oMtip = states[5]
    f.add_tip(ns, oMtip)
    assert f.oMbase is None
    f.add_chain(ns, local_T)
    assert f.updates == 1
    base = f.oMbase.copy()
    ns_old, local_old, oMtip_old = states[3]
    f.add_chain(ns_old, local_old)
    wrong = oMtip_old.copy()
    wrong[:3, 3] += 0.5
    f.add_tip(ns_old, wrong)
    assert f.updates == 1 and np.array_equal(f.oMbase, base)   # older than the estimate: ignored


def test_the_chains_kept_are_bounded(motion):
    _, states = motion
    f = TipFusion(keep=4)
    for ns, local_T, _ in states:
        f.add_chain(ns, local_T)
    assert sorted(f._chains) == [s[0] for s in states[-4:]]
    ns, _, oMtip = states[0]
    f.add_tip(ns, oMtip)                     # its chain is gone: kept waiting, never used
    assert f.oMbase is None


def test_the_filter_averages_a_noisy_camera_on_a_fixed_base(motion):
    """Tip poses with 1 mm and 2 mrad noise: the filtered base is far nearer the truth than one measurement,
    tau = 0 is the last measurement, and the filter never lags a fixed base."""
    arm, states = motion
    rng = np.random.default_rng(3)
    errs = {}
    for tau in (0.0, 0.3):
        f = TipFusion(tau=tau, keep=64)
        last = []
        for ns, local_T, oMtip in states:
            noisy = oMtip.copy()
            noisy[:3, 3] += rng.normal(scale=1e-3, size=3)
            noisy[:3, :3] = exp_so3(rng.normal(scale=2e-3, size=3)) @ noisy[:3, :3]
            f.add_chain(ns, local_T)
            f.add_tip(ns, noisy)
            last.append(np.linalg.norm(f.oMbase[:3, 3] - arm.G_T_0[:3, 3]))
        errs[tau] = np.sqrt(np.mean(np.square(last[10:])))
        R = f.oMbase[:3, :3]
        assert np.abs(R @ R.T - np.eye(3)).max() <= 1e-12        # still a rotation
    assert errs[0.3] < 0.5 * errs[0.0]


@pytest.mark.parametrize("tau", [-0.1, float("nan"), float("inf")])
def test_a_bad_time_constant_is_refused(tau):
    with pytest.raises(ValueError, match="tau must be"):
        TipFusion(tau=tau)
