"""A lost segment told where it is (issue 11): the controller's pose hint and the segment that finds its pose from it,
node by node over real DDS. The ROS-free halves are in test_policy.py (SegmentLossPolicy.estimates) and
test_proprioception.py (Proprioception.hint)."""
import time

import numpy as np
import pytest

rclpy = pytest.importorskip("rclpy")
from geometry_msgs.msg import TransformStamped  # noqa: E402
from rclpy.node import Node  # noqa: E402
from rclpy.parameter import Parameter  # noqa: E402
from sensor_msgs.msg import JointState  # noqa: E402
from test_proprioception import _HINTED, _LOST_LEGS, _pose  # noqa: E402

from octo_ros.kinematics import ArmModel, exp_so3  # noqa: E402
from octo_ros.kinematics.quaternion import matrix_pq  # noqa: E402
from octo_ros.nodes.segment import SegmentNode  # noqa: E402
from octo_ros.ros.executor import make_executor  # noqa: E402
from octo_ros.ros.names import segment_frame  # noqa: E402
from octo_ros.ros.qos import state_qos  # noqa: E402
from octo_ros.ros.wire import (  # noqa: E402
    decode_transform_stamped,
    encode_joint_state,
    encode_transform_stamped,
    joint_names_blob,  # noqa: E402
)

HINT, JOINTS, POSE = ("/octo/segment_06/pose_hint", "/octo/segment_06/joint_states", "/octo/segment_06/local_pose")
NAMES = joint_names_blob([f"seg06_leg{k}" for k in range(1, 7)])


def spin_until(executor, predicate, timeout=10.0):
    t_end = time.monotonic() + timeout
    while not predicate() and time.monotonic() < t_end:
        executor.spin_once(timeout_sec=0.02)
    return predicate()


def _segment_alone(ros_context, i):
    """Segment ``i`` (paper, N = 20) on an events executor with a node ``io`` publishing its joint_states and
    pose_hint and recording its local_pose. :return: (segment, io, joint publisher, hint publisher, poses heard,
    executor)."""
    seg = SegmentNode(i, context=ros_context, namespace="/octo",
                      parameter_overrides=[Parameter("arm.segments", value=20)])
    io = Node("io", context=ros_context)
    pub_joint = io.create_publisher(JointState, f"/octo/segment_{i:02d}/joint_states", state_qos(10))
    pub_hint = io.create_publisher(TransformStamped, f"/octo/segment_{i:02d}/pose_hint", state_qos(10))
    poses = []
    io.create_subscription(TransformStamped, f"/octo/segment_{i:02d}/local_pose",
                           lambda data: poses.append(decode_transform_stamped(data)), state_qos(100), raw=True)
    ex = make_executor("events", ros_context)
    for n in (seg, io):
        ex.add_node(n)
    return seg, io, pub_joint, pub_hint, poses, ex


def test_a_lost_segment_finds_its_pose_from_the_hint_on_its_topic(ros_context):
    """Segment 6 (paper, N = 20) alone: a state whose legs have no pose loses it, and it listens to its pose_hint;
    the legs of a real run's lost segment (eight poses, none reached from its history, home or the pressed home)
    stay rejected; a hint with NaN is rejected and named; the hint 1 mm and 0.01 rad off the pose gives, at the next
    state, local_pose on the hinted pose to 1e-9."""
    seg, io, pub_joint, pub_hint, poses, ex = _segment_alone(ros_context, 6)
    m = ArmModel.from_preset("paper", 20).subset(5)
    home = m.home_local_T()[0]
    legs0 = m.leg_lengths(home[None])[0]

    def state(k, legs):
        pub_joint.publish(encode_joint_state(k * 10_000_000, NAMES, legs, np.zeros(6)))

    try:
        assert spin_until(ex, lambda: io.count_subscribers(JOINTS) and io.count_publishers(POSE))
        state(1, legs0)
        assert spin_until(ex, lambda: len(poses) == 1)
        assert spin_until(ex, lambda: io.count_subscribers(HINT) == 1)   # listening from the start
        bad = legs0.copy()
        bad[0] *= 3.0
        state(2, bad)                                              # no pose: lost
        assert spin_until(ex, lambda: seg.guard.count == 1)
        state(3, _LOST_LEGS)                                       # its own search finds none
        assert spin_until(ex, lambda: seg.guard.count == 2) and len(poses) == 1
        nan = encode_transform_stamped(30_000_000, segment_frame(5), segment_frame(6), [np.nan] + [0.0] * 5 + [1.0])
        pub_hint.publish(nan)
        assert spin_until(ex, lambda: seg.guard.count == 3)
        assert seg.guard.last_topic == HINT and "NaN" in seg.guard.last_reason and seg.proprioception.hints == 0
        truth = _pose(_HINTED)
        hint = truth.copy()
        hint[:3, :3] = exp_so3(np.array([[0.0, 0.01, 0.0]]))[0] @ truth[:3, :3]
        hint[:3, 3] += 1e-3
        pub_hint.publish(encode_transform_stamped(30_000_000, segment_frame(5), segment_frame(6), matrix_pq(hint)))
        assert spin_until(ex, lambda: seg.proprioception.hints == 1)
        state(4, _LOST_LEGS)
        assert spin_until(ex, lambda: len(poses) == 2)
        ns, frame, child, pq = poses[-1]
        assert ns == 40_000_000 and (frame, child) == (segment_frame(5), segment_frame(6))
        assert np.abs(pq[:3] - truth[:3, 3]).max() <= 1e-9
        assert np.abs(pq - matrix_pq(truth)).max() <= 1e-9 or np.abs(pq[3:] + matrix_pq(truth)[3:]).max() <= 1e-9
        assert seg.guard.count == 3 and seg.proprioception.from_hint == 1
        assert seg.proprioception.corrections == 0
    finally:
        ex.shutdown()
        for n in (seg, io):
            n.destroy_node()


