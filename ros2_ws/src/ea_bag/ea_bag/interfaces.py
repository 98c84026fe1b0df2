"""ROS interfaces without a ROS runtime: message definitions and type hashes (rosbags), CDR layouts (.msg files).

* :func:`message_definition` — the concatenated ``ros2msg`` text a rosbag2 MCAP schema holds, and
  :func:`type_description_hash` — ``RIHS01_<sha256>`` (REP-2011), what rosbag2 records per topic: both from
  rosbags' Jazzy type store (``rosbags.typesys``, Stores.ROS2_JAZZY; rosbags is pinned), loaded on the first call
  (~0.3 s: only a writer of bags needs it; readers and the nodes never load it).
* :func:`message_fields` — the fields of a message type with their CDR kind, for the layout walkers
  (:mod:`ea_bag.codec`, :mod:`ea_bag.canonical`), parsed from the installed ``.msg`` files (``<prefix>/share/
  <pkg>/msg`` for each prefix of ``AMENT_PREFIX_PATH``, then ``sys.prefix``, as ament_index does): every node and
  the scoring path build their layouts at start, where rosbags' store would cost them its 0.3 s; tested field for
  field against rosbags' definitions. ``_cdr_plan`` is the compact form the canonical-CDR walk uses.
"""

from __future__ import annotations

import functools
import os
import re
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, NamedTuple

from ea_bag.errors import BagError, UnsupportedLayoutError

if TYPE_CHECKING:
    from rosbags.typesys.store import Typestore

__all__ = [
    "FieldLayout",
    "message_definition",
    "message_fields",
    "type_description_hash",
]

_TYPE_RE = re.compile(r"^([A-Za-z][A-Za-z0-9_]*)/(?:([A-Za-z][A-Za-z0-9_]*)/)?([A-Za-z][A-Za-z0-9_]*)$")


def _split_type(type_name: str) -> tuple[str, str, str]:
    """``pkg/msg/Type`` or ``pkg/Type`` -> (pkg, interface namespace, Type)."""
    match = _TYPE_RE.match(type_name)
    if match is None:
        raise BagError(f"invalid ROS interface type name {type_name!r} (expected 'pkg/msg/Type')")
    pkg, ns, name = match.groups()
    return pkg, ns or "msg", name


def _ament_prefixes() -> list[Path]:
    """Install prefixes searched for interface files: AMENT_PREFIX_PATH, then sys.prefix."""
    prefixes = [Path(p) for p in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep) if p]
    prefixes.append(Path(sys.prefix))
    return prefixes


def _interface_file(pkg: str, ns: str, name: str, ext: str) -> Path:
    """The first ``share/<pkg>/<ns>/<name><ext>`` found under the prefixes; BagError naming them otherwise."""
    searched = []
    for prefix in _ament_prefixes():
        candidate = prefix / "share" / pkg / ns / f"{name}{ext}"
        if candidate.is_file():
            return candidate
        searched.append(str(candidate.parent))
    raise BagError(
        f"no {ext} file for {pkg}/{ns}/{name}; searched {', '.join(searched)} "
        "(set AMENT_PREFIX_PATH to the install prefix holding the interface package)"
    )


# --------------------------------------------------------------------------------------------------
# Message definitions and type hashes: rosbags' Jazzy type store
# --------------------------------------------------------------------------------------------------


@functools.cache
def _jazzy_store() -> Typestore:
    """rosbags' type store of ROS 2 Jazzy (imported and built on first use: ~0.3 s)."""
    from rosbags.typesys import Stores, get_typestore  # lazily: ~0.12-0.3 s, only when a bag is written

    return get_typestore(Stores.ROS2_JAZZY)


def _full_name(type_name: str) -> str:
    """``pkg/msg/Type`` of a type known to rosbags' Jazzy store; BagError naming the type otherwise."""
    pkg, ns, name = _split_type(type_name)
    full = f"{pkg}/{ns}/{name}"
    if full not in _jazzy_store().fielddefs:
        raise BagError(f"message type {full} is not in rosbags' ROS 2 Jazzy type store: no definition or type hash "
                       "for its bag schema (only standard Jazzy interfaces can be recorded)")
    return full


@functools.cache
def message_definition(type_name: str) -> str:
    """The concatenated ``ros2msg`` definition a rosbag2 MCAP schema holds (rosbags' ``generate_msgdef``).

    The type's fields, then for each type it uses (depth-first, each once) a line of 80 ``=``, ``MSG: pkg/Type``
    and that type's fields; constants included, comments not. What Foxglove, mcap-ros2-support and rosbags
    parse a bag's messages with.
    """
    return _jazzy_store().generate_msgdef(_full_name(type_name), ros_version=2)[0]


@functools.cache
def type_description_hash(type_name: str) -> str:
    """``RIHS01_<hex>`` type hash of a message type (REP-2011), as rosbag2 records it (``topic_type_hash``):
    rosbags' ``hash_rihs01`` (tested equal to what rosidl generates into ``share/<pkg>/msg/<Type>.json``)."""
    return _jazzy_store().hash_rihs01(_full_name(type_name))


# --------------------------------------------------------------------------------------------------
# CDR layout of a message type, from its .msg file
# --------------------------------------------------------------------------------------------------

