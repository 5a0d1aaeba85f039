"""A ROS-free model of the real-time loop: the package's controller and simulator with the command delayed.

The command computed from the state at t_k reaches the actuators d ticks later and acts over
[t_{k+d}, t_{k+d+1}); a fraction ``loss`` of commands is lost at random (seeded). Command semantics:

- ``rates``: bare leg rates, integrated legs += rates dt (:meth:`ArmSimulator.step`); when no command
  arrives the newest rates are applied again.
- ``setpoints``: set-points with feed-forward through the position actuators
  (:mod:`octo_ros.sim.actuator`); when no command arrives the actuators keep the newest one.

With ``predict`` the controller steps on the arm predicted at t_a = t_k + d dt (its reference time;
:class:`~octo_ros.control.latency.LatencyCompensator`), otherwise on the state at t_k with reference time t_k.
A ``horizon`` H > 1 sends the set-points for t_a + dt ... t_a + H dt in every command.

The run is scored as the lock-step loop (:func:`octo_ros.sim.run.summarize`): at every tick j, the true tip
at t_j against the reference the controller computed for the reference time t_j. Legs that no pose can
reach are handled as the real-time simulator node does: the offending segments are held for that step,
and the step is counted in ``unreachable_steps``.
"""
import time

import numpy as np

from octo_ros.control.latency import LatencyCompensator
from octo_ros.kinematics.forward import UnreachableLegsError
from octo_ros.sim.actuator import PositionActuators
from octo_ros.sim.run import RunLog, RunResult, summarize
from octo_ros.sim.simulator import ArmSimulator

SEMANTICS = ("rates", "setpoints")


class DropAfterSwitch:
    """Which commands are lost: ``count`` commands from the ``after``-th step after each step at which a new
    waypoint became active (switching, Eq. 21); none otherwise. There the twists jump, and the commands in flight
    are what the actuators follow while the commands are missing.

    :param count: commands lost after each switch.  :param after: steps after the switch step (>= 0).
    """

    def __init__(self, count, after=1):
        if int(count) < 0 or int(after) < 0:
            raise ValueError(f"need count >= 0 and after >= 0, got {count}, {after}")
        self.count, self.after = int(count), int(after)
        self._waypoint = None
        self._due = []          # steps to come whose command is lost, counted down

    def __call__(self, out):
        """Whether the command of this step (its :class:`~octo_ros.control.ControlOutput`) is lost."""
        switched = self._waypoint is not None and out.waypoint != self._waypoint
        self._waypoint = out.waypoint
        self._due = [d - 1 for d in self._due if d > 0]
        if switched:
            self._due += list(range(self.after, self.after + self.count))
        return 0 in self._due


class LostBursts:
    """Lose ``count`` commands in a row in every ``every`` steps once the arm has left regulation (the tracking
    phase, or switching): a stall of a real-time graph's process, which answers no state for a while. The burst
    ends each period, so the start of tracking is never in one.

    :param count: commands lost per burst (0..every).  :param every: steps per period (>= 1).
    """

    def __init__(self, count, every=37):
        if not 1 <= int(every) or not 0 <= int(count) <= int(every):
            raise ValueError(f"need every >= 1 and 0 <= count <= every, got {count}, {every}")
        self.count, self.every = int(count), int(every)
        self._steps = 0         # steps since the arm left regulation

    def __call__(self, out):
        """Whether the command of this step (its :class:`~octo_ros.control.ControlOutput`) is lost."""
        if out.status == "regulating":
            return False
        m, self._steps = self._steps, self._steps + 1
        return m % self.every >= self.every - self.count


