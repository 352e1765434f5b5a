"""Unitree hg LowCmd_/LowState_ C-layout packing and CRC (fact sheet §3; msgs/src/unitree.rs is the Rust twin).

The robot checks a CRC over the *packed C struct* (natural alignment, zero padding), not over the DDS bytes:
CRC-32/MPEG-2 (poly 0x04C11DB7, init 0xFFFFFFFF, no reflection, no final xor) over the struct read as
little-endian u32 words, each word fed most significant byte first, all words but the trailing crc.

Speed: the CRC is computed with zlib's (reflected) CRC-32 on bit-reversed bytes, which gives the bit-reversed
non-reflected CRC with the same polynomial and the symmetric init 0xFFFFFFFF; a few µs instead of milliseconds
for a bitwise Python loop. `crc32_mpeg2_bitwise` is the plain definition the tests compare against.
"""
from __future__ import annotations

import struct
import zlib

import numpy as np

LOWCMD_PACKED_LEN = 1004
LOWSTATE_PACKED_LEN = 2092
MOTOR_SLOTS = 35

_MOTOR_CMD = "B3x5fI"
LOWCMD_FORMAT = "<BB2x" + _MOTOR_CMD * MOTOR_SLOTS + "4I" + "I"
_IMU = "4f3f3f3fh2x"
_MOTOR_STATE = "B3x4f2hf2II4I"
LOWSTATE_FORMAT = "<2IBB2xI" + _IMU + _MOTOR_STATE * MOTOR_SLOTS + "40B" + "4I" + "I"
assert struct.calcsize(LOWCMD_FORMAT) == LOWCMD_PACKED_LEN
assert struct.calcsize(LOWSTATE_FORMAT) == LOWSTATE_PACKED_LEN

_BIT_REVERSE = bytes(int(f"{i:08b}"[::-1], 2) for i in range(256))


def _reverse32(x: int) -> int:
    return int(f"{x:032b}"[::-1], 2)


def _words_msb_first(packed: bytes) -> bytes:
    """All words but the last (the crc field), each LE word re-ordered most significant byte first."""
    return np.frombuffer(packed, dtype="<u4", count=len(packed) // 4 - 1).byteswap().tobytes()


def crc32_mpeg2(data: bytes) -> int:
    """CRC-32/MPEG-2 of a byte string (check value: b"123456789" → 0x0376E6E7)."""
    return _reverse32(zlib.crc32(data.translate(_BIT_REVERSE)) ^ 0xFFFFFFFF)


def crc32_mpeg2_bitwise(data: bytes) -> int:
    crc = 0xFFFFFFFF
    for byte in data:
        crc ^= byte << 24
        for _ in range(8):
            crc = ((crc << 1) ^ 0x04C11DB7) & 0xFFFFFFFF if crc & 0x80000000 else (crc << 1) & 0xFFFFFFFF
    return crc


def unitree_crc(packed: bytes) -> int:
    """Unitree's crc32_core over a packed struct (its last 4 bytes, the crc field, are not covered)."""
    return crc32_mpeg2(_words_msb_first(packed))


def pack_lowcmd(msg) -> bytes:
    """Packed C layout of a harness LowCmd object (fields as in msgs/unitree_hg/msg/LowCmd.msg)."""
    values = [msg.mode_pr, msg.mode_machine]
    for m in msg.motor_cmd:
        values += [m.mode, m.q, m.dq, m.tau, m.kp, m.kd, m.reserve]
    values += list(msg.reserve) + [msg.crc]
    return struct.pack(LOWCMD_FORMAT, *values)


def lowcmd_crc_ok(msg) -> bool:
    return unitree_crc(pack_lowcmd(msg)) == msg.crc


def pack_lowstate(msg) -> bytes:
    imu = msg.imu_state
    values = [*msg.version, msg.mode_pr, msg.mode_machine, msg.tick, *imu.quaternion, *imu.gyroscope,
              *imu.accelerometer, *imu.rpy, imu.temperature]
    for m in msg.motor_state:
        values += [m.mode, m.q, m.dq, m.ddq, m.tau_est, *m.temperature, m.vol, *m.sensor, m.motorstate, *m.reserve]
    values += [*msg.wireless_remote, *msg.reserve, msg.crc]
    return struct.pack(LOWSTATE_FORMAT, *values)


def seal_lowstate(msg) -> None:
    msg.crc = unitree_crc(pack_lowstate(msg))


def seal_lowcmd(msg) -> None:
    msg.crc = unitree_crc(pack_lowcmd(msg))
