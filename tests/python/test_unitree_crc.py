"""Unitree's CRC of LowCmd / LowState as the Rust crate computes it (`seal`) equals a reference written
here from the algorithm's description (not from the Rust code):

pack the C struct with natural alignment and zero padding (little endian), read it as 32-bit
little-endian words, leave out the last word (the crc field), and run CRC-32/MPEG-2 over the words
(polynomial 0x04C11DB7, initial value 0xFFFFFFFF, no reflection, no final xor), bit by bit, each
word most significant bit first.
"""

from __future__ import annotations

import json
import random
import struct
import subprocess
import threading
import time

import pytest

from harness import msgs
from harness.rosbags_bridge import RosbagsSerializer

POLY = 0x04C11DB7
MOTORS = 35
LOWCMD_LEN = 1004
LOWSTATE_LEN = 2092


def crc_bits(crc: int, value: int, nbits: int) -> int:
    """Feeds the ``nbits`` low bits of ``value`` into the CRC register, most significant first."""
    for bit in range(nbits - 1, -1, -1):
        feedback = ((crc >> 31) & 1) ^ ((value >> bit) & 1)
        crc = (crc << 1) & 0xFFFFFFFF
        if feedback:
            crc ^= POLY
    return crc


def reference_crc(packed: bytes) -> int:
    assert len(packed) % 4 == 0
    words = struct.unpack(f"<{len(packed) // 4}I", packed)[:-1]
    crc = 0xFFFFFFFF
    for w in words:
        crc = crc_bits(crc, w, 32)
    return crc


def pack_lowcmd(v: dict) -> bytes:
    out = struct.pack("<BB2x", v["mode_pr"], v["mode_machine"])
    for m in v["motor_cmd"]:
        out += struct.pack("<B3x5fI", m["mode"], m["q"], m["dq"], m["tau"], m["kp"], m["kd"], m["reserve"])
    out += struct.pack("<4I", *v["reserve"]) + struct.pack("<I", v["crc"])
    assert len(out) == LOWCMD_LEN
    return out


def pack_lowstate(v: dict) -> bytes:
    out = struct.pack("<2IBB2xI", *v["version"], v["mode_pr"], v["mode_machine"], v["tick"])
    imu = v["imu_state"]
    out += struct.pack("<13fh2x", *imu["quaternion"], *imu["gyroscope"], *imu["accelerometer"], *imu["rpy"],
                       imu["temperature"])
    for m in v["motor_state"]:
        out += struct.pack("<B3x4f2hf2II4I", m["mode"], m["q"], m["dq"], m["ddq"], m["tau_est"],
                           *m["temperature"], m["vol"], *m["sensor"], m["motorstate"], *m["reserve"])
    out += bytes(v["wireless_remote"]) + struct.pack("<4I", *v["reserve"]) + struct.pack("<I", v["crc"])
    assert len(out) == LOWSTATE_LEN
    return out


def f32(x: float) -> float:
    return struct.unpack("<f", struct.pack("<f", x))[0]


def lowcmd_vectors() -> list[dict]:
    zero = msgs.to_dict(msgs.types["unitree_hg/msg/LowCmd"]())
    patterned = {
        "mode_pr": 1, "mode_machine": 5,
        "motor_cmd": [{"mode": 1 if i < 29 else 0, "q": f32(0.1 * i - 1.0), "dq": f32(-0.01 * i), "tau": 0.5,
                       "kp": float(60 + i), "kd": 1.5, "reserve": i} for i in range(MOTORS)],
        "reserve": [1, 2, 3, 0xFFFFFFFF], "crc": 0xDEADBEEF,
    }
    rng = random.Random(3)
    rand = {
        "mode_pr": rng.randint(0, 255), "mode_machine": rng.randint(0, 255),
        "motor_cmd": [{"mode": rng.randint(0, 255), **{k: f32(rng.uniform(-300, 300)) for k in
                       ("q", "dq", "tau", "kp", "kd")}, "reserve": rng.getrandbits(32)} for _ in range(MOTORS)],
        "reserve": [rng.getrandbits(32) for _ in range(4)], "crc": 0,
    }
    return [zero, patterned, rand]