def run_delayed(arm, controller, delay=1, semantics="setpoints", predict=True, loss=0.0, seed=0, horizon=1,
                max_command_age=None, actuator_mode="servo", time_limit=60.0, info=None, drop=None):
    """Run the closed loop with each command acting ``delay`` ticks after the state it was computed from.

    :param arm: :class:`~octo_ros.kinematics.ArmModel`.
    :param controller: :class:`~octo_ros.control.ArmController` (its config.dt is the tick dt, s).
    :param delay: d, ticks >= 0 (0 with no loss is the lock-step loop :func:`octo_ros.sim.run`).
    :param semantics: "rates" | "setpoints" (module docstring).
    :param predict: step the controller on the arm predicted at t_k + d dt (Smith predictor).
    :param loss: fraction in [0, 1) of commands lost at random.  :param seed: of the loss.
    :param horizon: H, set-points per command (``setpoints`` only).
    :param max_command_age: s, age after which the actuators call a point stale (default 2 dt).
    :param actuator_mode: "servo" | "feedforward" (:mod:`octo_ros.sim.actuator`).
    :param time_limit: simulated seconds before giving up.
    :param info: dict of extra summary fields.
    :param drop: callable(ControlOutput) -> bool, whether each step's command is lost (e.g. :class:`DropAfterSwitch`),
        instead of ``loss``.
    :return: a :class:`~octo_ros.sim.run.RunResult`; its summary adds delay_ticks, semantics, predict, loss,
        horizon, lost_commands, unreachable_steps, stale_segment_steps, nonfinite_steps.
    """
    if semantics not in SEMANTICS:
        raise ValueError(f"semantics {semantics!r} unknown; valid: {', '.join(SEMANTICS)}")
    delay = int(delay)
    if delay < 0 or not 0.0 <= loss < 1.0:
        raise ValueError(f"need delay >= 0 ticks and 0 <= loss < 1, got {delay}, {loss}")
    cfg = controller.config
    dt = cfg.dt
    sim = ArmSimulator(arm, dt, limits=cfg.limits, max_command_age=max_command_age, actuator_mode=actuator_mode)
    legs_after = None
    if semantics == "setpoints":
        def legs_after(tick, legs, setpoints, rates):
            """The prediction's actuators: these actuators, the command on time."""
            act = PositionActuators(arm.N, dt, cfg.limits, mode=actuator_mode)
            act.command(tick * dt, setpoints, rates)
            return act.advance((tick - 1) * dt, legs)[0]
    comp = LatencyCompensator(controller, latency=delay if predict else 0,
                              horizon=horizon if semantics == "setpoints" else 1, actuators=semantics,
                              legs_after=legs_after)
    rng = np.random.default_rng(seed)
    log = RunLog()
    refs = {}          # reference tick -> (target, status, waypoint)
    arriving = {}      # tick the actuators get it -> Command
    rates = np.zeros((arm.N, 6))
    lost = unreachable = stale = nonfinite = 0
    out = None
    active = True
    stop_reason, stop_segment = "", 0
    wall0 = time.perf_counter()
    k = 0
    while True:
        t = k * dt
        if active:
            cmd = comp.step(sim.t, sim.G_T[-1], sim.local_T)
            out = cmd.output
            a = int(round(cmd.t_act / dt))
            refs[a] = (out.target, out.status, out.waypoint)
            if out.limited_by:
                log.limited += 1
            if out.stopped or out.done:
                active = False
                if out.stopped:
                    stop_reason, stop_segment = out.reason, out.segment
            if (drop(out) if drop is not None else rng.random() < loss):
                lost += 1
            else:
                arriving[k + delay] = cmd
        if k in refs:
            target, status, wp = refs.pop(k)
            tip = sim.G_T[-1, :3, 3]
            nonfinite += int(not np.all(np.isfinite(tip)))
            log.add_state(arm, t, tip, target, status, wp, sim.local_T, sim.G_T)
        if not active and not refs:
            break
        if t >= time_limit - 1e-12:
            stop_reason = stop_reason or f"time limit {time_limit:g} s reached at step {k}"
            break
        c = arriving.pop(k, None)
        if c is not None:
            if semantics == "rates":
                rates = c.rates[0]
            elif np.all(np.isfinite(c.setpoints)):
                sim.command(c.stamps, c.setpoints, c.rates)
        hold = np.zeros(arm.N, dtype=bool)
        for _ in range(arm.N + 1):
            try:
                rep = sim.step(rates, hold=hold) if semantics == "rates" else sim.step_command(hold=hold)
                break
            except UnreachableLegsError as exc:
                hold[np.asarray(exc.segments) - 1] = True
        else:   # pragma: no cover - holding every segment is always reachable
            stop_reason = f"step {k}: no reachable legs"
            break
        unreachable += int(hold.any())
        log.clamped += int(rep.speed_clamped.sum() + rep.length_clamped.sum())
        if semantics == "setpoints":
            stale += int(rep.stale.sum())
        k += 1
    wall = time.perf_counter() - wall0
    res = RunResult(np.asarray(log.t), np.asarray(log.tip), np.asarray(log.target), log.status,
                    np.asarray(log.waypoint), log.snapshots, {}, list(controller.dwell),
                    bool(out is not None and out.done), stop_reason)
    extra = {"delay_ticks": delay, "semantics": semantics, "predict": bool(predict), "loss": float(loss),
             "seed": int(seed), "horizon": int(comp.horizon), "actuator_mode": actuator_mode, "lost_commands": lost,
             "unreachable_steps": unreachable, "stale_segment_steps": stale, "nonfinite_steps": nonfinite}
    res.summary = summarize(arm, controller, res, wall, log.vol_drift, log.fold_crossings, log, stop_segment,
                            {**(info or {}), **extra}, dt=dt)
    return res
