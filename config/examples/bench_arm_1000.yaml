# The bench's 1000-segment arm (scripts/bench.py: alpha = 0.95^(19/(N-1)) keeps the 20-segment arm's total taper):
#   python scripts/simulate.py --config config/examples/bench_arm_1000.yaml
/**:
  ros__parameters:
    arm:
      segments: 1000       # N
      alpha: 0.9990249275508837   # r_b / r_a of every segment, 0.95^(19/999)
