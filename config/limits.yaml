# Leg actuator limits (octo_ros.control.LegLimits), in ROS 2 parameter-file format. The controller
# keeps its steps inside them (it scales a step down, keeping its direction, and reports it), and the
# simulator clamps and reports. Every value is listed once, with its unit and range, in
# octo_ros/spec/settings.py (LIMIT_SPECS).
#
# The length limits scale with the arm: 0 means relative to each segment's own home legs (l_min_ratio x
# its shortest, l_max_ratio x its longest, a band of margin_ratio x the range), so every N from 1 to 100
# (and the bench's 1000) starts inside its limits from both presets. A value > 0 is absolute and holds for
# every segment (it wins over the ratio); an arm whose home pose it excludes is refused in one line.
# The ratios cover, with ~1.5x headroom, the legs of the five trajectories run without limits (0.57-4.6 x
# home at N = 20, 0.032-6.9 x at N = 100 from the paper preset with alpha = 0.95; octo_ros/control/limits.py).
# v_max is absolute: at N = 20 it slows only the first 40 ms of reach from the paper home (K |E| = 90 m/s
# asks segment 1 for 133 m/s; every other run stays below 3.7 m/s).
/**:
  ros__parameters:
    limits:
      l_min: 0.0           # shortest leg length, m, [0, 100]; 0: relative (l_min_ratio x each segment's shortest home leg)
      l_max: 0.0           # longest leg length, m, [0, 100]; 0: relative (l_max_ratio x each segment's longest home leg);
                           # also sets the reach checked before a run (the straight arm with every leg at its l_max:
                           # 37.8 m for N = 20, paper)
      v_max: 10.0          # largest leg speed |dl/dt|, m/s, [1e-06, 1e+06], absolute
      margin: 0.0          # band inside each length limit where the null-space task acts, m, [0, 10]; 0: relative
                           # (margin_ratio x (l_max - l_min) of each segment); 2 * margin < l_max - l_min
      l_min_ratio: 0.02    # relative l_min: this times each segment's shortest home leg, [1e-06, 1]
      l_max_ratio: 6.0     # relative l_max: this times each segment's longest home leg, [1, 1e+06]
      margin_ratio: 0.02   # relative margin: this times each segment's l_max - l_min, [0, 0.49]
