"""A controller's progress kept outside it (octo_ros.control.progress) and the pause of a timed reference while
the arm is held (ArmController.pause): a controller started again resumes its task where the one before it was,
driving the real kinematics (ArmSimulator) through the same loop as octo_ros.sim.run."""
import json

import numpy as np
import pytest

from octo_ros.control import ArmController, ControllerConfig
from octo_ros.control.progress import (
    Progress,
    ProgressWriter,
    progress_of,
    read_progress,
    reference_key,
    resume,
    write_progress,
)
from octo_ros.kinematics import ArmModel
from octo_ros.sim.simulator import ArmSimulator
from octo_ros.trajectories import get_trajectory

DT = 0.01


def _setup(mode="tracking", N=4, duration=3.0, trajectory="ellipse"):
    arm = ArmModel.from_preset("paper", N)
    cfg = ControllerConfig(mode=mode, dt=DT, duration=duration)
    return arm, get_trajectory(trajectory), cfg


def _step(ctrl, sim):
    """One closed-loop step (as octo_ros.sim.run): the controller on the measured arm, the command applied."""
    out = ctrl.step(sim.t, sim.G_T[-1], sim.local_T)
    if not (out.done or out.stopped):
        sim.command(sim.t + sim.dt, out.leg_setpoints, out.leg_rates)
        sim.step_command()
    return out


def _hold(sim, steps):
    """The simulator's clock goes on while the arm stands (no command: every segment held)."""
    sim.k += steps
    sim.t = sim.k * sim.dt


def _run_until(ctrl, sim, pred, limit=4000):
    for _ in range(limit):
        out = _step(ctrl, sim)
        if pred(out):
            return out
    raise AssertionError("condition never met")


def test_progress_file_round_trip_and_bad_files(tmp_path):
    p = Progress("tracking", "0123456789abcdef", 1.25, 0, "tracking", 0.75, None, False)
    path = tmp_path / "progress.json"
    assert read_progress(path) is None                       # no file: nothing to resume
    write_progress(path, p)
    assert read_progress(path) == p
    assert not (tmp_path / "progress.json.tmp").exists()     # written through a temporary file, replaced at once
    path.write_text("{not json")
    with pytest.raises(ValueError, match=r"progress\.json: not a controller progress file"):
        read_progress(path)
    path.write_text(json.dumps({"mode": "tracking"}))        # fields missing
    with pytest.raises(ValueError, match="not a controller progress file"):
        read_progress(path)
    bad = dict(mode="switching", reference="x", t=1.0, waypoint=-3, phase="tracking", tau=None, t_first=None,
               finished=False)
    path.write_text(json.dumps(bad))
    with pytest.raises(ValueError, match="invalid waypoint -3"):
        read_progress(path)


def test_the_writer_writes_changes_at_once_and_else_every_period():
    w = ProgressWriter(0.1)
    base = Progress("switching", "k", 0.0, 0, "tracking", None, None, False)
    assert w.due(base)                                            # the first step
    assert not w.due(base.__class__(**{**base.__dict__, "t": 0.05}))
    assert w.due(base.__class__(**{**base.__dict__, "t": 0.06, "waypoint": 1}))    # a new waypoint: at once
    assert not w.due(base.__class__(**{**base.__dict__, "t": 0.15, "waypoint": 1}))
    assert w.due(base.__class__(**{**base.__dict__, "t": 0.16, "waypoint": 1}))    # the period
    assert w.due(base.__class__(**{**base.__dict__, "t": 0.17, "waypoint": 1, "finished": True}))
    with pytest.raises(ValueError):
        ProgressWriter(0.0)


