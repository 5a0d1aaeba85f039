"""A stated network scope (issue #15): launch_arm says which discovery range its nodes use (the printed header
and summary.json); with nothing in the environment a single-host run stays on the host (LOCALHOST), --network
subnet opens it to the subnet, and ROS_AUTOMATIC_DISCOVERY_RANGE in the environment wins.

conftest.py sets ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST for every test; the tests that need it unset remove it
(monkeypatch, or the subprocess's environment).
"""
import json
import os
import subprocess
import sys
import time
from pathlib import Path

import pytest

from octo_ros.cli.launch_arm import _parser
from octo_ros.launch.options import NETWORKS, GraphOptions, discovery_scope
from octo_ros.launch.transport import LOCALHOST_UDP_PROFILE, PROFILE_NAME, node_transport, node_transport_env

REPO = Path(__file__).resolve().parents[1]
RUN = ["--segments", "6", "--dt", "0.01", "--trajectory", "ellipse", "--controller", "tracking", "--duration", "0.5"]


def test_the_environment_wins_else_the_network_option_decides():
    s = discovery_scope("host", {})
    assert (s.range, s.source, s.env) == ("LOCALHOST", "--network host", {"ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST"})
    assert "this host only" in s.text()
    s = discovery_scope("subnet", {"ROS_AUTOMATIC_DISCOVERY_RANGE": ""})          # empty counts as unset
    assert (s.range, s.env) == ("SUBNET", {"ROS_AUTOMATIC_DISCOVERY_RANGE": "SUBNET"})
    for network in NETWORKS:
        s = discovery_scope(network, {"ROS_AUTOMATIC_DISCOVERY_RANGE": "subnet", "ROS_STATIC_PEERS": "10.0.0.7"})
        assert (s.range, s.env, s.peers) == ("SUBNET", {}, "10.0.0.7") and "environment" in s.source
        assert "static peers 10.0.0.7" in s.text()
    s = discovery_scope("subnet", {"ROS_LOCALHOST_ONLY": "1"})
    assert (s.range, s.env) == ("LOCALHOST", {}) and "ROS_LOCALHOST_ONLY" in s.source
    assert s.as_dict() == {"discovery_range": "LOCALHOST", "from": s.source, "static_peers": ""}
    with pytest.raises(ValueError, match="host, subnet"):
        discovery_scope("planet", {})
    assert GraphOptions().network == "host"
    action = next(a for a in _parser()._actions if a.dest == "network")
    assert tuple(action.choices) == tuple(NETWORKS) and action.default == "host"


def _environ(pid):
    raw = Path(f"/proc/{pid}/environ").read_bytes().split(b"\0")
    return dict(kv.decode().split("=", 1) for kv in raw if b"=" in kv)


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc/<pid>/environ")
@pytest.mark.parametrize("given,network,expected", [(None, "host", "LOCALHOST"), (None, "subnet", "SUBNET"),
                                                    ("SUBNET", "host", "SUBNET"), ("LOCALHOST", "subnet", "LOCALHOST")])
def test_node_processes_get_the_range(tmp_path, monkeypatch, given, network, expected):
    """A node process of a --processes run (started by launch.processes.spawn) runs with the run's range."""
    pytest.importorskip("rclpy")
    from octo_ros.cli.common import build_parser, settings_from_args
    from octo_ros.launch import processes
    from octo_ros.launch.parameters import node_parameters

    if given is None:
        monkeypatch.delenv("ROS_AUTOMATIC_DISCOVERY_RANGE", raising=False)
    else:
        monkeypatch.setenv("ROS_AUTOMATIC_DISCOVERY_RANGE", given)
    s = settings_from_args(build_parser("t", "").parse_args(RUN + ["--no-output"]))
    # a new interpreter per node (fork=False): /proc/<pid>/environ shows the environment a process was exec'd
    # with; a node forked from the launcher's server gets the same variables set in its os.environ before
    # rclpy.init (octo_ros.launch.child), which that file does not show
    opts = GraphOptions(processes=True, network=network, log_dir=str(tmp_path), fork=False)
    procs = processes.spawn(node_parameters(s, opts), opts, names=["tip_vision"])
    try:
        env = _environ(procs[0][1].pid)
    finally:
        processes.stop_children(procs, quick=True)
    if expected == "LOCALHOST":
        # the same scope through a Fast DDS profile: UDP on the loopback instead of rmw's shared memory
        assert env.get("ROS_AUTOMATIC_DISCOVERY_RANGE") == "SYSTEM_DEFAULT"
        assert Path(env["FASTRTPS_DEFAULT_PROFILES_FILE"]).read_text() == LOCALHOST_UDP_PROFILE
    else:
        assert env.get("ROS_AUTOMATIC_DISCOVERY_RANGE") == expected
        assert env.get("FASTDDS_BUILTIN_TRANSPORTS") == "UDPv4" and "FASTRTPS_DEFAULT_PROFILES_FILE" not in env
    assert os.environ.get("ROS_AUTOMATIC_DISCOVERY_RANGE") == given            # the launcher's own unchanged


