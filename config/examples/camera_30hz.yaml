# A realistic tip camera (issue 11's target): 30 Hz, 20 ms latency, 0.5 mm noise per axis, e.g.
#   python scripts/launch_arm.py --controller tracking --duration 5 --dt 0.01 --realtime \
#       --config config/examples/camera_30hz.yaml
/**/tip_vision:
  ros__parameters:
    rate: 30.0               # measurements per simulated second, Hz
    latency: 0.02            # delay between taking and publishing a measurement, sim s
    noise_position: 0.0005   # standard deviation of the position noise per axis, m
    seed: 0