def test_a_tracking_controller_started_again_resumes_at_the_tip_and_keeps_tracking():
    """The first controller tracks; its progress is written every 0.1 s; it dies 0.07 s after the last write and
    the arm is held there. A new controller resumed from the file finds the tracking time at the tip (not the
    written one, 7 steps older, and not 0: regulating to p_d(0) again) and goes on with a small error."""
    arm, traj, cfg = _setup()
    ctrl = ArmController(arm, traj, cfg)
    sim = ArmSimulator(arm, DT, limits=cfg.limits)
    writer, written = ProgressWriter(0.1), None
    _run_until(ctrl, sim, lambda out: ctrl.phase == "tracking")
    for _ in range(400):                                 # 1.5 s of tracking, then up to the next write
        _step(ctrl, sim)
        prog = progress_of(ctrl, ctrl.t_last)
        if writer.due(prog):
            written = prog
            if prog.tau >= 1.5:
                break
    for _ in range(7):                                    # 7 more steps, not written
        _step(ctrl, sim)
    tau_death = ctrl.t_last + DT - ctrl.t_track0          # the tracking time of the next step
    assert written.phase == "tracking" and abs(tau_death - written.tau - 8 * DT) < 1e-9
    fresh = ArmController(arm, traj, cfg)
    _hold(sim, 50)                                        # the arm held for 0.5 s while no controller ran
    t_now = sim.t
    text = resume(fresh, written, t_now, sim.G_T[-1, :3, 3], window=0.3)
    assert "tracking again" in text
    tau = t_now - fresh.t_track0
    assert abs(tau - tau_death) <= 1.5 * DT, (tau, tau_death)
    errors = []
    for _ in range(50):
        out = _step(fresh, sim)
        errors.append(float(np.linalg.norm(out.tip_error)))
    assert fresh.phase == "tracking" and max(errors) < 0.02 and errors[-1] < 1e-3, errors[:5]


def test_a_switching_controller_started_again_heads_for_the_same_waypoint(tmp_path):
    arm, traj, cfg = _setup(mode="switching")
    ctrl = ArmController(arm, traj, cfg)
    sim = ArmSimulator(arm, DT, limits=cfg.limits)
    _run_until(ctrl, sim, lambda out: ctrl.waypoint >= 7)
    write_progress(tmp_path / "p.json", progress_of(ctrl, ctrl.t_last))
    fresh = ArmController(arm, traj, cfg)
    assert resume(fresh, read_progress(tmp_path / "p.json"), sim.t, sim.G_T[-1, :3, 3], 0.3) == \
        f"heading for waypoint {ctrl.waypoint} again"
    assert fresh.waypoint == ctrl.waypoint and fresh.t_first == ctrl.t_first
    out = _run_until(fresh, sim, lambda out: out.done or out.stopped)
    assert out.done and fresh.waypoint == len(fresh.P) - 1        # the rest of the waypoints, not all 21 again


def test_a_progress_of_another_task_is_refused():
    arm, traj, cfg = _setup()
    ctrl = ArmController(arm, traj, cfg)
    other = ArmController(arm, get_trajectory("line"), cfg)
    longer = ArmController(arm, traj, ControllerConfig(mode="tracking", dt=DT, duration=5.0))
    assert reference_key(ctrl) != reference_key(other) != reference_key(longer)
    assert reference_key(ctrl) == reference_key(ArmController(arm, traj, cfg))
    p = progress_of(other, 1.0)
    with pytest.raises(ValueError, match="for another task"):
        resume(ctrl, p, 1.0, np.zeros(3), 0.3)


def test_a_paused_timed_reference_goes_on_from_where_it_was():
    """ArmController.pause: the steps the node answered by holding the arm do not advance the tracking time."""
    arm, traj, cfg = _setup()
    ctrl = ArmController(arm, traj, cfg)
    sim = ArmSimulator(arm, DT, limits=cfg.limits)
    _run_until(ctrl, sim, lambda out: ctrl.phase == "tracking")
    for _ in range(20):
        _step(ctrl, sim)
    tau_next = ctrl.t_last + DT - ctrl.t_track0
    for _ in range(30):                # 30 states answered by holding: no controller step, the simulator holds
        ctrl.pause()
        _hold(sim, 1)
    out = _step(ctrl, sim)
    assert abs((ctrl.t_last - ctrl.t_track0) - tau_next) < 1e-9
    assert float(np.linalg.norm(out.tip_error)) < 1e-3          # the reference waited where the arm stood


