"""Scenario tests of `g1_bridge` against a Cyclone DDS peer playing the G1 on rt/lowstate / rt/lowcmd
(the harness is the robot and the controller). Issue: whole-body controller and G1 bridge.

The robot peer publishes LowState at 200 Hz with Unitree's CRC and, when it is "in debug mode",
moves its joints to the commanded positions; the CRC of every LowCmd is checked with the reference
algorithm written here from its description, not with project code.
"""
from __future__ import annotations

import math
import signal
import struct
import time

import pytest

from harness import msgs
from harness.periodic import Periodic
from harness.pytest_plugin import require_executable

pytestmark = pytest.mark.dds

JOINTS = [
    "left_hip_pitch_joint", "left_hip_roll_joint", "left_hip_yaw_joint", "left_knee_joint",
    "left_ankle_pitch_joint", "left_ankle_roll_joint", "right_hip_pitch_joint", "right_hip_roll_joint",
    "right_hip_yaw_joint", "right_knee_joint", "right_ankle_pitch_joint", "right_ankle_roll_joint",
    "waist_yaw_joint", "waist_roll_joint", "waist_pitch_joint", "left_shoulder_pitch_joint",
    "left_shoulder_roll_joint", "left_shoulder_yaw_joint", "left_elbow_joint", "left_wrist_roll_joint",
    "left_wrist_pitch_joint", "left_wrist_yaw_joint", "right_shoulder_pitch_joint", "right_shoulder_roll_joint",
    "right_shoulder_yaw_joint", "right_elbow_joint", "right_wrist_roll_joint", "right_wrist_pitch_joint",
    "right_wrist_yaw_joint",
]
#: Upper limit of the left knee (URDF), for the clamp test.
KNEE_UPPER_RAD = 2.8798
MODE_MACHINE = 5
RAMP_S = 0.5


# --- Unitree's CRC, from its description: packed C layout with zero padding, CRC-32/MPEG-2 over the
# little-endian u32 words (all but the crc word), each word fed most significant bit first.
def reference_crc(packed: bytes) -> int:
    crc = 0xFFFFFFFF
    for (word,) in struct.iter_unpack("<I", packed[:-4]):
        for bit in range(31, -1, -1):
            top = crc & 0x80000000
            crc = (crc << 1) & 0xFFFFFFFF
            if top:
                crc ^= 0x04C11DB7
            if (word >> bit) & 1:
                crc ^= 0x04C11DB7
    return crc


def pack_lowcmd(m) -> bytes:
    values = [m.mode_pr, m.mode_machine]
    for c in m.motor_cmd:
        values += [c.mode, c.q, c.dq, c.tau, c.kp, c.kd, c.reserve]
    return struct.pack("<BB2x" + "B3x5fI" * 35 + "4I" + "I", *values, *m.reserve, m.crc)


def pack_lowstate(s) -> bytes:
    i = s.imu_state
    values = [*s.version, s.mode_pr, s.mode_machine, s.tick, *i.quaternion, *i.gyroscope, *i.accelerometer,
              *i.rpy, i.temperature]
    for m in s.motor_state:
        values += [m.mode, m.q, m.dq, m.ddq, m.tau_est, *m.temperature, m.vol, *m.sensor, m.motorstate, *m.reserve]
    values += [*s.wireless_remote, *s.reserve, s.crc]
    return struct.pack("<2IBB2xI4f3f3f3fh2x" + "B3x4f2hf2II4I" * 35 + "40B4II", *values)


