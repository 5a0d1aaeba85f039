# Leg speed limit of issue 13's benchmarks (README, "Issue 13"): every other value is the spec default.
#   python scripts/simulate.py --trajectory ellipse --controller tracking --duration 2.5 --config config/examples/v_max_0.5.yaml
/**:
  ros__parameters:
    limits:
      v_max: 0.5       # largest leg speed |dl/dt|, m/s
