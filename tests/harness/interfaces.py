"""Parser for the project's ROS 2 interface files (``.msg``, ``.srv``, ``.action``).

It reads the same files, with the same rules, as ``msgs/build.rs`` (the Rust side), so a field is
defined in one place only: primitive types, (bounded) strings, nested types, fixed arrays ``T[N]``,
unbounded and bounded sequences ``T[]`` / ``T[<=N]``, constants (``TYPE NAME=VALUE``) and scalar
defaults (``TYPE name VALUE``). ``Header`` means ``std_msgs/Header``; a bare type name refers to the
same package. An empty structure gets ``uint8 structure_needs_at_least_one_member`` as rosidl does.

Services give ``Name_Request`` / ``Name_Response``; actions give ``Name_Goal``, ``Name_Result``,
``Name_Feedback`` and the wire types rosidl derives for an action: ``Name_SendGoal_Request/Response``,
``Name_GetResult_Request/Response`` and ``Name_FeedbackMessage`` (these need
``unique_identifier_msgs/UUID`` and ``builtin_interfaces/Time``).
"""

from __future__ import annotations

import ast
from dataclasses import dataclass, field
from pathlib import Path
from typing import Dict, List, Optional, Tuple

#: Repository root (tests/harness/interfaces.py → ../..).
REPO_ROOT = Path(__file__).resolve().parents[2]

PRIMITIVES = (
    "bool", "byte", "char", "uint8", "int8", "uint16", "int16", "uint32", "int32",
    "uint64", "int64", "float32", "float64", "string",
)

#: (min, max) of every integer primitive.
INT_RANGES = {
    "byte": (0, 2**8 - 1), "char": (0, 2**8 - 1), "uint8": (0, 2**8 - 1), "int8": (-(2**7), 2**7 - 1),
    "uint16": (0, 2**16 - 1), "int16": (-(2**15), 2**15 - 1),
    "uint32": (0, 2**32 - 1), "int32": (-(2**31), 2**31 - 1),
    "uint64": (0, 2**64 - 1), "int64": (-(2**63), 2**63 - 1),
}


def is_primitive(base: str) -> bool:
    return base in PRIMITIVES or base.startswith("string<=")


@dataclass(frozen=True)
class Field:
    name: str
    #: Resolved base type: a primitive (``float64``, ``string``, ``string<=N``) or ``pkg/Name``.
    base: str
    #: ``scalar``, ``array`` (fixed size) or ``sequence``.
    container: str = "scalar"
    #: Array size, or the bound of a bounded sequence.
    size: Optional[int] = None
    #: Default value (already a Python value), or None.
    default: object = None

    @property
    def string_bound(self) -> Optional[int]:
        return int(self.base[len("string<="):]) if self.base.startswith("string<=") else None


@dataclass(frozen=True)
class Constant:
    name: str
    base: str
    value: object


@dataclass
class Struct:
    package: str
    #: ``msg``, ``srv`` or ``action``.
    kind: str
    #: e.g. ``Pose``, ``Trigger_Request``, ``Deliver_SendGoal_Request``.
    name: str
    fields: List[Field] = field(default_factory=list)
    constants: List[Constant] = field(default_factory=list)

    @property
    def type_name(self) -> str:
        """``pkg/kind/Name`` as ``ros2 topic`` writes it."""
        return f"{self.package}/{self.kind}/{self.name}"

    @property
    def key(self) -> str:
        """``pkg/Name``, how fields refer to the type."""
        return f"{self.package}/{self.name}"

    @property
    def dds_type_name(self) -> str:
        """The DDS type name ROS 2 middlewares use, e.g. ``geometry_msgs::msg::dds_::Pose_``."""
        return f"{self.package}::{self.kind}::dds_::{self.name}_"


class InterfaceError(ValueError):
    pass


def resolve_base(package: str, base: str) -> str:
    if is_primitive(base):
        return base
    if base == "Header":
        return "std_msgs/Header"
    if "/" in base:
        parts = base.split("/")
        return f"{parts[0]}/{parts[-1]}"
    return f"{package}/{base}"


def _literal(base: str, text: str, where: str) -> object:
    text = text.strip()
    if base == "string" or base.startswith("string<="):
        if len(text) >= 2 and text[0] == text[-1] and text[0] in "\"'":
            return ast.literal_eval(text)
        return text
    if base == "bool":
        if text in ("true", "True", "1"):
            return True
        if text in ("false", "False", "0"):
            return False
        raise InterfaceError(f"{where}: bad bool literal {text!r}")
    if base in ("float32", "float64"):
        return float(text)
    if base in INT_RANGES:
        return int(text, 0)
    raise InterfaceError(f"{where}: constants and defaults must be primitives, not {base}")


