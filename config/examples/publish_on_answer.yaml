# Real time: a state held for the graph's answer goes out as soon as the answer comes (stamped with its tick),
# instead of the next tick's state (the simulator's publish_on_answer, default false; README, "One state at a time"), e.g.
#   python scripts/launch_arm.py --controller tracking --duration 5 --dt 0.01 --realtime \
#       --config config/examples/publish_on_answer.yaml
/**/simulator:
  ros__parameters:
    publish_on_answer: true
