"""Recording and replay: rosbag2/MCAP bags written by the recorder node, read back complete or cut short.

Real DDS (the per-run domain of conftest.py): small publisher nodes of this test feed a recorder in
the same process, or a recorder subprocess that is killed with SIGKILL mid-run.
"""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

rclpy = pytest.importorskip("rclpy")

from builtin_interfaces.msg import Time  # noqa: E402
from geometry_msgs.msg import Pose, PoseArray, PoseStamped  # noqa: E402
from rclpy.executors import SingleThreadedExecutor  # noqa: E402
from rclpy.node import Node  # noqa: E402
from rclpy.qos import QoSProfile, ReliabilityPolicy  # noqa: E402
from rosbags.rosbag2 import Reader  # noqa: E402
from rosgraph_msgs.msg import Clock as ClockMsg  # noqa: E402
from sensor_msgs.msg import JointState  # noqa: E402
from std_msgs.msg import String  # noqa: E402

from octo_ros.recording import (  # noqa: E402
    BagError,
    BagInfo,
    BagWriter,
    add_recorder,
    bag_info,
    publish_run_info,
    read_bag,
    read_messages,
    recover_bag,
)
from octo_ros.recording.bag import jazzy_typestore  # noqa: E402

NS = "/rec"
MS = 1_000_000


