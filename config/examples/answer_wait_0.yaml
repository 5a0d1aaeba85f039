# Real time with every tick's state published, as before the simulator's answer_wait (the states queue behind each
# other in a graph that needs more than a tick per state), e.g.
#   python scripts/launch_arm.py --controller tracking --duration 5 --dt 0.01 --realtime \
#       --config config/examples/answer_wait_0.yaml
/**/simulator:
  ros__parameters:
    answer_wait: 0           # ticks a state may wait for the answer to the last one (0: every tick published)
