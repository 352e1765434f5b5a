"""Seeded random message values in the dict form (see :mod:`harness.msgs`), for wire-exactness tests.

The values stress what CDR gets wrong most easily: alignment after strings of every length mod 4
(and empty ones, and multi-byte UTF-8), empty and long sequences, integer extremes, float32 values
that need all their bits, doubles of every magnitude. Every float is one that a decimal text
(JSON) carries exactly, so a value survives the trip to another serializer unchanged.
"""

from __future__ import annotations

import random
import struct
from typing import Any, Dict, Optional

from . import interfaces
from .interfaces import Field, Struct

#: Characters strings are drawn from: ASCII (1 byte), Latin and Greek (2 bytes), CJK (3 bytes).
_ALPHABET = "abcdefghijklmnopqrstuvwxyzABCDEFGHIJKLMNOPQRSTUVWXYZ0123456789 _-./:=é߷λ中文"
#: Largest sequence the generator makes ("long" sequences), elements.
LONG_SEQUENCE = 300
#: Largest sequence of nested structures, elements.
LONG_STRUCT_SEQUENCE = 12

_F32_EXTREMES = [0.0, -0.0, 1.0, -1.0, 3.4028234663852886e38, -3.4028234663852886e38,
                 1.1754943508222875e-38, 1.401298464324817e-45]
_F64_EXTREMES = [0.0, -0.0, 1.0, -1.0, 1.7976931348623157e308, -1.7976931348623157e308,
                 2.2250738585072014e-308, 5e-324, 0.1, 1e-9]


class ValueGenerator:
    def __init__(self, definitions: Dict[str, Struct], seed: int = 0):
        self.rng = random.Random(seed)
        self.by_key = {s.key: s for s in definitions.values()}
        self.definitions = definitions
        #: Counts string lengths generated mod 4, so a test can check every residue was covered.
        self.string_len_mod4 = [0, 0, 0, 0]

    def string(self, bound: Optional[int] = None) -> str:
        r = self.rng.random()
        if r < 0.15:
            n = 0
        elif r < 0.9:
            n = self.rng.randint(1, 11)
        else:
            n = self.rng.randint(12, 90)
        if bound is not None:
            n = min(n, bound)
        s = "".join(self.rng.choice(_ALPHABET) for _ in range(n))
        # Bounds count characters in rosidl; keep multi-byte strings within them too.
        if bound is not None:
            while len(s.encode()) > bound:
                s = s[:-1]
        self.string_len_mod4[len(s.encode()) % 4] += 1
        return s

    def float32(self) -> float:
        if self.rng.random() < 0.2:
            return self.rng.choice(_F32_EXTREMES)
        while True:
            v = struct.unpack("<f", self.rng.getrandbits(32).to_bytes(4, "little"))[0]
            if v == v and abs(v) != float("inf"):
                return v

    def float64(self) -> float:
        r = self.rng.random()
        if r < 0.2:
            return self.rng.choice(_F64_EXTREMES)
        if r < 0.6:
            # A decimal with up to 15 significant digits (what sensors and poses look like).
            m = self.rng.randint(-(10**15), 10**15)
            return float(f"{m}e{self.rng.randint(-20, 5)}")
        while True:
            v = struct.unpack("<d", self.rng.getrandbits(64).to_bytes(8, "little"))[0]
            if v == v and abs(v) != float("inf"):
                return v

    def integer(self, base: str) -> int:
        lo, hi = interfaces.INT_RANGES[base]
        r = self.rng.random()
        if r < 0.3:
            return self.rng.choice([lo, hi, 0, 1, hi - 1] + ([-1] if lo < 0 else []))
        return self.rng.randint(lo, hi)

    def scalar(self, base: str) -> Any:
        if base == "bool":
            return self.rng.random() < 0.5
        if base == "float32":
            return self.float32()
        if base == "float64":
            return self.float64()
        if base == "string":
            return self.string()
        if base.startswith("string<="):
            return self.string(int(base[len("string<="):]))
        if base in interfaces.INT_RANGES:
            return self.integer(base)
        return self.message(self.by_key[base], depth=1)

    def _sequence_length(self, f: Field, depth: int) -> int:
        nested = not interfaces.is_primitive(f.base)
        r = self.rng.random()
        if r < 0.2 or depth > 3:
            n = 0
        elif r < 0.8:
            n = self.rng.randint(1, 5)
        else:
            n = self.rng.randint(6, LONG_STRUCT_SEQUENCE if nested else LONG_SEQUENCE)
        if f.size is not None:
            n = min(n, f.size)
        return n

    def field(self, f: Field, depth: int) -> Any:
        if f.container == "scalar":
            if interfaces.is_primitive(f.base):
                return self.scalar(f.base)
            return self.message(self.by_key[f.base], depth + 1)
        n = f.size if f.container == "array" else self._sequence_length(f, depth)
        if interfaces.is_primitive(f.base):
            return [self.scalar(f.base) for _ in range(n)]
        return [self.message(self.by_key[f.base], depth + 1) for _ in range(n)]

    def message(self, s: Struct, depth: int = 0) -> Dict[str, Any]:
        return {f.name: self.field(f, depth) for f in s.fields}

    def value(self, type_name: str) -> Dict[str, Any]:
        return self.message(self.definitions[type_name])


def _f32(x: float) -> float:
    return struct.unpack("<f", struct.pack("<f", x))[0]


def round_float32(definitions: Dict[str, Struct], type_name: str, value: Dict[str, Any]) -> Dict[str, Any]:
    """``value`` with every float32 field rounded to float32 (a text form may print them shorter)."""
    by_key = {s.key: s for s in definitions.values()}

    def walk(s: Struct, v: Dict[str, Any]) -> Dict[str, Any]:
        out = {}
        for f in s.fields:
            x = v[f.name]
            if f.base == "float32":
                out[f.name] = [_f32(e) for e in x] if f.container != "scalar" else _f32(x)
            elif interfaces.is_primitive(f.base):
                out[f.name] = x
            elif f.container == "scalar":
                out[f.name] = walk(by_key[f.base], x)
            else:
                out[f.name] = [walk(by_key[f.base], e) for e in x]
        return out

    return walk(definitions[type_name], value)
