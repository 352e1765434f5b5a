"""Hand-written XCDR1 (little-endian CDR) for the messages the simulator sends at high rates.

cyclonedds-python serialises a `uint8[]` element by element (about 120 ms for one 640×480 rgb8 image) and a
LowState in about 1.3 ms; both would eat the simulator's real-time budget. Fixed layouts are packed with `struct`
instead, byte for byte what rosidl/Cyclone write: every primitive aligned to its size relative to the start of the
payload (after the 4-byte encapsulation header), no padding at struct ends (unlike the C layout the Unitree CRC
uses, see unitree.py). tests/test_cdr.py checks every encoder against the harness classes' own serialisation.
"""
from __future__ import annotations

import struct

ENCAPSULATION_CDR_LE = b"\x00\x01\x00\x00"
_ALIGN = {"B": 1, "b": 1, "?": 1, "h": 2, "H": 2, "i": 4, "I": 4, "f": 4, "q": 8, "Q": 8, "d": 8}


def struct_format(spec, c_layout: bool) -> str:
    """A struct format for a nested field spec: items are (code, count) or ("struct", subspec, count).
    c_layout: natural C alignment with padding at struct ends; otherwise CDR rules."""
    parts: list[str] = []
    offset = 0

    def max_align(sp) -> int:
        return max(_ALIGN[i[0]] if i[0] != "struct" else max_align(i[1]) for i in sp)

    def walk(sp):
        nonlocal offset
        for item in sp:
            if item[0] == "struct":
                _, sub, count = item
                a = max_align(sub)
                for _ in range(count):
                    if c_layout:
                        pad(a)
                    walk(sub)
                    if c_layout:
                        pad(a)
            else:
                code, count = item
                pad(_ALIGN[code])
                parts.append(f"{count}{code}")
                offset += _ALIGN[code] * count

    def pad(a: int):
        nonlocal offset
        n = (-offset) % a
        if n:
            parts.append(f"{n}x")
            offset += n

    walk(spec)
    if c_layout:
        pad(max_align(spec))
    return "<" + "".join(parts)


MOTOR_CMD = [("B", 1), ("f", 5), ("I", 1)]
LOWCMD = [("B", 2), ("struct", MOTOR_CMD, 35), ("I", 4), ("I", 1)]
IMU_STATE = [("f", 13), ("h", 1)]
MOTOR_STATE = [("B", 1), ("f", 4), ("h", 2), ("f", 1), ("I", 2), ("I", 1), ("I", 4)]
LOWSTATE = [("I", 2), ("B", 2), ("I", 1), ("struct", IMU_STATE, 1), ("struct", MOTOR_STATE, 35), ("B", 40),
            ("I", 4), ("I", 1)]

LOWCMD_CDR = struct.Struct(struct_format(LOWCMD, c_layout=False))
LOWCMD_C = struct.Struct(struct_format(LOWCMD, c_layout=True))
LOWSTATE_CDR = struct.Struct(struct_format(LOWSTATE, c_layout=False))
LOWSTATE_C = struct.Struct(struct_format(LOWSTATE, c_layout=True))
assert LOWCMD_C.size == 1004 and LOWSTATE_C.size == 2092


class Writer:
    """Appends CDR fields; `payload()` is the sample with its encapsulation header."""

    def __init__(self) -> None:
        self._parts: list[bytes] = []
        self._size = 0

    def _put(self, b: bytes) -> None:
        self._parts.append(b)
        self._size += len(b)

    def align(self, n: int) -> None:
        pad = (-self._size) % n
        if pad:
            self._put(b"\0" * pad)

    def pack(self, code: str, *values) -> None:
        self.align(_ALIGN[code.lstrip("0123456789")[0]])
        self._put(struct.pack("<" + code, *values))

    def string(self, s: str) -> None:
        raw = s.encode()
        self.pack("I", len(raw) + 1)
        self._put(raw + b"\0")

    def octets(self, data: bytes) -> None:
        self.pack("I", len(data))
        self._put(data)

    def header(self, stamp_s: float, frame_id: str) -> None:
        self.pack("iI", *split_stamp(stamp_s))
        self.string(frame_id)

    def pose(self, pos, quat_xyzw) -> None:
        self.pack("7d", *[float(v) for v in pos], *[float(v) for v in quat_xyzw])

    def payload(self) -> bytes:
        return ENCAPSULATION_CDR_LE + b"".join(self._parts)


def image(stamp_s: float, frame_id: str, height: int, width: int, encoding: str, step: int, data: bytes) -> bytes:
    w = Writer()
    w.header(stamp_s, frame_id)
    w.pack("II", height, width)
    w.string(encoding)
    w.pack("B", 0)  # is_bigendian: little-endian host data
    w.pack("I", step)
    w.octets(data)
    return w.payload()


def pose_stamped(stamp_s: float, frame_id: str, pos, quat_xyzw) -> bytes:
    w = Writer()
    w.header(stamp_s, frame_id)
    w.pose(pos, quat_xyzw)
    return w.payload()


def tf_message(stamp_s: float, parent: str, frames: list[tuple[str, object, object]]) -> bytes:
    """tf2_msgs/TFMessage: one TransformStamped per (child_frame_id, translation, rotation xyzw)."""
    stamp = struct.pack("<iI", *split_stamp(stamp_s))
    parent_raw = parent.encode() + b"\0"
    parts = [struct.pack("<I", len(frames))]
    size = 4
    for child, pos, quat in frames:
        pad = (-size) % 4
        child_raw = child.encode() + b"\0"
        head = b"\0" * pad + stamp + struct.pack("<I", len(parent_raw)) + parent_raw
        head += b"\0" * ((-(size + len(head))) % 4) + struct.pack("<I", len(child_raw)) + child_raw
        head += b"\0" * ((-(size + len(head))) % 8)
        parts.append(head)
        parts.append(struct.pack("<7d", *pos, *quat))
        size += len(head) + 56
    return ENCAPSULATION_CDR_LE + b"".join(parts)


def split_stamp(stamp_s: float) -> tuple[int, int]:
    """builtin_interfaces/Time (sec, nanosec) of ``stamp_s``, rounded to the nearest nanosecond (2.9999999996 s is
    3 s 0 ns, never 2 s 999999999 ns: a node waiting for 3 s must see it)."""
    total_ns = int(round(stamp_s * 1e9))
    return total_ns // 1_000_000_000, total_ns % 1_000_000_000


def stamp_seconds(stamp) -> float:
    """A builtin_interfaces/Time (anything with sec and nanosec) in seconds; the inverse of :func:`split_stamp`."""
    return stamp.sec + stamp.nanosec * 1e-9


def clock(stamp_s: float) -> bytes:
    w = Writer()
    w.pack("iI", *split_stamp(stamp_s))
    return w.payload()