def test_the_controller_tells_a_segment_missing_from_the_chain_where_it_is(ros_context):
    """The controller alone (N = 6): a chain with a gap at segment 3 and the tip of the same stamp, a bent arm; it
    publishes segment_03/pose_hint, stamped with the state, the segment's pose by Eq. 15 to 1e-9, and no hint to
    the segments it hears."""
    from geometry_msgs.msg import PoseArray, PoseStamped

    from octo_ros.cli.common import build_parser, settings_from_args
    from octo_ros.kinematics import make_T
    from octo_ros.launch import GraphOptions
    from octo_ros.launch.parameters import node_parameters
    from octo_ros.nodes.controller import ControllerNode
    from octo_ros.ros.guard import GAP_ROW
    from octo_ros.ros.wire import encode_pose_array, encode_pose_stamped

    s = settings_from_args(build_parser("t", "").parse_args(["--segments", "6", "--dt", "0.005", "--no-output"]))
    params = node_parameters(s, GraphOptions())["controller"]
    ctrl = ControllerNode(context=ros_context, namespace="/octo",
                          parameter_overrides=[Parameter(k, value=v) for k, v in params.items()])
    io = Node("io", context=ros_context, namespace="/octo")
    pub_chain = io.create_publisher(PoseArray, "segment_06/chain", state_qos(10))
    pub_tip = io.create_publisher(PoseStamped, "tip_vision/tip_pose", state_qos(10))
    hints = {}
    for i in (2, 3, 4):
        io.create_subscription(TransformStamped, f"segment_0{i}/pose_hint",
                               lambda data, i=i: hints.setdefault(i, []).append(decode_transform_stamped(data)),
                               state_qos(10), raw=True)
    ex = make_executor("events", ros_context)
    for n in (ctrl, io):
        ex.add_node(n)
    arm = s.arm
    rng = np.random.default_rng(11)
    T = arm.home_local_T()
    T = make_T(exp_so3(rng.normal(scale=0.1, size=(6, 3))) @ T[:, :3, :3], T[:, :3, 3])
    rows = np.array([matrix_pq(x) for x in T])
    rows[2] = GAP_ROW
    tip = matrix_pq(arm.G_T_0 @ arm.chain(T)[-1])
    try:
        assert spin_until(ex, lambda: pub_chain.get_subscription_count() and pub_tip.get_subscription_count())
        ns = 5_000_000
        t_end = time.monotonic() + 10
        while 3 not in hints and time.monotonic() < t_end:   # the hint's publisher is made at the first gap
            pub_chain.publish(encode_pose_array(ns, "base", rows))
            pub_tip.publish(encode_pose_stamped(ns, "world", tip))
            spin_until(ex, lambda: 3 in hints, 0.3)
            ns += 5_000_000
        assert 3 in hints, "no pose hint for the segment missing from the chain"
        stamp, frame, child, pq = hints[3][-1]
        assert (frame, child) == (segment_frame(2), segment_frame(3)) and stamp % 5_000_000 == 0
        assert np.abs(pq[:3] - T[2, :3, 3]).max() <= 1e-9
        assert min(np.abs(pq[3:] - matrix_pq(T[2])[3:]).max(), np.abs(pq[3:] + matrix_pq(T[2])[3:]).max()) <= 1e-9
        assert 2 not in hints and 4 not in hints
    finally:
        ex.shutdown()
        for n in (ctrl, io):
            n.destroy_node()


