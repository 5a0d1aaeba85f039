# A fixed per-segment taper alpha = 0.95 for every N (the default before issue 13; the default now follows the arm:
# 0.95 up to N = 20, 0.95^(19/(N-1)) beyond). At N = 100 from the paper preset it gives the near-flat lower segments
# (19 um tall at the base) that the simulator's fallbacks handle (README, "Issue 13"), e.g.
#   python scripts/simulate.py --segments 100 --trajectory fetch --config config/examples/alpha_0.95.yaml
/**:
  ros__parameters:
    arm:
      alpha: 0.95          # r_b / r_a of every segment (Eq. 5), (0, 1]: holds for every N
