# Leg speed limit lifted (the reference runs of README, "Issue 13").
/**:
  ros__parameters:
    limits:
      v_max: 1000.0    # largest leg speed |dl/dt|, m/s
