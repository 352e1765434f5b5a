"""The simulator's hand-written encoders and the Unitree CRC, against the harness's generated classes."""
from __future__ import annotations

import os
import struct

import numpy as np
import pytest

from harness import msgs
from headsim import cdr, unitree


def test_crc_check_value_and_bitwise_definition():
    assert unitree.crc32_mpeg2(b"123456789") == 0x0376E6E7
    rng = np.random.default_rng(1)
    for n in (4, 64, 1000):
        data = rng.integers(0, 256, n, dtype=np.uint8).tobytes()
        assert unitree.crc32_mpeg2(data) == unitree.crc32_mpeg2_bitwise(data)


def test_c_layout_padding_matches_the_robot():
    # LowCmd: 2 bytes of padding after mode_machine, 3 after each motor's mode; q of motor 1 at byte 36.
    assert cdr.LOWCMD_C.size == 1004 and cdr.LOWSTATE_C.size == 2092
    m = msgs.from_dict("unitree_hg/msg/LowCmd", {"mode_machine": 5, "motor_cmd": [{"mode": 1, "q": 0.1 * i}
                                                                                    for i in range(35)]})
    packed = unitree.pack_lowcmd(m)
    assert packed[2:4] == b"\0\0" and packed[4] == 1 and packed[5:8] == b"\0\0\0"
    assert struct.unpack_from("<f", packed, 36)[0] == pytest.approx(0.1)
    s = msgs.from_dict("unitree_hg/msg/LowState", {"tick": 1234, "imu_state": {"temperature": -3}})
    p = unitree.pack_lowstate(s)
    assert struct.unpack_from("<I", p, 12)[0] == 1234
    assert struct.unpack_from("<h", p, 68)[0] == -3 and p[70:72] == b"\0\0"


def test_crc_detects_a_changed_field():
    m = msgs.from_dict("unitree_hg/msg/LowCmd", {"mode_machine": 5})
    unitree.seal_lowcmd(m)
    assert unitree.lowcmd_crc_ok(m)
    m.motor_cmd[3].q += 1e-3
    assert not unitree.lowcmd_crc_ok(m)


def _lowstate_values(d: dict) -> list:
    imu = d["imu_state"]
    v = [*d["version"], d["mode_pr"], d["mode_machine"], d["tick"], *imu["quaternion"], *imu["gyroscope"],
         *imu["accelerometer"], *imu["rpy"], imu["temperature"]]
    for s in d["motor_state"]:
        v += [s["mode"], s["q"], s["dq"], s["ddq"], s["tau_est"], *s["temperature"], s["vol"], *s["sensor"],
              s["motorstate"], *s["reserve"]]
    return v + [*d["wireless_remote"], *d["reserve"], d["crc"]]


def test_lowstate_and_lowcmd_cdr_match_generated_classes():
    rng = np.random.default_rng(2)
    s = msgs.from_dict("unitree_hg/msg/LowState", {
        "tick": 77, "mode_machine": 5, "imu_state": {"quaternion": [1.0, 0.0, 0.0, 0.0], "temperature": -2},
        "motor_state": [{"mode": 1, "q": float(np.float32(rng.normal())), "temperature": [3, 4]} for _ in range(35)],
        "wireless_remote": list(range(40)), "crc": 12345})
    assert cdr.ENCAPSULATION_CDR_LE + cdr.LOWSTATE_CDR.pack(*_lowstate_values(msgs.to_dict(s))) == s.serialize()
    c = msgs.from_dict("unitree_hg/msg/LowCmd", {"mode_machine": 5, "motor_cmd": [
        {"mode": 1, "q": float(np.float32(0.01 * i)), "kp": 40.0, "kd": 2.0, "reserve": i} for i in range(35)]})
    unitree.seal_lowcmd(c)
    values = cdr.LOWCMD_CDR.unpack_from(c.serialize(), 4)
    assert values[-1] == c.crc
    assert unitree.unitree_crc(cdr.LOWCMD_C.pack(*values)) == c.crc


def test_ros_message_encoders_match_generated_classes():
    header = {"stamp": {"sec": 3, "nanosec": 250_000_000}, "frame_id": "cam"}
    data = os.urandom(2 * 3 * 3)
    img = msgs.from_dict("sensor_msgs/msg/Image", {"header": header, "height": 2, "width": 3, "encoding": "rgb8",
                                                   "step": 9, "data": list(data)})
    assert cdr.image(3.25, "cam", 2, 3, "rgb8", 9, data) == img.serialize()
    ps = msgs.from_dict("geometry_msgs/msg/PoseStamped", {"header": header, "pose": {
        "position": {"x": 1.0, "y": -2.0, "z": 0.5}, "orientation": {"x": 0.0, "y": 0.6, "z": 0.0, "w": 0.8}}})
    assert cdr.pose_stamped(3.25, "cam", [1.0, -2.0, 0.5], [0.0, 0.6, 0.0, 0.8]) == ps.serialize()
    tf = msgs.from_dict("tf2_msgs/msg/TFMessage", {"transforms": [
        {"header": header, "child_frame_id": name, "transform": {"translation": {"x": x}, "rotation": {"w": 1.0}}}
        for name, x in (("pelvis", 1.0), ("left_hip_pitch_link", 2.0))]})
    assert cdr.tf_message(3.25, "cam", [("pelvis", [1, 0, 0], [0, 0, 0, 1]),
                                        ("left_hip_pitch_link", [2, 0, 0], [0, 0, 0, 1])]) == tf.serialize()
    clock = msgs.from_dict("rosgraph_msgs/msg/Clock", {"clock": {"sec": 3, "nanosec": 250_000_000}})
    assert cdr.clock(3.25) == clock.serialize()


def test_unitree_crc_feeds_little_endian_words_most_significant_byte_first():
    rng = np.random.default_rng(3)
    packed = rng.integers(0, 256, 1004, dtype=np.uint8).tobytes()
    words = struct.unpack("<250I", packed[:1000])
    reference = unitree.crc32_mpeg2_bitwise(b"".join(struct.pack(">I", w) for w in words))
    assert unitree.unitree_crc(packed) == reference
