"""An independent serializer for comparison: the ``rosbags`` typestore of ROS 2 Jazzy.

Standard types come from rosbags' own Jazzy store (not from this project's files, so a wrong
interface file shows up as a difference). The project's own types (``head_msgs``, ``unitree_hg``),
service and action parts, which rosbags' store does not have, are registered from the project's
interface files with ``get_types_from_msg``.
"""

from __future__ import annotations

from typing import Any, Dict, List

import numpy as np
from rosbags.typesys import Stores, get_types_from_msg, get_typestore
from rosbags.typesys.store import Typestore

from . import interfaces
from .interfaces import Struct

_NUMPY = {
    "bool": np.bool_, "byte": np.uint8, "char": np.uint8, "uint8": np.uint8, "int8": np.int8,
    "uint16": np.uint16, "int16": np.int16, "uint32": np.uint32, "int32": np.int32,
    "uint64": np.uint64, "int64": np.int64, "float32": np.float32, "float64": np.float64,
}


def _ref(base: str, defs_by_key: Dict[str, Struct]) -> str:
    if interfaces.is_primitive(base):
        return base
    return defs_by_key[base].type_name


def _msg_text(s: Struct, defs_by_key: Dict[str, Struct]) -> str:
    """The structure as ``.msg`` text with fully qualified (pkg/kind/Name) references."""
    lines = []
    for c in s.constants:
        v = c.value
        if isinstance(v, bool):
            v = "true" if v else "false"
        lines.append(f"{c.base} {c.name}={v}")
    for f in s.fields:
        t = _ref(f.base, defs_by_key)
        if f.container == "array":
            t += f"[{f.size}]"
        elif f.container == "sequence":
            t += f"[<={f.size}]" if f.size else "[]"
        lines.append(f"{t} {f.name}")
    return "\n".join(lines) + "\n"


class RosbagsSerializer:
    """rosbags' Jazzy store plus the project types it lacks; dict values in and out."""

    def __init__(self, definitions: Dict[str, Struct]):
        self.definitions = definitions
        self.store: Typestore = get_typestore(Stores.ROS2_JAZZY)
        by_key = {s.key: s for s in definitions.values()}
        self.registered_from_project: List[str] = []
        #: Project type name → rosbags' name for it (rosbags spells `pkg/srv/X` as `pkg/srv/msg/X`).
        self.names: Dict[str, str] = {}
        extra = {}
        for name, s in definitions.items():
            if name in self.store.fielddefs:
                self.names[name] = name
                continue
            found = get_types_from_msg(_msg_text(s, by_key), name)
            (self.names[name],) = found.keys()
            extra.update(found)
            self.registered_from_project.append(name)
        self.store.register(extra)

    # -- dict <-> rosbags objects ------------------------------------------------------------------
    def _field_def(self, type_name: str):
        return self.store.fielddefs[type_name][1]

    def build(self, type_name: str, value: Dict[str, Any]) -> Any:
        cls = self.store.types[type_name]
        kwargs = {}
        for fname, (node, desc) in self._field_def(type_name):
            kwargs[fname] = self._build_field(node, desc, value[fname])
        return cls(**kwargs)

    def _build_field(self, node, desc, v):
        kind = node.name
        if kind == "BASE":
            # rosbags holds a scalar `byte` as a signed int8; the project (and rosidl) as 0..255.
            return v - 256 if desc[0] == "byte" and v > 127 else v
        if kind == "NAME":
            return self.build(desc, v)
        (inner_node, inner_desc), _size = desc
        if inner_node.name == "BASE" and inner_desc[0] in _NUMPY:
            return np.array(v, dtype=_NUMPY[inner_desc[0]])
        return [self._build_field(inner_node, inner_desc, x) for x in v]

    def to_dict(self, type_name: str, obj: Any) -> Dict[str, Any]:
        out = {}
        for fname, (node, desc) in self._field_def(type_name):
            out[fname] = self._field_to_py(node, desc, getattr(obj, fname))
        return out

    def _field_to_py(self, node, desc, v):
        kind = node.name
        if kind == "BASE":
            v = v.item() if isinstance(v, np.generic) else v
            return v & 0xFF if desc[0] == "byte" else v
        if kind == "NAME":
            return self.to_dict(desc, v)
        (inner_node, inner_desc), _size = desc
        if isinstance(v, np.ndarray):
            return v.tolist()
        return [self._field_to_py(inner_node, inner_desc, x) for x in v]

    # -- bytes ---------------------------------------------------------------------------------------
    def serialize(self, type_name: str, value: Dict[str, Any]) -> bytes:
        """CDR bytes (with the encapsulation header) of ``value``, a dict of the project type ``type_name``."""
        name = self.names[type_name]
        return bytes(self.store.serialize_cdr(self.build(name, value), name))

    def deserialize(self, type_name: str, data: bytes) -> Dict[str, Any]:
        name = self.names[type_name]
        return self.to_dict(name, self.store.deserialize_cdr(data, name))

    def field_names(self, type_name: str) -> List[str]:
        return [n for n, _ in self._field_def(self.names[type_name])]
