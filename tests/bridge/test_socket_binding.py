"""Sockets only where the configuration says (issue #19).

With ``ROS_LOCALHOST_ONLY=1`` (or ``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST``) a node must not be reachable from
the LAN: rustdds 0.15.1 bound every unicast socket to 0.0.0.0 whatever the participant's address filter, so a
datagram from another host to the machine's LAN address reached a "localhost only" node. The bridge's robot link
(``network_interface``) must likewise listen on that interface only. third_party/rustdds (PATCH.md) binds the
unicast sockets to the one filtered address and the multicast ones to the group, joined on the filtered
interfaces only.

Each test gives the private network namespace a second interface (a veth pair, 10.77.0.1/24: the robot PC's
LAN), starts a node and reads its UDP sockets with ``ss``.
"""
from __future__ import annotations

import ipaddress
import re
import subprocess
import time

import pytest

from harness import netns
from harness.pytest_plugin import require_executable

pytestmark = pytest.mark.dds

LAN_INTERFACE, LAN_PEER = "lan0", "lan0peer"
LAN_ADDRESS = "10.77.0.1"
LAN_PEER_ADDRESS = "10.77.0.2"
#: The group every RTPS participant joins (RTPS 2.3, 9.6.1.4.1); a socket bound to it takes only that group.
RTPS_GROUP = "239.255.0.1"
LOOPBACK = "127.0.0.1"


@pytest.fixture(scope="module")
def lan():
    """A second interface in this namespace (removed after the module)."""
    if not netns.inside():
        pytest.skip("needs the private network namespace (python -m harness.netns -- pytest ...)")
    run = lambda *a: subprocess.run(["ip", *a], check=True, capture_output=True, text=True)  # noqa: E731
    try:
        run("link", "add", LAN_INTERFACE, "type", "veth", "peer", "name", LAN_PEER)
    except subprocess.CalledProcessError as e:
        pytest.skip(f"cannot add a veth pair here: {e.stderr.strip()}")
    run("addr", "add", f"{LAN_ADDRESS}/24", "dev", LAN_INTERFACE)
    run("addr", "add", f"{LAN_PEER_ADDRESS}/24", "dev", LAN_PEER)
    run("link", "set", LAN_INTERFACE, "up")
    run("link", "set", LAN_PEER, "up")
    # Multicast for the LAN interface, as a real NIC has it.
    run("link", "set", LAN_INTERFACE, "multicast", "on")
    yield LAN_INTERFACE
    subprocess.run(["ip", "link", "del", LAN_INTERFACE], capture_output=True)


def udp_sockets(pid: int) -> list[tuple[str, int]]:
    """(local address, port) of every UDP socket process ``pid`` holds."""
    out = subprocess.run(["ss", "-uanpH"], check=True, capture_output=True, text=True).stdout
    found = []
    for line in out.splitlines():
        if f"pid={pid}," not in line:
            continue
        local = line.split()[3]  # State Recv-Q Send-Q Local Peer Process
        m = re.fullmatch(r"\[?([0-9a-fA-F.:*]+?)\]?(?:%\S+)?:(\d+)", local)
        assert m, f"cannot read {local!r} in {line!r}"
        found.append((m.group(1), int(m.group(2))))
    return found


def wait_for_sockets(pid: int, at_least: int, timeout: float = 10.0) -> list[tuple[str, int]]:
    deadline = time.monotonic() + timeout
    while True:
        s = udp_sockets(pid)
        if len(s) >= at_least or time.monotonic() > deadline:
            return s
        time.sleep(0.1)


def assert_bound_only_to(sockets, allowed: set[str]) -> None:
    assert sockets, "the node holds no UDP socket"
    wrong = [s for s in sockets if s[0] not in allowed]
    assert not wrong, f"sockets outside {sorted(allowed)}: {wrong} (all: {sockets})"
    for address, _ in sockets:
        ipaddress.ip_address(address)  # a concrete address, never '*' or '0.0.0.0' (checked above)


def test_a_localhost_only_node_holds_no_socket_on_another_address(lan, procs):
    talker = procs.node(require_executable("talker").name, env={"ROS_LOCALHOST_ONLY": "1"})
    talker.wait_for_output("publishing on", timeout=20)
    # SPDP and user unicast, their multicast twins, the sender: at least three.
    sockets = wait_for_sockets(talker.pid, 3)
    assert_bound_only_to(sockets, {LOOPBACK, RTPS_GROUP})
    assert any(a == LOOPBACK for a, _ in sockets), sockets


def test_the_bridge_robot_link_listens_on_its_interface_only(lan, procs):
    exe = require_executable("g1_bridge")
    bridge = procs.node(exe.name, env={"ROS_LOCALHOST_ONLY": "1", "ROS_DOMAIN_ID": "7"},
                        ros_args=["-p", f"network_interface:={lan}", "-p", "robot_domain_id:=0"])
    bridge.wait_for_output("PASSIVE", timeout=20)
    sockets = wait_for_sockets(bridge.pid, 6)
    # The ROS graph's participant on loopback, the robot link's on the LAN address; multicast on the group.
    assert_bound_only_to(sockets, {LOOPBACK, LAN_ADDRESS, RTPS_GROUP})
    assert any(a == LAN_ADDRESS for a, _ in sockets), sockets
    assert any(a == LOOPBACK for a, _ in sockets), sockets
