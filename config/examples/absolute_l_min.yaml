# The absolute shortest leg of the package before issue 13 (README, "Issue 13"): an arm whose home it excludes
# is refused in one line, e.g. python scripts/simulate.py --segments 50 --config config/examples/absolute_l_min.yaml
/**:
  ros__parameters:
    limits:
      l_min: 0.08      # shortest leg length, m, for every segment
