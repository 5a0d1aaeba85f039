"""The SROS2 policy shipped in config/sros2/octo_policy.xml (issue #15): one enclave per node, each allowed exactly
the endpoints the node has on a live run (every publisher and subscriber of every topic and every service, as
rclpy's graph queries report them), nothing more; plus the documented fault paths and the operator's enclave.
And what the PyPI Fast DDS wheel says when asked for DDS Security."""
import subprocess
import sys
import time
from pathlib import Path

import pytest

from octo_ros.ros.sros2 import (
    KINDS,
    OPERATOR,
    PARAMETER_SERVICES,
    fault_endpoints,
    policy_endpoints,
    policy_xml,
    read_policy,
)

REPO = Path(__file__).resolve().parents[1]
POLICY = REPO / "config" / "sros2" / "octo_policy.xml"
N, NS = 20, "/octo"          # the shipped file: the default arm (config/arm.yaml) in the default namespace


def _shipped():
    return read_policy(POLICY.read_text())


def test_the_shipped_policy_is_the_generated_one():
    assert POLICY.read_text() == policy_xml(N, NS), "regenerate: python scripts/sros2_policy.py --output " + str(POLICY)
    pol = _shipped()
    expected = {f"{NS}/{node}": kinds for node, kinds in policy_endpoints(N, NS).items()}
    assert {k: v for k, v in pol.items() if k != f"{NS}/{OPERATOR}"} == expected
    assert len(pol) == N + 4                                  # simulator, N segments, tip_vision, controller, operator
    seg = pol[f"{NS}/segment_07"]
    assert seg["publish"] == {f"{NS}/segment_07/local_pose", f"{NS}/segment_07/chain", "/diagnostics", "/rosout",
                              "/parameter_events"}               # its own local_pose and chain, and nothing else
    assert f"{NS}/segment_07/describe_parameters" in seg["reply"] and not seg["request"]
    op = pol[f"{NS}/{OPERATOR}"]
    assert op["request"] == {f"{NS}/simulator/{s}" for s in PARAMETER_SERVICES} and not op["reply"]
    assert not any(k["publish"] & {f"{NS}/segment_01/leg_velocity_cmd"} for e, k in pol.items()
                   if e != f"{NS}/controller")                # one commander: only the controller may command


def test_read_policy_resolves_names_and_refuses_deny():
    text = ('<policy version="0.2.0"><enclaves><enclave path="/a/n"><profiles><profile ns="/a" node="n">'
            '<topics publish="ALLOW"><topic>x/y</topic><topic>/z</topic></topics>'
            '<services reply="ALLOW"><service>~/get_parameters</service></services>'
            '</profile></profiles></enclave></enclaves></policy>')
    got = read_policy(text)["/a/n"]
    assert got["publish"] == {"/a/x/y", "/z"} and got["reply"] == {"/a/n/get_parameters"}
    with pytest.raises(ValueError, match="only ALLOW"):
        read_policy(text.replace('publish="ALLOW"', 'publish="DENY"'))
    with pytest.raises(ValueError, match="not an SROS2 policy"):
        read_policy("<permissions/>")


def _live_graph(observer, nodes_ns, want):
    """{enclave path: {kind: names}} of every node in ``nodes_ns`` from the graph: every publisher and subscriber of
    every topic (get_publishers_info_by_topic / get_subscriptions_info_by_topic), every service the node answers
    and calls (get_service_names_and_types_by_node / get_client_names_and_types_by_node)."""
    live = {}
    seen_nodes = {n for n, ns in observer.get_node_names_and_namespaces() if ns == nodes_ns}
    for node in seen_nodes:
        kinds = live.setdefault(f"{nodes_ns}/{node}", {k: set() for k in KINDS})
        kinds["reply"] |= {s for s, _ in observer.get_service_names_and_types_by_node(node, nodes_ns)}
        kinds["request"] |= {s for s, _ in observer.get_client_names_and_types_by_node(node, nodes_ns)}
    for topic, _ in observer.get_topic_names_and_types():
        for kind, infos in (("publish", observer.get_publishers_info_by_topic(topic)),
                            ("subscribe", observer.get_subscriptions_info_by_topic(topic))):
            for info in infos:
                if info.node_namespace == nodes_ns:
                    live.setdefault(f"{nodes_ns}/{info.node_name}", {k: set() for k in KINDS})[kind].add(topic)
    return live