def lowstate_vectors() -> list[dict]:
    zero = msgs.to_dict(msgs.types["unitree_hg/msg/LowState"]())
    rng = random.Random(5)
    rand = {
        "version": [rng.getrandbits(32), rng.getrandbits(32)], "mode_pr": 0, "mode_machine": 6,
        "tick": rng.getrandbits(32),
        "imu_state": {"quaternion": [1.0, 0.0, 0.0, 0.0], "gyroscope": [f32(0.01), f32(-0.02), f32(0.5)],
                      "accelerometer": [0.0, 0.0, f32(9.81)], "rpy": [f32(0.1), 0.0, f32(-3.1)],
                      "temperature": -12},
        # q within 0.5 rad of every joint's range (all contain 0): the bridge ignores an implausible joint position.
        "motor_state": [{"mode": 1, "q": f32(rng.uniform(-0.5, 0.5)), "dq": f32(rng.uniform(-20, 20)),
                         "ddq": 0.0, "tau_est": f32(rng.uniform(-80, 80)),
                         "temperature": [rng.randint(-32768, 32767), rng.randint(20, 90)],
                         "vol": f32(rng.uniform(0, 60)), "sensor": [rng.getrandbits(32), 7],
                         "motorstate": rng.getrandbits(32), "reserve": [0, 1, 2, rng.getrandbits(32)]}
                        for _ in range(MOTORS)],
        "wireless_remote": [rng.randint(0, 255) for _ in range(40)], "reserve": [9, 8, 7, 6], "crc": 0,
    }
    return [zero, rand]


def test_reference_is_crc32_mpeg2():
    # The catalogue check value of CRC-32/MPEG-2 over the ASCII bytes "123456789".
    crc = 0xFFFFFFFF
    for b in b"123456789":
        crc = crc_bits(crc, b, 8)
    assert crc == 0x0376E6E7


def test_reference_covers_everything_but_the_crc_word():
    v = lowcmd_vectors()[1]
    base = reference_crc(pack_lowcmd(v))
    assert reference_crc(pack_lowcmd({**v, "crc": 1})) == base
    changed = json.loads(json.dumps(v))
    changed["motor_cmd"][34]["reserve"] ^= 1
    assert reference_crc(pack_lowcmd(changed)) != base


def _sealed_by_rust(headctl, type_name: str, values: list[dict]) -> list[bytes]:
    """Bytes of the messages as the Rust crate seals them (`headctl msg encode --seal`)."""
    text = "".join(json.dumps({"type": type_name, "value": v}) + "\n" for v in values)
    out = subprocess.run([str(headctl), "msg", "encode", "--seal"], input=text, capture_output=True, text=True,
                         timeout=60)
    if out.returncode == 2 and "seal" in out.stderr:
        pytest.skip("`headctl msg encode --seal` (Rust LowCmd::seal / LowState::seal) is not available yet")
    lines = out.stdout.splitlines()
    assert out.returncode == 0 and len(lines) == len(values), out.stdout + out.stderr
    return [bytes.fromhex(line) for line in lines]


@pytest.mark.parametrize("type_name,vectors,pack", [
    ("unitree_hg/msg/LowCmd", lowcmd_vectors, pack_lowcmd),
    ("unitree_hg/msg/LowState", lowstate_vectors, pack_lowstate),
])
def test_rust_seal_equals_reference(headctl, type_name, vectors, pack):
    rb = RosbagsSerializer(msgs.definitions)
    values = vectors()
    sealed = _sealed_by_rust(headctl, type_name, values)
    crcs = []
    for v, data in zip(values, sealed):
        decoded = rb.deserialize(type_name, data)
        expected = reference_crc(pack(v))
        assert decoded["crc"] == expected, f"{type_name}: Rust crc {decoded['crc']:#010x}, reference {expected:#010x}"
        # Sealing changes nothing but the crc field.
        assert {**decoded, "crc": 0} == {**v, "crc": 0}
        crcs.append(expected)
    assert len(set(crcs)) == len(crcs), "the vectors should give different CRCs"


@pytest.mark.dds
def test_bridge_lowcmd_stream_carries_the_reference_crc(procs, dds):
    """On real traffic: every rt/lowcmd the Rust g1_bridge streams (PASSIVE: zero gains) is sealed with the
    reference CRC."""
    from harness.pytest_plugin import require_executable

    bridge = require_executable("g1_bridge")
    sub = dds.subscribe("/lowcmd", "unitree_hg/msg/LowCmd", "sensor")
    node = procs.start([bridge], name="g1_bridge")
    try:
        sub.wait_for_count(5, timeout=15)
    except TimeoutError:
        raise AssertionError(f"no rt/lowcmd from g1_bridge:\n{node.output}") from None
    for m in sub.messages:
        v = msgs.to_dict(m)
        assert v["crc"] == reference_crc(pack_lowcmd(v)), f"crc {v['crc']:#010x} is not the reference"


