"""Cyclone DDS Python classes for every ROS 2 type of the project, generated at import time.

The classes are built from the project's own interface files (``msgs/interfaces``, ``msgs/head_msgs``,
``msgs/unitree_hg``) by :mod:`harness.interfaces`, with the same rules as the Rust ``msgs`` crate, so
nothing is typed twice. Each class is a ``cyclonedds.idl.IdlStruct`` whose DDS type name is the one
the ROS 2 middlewares use (``geometry_msgs::msg::dds_::Pose_``) and whose members have the exact
wire types (``uint8`` → ``types.uint8``, ``float32``, fixed arrays ``types.array[T, N]``, sequences
``types.sequence[T]``, strings).

    >>> from harness.msgs import types, from_dict, to_dict
    >>> Pose = types["geometry_msgs/msg/Pose"]
    >>> p = from_dict("geometry_msgs/msg/Pose", {"position": {"x": 1.0}})
    >>> to_dict(p)["position"]["x"]
    1.0

Dicts use the same form as the Rust crate's JSON/YAML (and ``ros2 topic echo``): field names as in
the ``.msg`` file, nested messages as dicts, arrays and sequences (``uint8[]`` too) as lists.
Constants are class attributes (``types["head_msgs/msg/DeliveryStatus"].PHASE_IDLE``).
"""

from __future__ import annotations

import dataclasses
import keyword
import math
from typing import Any, Dict, Mapping

from cyclonedds.idl import IdlMeta, IdlStruct
from cyclonedds.idl import types as idl_types

from . import interfaces
from .interfaces import Field, Struct

_PRIMITIVE_IDL = {
    "bool": bool,
    # rosidl maps `byte` to IDL octet, `char` and `uint8` to uint8.
    "byte": idl_types.byte,
    "char": idl_types.uint8,
    "uint8": idl_types.uint8,
    "int8": idl_types.int8,
    "uint16": idl_types.uint16,
    "int16": idl_types.int16,
    "uint32": idl_types.uint32,
    "int32": idl_types.int32,
    "uint64": idl_types.uint64,
    "int64": idl_types.int64,
    "float32": idl_types.float32,
    "float64": idl_types.float64,
    "string": str,
}

#: Every interface structure by ``pkg/kind/Name`` (the parsed definitions).
definitions: Dict[str, Struct] = interfaces.load()
_by_key: Dict[str, Struct] = {s.key: s for s in definitions.values()}

#: Every generated class by ``pkg/kind/Name``.
types: Dict[str, type] = {}
_class_by_key: Dict[str, type] = {}


def _primitive_default(base: str) -> Any:
    if base == "bool":
        return False
    if base in ("float32", "float64"):
        return 0.0
    if base == "string" or base.startswith("string<="):
        return ""
    return 0


def _element_type(base: str):
    if base.startswith("string<="):
        return idl_types.bounded_str[int(base[len("string<="):])]
    if base in _PRIMITIVE_IDL:
        return _PRIMITIVE_IDL[base]
    return _build(_by_key[base])


def _field_type(f: Field):
    t = _element_type(f.base)
    if f.container == "array":
        return idl_types.array[t, f.size]
    if f.container == "sequence":
        return idl_types.sequence[t, f.size] if f.size else idl_types.sequence[t]
    return t


def _default_factory(f: Field):
    """A factory for the field's default, as rosidl initialises it (defaults from the .msg file)."""
    if f.container == "scalar":
        if interfaces.is_primitive(f.base):
            value = f.default if f.default is not None else _primitive_default(f.base)
            return lambda: value
        return lambda: _class_by_key[f.base]()
    if f.container == "array":
        if f.base in ("uint8", "byte"):
            # cyclonedds (de)serializes fixed byte arrays as bytes.
            init = bytes(f.default) if f.default is not None else bytes(f.size)
            return lambda: init
        if interfaces.is_primitive(f.base):
            init = list(f.default) if f.default is not None else [_primitive_default(f.base)] * f.size
            return lambda: list(init)
        return lambda: [_class_by_key[f.base]() for _ in range(f.size)]
    init = list(f.default) if f.default is not None else []
    return lambda: list(init)


def _build(s: Struct) -> type:
    if s.key in _class_by_key:
        return _class_by_key[s.key]
    bases = (IdlStruct,)
    ns = IdlMeta.__prepare__(s.name, bases, typename=s.dds_type_name)
    for f in s.fields:
        if keyword.iskeyword(f.name):
            raise interfaces.InterfaceError(f"{s.type_name}: field name {f.name!r} is a Python keyword")
        ns["__annotations__"][f.name] = _field_type(f)
        ns[f.name] = dataclasses.field(default_factory=_default_factory(f))
    ns["__module__"] = __name__
    ns["__qualname__"] = s.name
    cls = IdlMeta(s.name, bases, ns)
    cls = dataclasses.dataclass(cls)
    for c in s.constants:
        setattr(cls, c.name, c.value)
    cls.__ros_type_name__ = s.type_name
    _class_by_key[s.key] = cls
    return cls


for _s in definitions.values():
    types[_s.type_name] = _build(_s)