def test_the_policy_equals_the_live_graph(ros_context):
    """A live lock-step run of the default arm (N = 20, in-process): the graph's endpoints of every node are the
    policy's, nothing more and nothing less, the fault paths aside (allowed, there only during a fault); a segment
    bridging a silent neighbour subscribes to exactly its fault path."""
    rclpy = pytest.importorskip("rclpy")
    from rclpy.node import Node

    from octo_ros.cli.common import build_parser, settings_from_args
    from octo_ros.launch.inprocess import build_nodes
    from octo_ros.launch.options import GraphOptions
    from octo_ros.launch.parameters import node_parameters
    from octo_ros.ros.executor import make_executor

    s = settings_from_args(build_parser("t", "").parse_args(["--segments", str(N), "--no-output"]))
    opts = GraphOptions(namespace=NS)
    params = node_parameters(s, opts)
    params["simulator"]["autostart"] = False
    graph_ctx = rclpy.Context()
    rclpy.init(context=graph_ctx)
    nodes = build_nodes(params, opts, graph_ctx)
    ex = make_executor("events", graph_ctx)
    for n in nodes:
        ex.add_node(n)
    observer = Node("policy_observer", namespace="/policy_test", context=ros_context)
    policy = {k: v for k, v in _shipped().items() if k != f"{NS}/{OPERATOR}"}
    faults = {f"{NS}/{node}": kinds for node, kinds in fault_endpoints(N, NS).items()}

    def without_faults(pol):
        out = {}
        for enclave, kinds in pol.items():
            extra = faults.get(enclave, {})
            out[enclave] = {k: names - extra.get(k, set()) for k, names in kinds.items()}
        return out

    expected = without_faults(policy)
    sim = nodes[0]
    try:
        t_end = time.monotonic() + 60
        while not sim.graph_ready():
            assert time.monotonic() < t_end, "graph not up"
            ex.spin_once(timeout_sec=0.02)
        sim.start()
        while sim.sim.k < 5:
            assert time.monotonic() < t_end, "the run does not step"
            ex.spin_once(timeout_sec=0.02)
        def fits(live):
            return set(live) == set(expected) and all(
                expected[e][k] <= live[e][k] <= policy[e][k] for e in expected for k in KINDS)

        live = {}
        while not fits(live) and time.monotonic() < t_end:   # the observer's graph cache catches up
            ex.spin_once(timeout_sec=0.05)
            live = _live_graph(observer, NS, expected)
        assert set(live) == set(expected), (set(live) ^ set(expected))
        for enclave in sorted(expected):
            for kind in KINDS:
                # every endpoint the policy has, fault paths aside, and nothing it lacks (a fault path may be
                # there already on a loaded machine: the controller's bypass of a late segment N)
                assert expected[enclave][kind] <= live[enclave][kind] <= policy[enclave][kind], (
                    enclave, kind, "live only:", live[enclave][kind] - policy[enclave][kind],
                    "policy only:", expected[enclave][kind] - live[enclave][kind])
        # a fault path: segment_05 bridging a silent segment_04 subscribes to segment_03/chain, as allowed
        seg5 = next(n for n in nodes if n.get_name() == "segment_05")
        seg5._set_relay(True)
        topic = f"{NS}/segment_03/chain"
        while not any(i.node_name == "segment_05" for i in observer.get_subscriptions_info_by_topic(topic)):
            assert time.monotonic() < t_end + 10, "the bridge subscription never showed"
            ex.spin_once(timeout_sec=0.05)
        hint = f"{NS}/segment_05/pose_hint"         # the other fault path of a segment: its pose hint while lost
        assert faults[f"{NS}/segment_05"]["subscribe"] == {topic, hint} <= policy[f"{NS}/segment_05"]["subscribe"]
        assert faults[f"{NS}/controller"]["publish"] >= {hint} and hint in policy[f"{NS}/controller"]["publish"]
    finally:
        ex.shutdown()
        for n in nodes:
            n.destroy_node()
        rclpy.try_shutdown(context=graph_ctx)
    total = sum(len(v) for kinds in expected.values() for v in kinds.values())
    print(f"\n{len(expected)} enclaves, {total} endpoints: the live graph equals the policy")


def _pypi_fast_dds() -> bool:
    """Whether Fast DDS comes from the PyPI wheel (distribution ros-fastrtps), built without DDS Security."""
    from importlib import metadata

    try:
        metadata.distribution("ros-fastrtps")
    except metadata.PackageNotFoundError:
        return False
    return True


def test_the_pypi_fast_dds_refuses_dds_security(tmp_path, ros_subprocess_env):
    """ROS_SECURITY_STRATEGY=Enforce with an enclave in place: the node refuses to start with Fast DDS's own
    message (the PyPI wheel is built without -DSECURITY=ON); any other Fast DDS refuses these empty certificates."""
    enclave = tmp_path / "keystore" / "enclaves" / "octo" / "tip_vision"
    enclave.mkdir(parents=True)
    for f in ("identity_ca.cert.pem", "cert.pem", "key.pem", "permissions_ca.cert.pem", "governance.p7s",
              "permissions.p7s"):
        (enclave / f).write_text("")        # never read: the wheel fails before it opens them
    env = dict(ros_subprocess_env, ROS_SECURITY_KEYSTORE=str(tmp_path / "keystore"), ROS_SECURITY_ENABLE="true",
               ROS_SECURITY_STRATEGY="Enforce")
    p = subprocess.run([sys.executable, "-m", "octo_ros.nodes.tip_vision", "--ros-args", "-r", "__ns:=/octo",
                        "--enclave", "/octo/tip_vision"], capture_output=True, text=True, timeout=60, env=env)
    out = p.stdout + p.stderr
    assert p.returncode != 0, out          # any Fast DDS: empty certificates cannot start a secure node
    if _pypi_fast_dds():
        # the wheel this package installs: no DDS Security at all, said in Fast DDS's own words
        assert "This Fast DDS version doesn't have the security libraries" in out, out