@pytest.mark.dds
def test_bridge_accepts_reference_sealed_lowstate_and_rejects_a_wrong_crc(procs, dds):
    """The bridge turns rt/lowstate into joint_states only when its CRC is the reference one."""
    from harness.pytest_plugin import require_executable

    bridge = require_executable("g1_bridge")
    joint_states = dds.subscribe("/joint_states", "sensor_msgs/msg/JointState", "sensor")
    lowstate = dds.publisher("/lowstate", "unitree_hg/msg/LowState", "sensor")
    node = procs.start([bridge], name="g1_bridge")
    lowstate.wait_for_subscribers(1, timeout=15)
    v = lowstate_vectors()[1]
    good = {**v, "crc": reference_crc(pack_lowstate(v))}
    bad = {**v, "crc": good["crc"] ^ 0x1}
    for _ in range(20):
        lowstate.publish(bad)
        time.sleep(0.02)
    assert joint_states.count == 0, f"joint_states from a lowstate with a wrong CRC:\n{node.output}"
    for _ in range(200):
        lowstate.publish(good)
        time.sleep(0.02)
        if joint_states.count:
            break
    assert joint_states.count > 0, f"no joint_states from reference-sealed lowstates:\n{node.output}"


@pytest.mark.dds
def test_bridge_lowcmd_crc_is_the_reference_in_every_state(procs, dds):
    """Armed and commanded, the bridge goes PASSIVE → RAMP → ACTIVE, streaming commands with gains and
    positions, then DAMPING when the commands stop; every LowCmd carries the reference CRC."""
    from harness.pytest_plugin import require_executable

    bridge = require_executable("g1_bridge")
    lowcmd = dds.subscribe("/lowcmd", "unitree_hg/msg/LowCmd", "sensor")
    joint_states = dds.subscribe("/joint_states", "sensor_msgs/msg/JointState", "sensor")
    lowstate = dds.publisher("/lowstate", "unitree_hg/msg/LowState", "sensor")
    joint_command = dds.publisher("/joint_command", "head_msgs/msg/JointCommand", "reliable")
    # The robot here is this Python process at 100 Hz: on a busy 2-core runner it paused past the bridge's 0.1 s
    # default once ("rt/lowstate is 0.102 s old" at arming), so the staleness limit allows its pauses.
    node = procs.node(bridge.name, ros_args=["-p", "lowstate_timeout_s:=0.5"], name="g1_bridge")
    lowstate.wait_for_subscribers(1, timeout=15)
    v = lowstate_vectors()[1]
    sealed = {**v, "crc": reference_crc(pack_lowstate(v))}
    command: dict = {}
    stop = threading.Event()

    def stream():
        # The robot's side (sealed rt/lowstate) and a controller (joint_command), 100 Hz, bounded in time.
        end = time.monotonic() + 30
        while not stop.is_set() and time.monotonic() < end:
            lowstate.publish(sealed)
            if command:
                joint_command.publish(command)
            time.sleep(0.01)

    streamer = threading.Thread(target=stream, daemon=True)
    streamer.start()
    try:
        names = list(joint_states.wait_for(timeout=15).name)
        n = len(names)
        positions = [m["q"] for m in v["motor_state"][:n]]
        command.update({"name": names, "position": positions, "velocity": [0.0] * n, "effort": [0.0] * n,
                        "kp": [40.0] * n, "kd": [1.0] * n})
        joint_command.wait_for_subscribers(1, timeout=10)
        time.sleep(0.2)
        reply = dds.service_call("/g1_bridge/arm", "std_srvs/srv/SetBool", {"data": True}, timeout=10)
        assert reply.success, f"arm refused: {reply.message}\n{node.output}"
        lowcmd.wait_for(lambda m: any(x.kd > 0 or x.kp > 0 for x in m.motor_cmd), timeout=10)
        command.clear()  # the controller stops: the bridge goes to DAMPING
        time.sleep(0.5)
    finally:
        stop.set()
        streamer.join(5)
    commands = [msgs.to_dict(m) for m in lowcmd.messages]
    with_gains = [c for c in commands if any(m["kd"] > 0 or m["kp"] > 0 for m in c["motor_cmd"])]
    assert with_gains, f"no LowCmd with gains after arming:\n{node.output}"
    # Many different commands were checked, not one repeated vector.
    assert len({c["crc"] for c in commands}) > 3, node.output
    for c in commands:
        assert c["crc"] == reference_crc(pack_lowcmd(c)), f"crc {c['crc']:#010x} is not the reference"