def canonical_type_name(name: str) -> str:
    """``pkg/kind/Name`` for ``pkg/kind/Name``, ``pkg/Name`` or ``pkg::kind::dds_::Name_``.

    Raises KeyError naming the type when the project does not define it.
    """
    n = name.strip()
    if "::" in n:
        parts = [p for p in n.split("::") if p != "dds_"]
        if len(parts) == 3:
            n = f"{parts[0]}/{parts[1]}/{parts[2].removesuffix('_')}"
    parts = n.split("/")
    if len(parts) == 3 and n in types:
        return n
    if len(parts) == 2 and f"{parts[0]}/{parts[1]}" in _by_key:
        return _by_key[f"{parts[0]}/{parts[1]}"].type_name
    raise KeyError(f"unknown message type {name!r} (not in the project's interface files)")


def get(type_name: str) -> type:
    """The class of ``type_name`` (any form :func:`canonical_type_name` accepts)."""
    return types[canonical_type_name(type_name)]


def definition(type_name: str) -> Struct:
    return definitions[canonical_type_name(type_name)]


def _value_from(f: Field, value: Any, path: str) -> Any:
    if f.container == "scalar":
        return _scalar_from(f.base, value, path)
    if not isinstance(value, (list, tuple, bytes, bytearray)) and not hasattr(value, "tolist"):
        raise TypeError(f"{path}: expected a list, got {type(value).__name__}")
    if hasattr(value, "tolist"):
        value = value.tolist()
    if f.base in ("uint8", "byte", "char") and isinstance(value, (bytes, bytearray)):
        # Images: no per-element checks for what is already bytes.
        items = list(value)
    else:
        items = [_scalar_from(f.base, v, f"{path}[{i}]") for i, v in enumerate(value)]
    if f.container == "array":
        if len(items) != f.size:
            raise ValueError(f"{path}: expected {f.size} elements, got {len(items)}")
        if f.base in ("uint8", "byte"):
            return bytes(items)
    elif f.size is not None and len(items) > f.size:
        raise ValueError(f"{path}: at most {f.size} elements, got {len(items)}")
    return items


def _scalar_from(base: str, value: Any, path: str) -> Any:
    if not interfaces.is_primitive(base):
        if isinstance(value, IdlStruct):
            return value
        if not isinstance(value, Mapping):
            raise TypeError(f"{path}: expected a mapping for {base}, got {type(value).__name__}")
        return _struct_from(_by_key[base], value, path)
    if base == "bool":
        if not isinstance(value, bool):
            raise TypeError(f"{path}: expected a bool, got {value!r}")
        return value
    if base in ("float32", "float64"):
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise TypeError(f"{path}: expected a number, got {value!r}")
        return float(value)
    if base == "string" or base.startswith("string<="):
        if not isinstance(value, str):
            raise TypeError(f"{path}: expected a string, got {value!r}")
        return value
    if isinstance(value, bool) or not isinstance(value, int):
        raise TypeError(f"{path}: expected an integer ({base}), got {value!r}")
    lo, hi = interfaces.INT_RANGES[base]
    if not lo <= value <= hi:
        raise ValueError(f"{path}: {value} is out of range for {base} [{lo}, {hi}]")
    return value


def _struct_from(s: Struct, data: Mapping[str, Any], path: str) -> IdlStruct:
    known = {f.name: f for f in s.fields}
    unknown = set(data) - set(known)
    if unknown:
        raise KeyError(f"{path or s.type_name}: unknown field(s) {sorted(unknown)} of {s.type_name}")
    cls = _class_by_key[s.key]
    kwargs = {}
    for name, value in data.items():
        kwargs[name] = _value_from(known[name], value, f"{path}.{name}" if path else name)
    return cls(**kwargs)


def from_dict(type_name: str, data: Mapping[str, Any] | None = None) -> IdlStruct:
    """A message of ``type_name`` from a (possibly partial) dict; missing fields keep their defaults.

    Raises TypeError/ValueError/KeyError naming the offending field.
    """
    return _struct_from(definition(type_name), data or {}, "")


def to_dict(msg: IdlStruct) -> Dict[str, Any]:
    """The dict form of a message (fixed byte arrays and ``uint8[]`` become lists of ints)."""
    s = definitions[msg.__ros_type_name__]
    out: Dict[str, Any] = {}
    for f in s.fields:
        v = getattr(msg, f.name)
        if f.container == "scalar":
            out[f.name] = to_dict(v) if isinstance(v, IdlStruct) else v
        else:
            out[f.name] = [to_dict(x) if isinstance(x, IdlStruct) else x for x in v]
    return out


def type_name_of(msg_or_cls: Any) -> str:
    """``pkg/kind/Name`` of a generated message or class."""
    return msg_or_cls.__ros_type_name__


def to_cdr(msg: IdlStruct) -> bytes:
    """XCDR1 little-endian bytes with the 4-byte encapsulation header, as ROS 2 puts them on the wire."""
    from cyclonedds.idl._support import Endianness

    return msg.serialize(endianness=Endianness.Little, use_version_2=False)


def from_cdr(type_name: str, data: bytes) -> IdlStruct:
    return get(type_name).deserialize(data)


def float32_round(x: float) -> float:
    """``x`` as a float32 holds it (what a float32 field gives back after a round trip)."""
    import struct

    if math.isnan(x) or math.isinf(x):
        return x
    return struct.unpack("<f", struct.pack("<f", x))[0]