def parse_part(package: str, kind: str, name: str, text: str) -> Struct:
    s = Struct(package, kind, name)
    where = f"{package}/{kind}/{name}"
    for raw in text.splitlines():
        code = raw.split("#", 1)[0].strip()
        if not code:
            continue
        parts = code.split(None, 1)
        if len(parts) != 2:
            raise InterfaceError(f"{where}: cannot parse line {raw!r}")
        type_token, rest = parts[0], parts[1].strip()
        container, size = "scalar", None
        if "[" in type_token:
            i = type_token.index("[")
            inner = type_token[i + 1:-1]
            if inner == "":
                container = "sequence"
            elif inner.startswith("<="):
                container, size = "sequence", int(inner[2:])
            else:
                container, size = "array", int(inner)
            type_token = type_token[:i]
        base = resolve_base(package, type_token)
        # A constant is `TYPE NAME=VALUE`; a field with a default is `TYPE name VALUE` (as build.rs).
        if "=" in rest:
            cname, value = rest.split("=", 1)
            s.constants.append(Constant(cname.strip(), base, _literal(base, value, where)))
            continue
        fparts = rest.split(None, 1)
        fname = fparts[0]
        default = None
        if len(fparts) == 2:
            if container == "scalar":
                default = _literal(base, fparts[1], where)
            else:
                default = list(ast.literal_eval(fparts[1].strip()))
        s.fields.append(Field(fname, base, container, size, default))
    if not s.fields:
        # rosidl gives every empty structure one byte, so the wire form is never empty.
        s.fields.append(Field("structure_needs_at_least_one_member", "uint8"))
    return s


def split_parts(text: str) -> List[str]:
    parts = [""]
    for line in text.splitlines():
        if line.strip() == "---":
            parts.append("")
        else:
            parts[-1] += line + "\n"
    return parts


def interface_roots(repo_root: Path = REPO_ROOT) -> List[Path]:
    """Package folders, in the order build.rs reads them (sorted by path)."""
    msgs = repo_root / "msgs"
    dirs = [p for p in (msgs / "interfaces").iterdir() if p.is_dir()]
    dirs += [msgs / name for name in ("head_msgs", "unitree_hg") if (msgs / name).is_dir()]
    return sorted(dirs)


def action_wire_types(package: str, name: str) -> List[Struct]:
    """The structures rosidl derives from an action ``name`` (see ``action_msgs`` and REP-2011)."""
    p = f"{package}/{name}"
    return [
        Struct(package, "action", f"{name}_SendGoal_Request",
               [Field("goal_id", "unique_identifier_msgs/UUID"), Field("goal", f"{p}_Goal")]),
        Struct(package, "action", f"{name}_SendGoal_Response",
               [Field("accepted", "bool"), Field("stamp", "builtin_interfaces/Time")]),
        Struct(package, "action", f"{name}_GetResult_Request",
               [Field("goal_id", "unique_identifier_msgs/UUID")]),
        Struct(package, "action", f"{name}_GetResult_Response",
               [Field("status", "int8"), Field("result", f"{p}_Result")]),
        Struct(package, "action", f"{name}_FeedbackMessage",
               [Field("goal_id", "unique_identifier_msgs/UUID"), Field("feedback", f"{p}_Feedback")]),
    ]


def load(repo_root: Path = REPO_ROOT, with_action_wire_types: bool = True) -> Dict[str, Struct]:
    """Every structure of the interface files, by ``pkg/kind/Name``, in build.rs order."""
    out: Dict[str, Struct] = {}
    for pkg_dir in interface_roots(repo_root):
        package = pkg_dir.name
        for kind in ("msg", "srv", "action"):
            d = pkg_dir / kind
            if not d.is_dir():
                continue
            for f in sorted(d.glob(f"*.{kind}")):
                text = f.read_text()
                stem = f.stem
                if kind == "msg":
                    structs = [parse_part(package, kind, stem, text)]
                else:
                    parts = split_parts(text)
                    suffixes = ("Request", "Response") if kind == "srv" else ("Goal", "Result", "Feedback")
                    if len(parts) != len(suffixes):
                        raise InterfaceError(f"{f}: expected {len(suffixes)} parts separated by ---")
                    structs = [parse_part(package, kind, f"{stem}_{sfx}", part)
                               for part, sfx in zip(parts, suffixes)]
                    if kind == "action" and with_action_wire_types:
                        structs += action_wire_types(package, stem)
                for s in structs:
                    out[s.type_name] = s
    by_key = {s.key: s for s in out.values()}
    for s in out.values():
        for f in s.fields:
            if not is_primitive(f.base) and f.base not in by_key:
                raise InterfaceError(f"{s.type_name}.{f.name}: unknown type {f.base}")
    return out


def interface_files(repo_root: Path = REPO_ROOT) -> List[Tuple[str, Path]]:
    """``(pkg/kind/Name, path)`` of every interface file."""
    out = []
    for pkg_dir in interface_roots(repo_root):
        for kind in ("msg", "srv", "action"):
            d = pkg_dir / kind
            if d.is_dir():
                out += [(f"{pkg_dir.name}/{kind}/{f.stem}", f) for f in sorted(d.glob(f"*.{kind}"))]
    return out
