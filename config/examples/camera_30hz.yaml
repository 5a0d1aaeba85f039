# A realistic tip camera (issue 11's target): 30 Hz, 20 ms latency, 0.5 mm noise per axis, e.g.
#   python scripts/launch_arm.py --controller tracking --duration 5 --dt 0.01 --realtime \
#       --config config/examples/camera_30hz.yaml
# The controller carries each tip pose through the chain to the state's stamp (octo_ros.control.tip_fusion) and
# averages the base frame the measurements give over tip_filter_tau (the arm's base is fixed).
/**/tip_vision:
  ros__parameters:
    rate: 30.0               # measurements per simulated second, Hz
    latency: 0.02            # delay between taking and publishing a measurement, sim s
    noise_position: 0.0005   # standard deviation of the position noise per axis, m
    seed: 0
/**/controller:
  ros__parameters:
    tip_filter_tau: 0.3      # time constant of the base estimate's low-pass filter, sim s (0: none)
