# The simulator node (octo_ros/nodes/simulator.py), in ROS 2 parameter-file format:
#   python -m octo_ros.nodes.simulator --ros-args --params-file config/arm.yaml --params-file config/limits.yaml \
#       --params-file config/simulator.yaml
# Its arm.* and limits.* come from config/arm.yaml and config/limits.yaml, its dt and realtime (shared with the
# controller) from config/controller.yaml; these are its own parameters,
# with their defaults (units and ranges as declared by the node: `ros2 param describe /octo/simulator max_command_age`).
# scripts/launch_arm.py reads this file too; its --dt, --time-limit, --trajectory and --realtime win.
# The section is /** (every node), as in arm.yaml: a node-specific section (/**/simulator) would not be
# overridden by a later `-p name:=value` in rcl once a /** file came first. The controller declares
# trajectory, diagnostics_period, commander and qos_depth too and shares these values; no other node declares the rest.
/**:
  ros__parameters:
    trajectory: "ellipse"  # Reference curve published on simulator/reference: a builtin name (line, ellipse, sinusoid, reach, fetch) or a CSV path. [read-only]
    reference_points: 400  # Points of the published reference Path. ([2, 100000])
    time_limit: 0.0  # Stop stepping at this simulated time, s (0: never). (>= 0)
    max_command_age: 0.02  # A command's set-point older than this is stale: its segment goes to the set-point and holds it (a position interface without a new command), sim s. (>= 0)
    resend_period: 1.0  # Lock-step: publish the current state again when not all commands arrived within this long, wall s. (>= 0.01)
    start_match_timeout: 5.0  # On start, wait at most this long for every joint_states, leg command and tip pose link of this node to be matched before state 0 is published, wall s. (>= 0)
    first_resend_period: 0.2  # Lock-step: until the first state is answered, publish it again after this long (links matched after the start; start-up, not a fault: logged at info), wall s. (>= 0.01)
    command_timeout: 1.5  # Lock-step: a segment whose command has not come this long after the state was published is held still and stepped without (0: wait for ever); real time: the start-up grace before a segment never commanded is reported as held, wall s. (>= 0)
    realtime_start_wait: 2.0  # Real time: the wall-clock schedule starts once every segment has its first command (the controller's answer to state 0, which the arm waits for at rest), or after this long (0: at once); state 0 is published again every first_resend_period meanwhile, wall s. (>= 0)
    autostart: true  # Start once every joint_states / leg_velocity_cmd / tip_pose endpoint is matched (false: wait for the simulator/start service). [read-only]
    markers_period: 0.05  # Simulated seconds between arm_markers (0: none). (>= 0)
    clock_period: 0.01  # Simulated seconds between /clock messages (0: every step; 0.01: 100 Hz, ten times gazebo_ros's default rate; every message carries its own stamp). (>= 0)
    publish_skipped: false  # Real time: the joint states of the ticks a late callback stepped before the newest, and of the ticks that waited for an answer (states_in_flight), are published too (the last 7 at most, after the newest /clock, before the newest state), so that every segment solves every tick's legs. The segments declare it too (hold up to 8 joint states, solve those behind the ROS clock without publishing them): this /** line sets both. [read-only]
    states_in_flight: 1  # Real time: at most this many states published and not yet answered (a leg command with a newer stamp answers one); a tick beyond them is stepped but its state waits, unpublished and counted, so that no state queues behind another in a graph that needs more than a tick per state (two in the split measured worse than one: README, "One state at a time"). ([1, 20]) [read-only]
    publish_on_answer: false  # Real time: a state held for states_in_flight goes out as soon as the answer comes, stamped with its tick (deferred), instead of the next tick's (README, "One state at a time": near the fold better, on the reach worse). [read-only]
    answer_wait: 3  # Real time: ticks in a row a state may wait for states_in_flight to fall; the next is published (a timeout: the states before count as lost), and after three timeouts in a row with no answer every tick is, until one comes (0: every tick published, states_in_flight ignored), ticks. ([0, 100]) [read-only]
    diagnostics_period: 0.1  # Simulated seconds between /diagnostics reports (0: every step, as the launcher's run collector needs; warnings and errors are always sent). (>= 0)
    commander: "controller"  # The node whose leg commands the simulator accepts (a name in the namespace, or an absolute /ns/name); other senders are refused and reported, and a controller that is not it stands by. Set the simulator's at run time to hand over (the node must be publishing the command topics); the controllers follow.
    qos_depth: 100  # Depth of every reliable keep-last stream. ([2, 100000]) [read-only]
