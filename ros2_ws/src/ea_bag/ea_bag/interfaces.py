"""ROS interface files without a ROS runtime: message definitions, type hashes and CDR layouts.

Interface files (``.msg``, ``.json``) are looked up in ``<prefix>/share/<pkg>/<ns>`` for each prefix
of ``AMENT_PREFIX_PATH`` (then ``sys.prefix``), as ament_index does.  Nothing here imports rclpy or a
message package at module import; :func:`type_description_hash` tries rclpy's type support lazily
(inside the call, guarded) and falls back to the ``.json`` files.

* :func:`message_definition` — the concatenated ``ros2msg`` text rosbag2 Jazzy stores as MCAP schema.
* :func:`type_description_hash` — ``RIHS01_<sha256>`` (REP-2011), what rosbag2 records per topic.
* :func:`message_fields` — the fields of a message type with their CDR kind, for layout walkers;
  ``_cdr_plan`` is the compact form the canonical-CDR walk uses.
"""

from __future__ import annotations

import ctypes
import functools
import hashlib
import importlib
import json
import os
import re
import sys
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import NamedTuple

from ea_bag.errors import BagError, UnsupportedLayoutError

__all__ = [
    "FieldLayout",
    "message_definition",
    "message_fields",
    "type_description_hash",
]

_DEFINITION_SEPARATOR = "=" * 80
_TYPE_RE = re.compile(r"^([A-Za-z][A-Za-z0-9_]*)/(?:([A-Za-z][A-Za-z0-9_]*)/)?([A-Za-z][A-Za-z0-9_]*)$")
# rosbag2_cpp LocalMessageDefinitionSource: field types in .msg text ("foo_msgs/Bar" in "foo_msgs/Bar[] b")
_MSG_FIELD_TYPE_RE = re.compile(r"(?:^|\n)\s*([a-zA-Z0-9_/]+)(?:\[[^\]]*\])?\s+")
# rosbag2's list, plus wstring (rosbag2 would look for "<pkg>/wstring" and fall back to IDL).
_PRIMITIVE_TYPES = frozenset(
    {
        "bool",
        "byte",
        "char",
        "float32",
        "float64",
        "int8",
        "uint8",
        "int16",
        "uint16",
        "int32",
        "uint32",
        "int64",
        "uint64",
        "string",
        "wstring",
    }
)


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
# Message definitions (MCAP schema data)
# --------------------------------------------------------------------------------------------------


@functools.cache
def message_definition(type_name: str) -> str:
    """The concatenated ``ros2msg`` definition rosbag2 Jazzy stores as the MCAP schema data.

    Root ``.msg`` text, then for each dependency (depth-first; a type's dependencies in sorted order;
    each type once) a newline, a line of 80 ``=``, ``MSG: pkg/Type`` and that type's ``.msg`` text.
    """
    pkg, ns, name = _split_type(type_name)
    seen: set[str] = set()

    def load(pkg_: str, ns_: str, name_: str) -> tuple[str, list[str]]:
        text = _interface_file(pkg_, ns_, name_, ".msg").read_bytes().decode("utf-8")
        deps = set()
        for match in _MSG_FIELD_TYPE_RE.finditer(text):
            dep = match.group(1)
            if dep in _PRIMITIVE_TYPES:
                continue
            deps.add(dep if "/" in dep else f"{pkg_}/{dep}")
        return text, sorted(deps)

    def append(pkg_: str, ns_: str, name_: str, depth: int) -> str:
        if depth <= 0:
            raise BagError(f"message definition of {type_name} nests too deeply")
        text, deps = load(pkg_, ns_, name_)
        parts = [text]
        for dep in deps:
            if dep in seen:
                continue
            seen.add(dep)
            parts.append(f"\n{_DEFINITION_SEPARATOR}\nMSG: {dep}\n")
            parts.append(append(*_split_type(dep), depth - 1))
        return "".join(parts)

    return append(pkg, ns, name, 50)


# --------------------------------------------------------------------------------------------------
# Type hashes (REP-2011)
# --------------------------------------------------------------------------------------------------