class FakeG1(Periodic):
    """Publishes LowState and follows LowCmd positions of stiff motors (when `following`)."""

    def __init__(self, dds, rate_hz: float = 200.0):
        super().__init__(period_s=1.0 / rate_hz)
        self.state_pub = dds.publisher("/lowstate", "unitree_hg/msg/LowState", "sensor")
        self.cmds = dds.subscribe("/lowcmd", "unitree_hg/msg/LowCmd", "reliable", keep=5000)
        self.q = [0.0] * 35
        self.following = True
        self.bad_crc = False
        #: When set, motor 3's q is published as this value (NaN, inf) with a valid CRC.
        self.bad_q = None
        self.silent = False
        self.lowstate_tick = 0

    def tick(self):
        msgs_ = self.cmds.messages
        if msgs_ and self.following:
            last = msgs_[-1]
            for k in range(29):
                if last.motor_cmd[k].kp > 0:
                    self.q[k] = last.motor_cmd[k].q
        if not self.silent:
            s = msgs.from_dict("unitree_hg/msg/LowState", {"mode_machine": MODE_MACHINE, "tick": self.lowstate_tick})
            s.imu_state.quaternion = [1.0, 0.0, 0.0, 0.0]
            for k in range(35):
                s.motor_state[k].q = self.q[k]
            if self.bad_q is not None:
                s.motor_state[3].q = self.bad_q
            s.crc = reference_crc(pack_lowstate(s))
            if self.bad_crc:
                s.crc ^= 0x1
            self.state_pub.publish(s)
            self.lowstate_tick += 1


class Controller(Periodic):
    """Streams joint_command at 50 Hz in a thread."""

    def __init__(self, dds, q: float = 0.1, kp: float = 40.0):
        super().__init__(period_s=0.02)
        self.pub = dds.publisher("joint_command", "head_msgs/msg/JointCommand", "reliable")
        self.q, self.kp = q, kp
        self.nan = False

    def tick(self):
        pos = [self.q] * 29
        if self.nan:
            pos[3] = math.nan
        self.pub.publish({"name": JOINTS, "position": pos, "velocity": [], "effort": [],
                          "kp": [self.kp] * 29, "kd": [2.0] * 29})


def start_bridge(procs, *params: str, env=None):
    exe = require_executable("g1_bridge")
    # Python peers (robot and controller) on a loaded 2-core machine can pause for more than the 0.1 s
    # defaults; the watchdog tests below set their own timeouts.
    ros_args = ["-p", f"ramp_s:={RAMP_S}", "-p", "lowstate_timeout_s:=0.5", "-p", "command_timeout_s:=0.5"]
    for p in params:
        ros_args += ["-p", p]
    proc = procs.node(exe.name, ros_args=ros_args, env=env)
    proc.wait_for_output("PASSIVE", timeout=20)
    return proc


def body(cmd):
    return cmd.motor_cmd[:29]


def is_damping(cmd) -> bool:
    return all(c.kp == 0.0 and abs(c.kd - 8.0) < 1e-6 for c in cmd.motor_cmd)


def arm(dds, enable: bool = True, timeout: float = 10.0):
    """Calls g1_bridge/arm. Arming is idempotent, so a call whose reply was lost (the reply writer may
    match the client's reader after the request went through) is simply repeated."""
    deadline = time.monotonic() + timeout
    while True:
        try:
            return dds.service_call("g1_bridge/arm", "std_srvs/srv/SetBool", {"data": enable}, timeout=2.0)
        except TimeoutError:
            if time.monotonic() > deadline:
                raise


def active_bridge(dds, procs, robot, controller, states):
    """Arms and waits for ACTIVE."""
    robot.cmds.wait_for_count(5, timeout=20)
    deadline = time.monotonic() + 10
    while True:
        r = arm(dds)
        if r.success or time.monotonic() > deadline:
            break
        time.sleep(0.2)
    assert r.success, r.message
    states.wait_for(lambda m: m.data.startswith("ACTIVE"), timeout=RAMP_S + 5)


def test_passive_streams_zero_gains_with_crc_mode_and_mode_machine(dds, procs):
    with FakeG1(dds) as robot:
        start_bridge(procs)
        robot.cmds.wait_for_count(20, timeout=20)
        time.sleep(0.3)
        cmds = robot.cmds.messages
        assert len(cmds) >= 20
        for c in cmds[-20:]:
            assert reference_crc(pack_lowcmd(c)) == c.crc
            assert c.mode_machine == MODE_MACHINE
            assert c.mode_pr == 0
            assert all(m.mode == 1 for m in body(c))
            assert all(m.kp == 0.0 and m.kd == 0.0 for m in c.motor_cmd)