def test_a_gap_between_steps_pauses_the_reference_only_when_long():
    """States nobody answered for longer than PAUSE_GAP (the simulator held the arm) pause the timed reference;
    a late tick (one step skipped) keeps it on time."""
    from octo_ros.control.controller import PAUSE_GAP

    arm, traj, cfg = _setup()
    ctrl = ArmController(arm, traj, cfg)
    sim = ArmSimulator(arm, DT, limits=cfg.limits)
    _run_until(ctrl, sim, lambda out: ctrl.phase == "tracking")
    _step(ctrl, sim)
    t0 = ctrl.t_track0
    _hold(sim, 1)                                  # one tick skipped: on time
    _step(ctrl, sim)
    assert ctrl.t_track0 == t0
    skip = int(round(2 * PAUSE_GAP / DT))
    _hold(sim, skip)                               # longer than PAUSE_GAP: paused
    _step(ctrl, sim)
    assert abs(ctrl.t_track0 - (t0 + skip * DT)) < 1e-9


def test_an_arm_held_while_regulating_to_the_start_does_not_run_out_the_regulation_timeout():
    """A segment lost under on_segment_loss: hold during the approach to p_d(0) (the fault test's segment_03 at
    t = 0.6 s): the arm stands for longer than regulate_timeout, the controller answering by holding. Once the arm
    moves again the approach goes on and reaches the start; before, the timeout counted the hold and the controller
    stopped ("tip did not reach the start point within 10 s") as the segment came back."""
    arm, traj, cfg = _setup()
    ctrl = ArmController(arm, traj, cfg)
    sim = ArmSimulator(arm, DT, limits=cfg.limits)
    for _ in range(20):
        out = _step(ctrl, sim)
    assert ctrl.phase == "regulating" and not out.stopped
    held = int(round(1.5 * cfg.regulate_timeout / DT))
    for _ in range(held // 50):                          # the node holds the arm and answers now and then
        ctrl.pause()
        _hold(sim, 50)
        ctrl.step(sim.t, sim.G_T[-1], sim.local_T)       # the arm stands: the command is not applied
    out = _run_until(ctrl, sim, lambda out: ctrl.phase == "tracking" or out.stopped)
    assert not out.stopped, out.reason
    assert sim.t > cfg.regulate_timeout


def test_steps_on_an_arm_that_stands_still_do_not_advance_the_reference():
    """A controller answering states on which the simulator held the arm (its tip the same to HELD_TIP: a
    controller started again answers the states that went by while it started) does not run its reference ahead
    of the arm; once the arm moves again the reference keeps time."""
    arm, traj, cfg = _setup()
    ctrl = ArmController(arm, traj, cfg)
    sim = ArmSimulator(arm, DT, limits=cfg.limits)
    _run_until(ctrl, sim, lambda out: ctrl.phase == "tracking")
    _step(ctrl, sim)
    tau = sim.t - ctrl.t_track0                          # the tracking time of the next step
    for _ in range(10):                                   # the commands are not applied: the arm stands
        ctrl.step(sim.t, sim.G_T[-1], sim.local_T)
        _hold(sim, 1)
    out = _step(ctrl, sim)
    # the first of those steps saw a new tip (tau); every later one the same tip: still tau
    assert abs((ctrl.t_last - ctrl.t_track0) - tau) < 1e-9, (ctrl.t_last - ctrl.t_track0, tau)
    t0 = ctrl.t_track0
    for _ in range(5):
        _step(ctrl, sim)
    assert ctrl.t_track0 == t0 and float(np.linalg.norm(out.tip_error)) < 0.02
