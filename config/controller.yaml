# Tip controller of Section III (octo_ros.control.ControllerConfig), in ROS 2 parameter-file format:
# `--ros-args --params-file config/controller.yaml` works for any node, and the command-line tools
# (scripts/simulate.py, scripts/launch_arm.py) read the same file. Every value is listed once, with
# its unit and range, in octo_ros/settings.py (CONTROLLER_SPECS); these are its defaults, the paper's
# values (K = 20, gamma = 0.05, m = 21) with the tracking duration T = 5 s and dt = 1 ms.
/**:
  ros__parameters:
    dt: 0.001                  # the step: control period of the controller and step of the simulator, one value
                               # for both (the simulator node reads it too), s, [1e-06, 1] [read-only]
    realtime: false            # true | false: the simulator steps on the wall clock and the controller predicts
                               # the tick its command acts at, or lock-step (deterministic) [read-only]
    controller:
      ## Reference and redundancy resolution
      mode: switching          # switching (Eq. 21: waypoint to waypoint) | tracking (p_d(t) over duration, with
                               # feed-forward) | regulate (Eq. 17 to the trajectory's end point)
      resolution: twist        # twist (minimum-norm segment twists: passes the fold) | leg_pinv (the paper's
                               # Qdot = -K J_v^+ E on the legs: fails at the fold, reported as a stop reason)

      ## Gains and timing
      gain: 20.0               # K of Eq. 17, 1/s, [0.001, 10000]; gain * dt must be < 1
      gamma: 0.05              # switching radius of Eq. 21, m, [1e-06, 10]
      waypoints: 21            # m, number of waypoints of Eq. 20 (start and end included), [2, 100000]
      duration: 5.0            # T, duration of the tracking phase (mode tracking), s, [0.001, 3600]
      start_tolerance: 1.0e-05 # tracking starts (regulate ends) this close to the point, m, [1e-09, 1]
      regulate_timeout: 10.0   # give up regulating to the start point after this long, s, [0.001, 3600]
      approach_speed: 5.0      # tracking: the largest tip speed of the approach to p_d(0), m/s, [0, 10000];
                               # 0 = unlimited (Eq. 17 as it is; from paper, fetch starts 7.1 m away: 140 m/s)

      ## Secondary tasks in the null space of the tip task (twist resolution)
      nullspace_gain: 5.0      # pushes legs back inside [l_min + margin, l_max - margin], 1/s, [0, 10000]; 0 = off
      fold_gain: 0.0           # pushes segment heights away from the fold height h*, m/s, [0, 100]; 0 = off

      ## Leg limits and the second-order step (twist resolution)
      limit_mode: saturate     # saturate | scale: a step that would break a leg limit is redistributed over the
                               # other degrees of freedom (saturation in the null space; the task is scaled only
                               # when nothing fits, reported as infeasible), or the whole step scaled at once
      second_order: true       # true | false: correct each step by the tip of the predicted chain, so the tip moves
                               # by v dt to O(dt^3) and the tracking error is O(dt^2); false: first order

      ## Paper's law options and damped least squares
      frozen_radii: false      # leg_pinv with the paper's frozen-radius Jacobian (Eq. 11), true | false
      epsilon: 0.001           # smallest singular value below which damping starts, m, [0, 1]
      lambda_max: 0.05         # damping factor at a singularity, m, [0, 1]

      ## Safety
      error_limit: 100.0       # tip error beyond which the controller stops as diverging, m, [1e-06, 1e+06]
      error_bound: 0.05        # rms tip error within which a completed run converges, m, [1e-09, 1000] (to the
                               # curve when switching, to p_d(t) when tracking)
