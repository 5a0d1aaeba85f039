# Leg actuator limits (octo_ros.control.LegLimits), in ROS 2 parameter-file format. The controller
# scales a step down (keeping its direction) so that no leg breaks them, and the simulator clamps and
# reports. Every value is listed once, with its unit and range, in octo_ros/settings.py (LIMIT_SPECS).
#
# The defaults let all five paper trajectories run from both presets, in both the switching and the
# tracking mode (N = 20, K = 20, dt = 1 ms). Measured without limits over
# those 20 runs: legs 0.140 m (fetch, paper) to 1.133 m (reach, paper), leg speed up to 132.9 m/s
# (reach from paper, in the first 40 ms: the tip starts 4.5 m from the first waypoint and K |E| = 90 m/s;
# every other run stays below 3.7 m/s). With v_max = 10 m/s the controller scales that approach down
# (reported as limited steps); the run still reaches all 21 waypoints with the same RMSE.
/**:
  ros__parameters:
    limits:
      l_min: 0.08      # shortest leg length, m, [0.0001, 100]; must be < l_max
      l_max: 1.5       # longest leg length, m, [0.0001, 100]; also sets the reach checked before a run
                       # (the straight arm with every leg at l_max: 30.0 m for the defaults)
      v_max: 10.0      # largest leg speed |dl/dt|, m/s, [1e-06, 1e+06]
      margin: 0.02     # band inside each length limit where the null-space task acts, m, [0, 10];
                       # 2 * margin < l_max - l_min