def test_arm_ramps_to_active_and_commands_are_clamped(dds, procs):
    states = dds.subscribe("g1_bridge/state", "std_msgs/msg/String", "latched")
    with FakeG1(dds) as robot, Controller(dds, q=0.3) as ctl:
        start_bridge(procs)
        active_bridge(dds, procs, robot, ctl, states)
        seen = [m.data.split(":")[0] for m in states.messages]
        assert "RAMP" in seen and seen.index("RAMP") < seen.index("ACTIVE"), seen
        last = robot.cmds.messages[-1]
        assert abs(body(last)[0].q - 0.3) < 1e-5 and body(last)[0].kp == 40.0
        # Beyond the knee's upper limit: the bridge sends at most the limit.
        ctl.q = 10.0
        start = robot.cmds.count
        robot.cmds.wait_for(lambda c: body(c)[3].q >= KNEE_UPPER_RAD - 1e-4, timeout=5, start=start)
        time.sleep(0.2)
        assert all(body(c)[3].q <= KNEE_UPPER_RAD + 1e-5 for c in robot.cmds.messages[-20:])
        assert all(reference_crc(pack_lowcmd(c)) == c.crc for c in robot.cmds.messages[-20:])


def test_estop_damps_at_once_and_stays_latched_until_rearmed(dds, procs):
    states = dds.subscribe("g1_bridge/state", "std_msgs/msg/String", "latched")
    estop = dds.publisher("estop", "std_msgs/msg/Bool", "latched")
    with FakeG1(dds) as robot, Controller(dds) as ctl:
        start_bridge(procs)
        active_bridge(dds, procs, robot, ctl, states)
        start = robot.cmds.count
        estop.publish({"data": True})
        # The very next LowCmd after the estop is damping (the bridge sends one on the estop itself).
        robot.cmds.wait_for(is_damping, timeout=2, start=start)
        states.wait_for(lambda m: m.data.startswith("DAMPING"), timeout=2)
        time.sleep(0.3)
        assert all(is_damping(c) for c in robot.cmds.messages[-10:]), "latched while commands keep coming"
        r = arm(dds)
        assert not r.success and "estop" in r.message
        estop.publish({"data": False})
        time.sleep(0.2)
        assert all(is_damping(c) for c in robot.cmds.messages[-5:]), "releasing the estop does not re-arm"
        assert arm(dds).success
        states.wait_for(lambda m: m.data.startswith("RAMP"), timeout=3, start=None)


class EstopHeartbeat(Periodic):
    """The operator's estop: `{data: false}` at 5 Hz, as `headctl topic pub /estop ... -r 5` sends it."""

    def __init__(self, dds):
        super().__init__(period_s=0.2)
        self.pub = dds.publisher("estop", "std_msgs/msg/Bool", "latched")

    def tick(self):
        self.pub.publish({"data": False})


def test_with_the_estop_heartbeat_a_silent_operator_damps_the_bridge(dds, procs):
    states = dds.subscribe("g1_bridge/state", "std_msgs/msg/String", "latched")
    with FakeG1(dds) as robot, Controller(dds) as ctl, EstopHeartbeat(dds) as operator:
        operator.running = False
        start_bridge(procs, "estop_heartbeat_timeout_s:=1.0")
        robot.cmds.wait_for_count(5, timeout=20)
        time.sleep(1.2)
        r = arm(dds)
        assert not r.success and "estop heartbeat" in r.message, r.message
        operator.running = True
        active_bridge(dds, procs, robot, ctl, states)
        # The operator's link drops: commands and state keep flowing, the estop falls silent.
        operator.running = False
        silent = time.monotonic()
        msg = states.wait_for(lambda m: m.data.startswith("DAMPING"), timeout=5)
        assert time.monotonic() - silent < 3.0
        assert "no estop heartbeat" in msg.data, msg.data
        robot.cmds.wait_for(is_damping, timeout=2)