def test_the_loopback_profile_keeps_discovery_and_data_on_the_host():
    """The profile a host-only run's node processes get: UDPv4 bound to 127.0.0.1, no builtin transports (no
    shared memory, no multicast), the loopback as the only initial peer and discovery locator."""
    import xml.etree.ElementTree as ET

    ns = {"d": "http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles"}
    root = ET.fromstring(LOCALHOST_UDP_PROFILE)
    (desc,) = root.findall(".//d:transport_descriptor", ns)
    assert desc.find("d:type", ns).text == "UDPv4"
    assert [a.text for a in desc.findall("d:interfaceWhiteList/d:address", ns)] == ["127.0.0.1"]
    assert int(desc.find("d:maxInitialPeersRange", ns).text) >= 32          # rmw_fastrtps LOCALHOST's range
    (part,) = root.findall(".//d:participant", ns)
    assert part.get("is_default_profile") == "true"
    assert part.find("d:rtps/d:useBuiltinTransports", ns).text == "false"
    assert part.find("d:rtps/d:builtin/d:metatrafficMulticastLocatorList", ns) is None
    for where in ("metatrafficUnicastLocatorList", "initialPeersList"):
        assert [a.text for a in part.findall(f"d:rtps/d:builtin/d:{where}/d:locator/d:udpv4/d:address", ns)] == [
            "127.0.0.1"]


def test_the_node_transport_follows_the_range_and_leaves_a_users_choice_alone(tmp_path):
    assert node_transport("LOCALHOST", {})[0] == "loopback"
    assert node_transport_env("LOCALHOST", tmp_path, {}) == {
        "ROS_AUTOMATIC_DISCOVERY_RANGE": "SYSTEM_DEFAULT",
        "FASTRTPS_DEFAULT_PROFILES_FILE": str(tmp_path / PROFILE_NAME)}
    assert node_transport_env("SUBNET", tmp_path, {}) == {"FASTDDS_BUILTIN_TRANSPORTS": "UDPv4"}
    for env in ({"FASTRTPS_DEFAULT_PROFILES_FILE": "/etc/mine.xml"}, {"RMW_IMPLEMENTATION": "rmw_cyclonedds_cpp"},
                {"FASTDDS_BUILTIN_TRANSPORTS": "SHM"}):
        for rng in ("LOCALHOST", "SUBNET"):
            if "FASTDDS_BUILTIN_TRANSPORTS" in env and rng == "LOCALHOST":
                continue            # rmw's LOCALHOST ignores that variable: the profile still applies
            assert node_transport(rng, env)[0] == "environment" and node_transport_env(rng, tmp_path, env) == {}


def test_launch_arm_states_the_range_and_a_single_host_run_stays_on_the_host(tmp_path, ros_subprocess_env):
    """Nothing in the environment: the header and summary.json say LOCALHOST from --network host; the in-process
    nodes were initialised with it (the environment of the launcher is restored afterwards)."""
    env = {k: v for k, v in ros_subprocess_env.items() if k != "ROS_AUTOMATIC_DISCOVERY_RANGE"}
    code = ("import os, sys; from octo_ros.cli.launch_arm import main; rc = main(sys.argv[1:]); "
            "print('after:', os.environ.get('ROS_AUTOMATIC_DISCOVERY_RANGE')); sys.exit(rc)")
    t0 = time.monotonic()
    p = subprocess.run([sys.executable, "-c", code, *RUN, "--output", str(tmp_path / "run")], capture_output=True,
                       text=True, timeout=300, env=env, cwd=REPO)
    assert p.returncode == 0, (p.stdout, p.stderr)
    lines = p.stdout.splitlines()
    assert lines[0] == "network: discovery range LOCALHOST (this host only; from --network host)", lines[:2]
    assert lines[-1] == "after: None"
    net = json.loads((tmp_path / "run" / "summary.json").read_text())["graph"]["network"]
    assert net == {"discovery_range": "LOCALHOST", "from": "--network host", "static_peers": ""}   # in-process
    print(f"\n{lines[0]} ({time.monotonic() - t0:.1f} s)")


def test_launch_arm_the_environment_wins(tmp_path, ros_subprocess_env):
    env = dict(ros_subprocess_env, ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    p = subprocess.run([sys.executable, str(REPO / "scripts" / "launch_arm.py"), *RUN, "--network", "subnet",
                        "--output", str(tmp_path / "run")], capture_output=True, text=True, timeout=300, env=env)
    assert p.returncode == 0, (p.stdout, p.stderr)
    assert p.stdout.splitlines()[0] == ("network: discovery range LOCALHOST (this host only; from the environment "
                                        "(ROS_AUTOMATIC_DISCOVERY_RANGE))")
    net = json.loads((tmp_path / "run" / "summary.json").read_text())["graph"]["network"]
    assert net["discovery_range"] == "LOCALHOST" and "environment" in net["from"]
