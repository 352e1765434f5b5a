"""The link between the robot PC and another host cut while the robot is driven (issue #19).

This namespace is the robot PC: the G1 (the harness's FakeG1 on loopback) and g1_bridge, whose ROS side is on the
LAN (not localhost-only). A second namespace joined by a veth pair (harness.twohost) is the other host:
tests/bridge/workstation.py there streams joint_command (the controller on a workstation) or the operator's estop
heartbeat. Cutting the link must damp the robot within the configured timeout with the reason in
g1_bridge/state, and when the link returns nothing may move until someone arms the bridge again.
"""
from __future__ import annotations

import sys
import time
from pathlib import Path

import pytest

from harness.pytest_plugin import require_executable
from harness.twohost import SecondHost

sys.path.insert(0, str(Path(__file__).resolve().parent))
from test_g1_bridge import JOINTS, RAMP_S, Controller, FakeG1, arm, body, is_damping  # noqa: E402

pytestmark = pytest.mark.dds

WORKSTATION = Path(__file__).with_name("workstation.py")
#: The bridge's timeouts here (s): generous against a loaded machine's Python peers, short for the test.
COMMAND_TIMEOUT_S = 0.5
ESTOP_HEARTBEAT_TIMEOUT_S = 1.0
#: Allowance beyond a timeout for DDS and this process's polling on a loaded 2-core machine (s).
DETECTION_SLACK_S = 1.0
#: How long the link stays cut, and how long the bridge is watched after it returns (s).
CUT_S = 2.0
AFTER_RETURN_S = 2.0
#: The workstation's command (workstation.py).
WORKSTATION_Q_RAD = 0.1
WORKSTATION_KP = 40.0

LAN_ENV = {"ROS_LOCALHOST_ONLY": "0", "ROS_AUTOMATIC_DISCOVERY_RANGE": "SUBNET"}


@pytest.fixture
def second_host():
    try:
        host = SecondHost().__enter__()
    except (RuntimeError, FileNotFoundError) as e:  # no veth in this kernel, no nsenter
        pytest.skip(f"cannot make a second host here: {e}")
    try:
        yield host
    finally:
        host.__exit__(None, None, None)


def start_workstation(procs, host: SecondHost, *flags: str):
    argv = host.command([sys.executable, str(WORKSTATION), *flags, "--joint-names", ",".join(JOINTS)])
    peer = procs.start(argv, name="workstation", env=LAN_ENV)
    peer.wait_for_output("workstation: publishing", timeout=20)
    return peer


def start_lan_bridge(procs, *params: str):
    exe = require_executable("g1_bridge")
    ros_args = ["-p", f"ramp_s:={RAMP_S}", "-p", "lowstate_timeout_s:=0.5", "-p", f"command_timeout_s:={COMMAND_TIMEOUT_S}"]
    for p in params:
        ros_args += ["-p", p]
    bridge = procs.node(exe.name, ros_args=ros_args, env=LAN_ENV)
    bridge.wait_for_output("PASSIVE", timeout=20)
    return bridge


def arm_until_active(dds, states, timeout_s: float = 20.0) -> None:
    deadline = time.monotonic() + timeout_s
    while True:
        r = arm(dds)
        if r.success:
            break
        assert time.monotonic() < deadline, f"arming kept failing: {r.message}"
        time.sleep(0.3)
    states.wait_for(lambda m: m.data.startswith("ACTIVE"), timeout=RAMP_S + 5)


def state_lines_after(peer, start: int) -> list[str]:
    return [line for line in peer.lines[start:] if "state: " in line]


def wait_for_peer_state(peer, start: int, prefix: str, timeout_s: float) -> str:
    """The first g1_bridge/state the peer printed after its output line ``start`` that starts with ``prefix``."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        for line in state_lines_after(peer, start):
            data = line.split("state: ", 1)[1]
            if data.startswith(prefix):
                return data
        time.sleep(0.05)
    raise AssertionError(f"the other host saw no state {prefix!r}: {state_lines_after(peer, start)[-5:]}")


def assert_still_damping_after_the_link_returned(dds, states, robot, peer, host: SecondHost) -> None:
    """Link back: the other host hears the bridge again, yet the robot stays damped until armed again."""
    seen = len(peer.lines)
    host.link_up()
    # The bridge's latched state reaches the other host again: the link carries its traffic both ways.
    wait_for_peer_state(peer, seen, "DAMPING", timeout_s=20)
    count = robot.cmds.count
    time.sleep(AFTER_RETURN_S)
    new = robot.cmds.count - count
    assert new > 10, "the bridge stopped streaming rt/lowcmd"
    after = robot.cmds.messages[-new:]
    assert all(is_damping(c) for c in after), "a command moved the robot after the link returned, unarmed"
    assert states.messages[-1].data.startswith("DAMPING"), states.messages[-1].data


def cut_and_expect_damping(dds, states, robot, peer, host: SecondHost, timeout_s: float, reason: str) -> None:
    """Cuts the link for CUT_S: DAMPING within ``timeout_s`` (and the slack) for ``reason``; then the link returns
    and the robot stays damped."""
    host.link_down()
    cut = time.monotonic()
    msg = states.wait_for(lambda m: m.data.startswith("DAMPING"), timeout=timeout_s + 10)
    assert time.monotonic() - cut < timeout_s + DETECTION_SLACK_S, time.monotonic() - cut
    assert reason in msg.data, msg.data
    robot.cmds.wait_for(is_damping, timeout=2, start=robot.cmds.count)
    time.sleep(max(0.0, CUT_S - (time.monotonic() - cut)))
    assert_still_damping_after_the_link_returned(dds, states, robot, peer, host)


def test_the_link_to_the_controller_cut_mid_command_damps_until_rearmed(dds, procs, second_host):
    states = dds.subscribe("g1_bridge/state", "std_msgs/msg/String", "latched", keep=100)
    with FakeG1(dds) as robot:
        start_lan_bridge(procs)
        peer = start_workstation(procs, second_host, "--joint-command")
        robot.cmds.wait_for_count(5, timeout=20)
        arm_until_active(dds, states)
        # The workstation's command drives the robot, over the link.
        robot.cmds.wait_for(lambda c: abs(body(c)[0].q - WORKSTATION_Q_RAD) < 1e-5 and body(c)[0].kp == WORKSTATION_KP,
                            timeout=5, start=robot.cmds.count)
        cut_and_expect_damping(dds, states, robot, peer, second_host, COMMAND_TIMEOUT_S, "joint_command")
        # Armed again, the workstation's commands drive the robot once more.
        arm_until_active(dds, states)
        robot.cmds.wait_for(lambda c: abs(body(c)[0].q - WORKSTATION_Q_RAD) < 1e-5, timeout=5, start=robot.cmds.count)


def test_the_link_to_the_operator_cut_damps_on_the_missing_estop_heartbeat(dds, procs, second_host):
    # The controller runs on the robot PC (loopback); the operator's estop comes from the other host.
    states = dds.subscribe("g1_bridge/state", "std_msgs/msg/String", "latched", keep=100)
    with FakeG1(dds) as robot, Controller(dds, q=0.2):
        start_lan_bridge(procs, f"estop_heartbeat_timeout_s:={ESTOP_HEARTBEAT_TIMEOUT_S}")
        peer = start_workstation(procs, second_host, "--estop-heartbeat")
        robot.cmds.wait_for_count(5, timeout=20)
        arm_until_active(dds, states)
        cut_and_expect_damping(dds, states, robot, peer, second_host, ESTOP_HEARTBEAT_TIMEOUT_S, "no estop heartbeat")
        arm_until_active(dds, states)

