"""The DDS transport of the node processes: UDP on the loopback for a run kept on this host.

With ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST, rmw_fastrtps (Jazzy, 8.4.3 here) replaces Fast DDS's
transports by shared memory plus UDP, whatever FASTDDS_BUILTIN_TRANSPORTS says. Between 24 node processes
on 2 cores, shared memory lost the first messages of a link (measured, N = 20, `launch_arm.py --processes`:
the first state resent or a neighbour "never heard" on 4 runs of 5, two of them stalled for 30 s), and UDP on
the loopback did not (6 runs of 6 without a resend or a warning). So a node process of a host-only run gets
the same scope from a Fast DDS profile instead: discovery and data over UDPv4 bound to 127.0.0.1, no
multicast, the loopback's ports of participants 0-31 as initial peers (what rmw_fastrtps's LOCALHOST does),
and ROS_AUTOMATIC_DISCOVERY_RANGE=SYSTEM_DEFAULT so that rmw applies the profile as given. A participant
started by hand with LOCALHOST (``ros2 topic echo``, the launcher's own collector) still meets them over UDP.

A profile file of the user's own (FASTRTPS_DEFAULT_PROFILES_FILE), another middleware (RMW_IMPLEMENTATION)
or another range leaves the nodes as the environment says (for SUBNET: Fast DDS's builtin UDPv4 only).
"""
from __future__ import annotations

import os
from pathlib import Path
from typing import Mapping, Optional

__all__ = ["LOCALHOST_UDP_PROFILE", "PROFILE_NAME", "node_transport", "node_transport_env"]

#: file name of the profile, written into the run's log directory
PROFILE_NAME = "fastdds_localhost_udp.xml"

#: Fast DDS 2.x XML: every participant on UDPv4 bound to the loopback, no multicast discovery
LOCALHOST_UDP_PROFILE = """<?xml version="1.0" encoding="UTF-8" ?>
<!-- octo_ros: a host-only run's node processes (octo_ros/launch/transport.py) -->
<dds xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <profiles>
    <transport_descriptors>
      <transport_descriptor>
        <transport_id>octo_udp_loopback</transport_id>
        <type>UDPv4</type>
        <interfaceWhiteList><address>127.0.0.1</address></interfaceWhiteList>
        <maxInitialPeersRange>32</maxInitialPeersRange>
      </transport_descriptor>
    </transport_descriptors>
    <participant profile_name="octo_localhost_udp" is_default_profile="true">
      <rtps>
        <userTransports><transport_id>octo_udp_loopback</transport_id></userTransports>
        <useBuiltinTransports>false</useBuiltinTransports>
        <builtin>
          <metatrafficUnicastLocatorList>
            <locator><udpv4><address>127.0.0.1</address></udpv4></locator>
          </metatrafficUnicastLocatorList>
          <initialPeersList>
            <locator><udpv4><address>127.0.0.1</address></udpv4></locator>
          </initialPeersList>
        </builtin>
      </rtps>
    </participant>
  </profiles>
</dds>
"""

_PROFILE_VARS = ("FASTRTPS_DEFAULT_PROFILES_FILE", "FASTDDS_DEFAULT_PROFILES_FILE")


def node_transport(discovery_range: str, environ: Optional[Mapping[str, str]] = None) -> tuple:
    """Which transport the node processes of a run get: (kind, one line for summary.json), kind ``loopback``
    (the profile), ``udp`` (FASTDDS_BUILTIN_TRANSPORTS=UDPv4) or ``environment`` (left as it is).

    :param discovery_range: LOCALHOST, SUBNET, OFF or SYSTEM_DEFAULT (:func:`~octo_ros.launch.options.discovery_scope`).
    :param environ: the environment the nodes inherit (default ``os.environ``).
    """
    env = os.environ if environ is None else environ
    rmw = env.get("RMW_IMPLEMENTATION", "").strip() or "rmw_fastrtps_cpp"
    if rmw not in ("rmw_fastrtps_cpp", "rmw_fastrtps_dynamic_cpp"):
        return "environment", f"{rmw}'s own"
    own = next((v for v in _PROFILE_VARS if env.get(v, "").strip()), None)
    if own:
        return "environment", f"the Fast DDS profile of {own}"
    if discovery_range.upper() == "LOCALHOST":
        return "loopback", "UDPv4 on the loopback (Fast DDS profile, octo_ros.launch.transport)"
    if env.get("FASTDDS_BUILTIN_TRANSPORTS", "").strip():
        return "environment", f"FASTDDS_BUILTIN_TRANSPORTS={env['FASTDDS_BUILTIN_TRANSPORTS']}"
    return "udp", "UDPv4 (Fast DDS builtin transports)"


def node_transport_env(discovery_range: str, directory, environ: Optional[Mapping[str, str]] = None) -> dict:
    """Variables to set for the node processes (:func:`node_transport`); the profile, when used, is written
    into ``directory`` (the run's log directory)."""
    kind, _ = node_transport(discovery_range, environ)
    if kind == "loopback":
        path = Path(directory) / PROFILE_NAME
        path.write_text(LOCALHOST_UDP_PROFILE)
        return {"ROS_AUTOMATIC_DISCOVERY_RANGE": "SYSTEM_DEFAULT", "FASTRTPS_DEFAULT_PROFILES_FILE": str(path)}
    if kind == "udp":
        # a loaded machine does not schedule a shared-memory reader within its port health check; UDP does not
        # depend on it
        return {"FASTDDS_BUILTIN_TRANSPORTS": "UDPv4"}
    return {}