def _rihs01(type_description: Mapping[str, object]) -> str:
    """REP-2011 RIHS01 hash of a serialized TypeDescription (the ``type_description_msg`` JSON)."""
    hashable = json.loads(json.dumps(type_description))
    for td in [hashable["type_description"], *hashable["referenced_type_descriptions"]]:
        for fld in td["fields"]:
            fld.pop("default_value", None)
    text = json.dumps(hashable, ensure_ascii=True, allow_nan=False, separators=(", ", ": "))
    return "RIHS01_" + hashlib.sha256(text.encode("utf-8")).hexdigest()


class _RosidlTypeHash(ctypes.Structure):
    _fields_ = [("version", ctypes.c_uint8), ("value", ctypes.c_uint8 * 32)]


_GET_TYPE_HASH_FUNC = ctypes.CFUNCTYPE(ctypes.POINTER(_RosidlTypeHash), ctypes.c_void_p)


class _RosidlMessageTypeSupport(ctypes.Structure):
    # rosidl_runtime_c/message_type_support_struct.h (Iron and later)
    _fields_ = [
        ("typesupport_identifier", ctypes.c_char_p),
        ("data", ctypes.c_void_p),
        ("func", ctypes.c_void_p),
        ("get_type_hash_func", _GET_TYPE_HASH_FUNC),
        ("get_type_description_func", ctypes.c_void_p),
        ("get_type_description_sources_func", ctypes.c_void_p),
    ]


def _hash_from_type_support(type_name: str) -> str | None:
    """The hash compiled into the message's C type support (what rcl advertises on the graph).

    Imports rclpy and the message package here, lazily; None if either is unavailable.
    """
    pkg, ns, name = _split_type(type_name)
    try:
        # rclpy.type_hash exists from Iron on, i.e. where rosidl_message_type_support_t carries
        # get_type_hash_func; on older distros the struct is shorter and must not be read.
        importlib.import_module("rclpy.type_hash")
        cls = getattr(importlib.import_module(f"{pkg}.{ns}"), name)
        if cls._TYPE_SUPPORT is None:
            cls.__class__.__import_type_support__()
        capsule = cls._TYPE_SUPPORT
    except Exception:
        return None
    get_pointer = ctypes.pythonapi.PyCapsule_GetPointer
    get_pointer.restype = ctypes.c_void_p
    get_pointer.argtypes = [ctypes.py_object, ctypes.c_char_p]
    try:
        address = get_pointer(capsule, None)
    except Exception:
        return None
    if not address:
        return None
    support = _RosidlMessageTypeSupport.from_address(address)
    if not support.get_type_hash_func:
        return None
    result = support.get_type_hash_func(address)
    if not result:
        return None
    digest = result.contents
    return f"RIHS{digest.version:02d}_{bytes(digest.value).hex()}"


def _hash_from_json(type_name: str) -> tuple[str | None, str | None]:
    """(hash listed by rosidl_generator_type_description, hash recomputed per REP-2011)."""
    pkg, ns, name = _split_type(type_name)
    try:
        data = json.loads(_interface_file(pkg, ns, name, ".json").read_text(encoding="utf-8"))
    except (BagError, OSError, ValueError):
        return None, None
    full_name = f"{pkg}/{ns}/{name}"
    listed = next((h["hash_string"] for h in data.get("type_hashes", []) if h["type_name"] == full_name), None)
    try:
        computed = _rihs01(data["type_description_msg"])
    except (KeyError, TypeError):
        computed = None
    return listed, computed


@functools.cache
def type_description_hash(type_name: str) -> str:
    """``RIHS01_<hex>`` type hash of a message type, as rosbag2 records it (``topic_type_hash``).

    Source, in order: the hash function of the message's C type support, reached from the rclpy
    message class (``_TYPE_SUPPORT`` capsule -> ``rosidl_message_type_support_t.get_type_hash_func``,
    exactly what rcl advertises and ``ros2 bag record`` stores); else the ``type_hashes`` entry of
    ``share/<pkg>/msg/<Type>.json`` generated by rosidl_generator_type_description; else the REP-2011
    hash recomputed from that JSON's type description.  Empty string if none is available (rosbag2
    also records an empty hash then).
    """
    found = _hash_from_type_support(type_name)
    if found:
        return found
    listed, computed = _hash_from_json(type_name)
    return listed or computed or ""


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


def _msg_fields(pkg: str, ns: str, name: str) -> list[tuple[str, str]]:
    """(type string, field name) of a .msg file, parsed the way rosidl_adapter does."""
    text = _interface_file(pkg, ns, name, ".msg").read_bytes().decode("utf-8").replace("\t", " ")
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