PRIMITIVE_SIZES: dict[str, int] = {
    "bool": 1,
    "byte": 1,
    "char": 1,
    "int8": 1,
    "uint8": 1,
    "int16": 2,
    "uint16": 2,
    "int32": 4,
    "uint32": 4,
    "int64": 8,
    "uint64": 8,
    "float32": 4,
    "float64": 8,
}
_FIELD_TYPE_RE = re.compile(r"^([A-Za-z][A-Za-z0-9_/]*)(?:<=\d+)?(?:\[(<=)?(\d*)\])?$")
#: Field arity: one value, a fixed-size array ``T[N]``, a (bounded) sequence ``T[]`` / ``T[<=N]``.
SCALAR, FIXED, SEQUENCE = 0, 1, 2
#: Field kind: primitive (fixed size), string, nested message, wstring (not handled by the walkers).
KIND_PRIMITIVE, KIND_STRING, KIND_MESSAGE, KIND_WSTRING = 0, 1, 2, 3


@dataclass(frozen=True)
class FieldLayout:
    """One field of a message type, as the CDR walkers see it.

    ``base`` is the element type (``float64``, ``string``, ``geometry_msgs/msg/Point``);
    ``element_size`` the primitive's size in bytes (0 otherwise); ``fixed_count`` N of ``T[N]``;
    ``nested`` the fields of a nested message type (empty otherwise).
    """

    name: str
    base: str
    kind: int
    arity: int
    fixed_count: int
    element_size: int
    nested: tuple[FieldLayout, ...]


def _msg_text(pkg: str, ns: str, name: str) -> str:
    """The .msg text of ``pkg/ns/name``: the installed file, or, for a type whose package this environment lacks
    (tf2_msgs: the PyPI wheels ship no tf2_msgs), the top-level block of rosbags' definition of it."""
    try:
        return _interface_file(pkg, ns, name, ".msg").read_bytes().decode("utf-8")
    except BagError:
        type_name = f"{pkg}/{ns}/{name}"
        if type_name not in _jazzy_store().fielddefs:
            raise
        return _jazzy_store().generate_msgdef(type_name, ros_version=2)[0].split("\n" + "=" * 80, 1)[0]


def _msg_fields(pkg: str, ns: str, name: str) -> list[tuple[str, str]]:
    """(type string, field name) of a .msg file, parsed the way rosidl_adapter does."""
    text = _msg_text(pkg, ns, name).replace("\t", " ")
    fields = []
    for raw_line in text.splitlines():
        line = raw_line.split("#", 1)[0].strip()
        if not line:
            continue
        type_string, _, rest = line.partition(" ")
        rest = rest.strip()
        if not rest or "=" in rest:  # constants carry no payload
            continue
        fields.append((type_string, rest.split(" ", 1)[0]))
    return fields


@functools.cache
def _fields(pkg: str, name: str, depth: int = 0) -> tuple[FieldLayout, ...]:
    """Fields of ``pkg/msg/name`` with nested types resolved (cached per type)."""
    if depth > 50:
        raise BagError(f"message {pkg}/{name} nests too deeply")
    out = []
    for type_string, field_name in _msg_fields(pkg, "msg", name):
        match = _FIELD_TYPE_RE.match(type_string)
        if match is None:
            raise BagError(f"cannot parse field type {type_string!r} of {field_name} in {pkg}/msg/{name}")
        base, bounded, count = match.groups()
        is_array = count is not None or "[" in type_string
        arity = (FIXED if count and not bounded else SEQUENCE) if is_array else SCALAR
        fixed = int(count) if arity == FIXED else 0
        if base in PRIMITIVE_SIZES:
            out.append(FieldLayout(field_name, base, KIND_PRIMITIVE, arity, fixed, PRIMITIVE_SIZES[base], ()))
        elif base in ("string", "wstring"):
            kind = KIND_STRING if base == "string" else KIND_WSTRING
            out.append(FieldLayout(field_name, base, kind, arity, fixed, 0, ()))
        else:
            parts = base.split("/")
            dep_pkg = parts[0] if len(parts) > 1 else pkg
            nested = _fields(dep_pkg, parts[-1], depth + 1)
            out.append(
                FieldLayout(field_name, f"{dep_pkg}/msg/{parts[-1]}", KIND_MESSAGE, arity, fixed, 0, nested)
            )
    if not out:  # rosidl gives empty messages one uint8 member
        out.append(FieldLayout("structure_needs_at_least_one_member", "uint8", KIND_PRIMITIVE, SCALAR, 0, 1, ()))
    return tuple(out)


def message_fields(type_name: str) -> tuple[FieldLayout, ...]:
    """The fields of a message type (``pkg/msg/Type``), in CDR order, nested types resolved."""
    pkg, _, name = _split_type(type_name)
    return _fields(pkg, name)


class CdrStep(NamedTuple):
    """One field of a :data:`CdrPlan`: its kind, the primitive's size in bytes (0 otherwise), the nested
    message's plan (empty otherwise), its arity and fixed count (``T[N]``)."""

    kind: int
    size: int
    nested: CdrPlan
    arity: int
    fixed: int


CdrPlan = tuple[CdrStep, ...]
"""The compact layout of a message the canonical-CDR walk follows, one :class:`CdrStep` per field."""


def _plan_of(fields: tuple[FieldLayout, ...]) -> CdrPlan:
    plan = []
    for f in fields:
        if f.kind == KIND_WSTRING:
            raise UnsupportedLayoutError(f"field {f.name} is a wstring")
        nested = _plan_of(f.nested) if f.kind == KIND_MESSAGE else ()
        plan.append(CdrStep(f.kind, f.element_size, nested, f.arity, f.fixed_count))
    return tuple(plan)


@functools.cache
def _cdr_plan(pkg: str, name: str) -> CdrPlan:
    """Layout of a message: (kind, element size, nested plan, arity, fixed count) per field.

    Raises UnsupportedLayoutError for types containing a wstring.
    """
    return _plan_of(_fields(pkg, name))