def test_a_segment_lost_for_lost_after_states_passes_the_chain_on_with_a_gap_at_itself(ros_context):
    """Segment 6 alone, lost_after = 3, the chain of segment 5 coming with every state: states whose legs have no
    pose get no chain until the third in a row, which goes on up the arm with a gap at segment 6 (whether the chain
    from below came before or after the joint state); before, a lost segment stopped the chain for good."""
    from geometry_msgs.msg import PoseArray

    from octo_ros.kinematics.quaternion import matrix_pq
    from octo_ros.ros.wire import decode_pose_array, encode_pose_array

    seg = SegmentNode(6, context=ros_context, namespace="/octo", parameter_overrides=[
        Parameter("arm.segments", value=20), Parameter("lost_after", value=3)])
    io = Node("io", context=ros_context)
    pub_joint = io.create_publisher(JointState, JOINTS, state_qos(10))
    pub_below = io.create_publisher(PoseArray, "/octo/segment_05/chain", state_qos(10))
    chains = []
    io.create_subscription(PoseArray, "/octo/segment_06/chain", lambda data: chains.append(decode_pose_array(data)),
                           state_qos(100), raw=True)
    ex = make_executor("events", ros_context)
    for n in (seg, io):
        ex.add_node(n)
    arm = ArmModel.from_preset("paper", 20)
    below = np.array([matrix_pq(T) for T in arm.home_local_T()[:5]])
    legs0 = arm.home_legs()[5]

    def joint(k, legs):
        pub_joint.publish(encode_joint_state(k * 10_000_000, NAMES, legs, np.zeros(6)))

    def chain(k):
        pub_below.publish(encode_pose_array(k * 10_000_000, "base", below))

    try:
        assert spin_until(ex, lambda: io.count_subscribers(JOINTS) and io.count_subscribers("/octo/segment_05/chain")
                          and io.count_publishers("/octo/segment_06/chain"))
        joint(1, legs0)
        chain(1)
        assert spin_until(ex, lambda: len(chains) == 1) and np.all(np.isfinite(chains[0][2]))
        for k in (2, 3):                                       # lost, not yet for lost_after states: no chain
            joint(k, _LOST_LEGS)
            assert spin_until(ex, lambda k=k: seg.guard.count == k - 1)
            chain(k)
            assert not spin_until(ex, lambda: len(chains) > 1, 0.3)
        chain(4)                                               # the chain from below first, then the joint state
        assert spin_until(ex, lambda: 40_000_000 in seg._pending)
        joint(4, _LOST_LEGS)
        assert spin_until(ex, lambda: len(chains) == 2)
        joint(5, _LOST_LEGS)                                   # the joint state first
        assert spin_until(ex, lambda: seg.guard.count == 4)
        chain(5)
        assert spin_until(ex, lambda: len(chains) == 3)
        for (ns, frame, pq), k in zip(chains[1:], (4, 5)):
            assert ns == k * 10_000_000 and frame == "base" and pq.shape == (6, 7)
            assert np.allclose(pq[:5], below) and np.all(np.isnan(pq[5]))   # a gap at segment 6
    finally:
        ex.shutdown()
        for n in (seg, io):
            n.destroy_node()


def test_a_segment_told_that_its_pose_is_the_other_one_of_its_legs_goes_on_from_there(ros_context):
    """Segment 1 (paper, N = 20) alone, 6 mm below its fold: its legs' other pose lies 6 mm above. A pose_hint of that
    other pose for its newest state, the controller's word from the tip (StatePredictor._unfold), replaces its motion,
    and its next state (legs of the upper pose moved 0.5 mm up) is solved on the upper side, to 1e-9; from its own
    history it lands on the lower one. A hint whose legs are not those of the state is ignored."""
    from octo_ros.kinematics import make_T

    names = joint_names_blob([f"seg01_leg{k}" for k in range(1, 7)])
    hint_topic, joints, pose_topic = ("/octo/segment_01/pose_hint", "/octo/segment_01/joint_states",
                                      "/octo/segment_01/local_pose")
    seg, io, pub_joint, pub_hint, poses, ex = _segment_alone(ros_context, 1)
    m = ArmModel.from_preset("paper", 20).subset(0)
    h_star = float(m.fold_height()[0])

    def straight(h):
        R = exp_so3(np.array([[0.02, 0.0, 0.0]]))[0]
        return make_T(R, R[:, 2] * h)

    below = straight(h_star - 0.006)
    above = m.across_fold(below[None])[0][0]
    assert m.heights(above[None])[0] > h_star + 0.005

    def state(k, T):
        pub_joint.publish(encode_joint_state(k * 10_000_000, names, m.leg_lengths(T[None])[0], np.zeros(6)))

    def hint(k, T):
        pub_hint.publish(encode_transform_stamped(k * 10_000_000, "base", segment_frame(1), matrix_pq(T)))

    try:
        assert spin_until(ex, lambda: io.count_subscribers(joints) and io.count_subscribers(hint_topic)
                          and io.count_publishers(pose_topic))
        state(1, below)
        assert spin_until(ex, lambda: poses and poses[-1][0] == 10_000_000)   # (then again, as a heartbeat)
        assert np.abs(poses[-1][3][:3] - below[:3, 3]).max() <= 1e-9         # from home (squat): the lower pose
        off = above.copy()
        off[2, 3] += 0.01
        hint(1, off)                                                         # not the legs of state 1: ignored
        spin_until(ex, lambda: seg.proprioception.corrections > 0, 0.5)
        assert seg.proprioception.corrections == 0
        hint(1, above)
        assert spin_until(ex, lambda: seg.proprioception.corrections == 1)
        nxt = above.copy()
        nxt[:3, 3] *= 1.0 + 0.0005 / m.heights(above[None])[0]
        state(2, nxt)
        assert spin_until(ex, lambda: poses[-1][0] == 20_000_000)
        assert np.abs(poses[-1][3][:3] - nxt[:3, 3]).max() <= 1e-9
        assert seg.guard.count == 0
    finally:
        ex.shutdown()
        for n in (seg, io):
            n.destroy_node()