def _stamp(k: int) -> Time:
    return Time(sec=k // 1000, nanosec=(k % 1000) * MS)


class _Source:
    """Publishers of a small fake run in namespace NS: /clock, joint states, a pose, a chain, a best-effort
    topic, one topic outside the namespace (not to be recorded) and one extra topic (to be recorded)."""

    def __init__(self, context, name="source"):
        self.node = Node(name, namespace=NS, context=context)
        n = self.node
        self.clock = n.create_publisher(ClockMsg, "/clock", 10)
        self.js = n.create_publisher(JointState, "segment_01/joint_states", 10)
        self.pose = n.create_publisher(PoseStamped, "simulator/tip_pose", 10)
        self.chain = n.create_publisher(PoseArray, "segment_02/chain", 10)
        best_effort = QoSProfile(depth=10, reliability=ReliabilityPolicy.BEST_EFFORT)
        self.noisy = n.create_publisher(PoseStamped, "tip_vision/tip_pose", best_effort)
        self.outside = n.create_publisher(String, "/elsewhere/chatter", 10)
        self.extra = n.create_publisher(String, "/extra_topic", 10)
        self.k = 0

    def publish(self) -> None:
        """One cycle: the clock at k ms, then one message per topic carrying k."""
        k = self.k
        self.clock.publish(ClockMsg(clock=_stamp(k)))
        self.js.publish(JointState(name=["seg01_leg1"], position=[float(k)], velocity=[0.5 * k]))
        ps = PoseStamped()
        ps.header.stamp = _stamp(k)
        ps.header.frame_id = "world"
        ps.pose.position.x = float(k)
        self.pose.publish(ps)
        self.noisy.publish(ps)
        self.chain.publish(PoseArray(poses=[Pose(), Pose()]))
        self.outside.publish(String(data=str(k)))
        self.extra.publish(String(data=str(k)))
        self.k += 1

    def recorder_matched(self, count=1) -> bool:
        pubs = (self.js, self.pose, self.chain, self.noisy)
        return all(p.get_subscription_count() >= count for p in pubs)


RECORDED = {
    "/clock": "rosgraph_msgs/msg/Clock",
    f"{NS}/segment_01/joint_states": "sensor_msgs/msg/JointState",
    f"{NS}/simulator/tip_pose": "geometry_msgs/msg/PoseStamped",
    f"{NS}/segment_02/chain": "geometry_msgs/msg/PoseArray",
    f"{NS}/tip_vision/tip_pose": "geometry_msgs/msg/PoseStamped",
    f"{NS}/run_info": "std_msgs/msg/String",
    "/extra_topic": "std_msgs/msg/String",
}


def _spin_until(executor, done, timeout=5.0):
    end = time.monotonic() + timeout
    while not done() and time.monotonic() < end:
        executor.spin_once(timeout_sec=0.005)
    return done()


def test_record_and_read_back(ros_context, tmp_path):
    """In-process recorder: every topic of the namespace + /clock + extras, counts, data, sim-time stamps,
    run_info, metadata.yaml read by rosbags' own rosbag2 reader."""
    executor = SingleThreadedExecutor(context=ros_context)
    src = _Source(ros_context)
    settings = {"segments": 3, "preset": "paper", "gain": 2.5, "waypoints": (1, 2)}
    publish_run_info(src.node, settings)
    executor.add_node(src.node)
    bag = tmp_path / "run"
    rec = add_recorder(executor, bag, namespace=NS, extra_topics=["/extra_topic"])
    try:
        assert rec.wait_until_ready(timeout=5.0)
        assert set(rec.topics) == set(RECORDED)
        assert rec.topics == RECORDED
        cycles = 40
        for _ in range(cycles):
            src.publish()
            executor.spin_once(timeout_sec=0.0)
        ok = _spin_until(
            executor,
            lambda: (
                all(rec.message_counts.get(t, 0) >= cycles for t in RECORDED if t != f"{NS}/run_info")
                and rec.message_counts[f"{NS}/run_info"] == 1
            ),
        )
        counts = rec.message_counts
        assert ok, counts
    finally:
        rec.close()
        rec.destroy_node()
        src.node.destroy_node()
        executor.shutdown()

    # rosbags' reader: a rosbag2 bag (metadata.yaml version 9, MCAP storage), topics, types, counts
    with Reader(bag) as reader:
        got = {c.topic: (c.msgtype, c.msgcount) for c in reader.connections}
        assert got == {t: (RECORDED[t], counts[t]) for t in RECORDED}
        assert reader.message_count == sum(counts.values())
        store = jazzy_typestore()
        js_conn = [c for c in reader.connections if c.topic.endswith("joint_states")]
        positions = [store.deserialize_cdr(raw, c.msgtype).position[0] for c, _, raw in reader.messages(js_conn)]
        assert positions == [float(k) for k in range(cycles)]
    meta = (bag / "metadata.yaml").read_text()
    assert "version: 9" in meta and "storage_identifier: mcap" in meta
    info = bag_info(bag)
    assert info.complete and not info.truncated
    assert info.counts == counts and info.types == RECORDED
    assert info.metadata["message_count"] == sum(counts.values())
    # the type hashes recorded are the ones the publishers announced
    hashes = {
        t["topic_metadata"]["name"]: t["topic_metadata"]["type_description_hash"]
        for t in info.metadata["topics_with_message_count"]
    }
    assert hashes[f"{NS}/segment_01/joint_states"] == store.hash_rihs01("sensor_msgs/msg/JointState")

    # our reader: decoded rclpy messages in recording order, stamped with the ROS clock (sim time)
    msgs = list(read_bag(bag))
    assert len(msgs) == sum(counts.values())
    by_topic = {}
    for topic, msgtype, t_ns, msg in msgs:
        assert msgtype == RECORDED[topic]
        by_topic.setdefault(topic, []).append((t_ns, msg))
    tip = by_topic[f"{NS}/simulator/tip_pose"]
    assert [m.pose.position.x for _, m in tip] == [float(k) for k in range(cycles)]
    assert all(isinstance(m, PoseStamped) for _, m in tip)
    log_times = [t for _, _, t, _ in msgs]
    assert log_times == sorted(log_times)  # receive times on the sim clock only move forward
    assert log_times[-1] <= (cycles - 1) * MS  # /clock reached (cycles - 1) ms: sim time, not wall time
    run_info = json.loads(by_topic[f"{NS}/run_info"][0][1].data)
    assert run_info == {**settings, "waypoints": [1, 2], "format": "octo_ros.run_info/1"}
    assert len(by_topic[f"{NS}/segment_02/chain"][0][1].poses) == 2
    only = list(read_bag(bag, topics=["/clock"], decode=False))
    assert len(only) == cycles and all(isinstance(m, bytes) for *_, m in only)


def test_bad_paths(tmp_path):
    with pytest.raises(BagError, match="no such bag"):
        next(read_bag(tmp_path / "missing"))
    (tmp_path / "empty_dir").mkdir()
    with pytest.raises(BagError, match="not a bag"):
        bag_info(tmp_path / "empty_dir")
    (tmp_path / "junk.mcap").write_bytes(b"not an mcap file at all")
    with pytest.raises(BagError, match="bad magic"):
        bag_info(tmp_path / "junk.mcap")


def test_recorder_refuses_existing_bag(ros_context, tmp_path):
    (tmp_path / "taken").mkdir()
    (tmp_path / "taken" / "file").write_text("x")
    from octo_ros.recording import Recorder

    with pytest.raises(BagError, match="exists already"):
        Recorder(NS, tmp_path / "taken", context=ros_context)


def _write_bag(path, n, chunk_size=2048, flush_every=7):
    """A bag written with BagWriter: n JointStates (position k) at k ms, flushed every few messages."""
    from rclpy.serialization import serialize_message

    store = jazzy_typestore()
    writer = BagWriter(path, chunk_size=chunk_size)
    writer.open()
    conn = writer.add_connection("/j", "sensor_msgs/msg/JointState", typestore=store)
    for k in range(n):
        writer.write(conn, k * MS, serialize_message(JointState(name=["a"], position=[float(k)])))
        if k % flush_every == flush_every - 1:
            writer.flush()
    return writer


def test_cut_file_reads_a_prefix(tmp_path):
    """A file cut at any byte reads as a prefix of the recording, never raises; recover_bag re-indexes it."""
    writer = _write_bag(tmp_path / "full", 300)
    writer.close()
    src = tmp_path / "full" / "full_0.mcap"
    data = src.read_bytes()
    expect = [float(k) for k in range(300)]
    assert [m.position[0] for *_, m in read_bag(tmp_path / "full")] == expect
    cut_dir = tmp_path / "cut"
    cut_dir.mkdir()
    previous = -1
    for size in list(range(0, len(data), max(1, len(data) // 97))) + [len(data) - 1]:
        (cut_dir / "cut_0.mcap").write_bytes(data[: max(size, 8)])
        info = BagInfo(path=cut_dir, mcap_path=cut_dir / "cut_0.mcap")
        got = [m.position[0] for *_, m in read_bag(cut_dir, info=info)]
        assert got == expect[: len(got)]
        assert len(got) >= previous  # more bytes never give fewer messages
        previous = len(got)
        assert info.truncated and not info.complete
        assert info.readable_bytes <= size
    assert previous >= 290  # one small chunk (2 KiB) lost at most
    out = recover_bag(cut_dir, tmp_path / "recovered")
    assert out.truncated
    with Reader(tmp_path / "recovered") as reader:
        assert reader.message_count == previous
        assert [c.topic for c in reader.connections] == ["/j"]


def test_unflushed_writer_dies(tmp_path):
    """A writer that never closes (the process dies): what was flushed is read back."""
    writer = _write_bag(tmp_path / "dead", 100, chunk_size=1 << 20, flush_every=10)
    # no close(): simulate the death by reading the file as the OS has it now
    got = [m.position[0] for *_, m in read_bag(tmp_path / "dead")]
    assert got == [float(k) for k in range(100)]  # the last flush was right after message 99
    info = bag_info(tmp_path / "dead")
    assert info.truncated and not info.complete and info.metadata is None
    writer.abort()


def _recorder_process(bag: Path, env: dict) -> subprocess.Popen:
    cmd = [sys.executable, "-m", "octo_ros.recording.recorder", str(bag), "--namespace", NS, "--flush-period", "0.1"]
    return subprocess.Popen(cmd, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def test_killed_recorder_is_readable(ros_context, ros_subprocess_env, tmp_path):
    """Two recorder processes on one run: SIGKILL to one (truncated bag, still readable up to its last flush,
    recoverable), SIGINT to the other (complete bag)."""
    src = _Source(ros_context, name="source_kill")
    killed, stopped = tmp_path / "killed", tmp_path / "stopped"
    procs = [_recorder_process(killed, ros_subprocess_env), _recorder_process(stopped, ros_subprocess_env)]
    try:
        end = time.monotonic() + 20.0
        while not src.recorder_matched(count=2) and time.monotonic() < end:
            time.sleep(0.02)
        assert src.recorder_matched(count=2), "recorder processes did not subscribe"
        time.sleep(0.1)
        rate = 400.0  # cycles per second asked, 9 messages each (7 recorded)

        def burst(seconds):
            t0 = time.monotonic()
            while time.monotonic() - t0 < seconds:
                src.publish()
                time.sleep(1.0 / rate)
            return time.monotonic() - t0

        burst(0.5)
        before_pause = src.k
        time.sleep(0.6)  # > flush period: all of it must survive the kill
        t_burst = burst(0.5)
        published = src.k
        rate = (published - before_pause) / t_burst  # as achieved
        procs[0].send_signal(signal.SIGKILL)
        procs[1].send_signal(signal.SIGINT)
        rcs = [p.wait(timeout=10) for p in procs]
        errs = [p.stderr.read() for p in procs]
    finally:
        for p in procs:
            if p.poll() is None:
                p.kill()
                p.wait()
        src.node.destroy_node()
    assert rcs[0] == -signal.SIGKILL
    assert rcs[1] == 0, errs[1]
    assert "Traceback" not in errs[1]

    # the killed one: no metadata.yaml, a truncated MCAP read up to the last flushed chunk
    assert not (killed / "metadata.yaml").exists()
    info = bag_info(killed)
    assert info.truncated and not info.complete
    js = [m.position[0] for _, _, _, m in read_bag(killed, topics=[f"{NS}/segment_01/joint_states"])]
    assert js == [float(k) for k in range(len(js))]  # a clean prefix, no gap, no garbage
    assert len(js) >= before_pause  # everything older than a flush period survives
    lost = published - len(js)
    lost_s = lost / rate
    print(f"SIGKILL after {published} cycles: {len(js)} recovered, {lost} lost ({1e3 * lost_s:.0f} ms of data)")
    assert lost_s < 1.0  # flush period (0.1 s) + messages in flight; generous for a loaded machine
    out = recover_bag(killed, tmp_path / "killed_fixed")
    assert out.counts == info.counts
    with Reader(tmp_path / "killed_fixed") as reader:
        assert reader.message_count == info.message_count

    # the stopped one: complete, every cycle
    info = bag_info(stopped)
    assert info.complete and (stopped / "metadata.yaml").exists()
    assert info.counts[f"{NS}/segment_01/joint_states"] == published
    assert info.counts["/clock"] == published
    assert f"{NS}/run_info" not in info.counts and "/elsewhere/chatter" not in info.counts


def test_a_recorder_stopped_while_behind_records_what_had_arrived(ros_context, ros_subprocess_env, tmp_path):
    """SIGINT to a recorder process that runs behind (here: suspended with SIGSTOP while 8 cycles are
    published, the SIGINT pending when it resumes): it records those cycles before it closes the bag."""
    src = _Source(ros_context, name="source_behind")
    bag = tmp_path / "behind"
    proc = _recorder_process(bag, ros_subprocess_env)
    try:
        end = time.monotonic() + 20.0
        while not src.recorder_matched() and time.monotonic() < end:
            time.sleep(0.02)
        assert src.recorder_matched(), "recorder process did not subscribe"
        time.sleep(0.1)
        for _ in range(5):
            src.publish()
        time.sleep(0.5)
        proc.send_signal(signal.SIGSTOP)
        for _ in range(8):  # within the publishers' history of 10: DDS delivers all of it on resume
            src.publish()
        proc.send_signal(signal.SIGINT)
        proc.send_signal(signal.SIGCONT)
        rc = proc.wait(timeout=10)
        err = proc.stderr.read()
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        src.node.destroy_node()
    assert rc == 0, err
    info = bag_info(bag)
    assert info.complete
    js = [m.position[0] for _, _, _, m in read_bag(bag, topics=[f"{NS}/segment_01/joint_states"])]
    assert js == [float(k) for k in range(13)]
    assert info.counts["/clock"] == 13


# --------------------------------------------------------------------------- replay of a launcher run


RUN_ARGS = ["--segments", "5", "--dt", "0.01", "--time-limit", "0.3", "--executor", "single", "--quiet"]
SCRIPT = Path(__file__).resolve().parents[1] / "scripts" / "replay_plot.py"


@pytest.fixture(scope="module")
def recorded_run(tmp_path_factory):
    """A lock-step launcher run (5 segments, 30 steps) recorded with --record and animated with --animate:
    (bag, live output dir)."""
    from octo_ros.cli.launch_arm import main

    root = tmp_path_factory.mktemp("launch")
    bag, live = root / "run_bag", root / "live"
    rc = main([*RUN_ARGS, "--record", str(bag), "--output", str(live), "--animate"])
    assert rc in (0, 1)  # 1: not converged within the short time limit
    return bag, live


def _summary(path):
    s = json.loads(Path(path).read_text())
    for k in ("wall_time_s", "cycles_per_s"):  # the replay estimates these from receive times
        s.pop(k)
    s.get("graph", {}).pop("cpu_ms_per_step", None)   # what the live run's processes spent: not in a bag
    return s


def _rechunk(bag, out, chunk_size):
    """Copy every message of ``bag`` (CDR bytes, both times) into a new bag with chunks of ``chunk_size``
    bytes; return its MCAP file."""
    from octo_ros.recording.bag import BagWriter, jazzy_typestore, read_messages

    ts = jazzy_typestore()
    w = BagWriter(out, chunk_size=chunk_size)
    w.open()
    conns = {}
    for m in read_messages(bag, decode=False):
        if m.topic not in conns:
            conns[m.topic] = w.add_connection(m.topic, m.type, typestore=ts)
        w.write(conns[m.topic], m.log_time, m.msg, m.publish_time)
    path = w.mcap_path
    w.close()
    return path


def test_replay_equals_live_run(recorded_run, tmp_path):
    """The bag alone gives the live run's summary.json, tip.csv and plots (byte for byte)."""
    from octo_ros.recording import load_replay, replay_bag

    bag, live = recorded_run
    info = bag_info(bag)
    assert info.complete
    N = 5
    expected = {
        "/clock",
        "/diagnostics",
        "/octo/run_info",
        "/octo/simulator/tip_pose",
        "/octo/tip_vision/tip_pose",
        "/octo/controller/target",
        "/octo/controller/tip_error",
        "/octo/arm_markers",
    }
    for i in range(1, N + 1):
        expected |= {
            f"/octo/segment_{i:02d}/{leaf}" for leaf in ("joint_states", "local_pose", "chain", "leg_velocity_cmd")
        }
    assert expected <= set(info.types)
    steps = json.loads((live / "summary.json").read_text())["steps"]
    assert info.counts[f"/octo/segment_{N:02d}/chain"] >= steps + 1
    assert info.counts["/octo/run_info"] == 1
    with Reader(bag) as reader:  # rosbags' reader agrees on every count
        assert {c.topic: c.msgcount for c in reader.connections} == info.counts

    rep = replay_bag(bag, tmp_path / "replay")
    out = tmp_path / "replay"
    assert _summary(out / "summary.json") == _summary(live / "summary.json")
    for name in ("tip.csv", "snapshots.png", "tip_xyz.png"):
        assert (out / name).read_bytes() == (live / name).read_bytes(), name
    assert rep.result.summary["wall_time_s"] > 0

    # the same messages in small chunks (a fast run may fit in one chunk of the recorder's, which flushes
    # every 0.2 s), that file cut in the middle: the run up to the last complete step
    small = _rechunk(bag, tmp_path / "small_chunks", chunk_size=4096)
    cut = tmp_path / "cut"
    cut.mkdir()
    data = small.read_bytes()
    (cut / "cut_0.mcap").write_bytes(data[: len(data) // 2])
    part = load_replay(cut)
    assert part.bag.truncated
    k = len(part.result.t)
    assert 0 < k < len(rep.result.t)
    assert np.array_equal(part.result.t, rep.result.t[:k]) and np.array_equal(part.result.tip, rep.result.tip[:k])
    assert "bag cut short" in part.result.stop_reason and not part.result.converged


def _gif_frame_count(path) -> int:
    from PIL import Image

    with Image.open(path) as im:
        assert im.format == "GIF"
        return im.n_frames


def test_replay_animation_has_the_live_frames(recorded_run, tmp_path):
    """--animate on the live run and on its replayed bag: the same frames (the same snapshots, the same marks
    read from the bag), so the same GIF."""
    from octo_ros.recording import replay_bag

    bag, live = recorded_run
    rep = replay_bag(bag, tmp_path / "anim", animate=True)
    n_live = _gif_frame_count(live / "arm.gif")
    assert n_live == len(rep.result.snapshots) == 7  # 0.3 s, a snapshot every 0.05 s: all kept
    assert _gif_frame_count(rep.animation["gif"]) == rep.animation["frames"] == n_live
    assert rep.animation["gif"].read_bytes() == (live / "arm.gif").read_bytes()
    assert rep.marks is not None and not rep.marks[1].any() and not rep.marks[2].any()  # nothing held or lost


def test_replay_plot_cli(recorded_run, tmp_path, ros_subprocess_env):
    bag, live = recorded_run
    out = tmp_path / "cli"
    ok = subprocess.run(
        [sys.executable, str(SCRIPT), str(bag), "--output", str(out), "--animate"],
        env=ros_subprocess_env,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert ok.returncode == 0, ok.stderr
    assert "complete" in ok.stdout
    assert _summary(out / "summary.json") == _summary(live / "summary.json")
    assert f"animation {out / 'arm.gif'}: 7 frames" in ok.stdout
    assert _gif_frame_count(out / "arm.gif") == _gif_frame_count(live / "arm.gif")


def test_replay_plot_bad_input(tmp_path, ros_subprocess_env):
    """Not a bag, a bag without run_info, a file as --output: one line on stderr, exit 2, no traceback."""
    writer = _write_bag(tmp_path / "no_run_info", 5)
    writer.close()
    (tmp_path / "afile").write_text("x")
    cases = [
        [str(tmp_path / "nothing_here")],
        [str(tmp_path / "no_run_info")],
        [str(tmp_path / "no_run_info"), "--output", str(tmp_path / "afile")],
        ["--bogus"],
    ]
    for args in cases:
        r = subprocess.run(
            [sys.executable, str(SCRIPT), *args], env=ros_subprocess_env, capture_output=True, text=True, timeout=60
        )
        assert r.returncode == 2, (args, r.stderr)
        lines = r.stderr.strip().splitlines()
        assert len(lines) == 1 and lines[0].startswith("replay_plot: error: "), (args, r.stderr)
        assert "Traceback" not in r.stderr


def test_replay_keeps_the_last_pose_of_a_bridged_segment():
    """A segment lost during the run travels in the chain as an all-NaN pose (bridged by its neighbour):
    the replay keeps its last pose, as the live collector does, instead of failing on the NaN."""
    import numpy as np
    from geometry_msgs.msg import Point, Pose, PoseArray, Quaternion
    from rclpy.serialization import serialize_message
    from std_msgs.msg import Header

    from octo_ros.cli.common import build_parser, settings_from_args
    from octo_ros.kinematics.quaternion import matrix_pq
    from octo_ros.recording.replay import RunRebuilder
    from octo_ros.ros.conversions import ns_to_time

    def pose_array(Ts, stamp_ns, frame_id):
        rows = [matrix_pq(T).tolist() for T in Ts]
        return PoseArray(header=Header(stamp=ns_to_time(stamp_ns), frame_id=frame_id),
                         poses=[Pose(position=Point(x=r[0], y=r[1], z=r[2]),
                                     orientation=Quaternion(x=r[3], y=r[4], z=r[5], w=r[6])) for r in rows])

    s = settings_from_args(build_parser("t", "").parse_args(["--segments", "4", "--dt", "0.01", "--no-output"]))
    rb = RunRebuilder(s)
    rb._now = 0.0
    home = s.arm.home_local_T()
    from octo_ros.ros.report import ControllerReport

    ctrl = ControllerReport(status="tracking", waypoint=0, step=0)
    tip, target = np.zeros(3), np.zeros(3)
    first = serialize_message(pose_array(home, 0, "base"))
    rb._record(0, {"chain": first, "ctrl": ctrl, "tip": tip, "target": target})
    gap = pose_array(home, 10_000_000, "base")
    p = gap.poses[2]
    p.position.x = p.position.y = p.position.z = float("nan")
    p.orientation.x = p.orientation.y = p.orientation.z = p.orientation.w = float("nan")
    assert isinstance(gap, PoseArray)
    ctrl1 = ControllerReport(status="tracking", waypoint=0, step=1)
    rb._record(10_000_000, {"chain": serialize_message(gap), "ctrl": ctrl1, "tip": tip, "target": target})
    assert len(rb.log.t) == 2 and rb.log.vol_drift <= 1e-15 and rb.log.fold_crossings == 0
    assert np.array_equal(rb.last_pq[2], [0, 0, s.arm.home_heights[2], 0, 0, 0, 1])


# --------------------------------------------------------------------------- segment frames (/tf)


def _pq_matrix(t) -> np.ndarray:
    """A geometry_msgs Transform (rosbags dataclass) as a 4x4 matrix."""
    from octo_ros.kinematics.quaternion import pq_to_matrices

    tr, q = t.translation, t.rotation
    return pq_to_matrices(np.array([[tr.x, tr.y, tr.z, q.x, q.y, q.z, q.w]]))[0]


def test_bag_tf_composes_to_the_arm_chain(recorded_run):
    """/tf, read back through rosbags' own reader: one TFMessage per state with the N + 1 transforms world ->
    base -> segment_01 -> ... -> segment_05, whose composition is the arm's chain() of that state's local poses
    (Eq. 8) to 1e-9 m, ends at the simulator's ground-truth tip, and agrees with every segment's local_pose;
    /tf_static holds segment_05 -> tip once, latched."""
    from octo_ros.kinematics.quaternion import pq_to_matrices
    from octo_ros.recording import load_replay
    from octo_ros.ros.wire import decode_pose_array, decode_pose_stamped, decode_transform_stamped

    bag, _ = recorded_run
    N = 5
    arm = load_replay(bag).settings.arm
    store = jazzy_typestore()
    tf, static = [], []
    with Reader(bag) as reader:
        conns = {c.topic: c for c in reader.connections}
        assert conns["/tf"].msgtype == conns["/tf_static"].msgtype == "tf2_msgs/msg/TFMessage"
        for c, _, raw in reader.messages([conns["/tf"], conns["/tf_static"]]):
            (tf if c.topic == "/tf" else static).append(store.deserialize_cdr(raw, c.msgtype))
    chains, tips, local = {}, {}, {}
    for m in read_messages(bag, decode=False):
        if m.topic == f"/octo/segment_{N:02d}/chain":
            ns, _, pq = decode_pose_array(m.msg)
            chains[ns] = pq
        elif m.topic == "/octo/simulator/tip_pose":
            ns, _, pq = decode_pose_stamped(m.msg)
            tips[ns] = pq_to_matrices(np.array([pq]))[0]
        elif m.topic.endswith("/local_pose"):
            ns, _, child, pq = decode_transform_stamped(m.msg)
            local[(ns, child)] = pq_to_matrices(np.array([pq]))[0]
    assert len(tf) == len(chains) >= 31  # every state 0..30 once
    frames = [("world", "base")] + [("base" if i == 1 else f"segment_{i - 1:02d}", f"segment_{i:02d}")
                                    for i in range(1, N + 1)]
    for msg in tf:
        assert [(t.header.frame_id, t.child_frame_id) for t in msg.transforms] == frames
        stamps = {t.header.stamp.sec * 1_000_000_000 + t.header.stamp.nanosec for t in msg.transforms}
        assert len(stamps) == 1
        ns = stamps.pop()
        T = np.stack([_pq_matrix(t.transform) for t in msg.transforms])
        composed = np.stack([np.linalg.multi_dot([np.eye(4), *T[: i + 1]]) for i in range(N + 1)])
        G_T = arm.chain(pq_to_matrices(chains[ns]))
        assert np.max(np.abs(composed - G_T)) < 1e-9
        assert np.max(np.abs(composed[-1] - tips[ns])) < 1e-9
        for i in range(1, N + 1):
            if (ns, f"segment_{i:02d}") in local:
                assert np.max(np.abs(T[i] - local[(ns, f"segment_{i:02d}")])) < 1e-9
    assert len(static) == 1
    (st,) = static[0].transforms
    assert (st.header.frame_id, st.child_frame_id) == (f"segment_{N:02d}", "tip")
    assert np.array_equal(_pq_matrix(st.transform), np.eye(4))
    qos = {t["topic_metadata"]["name"]: t["topic_metadata"]["offered_qos_profiles"]
           for t in bag_info(bag).metadata["topics_with_message_count"]}
    assert qos["/tf_static"][0]["durability"] == "transient_local" and qos["/tf"][0]["durability"] == "volatile"


def test_tf_writer_keeps_a_bridged_segment_and_skips_repeats(tmp_path):
    """A chain with a gap (a segment bridged by its neighbour) keeps that segment's last pose; a state sent
    again (lock-step resend) is written once; a gap before any pose is known writes nothing. Our reader
    decodes the TFMessage from the bag's schema (tf2_msgs is not installed)."""
    from octo_ros.recording.recorder import TfWriter
    from octo_ros.ros.wire import encode_pose_array

    w = BagWriter(tmp_path / "tf_bag")
    w.open()
    tfw = TfWriter(w, 3)
    pq = np.tile([0.0, 0.0, 0.2, 0.0, 0.0, 0.0, 1.0], (3, 1))
    gap = pq.copy()
    gap[1] = np.nan
    assert not tfw.write_chain(encode_pose_array(0, "base", gap), 0)      # nothing known of segment 2 yet
    assert tfw.write_chain(encode_pose_array(1 * MS, "base", pq), 1 * MS)
    assert not tfw.write_chain(encode_pose_array(1 * MS, "base", pq), 2 * MS)  # the same state again
    moved = gap.copy()
    moved[0, 2] = 0.25
    assert tfw.write_chain(encode_pose_array(2 * MS, "base", moved), 3 * MS)
    assert not tfw.write_chain(encode_pose_array(3 * MS, "base", pq[:2]), 4 * MS)  # not N poses
    with pytest.raises(RuntimeError):  # rclpy's deserializer on bytes that are no PoseArray
        tfw.write_chain(b"\x00\x01\x00\x00garbage", 5 * MS)  # the recorder counts these, and goes on
    w.close()
    msgs = list(read_bag(tmp_path / "tf_bag"))
    assert [(m[0], m[2]) for m in msgs] == [("/tf_static", 1 * MS), ("/tf", 1 * MS), ("/tf", 3 * MS)]
    last = msgs[-1][3].transforms
    assert len(last) == 4
    assert last[1].transform.translation.z == 0.25 and last[2].transform.translation.z == 0.2  # kept
    assert last[2].header.stamp.nanosec == 2 * MS


def test_segment_marks_from_diagnostics():
    """Held segments from the simulator's reports, lost ones from the controller's, each carried forward from
    its report until the next; other statuses ignored."""
    from octo_ros.recording import SegmentMarks
    from octo_ros.ros import diagnostics as diag
    from octo_ros.ros.report import ControllerReport

    dt = 0.01
    marks = SegmentMarks(4, dt)
    assert marks.arrays() is None

    def sim(k, held):
        return diag.array(k * 10 * MS, diag.status("simulator", "simulator", diag.WARN if held else diag.OK,
                                                   "m", {"step": k, "held": held}))

    def ctrl(k, lost):
        return diag.array(k * 10 * MS, diag.status("controller", "controller", diag.OK, "m",
                                                   ControllerReport(step=k, lost=lost).values()))

    for data in (sim(0, []), ctrl(0, []), sim(3, ["segment_02", "segment_04"]), ctrl(5, ["segment_03"]),
                 diag.array(6 * 10 * MS, diag.status("segment_01", "segment_01", diag.WARN, "m", {"held": "[1]"})),
                 sim(7, [])):
        marks.feed(data)
    t, held, lost = marks.arrays()
    assert np.allclose(t, [0.0, 0.03, 0.05, 0.07])
    assert held.tolist() == [[False] * 4, [False, True, False, True], [False, True, False, True], [False] * 4]
    assert lost.tolist() == [[False] * 4, [False] * 4, [False, False, True, False], [False, False, True, False]]


def test_recorder_learns_the_segments_from_run_info(ros_context, tmp_path):
    """A recorder given no run_info (as ``python -m octo_ros.recording.recorder`` is) learns N from the
    run_info it records, then writes /tf from segment N's chain: N + 1 transforms per state."""
    executor = SingleThreadedExecutor(context=ros_context)
    node = Node("tf_source", namespace=NS, context=ros_context)
    pub = node.create_publisher(PoseArray, "segment_02/chain", 10)
    info_pub = publish_run_info(node, {"values": {"arm.segments": 2}})
    executor.add_node(node)
    bag = tmp_path / "tf_run"
    rec = add_recorder(executor, bag, namespace=NS)
    try:
        assert rec.wait_until_ready(timeout=5.0)
        assert _spin_until(executor, lambda: rec.tf is not None), rec.message_counts
        for k in range(1, 6):
            msg = PoseArray(poses=[Pose(), Pose()])
            msg.header.stamp, msg.header.frame_id = _stamp(k), "base"
            msg.poses[0].position.z = 0.1 * k
            pub.publish(msg)
        assert _spin_until(executor, lambda: rec.tf.count == 5), rec.tf.count
    finally:
        rec.close()
        rec.destroy_node()
        node.destroy_publisher(info_pub)
        node.destroy_node()
        executor.shutdown()
    tf = [m for topic, _, _, m in read_bag(bag, topics=["/tf"])]
    assert len(tf) == 5 and all(len(m.transforms) == 3 for m in tf)
    assert [m.transforms[1].transform.translation.z for m in tf] == pytest.approx([0.1, 0.2, 0.3, 0.4, 0.5])
    assert [(t.header.frame_id, t.child_frame_id) for t in tf[0].transforms] == [
        ("world", "base"), ("base", "segment_01"), ("segment_01", "segment_02")]


def test_the_collector_counts_the_steps_commanded_for_a_later_tick():
    """Each controller report says by how many ticks its command acts after its state (delay_ticks); the run
    record counts the steps with one or more (``realtime.delayed_steps``), once per state."""
    from octo_ros.cli.common import build_parser, settings_from_args
    from octo_ros.recording.replay import RunRebuilder
    from octo_ros.ros import diagnostics as diag
    from octo_ros.ros.report import ControllerReport

    s = settings_from_args(build_parser("t", "").parse_args(["--segments", "4", "--dt", "0.01", "--no-output"]))
    rb = RunRebuilder(s)
    for k, d in enumerate([0, 1, 0, 2, 0]):
        rep = ControllerReport(step=k, delay_ticks=d)
        msg = diag.array((k + 1) * 10_000_000, diag.status("controller", "controller", diag.OK, "", rep.values()))
        rb.on_diag(msg)
        rb.on_diag(msg)                  # the same report again changes nothing
    assert rb.delayed_steps == 2
    st = diag.status("controller", "controller", diag.OK, "", ControllerReport(delay_ticks=3).values())
    assert ControllerReport.parse(diag.values_of(st)).delay_ticks == 3


def test_the_collector_counts_every_waypoint_a_report_names_once():
    """The waypoints reached come from every controller report as it arrives: one named by a report that a second
    report for the same tick replaced, or by a report whose state is never recorded, still counts; a report sent
    again adds nothing; the list is in the order the waypoints were reached."""
    from octo_ros.cli.common import build_parser, settings_from_args
    from octo_ros.recording.replay import RunRebuilder
    from octo_ros.ros import diagnostics as diag
    from octo_ros.ros.report import ControllerReport

    s = settings_from_args(build_parser("t", "").parse_args(["--segments", "4", "--dt", "0.01", "--no-output"]))
    rb = RunRebuilder(s)

    def report(ns, step, *reached):
        new = [{"index": i, "t_reached": t, "predicted_s": 0.1, "observed_s": 0.1} for i, t in reached]
        rep = ControllerReport(step=step, status="switching", waypoint=0, dwell_new=new)
        rb.on_diag(diag.array(ns, diag.status("controller", "controller", diag.OK, "", rep.values())))

    report(30_000_000, 1, (3, 0.03))
    report(30_000_000, 2)                   # the next state answered for the same tick: replaces it in the record
    report(40_000_000, 3, (4, 0.04))
    report(40_000_000, 3, (4, 0.04))        # sent again
    report(20_000_000, 0, (2, 0.02))        # late, out of order
    assert [d["index"] for d in sorted(rb.dwell, key=lambda d: d["t_reached"])] == [2, 3, 4]
    assert len(rb.dwell) == 3


def test_the_collector_keeps_the_controller_s_counts_of_reports_on_the_other_pose_of_their_legs():
    """The controller's reports carry, so far in the run, the segment reports it took for the command's pose and
    the segment-states it predicted from a report on the other pose of the command's legs; the run record keeps
    the newest (a report sent again or an older one changes nothing)."""
    from octo_ros.cli.common import build_parser, settings_from_args
    from octo_ros.recording.replay import RunRebuilder
    from octo_ros.ros import diagnostics as diag
    from octo_ros.ros.report import ControllerReport

    s = settings_from_args(build_parser("t", "").parse_args(["--segments", "4", "--dt", "0.01", "--no-output"]))
    rb = RunRebuilder(s)
    assert rb.other_pose == (0, 0)
    for k, (c, f) in enumerate([(0, 0), (1, 0), (1, 2), (3, 2)]):
        rep = ControllerReport(step=k, reports_corrected=c, followed_other_pose=f)
        rb.on_diag(diag.array((k + 1) * 10_000_000, diag.status("controller", "controller", diag.OK, "", rep.values())))
    old = ControllerReport(step=1, reports_corrected=1, followed_other_pose=0)
    rb.on_diag(diag.array(20_000_000, diag.status("controller", "controller", diag.OK, "", old.values())))
    assert rb.other_pose == (3, 2)


def test_a_real_time_record_ends_at_the_time_limit_when_no_answer_is_stamped_for_it():
    """Real time: each recorded state pairs its tip and chain with the controller report stamped for that tick (the
    state answered plus the latency). When the latency estimate changes over the last states, no report is stamped
    for the tick at the time limit: the record holds that state incomplete, and the answers to the last states act
    past the limit, where no tip comes. The record says so (``at_limit``) and ends there as the time limit, naming the
    last state answered, live (the collector, after LIMIT_GRACE) and from a bag (``result``); before, the live run
    waited for the 30 s stall watch and a bag said it was cut short. A record that has not heard the state at the
    limit is not ended."""
    from octo_ros.cli.common import build_parser, settings_from_args
    from octo_ros.kinematics.quaternion import matrix_pq
    from octo_ros.recording.replay import RunRebuilder
    from octo_ros.ros import diagnostics as diag
    from octo_ros.ros.report import ControllerReport
    from octo_ros.ros.wire import encode_pose_array, encode_pose_stamped

    s = settings_from_args(build_parser("t", "").parse_args(["--segments", "4", "--dt", "0.01", "--no-output",
                                                               "--time-limit", "0.05", "--trajectory", "ellipse"]))
    home = np.array([matrix_pq(T) for T in s.arm.home_local_T()])
    ms = 1_000_000

    def feed(rb, tips, answers):
        for k in tips:                    # the simulator's states 0..k, each with its distal chain
            rb.on_tip(encode_pose_stamped(k * 10 * ms, "world", (0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0)))
            rb.on_chain(encode_pose_array(k * 10 * ms, "base", home))
        for step, tick in enumerate(answers):      # the controller's answers, stamped for the tick they act at
            rb.on_target(encode_pose_stamped(tick * 10 * ms, "world", (0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0)))
            rep = ControllerReport(step=step, status="tracking", waypoint=0)
            rb.on_diag(diag.array(tick * 10 * ms, diag.status("controller", "controller", diag.OK, "", rep.values())))

    # answers to states 0..5 with a latency of 0, 1, 1, 3, 3, 3 ticks: stamped 0, 2, 3, 6, 7, 8 -- none for tick 4
    # nor for tick 5, the limit, whose tip is the simulator's last
    rb = RunRebuilder(s, realtime=True)
    feed(rb, range(6), [0, 2, 3, 6, 7, 8])
    assert not rb.finished and rb.last_ns == 30 * ms and rb.at_limit()
    assert rb.end_at_limit() and rb.finished and not rb.at_limit()
    assert rb.stop_reason == "time limit 0.05 s reached at step 2 (the last state answered before it: t = 0.03 s)"
    assert list(rb.log.t) == [0.0, 0.02, 0.03]
    # from a bag: the same record, ended by result()
    bag = RunRebuilder(s, realtime=True)
    feed(bag, range(6), [0, 2, 3, 6, 7, 8])
    res = bag.result()
    assert res.stop_reason == rb.stop_reason and not res.converged
    # the state at the limit not heard yet (its tip on its way): not ended; lock-step never
    early = RunRebuilder(s, realtime=True)
    feed(early, range(5), [0, 2, 3])
    assert not early.at_limit() and not early.end_at_limit() and not early.finished
    lock = RunRebuilder(s, realtime=False)
    feed(lock, range(6), [0, 2, 3, 6, 7, 8])
    assert not lock.at_limit()
    # an answer stamped for the limit completes it: the record ends there as before
    full = RunRebuilder(s, realtime=True)
    feed(full, range(6), [0, 2, 3, 5])
    assert full.finished and full.stop_reason == "time limit 0.05 s reached at step 3" and not full.at_limit()
