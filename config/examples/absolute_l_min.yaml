# The absolute shortest leg of the package before issue 13, on the arm of before issue 13 (a fixed alpha = 0.95; the
# default alpha now follows N, and its N = 50 arm's legs are all longer than 0.08 m): an arm whose home the limit
# excludes is refused in one line (README, "Issue 13"), e.g.
#   python scripts/simulate.py --segments 50 --config config/examples/absolute_l_min.yaml
/**:
  ros__parameters:
    arm:
      alpha: 0.95      # r_b / r_a of every segment (Eq. 5), (0, 1]
    limits:
      l_min: 0.08      # shortest leg length, m, for every segment