def test_no_command_for_the_timeout_damps(dds, procs):
    states = dds.subscribe("g1_bridge/state", "std_msgs/msg/String", "latched")
    with FakeG1(dds) as robot, Controller(dds) as ctl:
        start_bridge(procs, "command_timeout_s:=0.3")
        active_bridge(dds, procs, robot, ctl, states)
        ctl.running = False
        stopped = time.monotonic()
        msg = states.wait_for(lambda m: m.data.startswith("DAMPING"), timeout=3)
        assert time.monotonic() - stopped < 1.5
        assert "joint_command" in msg.data
        robot.cmds.wait_for(is_damping, timeout=2)


def test_a_nan_command_damps_and_is_counted(dds, procs):
    states = dds.subscribe("g1_bridge/state", "std_msgs/msg/String", "latched")
    diag = dds.subscribe("g1_bridge/diagnostics", "diagnostic_msgs/msg/DiagnosticArray", "reliable")
    with FakeG1(dds) as robot, Controller(dds) as ctl:
        start_bridge(procs)
        active_bridge(dds, procs, robot, ctl, states)
        ctl.nan = True
        states.wait_for(lambda m: m.data.startswith("DAMPING") and "non-finite" in m.data, timeout=3)
        robot.cmds.wait_for(is_damping, timeout=2)

        def rejected(a) -> bool:
            for s in a.status:
                for kv in s.values:
                    if kv.key == "commands_rejected" and int(kv.value) >= 1:
                        return True
            return False

        diag.wait_for(rejected, timeout=5)


def test_bad_crc_lowstate_is_ignored_and_silence_damps(dds, procs):
    states = dds.subscribe("g1_bridge/state", "std_msgs/msg/String", "latched")
    joint_states = dds.subscribe("joint_states", "sensor_msgs/msg/JointState", "sensor")
    with FakeG1(dds) as robot, Controller(dds) as ctl:
        start_bridge(procs)
        active_bridge(dds, procs, robot, ctl, states)
        joint_states.wait_for_count(1, timeout=5)
        robot.bad_crc = True
        time.sleep(0.2)
        count = joint_states.count
        time.sleep(0.2)
        assert joint_states.count == count, "a LowState with a bad CRC must not be used"
        msg = states.wait_for(lambda m: m.data.startswith("DAMPING"), timeout=3)
        assert "lowstate" in msg.data
        robot.cmds.wait_for(is_damping, timeout=2)


def finite_lowcmd(cmd) -> bool:
    return all(math.isfinite(v) for m in cmd.motor_cmd for v in (m.q, m.dq, m.tau, m.kp, m.kd))


def diag_value(arrays, key: str) -> int:
    for a in reversed(arrays):
        for s in a.status:
            for kv in s.values:
                if kv.key == key:
                    return int(kv.value)
    return 0


@pytest.mark.parametrize("bad_q", [math.nan, math.inf])
def test_a_non_finite_lowstate_with_a_valid_crc_refuses_arming_and_damps(dds, procs, bad_q):
    states = dds.subscribe("g1_bridge/state", "std_msgs/msg/String", "latched")
    diag = dds.subscribe("g1_bridge/diagnostics", "diagnostic_msgs/msg/DiagnosticArray", "reliable")
    with FakeG1(dds) as robot, Controller(dds) as ctl:
        robot.bad_q = bad_q
        start_bridge(procs)
        robot.cmds.wait_for_count(5, timeout=20)
        time.sleep(0.3)
        r = arm(dds)
        assert not r.success and "non-finite" in r.message and "left_knee_joint" in r.message, r.message
        robot.bad_q = None
        active_bridge(dds, procs, robot, ctl, states)
        start = robot.cmds.count
        robot.bad_q = bad_q
        # Rejected like a bad CRC: never used, so the lowstate watchdog damps (0.5 s here).
        msg = states.wait_for(lambda m: m.data.startswith("DAMPING"), timeout=3)
        assert "lowstate" in msg.data, msg.data
        robot.cmds.wait_for(is_damping, timeout=2, start=start)
        time.sleep(0.2)
        sent = robot.cmds.messages[-(robot.cmds.count - start):]
        assert sent and all(finite_lowcmd(c) for c in sent)
        assert all(reference_crc(pack_lowcmd(c)) == c.crc for c in sent)
        diag.wait_for(lambda a: diag_value([a], "lowstate_non_finite") >= 1, timeout=5)
        assert not arm(dds).success


