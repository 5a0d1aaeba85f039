# Real time with two states in the graph at once (the simulator's states_in_flight, default 1), e.g.
#   python scripts/launch_arm.py --controller tracking --duration 5 --dt 0.01 --realtime --processes split \
#       --config config/examples/states_in_flight_2.yaml
/**/simulator:
  ros__parameters:
    states_in_flight: 2      # states published and not yet answered, at most