def test_a_second_joint_command_writer_damps(dds, procs):
    states = dds.subscribe("g1_bridge/state", "std_msgs/msg/String", "latched")
    with FakeG1(dds) as robot, Controller(dds, q=0.1) as ctl:
        start_bridge(procs)
        active_bridge(dds, procs, robot, ctl, states)
        with Controller(dds, q=-0.1):
            msg = states.wait_for(lambda m: m.data.startswith("DAMPING"), timeout=5)
            assert "a second joint_command writer (" in msg.data, msg.data
            robot.cmds.wait_for(is_damping, timeout=2)
            time.sleep(0.3)
            assert all(is_damping(c) for c in robot.cmds.messages[-10:])
            r = arm(dds)
            assert not r.success and "two joint_command writers" in r.message, r.message


def test_a_panic_in_the_bridge_still_leaves_the_robot_damped(dds, procs):
    states = dds.subscribe("g1_bridge/state", "std_msgs/msg/String", "latched")
    with FakeG1(dds) as robot, Controller(dds) as ctl:
        proc = start_bridge(procs, env={"G1_BRIDGE_TEST_PANIC_WHEN_ACTIVE_S": "0.5"})
        active_bridge(dds, procs, robot, ctl, states)
        code = proc.wait(timeout=10)
        assert code != 0, proc.output
        assert "panicked" in proc.output
        msg = states.wait_for(lambda m: m.data.startswith("DAMPING: panic"), timeout=3)
        assert "test of the panic path" in msg.data
        time.sleep(0.2)
        assert is_damping(robot.cmds.messages[-1])


def test_a_robot_that_ignores_commands_is_reported(dds, procs):
    states = dds.subscribe("g1_bridge/state", "std_msgs/msg/String", "latched")
    with FakeG1(dds) as robot, Controller(dds, q=0.6) as ctl:
        robot.following = False  # not in debug mode: the joints stay where they are
        start_bridge(procs, "ramp_s:=0.2")
        active_bridge(dds, procs, robot, ctl, states)
        t = time.monotonic()
        msg = states.wait_for(lambda m: "not following" in m.data, timeout=5)
        assert time.monotonic() - t < 2.5
        assert "debug" in msg.data and "rt/lowcmd" in msg.data


def test_a_second_lowcmd_writer_is_warned_about(dds, procs):
    with FakeG1(dds) as robot:
        proc = start_bridge(procs)
        robot.cmds.wait_for_count(5, timeout=20)
        # The bridge finds other writers by discovery: creating one is enough. Writing on it is not done on
        # purpose: the write is delivered in-process to FakeG1's own rt/lowcmd reader, and a write there hung
        # this test (cyclonedds DataWriter.write never returned; seen in two clean-clone CI checks).
        dds.publisher("/lowcmd", "unitree_hg/msg/LowCmd", "reliable")
        proc.wait_for_output(r"other writer\(s\) on rt/lowcmd", timeout=10)


def test_sigint_stops_within_a_second_leaving_damping(dds, procs):
    states = dds.subscribe("g1_bridge/state", "std_msgs/msg/String", "latched")
    with FakeG1(dds) as robot, Controller(dds) as ctl:
        proc = start_bridge(procs)
        active_bridge(dds, procs, robot, ctl, states)
        code, took = proc.stop(timeout=5, sig=signal.SIGINT)
        assert took < 1.0, took
        assert code == 0, proc.output
        time.sleep(0.2)
        assert is_damping(robot.cmds.messages[-1])


