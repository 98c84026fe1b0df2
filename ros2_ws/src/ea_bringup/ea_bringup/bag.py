"""rosbag2 (Jazzy) MCAP bags written and read without the rosbag2 C++ stack.

A bag is the directory layout that ``ros2 bag record -s mcap`` produces in Jazzy::

    <bag_dir>/metadata.yaml          rosbag2_bagfile_information, version 9
    <bag_dir>/<bag_dir.name>_0.mcap  MCAP, profile "ros2"

meant to be opened by ``ros2 bag info/play``, rosbags, Foxglove/Lichtblick and the ``mcap`` CLI like a
recorded bag (tested here with mcap-python + mcap-ros2-support and with rosbags).  What is written,
and where it comes from:

* MCAP header: profile ``ros2``; library ``LIBRARY`` (this module + mcap-python version).
* One Schema per message type: name ``pkg/msg/Type``, encoding ``ros2msg``, data = the full message
  definition exactly as rosbag2's ``LocalMessageDefinitionSource`` builds it: the root ``.msg`` file
  verbatim, then, for every dependency (depth-first, each package's dependencies in sorted order, each
  type once), ``"\\n" + "=" * 80 + "\\nMSG: pkg/Type\\n"`` followed by that ``.msg`` file verbatim.
  ``.msg`` files are looked up in ``<prefix>/share/<pkg>/msg`` for each prefix of ``AMENT_PREFIX_PATH``
  (then ``sys.prefix``), as ament_index does.
* One Channel per topic: message encoding ``cdr``; metadata ``offered_qos_profiles`` (the YAML text
  rosbag2 Jazzy serializes with yaml-cpp: a block list of profiles with string policy names) and
  ``topic_type_hash`` (``RIHS01_<sha256 hex>``, see :func:`type_description_hash`).
* Messages: CDR payload (``rclpy.serialization.serialize_message`` or caller-supplied bytes), log time
  = receive time and publish time in nanoseconds, sequence 0 (as rosbag2 Jazzy writes it).  Payloads
  are canonicalized (see ``_canonical_cdr``): rmw_fastrtps' serializer leaves stale heap bytes in the
  CDR alignment padding and, for messages with strings/sequences, returns a buffer sized by its
  *estimate*, i.e. with garbage past the end that strict readers (rosbags) reject.  The padding is
  zeroed and the tail cut; field bytes are untouched (``canonicalize_payloads=False`` stores rclpy's
  bytes as they are).
* Metadata records: ``rosbag2`` with key ``serialized_metadata`` (the YAML of the bag metadata, as the
  Jazzy MCAP storage plugin writes right after opening and right before closing), and the run's
  resolved configuration under ``RUN_CONFIG_METADATA_NAME`` (``ea_run_config``), a flat str -> str
  map, plus anything added with :meth:`BagWriter.add_metadata`.
* Chunks: zstd-compressed, ``DEFAULT_CHUNK_SIZE`` (512 KiB uncompressed) each, with chunk CRCs,
  message indexes and a full summary (schemas, channels, statistics, chunk and metadata indexes).
* ``metadata.yaml`` is written when the bag is closed (like rosbag2), in yaml-cpp's block style.
  In version 9 ``offered_qos_profiles`` is a YAML list there (rosbag2 Jazzy stores a list since v9;
  only the MCAP channel metadata carries it as a string).

Crash behaviour: records reach the operating system as soon as a chunk is complete (the file is
unbuffered on the Python side; ``fsync=True`` also syncs at each :meth:`BagWriter.flush`), so a writer
that dies loses at most the chunk being filled (at most ``chunk_size`` bytes of messages; call
:meth:`BagWriter.flush` to close a chunk earlier), plus the schema/channel of any topic that had no
message in a complete chunk yet, and leaves a file without summary/footer and a directory without
``metadata.yaml``.  Metadata records (``ea_run_config``) are written outside chunks, at once.
Such a file is read record by record with mcap's non-seeking reader
(``mcap.reader.NonSeekingReader(f).iter_messages(log_time_order=False)``: it yields everything up to
the last complete chunk, then raises ``mcap.exceptions.EndOfFile`` or ``struct.error`` at the torn
record; ``log_time_order=True`` would sort first and so raise before yielding anything).
:func:`read_bag` does this with ``tolerate_truncation=True``, and :func:`recover_bag` rewrites a
complete MCAP file and ``metadata.yaml`` from it.

Determinism: nothing time- or host-dependent is written (no creation time, no host name), so the
same sequence of calls (same bag directory *name*, metadata, topics, payloads and times) gives
byte-identical ``.mcap`` and ``metadata.yaml`` files for a fixed library string and fixed
mcap/zstandard versions.  Payloads are always identical for identical messages.  What differs
between environments: ``LIBRARY`` (embeds the mcap version), zstd output across zstandard releases,
and the type hashes/definitions if the installed interface packages differ.

Reading needs no ROS runtime: :func:`read_bag` decodes with mcap-ros2-support's dynamic decoder.
"""

from __future__ import annotations

import contextlib
import ctypes
import functools
import hashlib
import importlib
import io
import json
import os
import re
import shutil
import struct
import sys
import threading
from collections.abc import Iterable, Iterator, Mapping, Sequence
from dataclasses import dataclass
from importlib.metadata import PackageNotFoundError
from importlib.metadata import version as _dist_version
from pathlib import Path
from typing import Any

import yaml
from mcap.reader import NonSeekingReader, make_reader
from mcap.records import Channel, Footer, Header, Message, Metadata, Schema
from mcap.stream_reader import StreamReader
from mcap.writer import CompressionType, Writer

__all__ = [
    "DEFAULT_CHUNK_SIZE",
    "DEFAULT_QOS_PROFILE",
    "LIBRARY",
    "ROSBAG2_METADATA_NAME",
    "RUN_CONFIG_METADATA_NAME",
    "BagError",
    "BagExistsError",
    "BagNotWritableError",
    "BagWriter",
    "bag_is_complete",
    "message_definition",
    "read_bag",
    "read_bag_metadata",
    "recover_bag",
    "topic_message_counts",
    "type_description_hash",
]


def _pkg_version(dist: str) -> str:
    try:
        return _dist_version(dist)
    except PackageNotFoundError:  # pragma: no cover - depends on the installation
        return "0"


#: MCAP header ``library`` field.  Fixed per installation (part of the byte-identity guarantee).
LIBRARY = f"ea_bringup.bag/1 (mcap-python/{_pkg_version('mcap')})"
#: Uncompressed chunk size. 512 KiB: a crash loses at most this much of the newest messages, while
#: zstd still gets ~10x on odometry/IMU streams (mcap-cpp, i.e. ros2 bag record, uses 768 KiB).
DEFAULT_CHUNK_SIZE = 512 * 1024
#: MCAP metadata record holding the run's resolved configuration.
RUN_CONFIG_METADATA_NAME = "ea_run_config"
#: MCAP metadata record the rosbag2 MCAP storage plugin writes (key ``serialized_metadata``).
ROSBAG2_METADATA_NAME = "rosbag2"
METADATA_VERSION = 9
ROS_DISTRO = "jazzy"
_SCHEMA_ENCODING = "ros2msg"
_MESSAGE_ENCODING = "cdr"
_DEFINITION_SEPARATOR = "=" * 80
# rosbag2 writes an empty bag's start time as time_point::max().
_EMPTY_BAG_START_NS = 2**63 - 1
_INFINITE_TIME = {"sec": 9223372036, "nsec": 854775807}  # RMW_DURATION_INFINITE as rosbag2 dumps it

#: The offer rosbag2 records for a publisher with rclpy's default QoS (as reported by the graph:
#: history/depth are not part of an offer, hence ``unknown``/0).
DEFAULT_QOS_PROFILE: dict[str, Any] = {
    "history": "unknown",
    "depth": 0,
    "reliability": "reliable",
    "durability": "volatile",
    "deadline": dict(_INFINITE_TIME),
    "lifespan": dict(_INFINITE_TIME),
    "liveliness": "automatic",
    "liveliness_lease_duration": dict(_INFINITE_TIME),
    "avoid_ros_namespace_conventions": False,
}
_QOS_POLICY_VALUES = {
    "history": ("system_default", "keep_last", "keep_all", "unknown"),
    "reliability": ("system_default", "reliable", "best_effort", "unknown", "best_available"),
    "durability": ("system_default", "transient_local", "volatile", "unknown", "best_available"),
    "liveliness": ("system_default", "automatic", "manual_by_topic", "unknown", "best_available"),
}
_QOS_TIME_KEYS = ("deadline", "lifespan", "liveliness_lease_duration")


class BagError(RuntimeError):
    """A bag cannot be written or read as asked."""


class BagExistsError(BagError):
    """The output bag directory already holds files."""


class BagNotWritableError(BagError):
    """The output bag directory or file cannot be created or written."""


# --------------------------------------------------------------------------------------------------
# Interface lookup: message definitions and type hashes
# --------------------------------------------------------------------------------------------------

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
    prefixes = [Path(p) for p in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep) if p]
    prefixes.append(Path(sys.prefix))
    return prefixes


def _interface_file(pkg: str, ns: str, name: str, ext: str) -> Path:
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


def _rihs01(type_description: Mapping[str, Any]) -> str:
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
    """The hash compiled into the message's C type support (what rcl advertises on the graph)."""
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
    listed = next(
        (h["hash_string"] for h in data.get("type_hashes", []) if h["type_name"] == full_name), None
    )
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
# Canonical CDR payloads
# --------------------------------------------------------------------------------------------------
#
# rclpy.serialization.serialize_message (rmw_fastrtps in Jazzy) sizes its output with the type
# support's *estimated* serialized size and never writes alignment padding, so its bytes carry stale
# heap memory in the padding and, for messages with strings/sequences, up to a few dozen garbage bytes
# past the end (rosbags refuses those payloads: "CDR message size mismatch").  The payload is therefore
# walked once along the type's layout (plain CDR / XCDR1, the encoding rmw_fastrtps uses): padding is
# zeroed and the tail cut at the real end.  Field bytes are untouched, so any CDR reader decodes the
# same values, and identical messages give identical payloads.

_PRIMITIVE_SIZES = {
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
_SCALAR, _FIXED, _SEQ = 0, 1, 2
_KIND_PRIM, _KIND_STRING, _KIND_MSG = 0, 1, 2


class _UnsupportedLayoutError(Exception):
    """The layout walker does not handle this type (wstring); payloads are kept as given."""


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
def _cdr_plan(pkg: str, name: str, depth: int = 0) -> tuple[tuple[int, Any, int, int], ...]:
    """Layout of a message: (kind, element size or nested plan, arity, fixed count) per field."""
    if depth > 50:
        raise BagError(f"message {pkg}/{name} nests too deeply")
    plan = []
    for type_string, field_name in _msg_fields(pkg, "msg", name):
        match = _FIELD_TYPE_RE.match(type_string)
        if match is None:
            raise BagError(f"cannot parse field type {type_string!r} of {field_name} in {pkg}/msg/{name}")
        base, bounded, count = match.groups()
        arity = (
            _SCALAR
            if count is None and "[" not in type_string
            else (_FIXED if count and not bounded else _SEQ)
        )
        fixed = int(count) if arity == _FIXED else 0
        if base in _PRIMITIVE_SIZES:
            plan.append((_KIND_PRIM, _PRIMITIVE_SIZES[base], arity, fixed))
        elif base == "string":
            plan.append((_KIND_STRING, 0, arity, fixed))
        elif base == "wstring":
            raise _UnsupportedLayoutError(f"{pkg}/msg/{name}.{field_name} is a wstring")
        else:
            parts = base.split("/")
            dep_pkg = parts[0] if len(parts) > 1 else pkg
            plan.append((_KIND_MSG, _cdr_plan(dep_pkg, parts[-1], depth + 1), arity, fixed))
    if not plan:  # rosidl gives empty messages one uint8 member
        plan.append((_KIND_PRIM, 1, _SCALAR, 0))
    return tuple(plan)


def _cdr_walk(
    plan: tuple, body: memoryview, pos: int, pads: list[tuple[int, int]], u32: struct.Struct
) -> int:
    for kind, elem, arity, fixed in plan:
        if arity == _SEQ:
            aligned = (pos + 3) & ~3
            if aligned != pos:
                pads.append((pos, aligned))
            (count,) = u32.unpack_from(body, aligned)
            pos = aligned + 4
        else:
            count = fixed if arity == _FIXED else 1
        if count == 0:
            continue
        if kind == _KIND_PRIM:
            aligned = (pos + elem - 1) & ~(elem - 1)
            if aligned != pos:
                pads.append((pos, aligned))
            pos = aligned + elem * count
            if pos > len(body):
                raise BagError("payload shorter than its type")
        elif kind == _KIND_STRING:
            for _ in range(count):
                aligned = (pos + 3) & ~3
                if aligned != pos:
                    pads.append((pos, aligned))
                (length,) = u32.unpack_from(body, aligned)
                pos = aligned + 4 + length
                if pos > len(body):
                    raise BagError("payload shorter than its type")
        else:
            for _ in range(count):
                pos = _cdr_walk(elem, body, pos, pads, u32)
    return pos


_U32 = {True: struct.Struct("<I"), False: struct.Struct(">I")}


def _canonical_cdr(type_name: str, data: bytes) -> bytes:
    """CDR ``data`` with zeroed alignment padding and without bytes past the message's end."""
    if len(data) < 4 or data[0] != 0 or data[1] not in (0, 1):
        return data  # not plain CDR (e.g. XCDR2): keep as given
    pkg, _, name = _split_type(type_name)
    try:
        plan = _cdr_plan(pkg, name)
    except _UnsupportedLayoutError:
        return data
    body = memoryview(data)[4:]
    pads: list[tuple[int, int]] = []
    try:
        end = _cdr_walk(plan, body, 0, pads, _U32[data[1] == 1])
    except (struct.error, BagError) as err:
        raise BagError(f"payload of {len(data)} bytes is not a CDR-serialized {type_name}: {err}") from err
    if not pads and end + 4 == len(data) and data[2:4] == b"\x00\x00":
        return data
    out = bytearray(data[: end + 4])
    out[2:4] = b"\x00\x00"  # options: no trailing padding
    for start, stop in pads:
        out[start + 4 : stop + 4] = bytes(stop - start)
    return bytes(out)


# --------------------------------------------------------------------------------------------------
# YAML in yaml-cpp's block style (what rosbag2 writes)
# --------------------------------------------------------------------------------------------------

_PLAIN_RE = re.compile(r"^[A-Za-z0-9_./+-](?:[A-Za-z0-9_./+ -]*[A-Za-z0-9_./+-])?$")


def _yaml_scalar(value: Any) -> str:
    if value is None:
        return "~"
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        return repr(value)
    text = str(value)
    if text and _PLAIN_RE.match(text) and not text.startswith("- "):
        try:
            if yaml.safe_load(text) == text:
                return text
        except yaml.YAMLError:
            pass
    return json.dumps(text, ensure_ascii=True)


def _yaml_lines(value: Any, indent: int) -> list[str]:
    pad = " " * indent
    lines: list[str] = []
    if isinstance(value, Mapping):
        for key, item in value.items():
            if isinstance(item, Mapping | list | tuple) and len(item) > 0:
                lines.append(f"{pad}{_yaml_scalar(key)}:")
                lines.extend(_yaml_lines(item, indent + 2))
            elif isinstance(item, Mapping):
                lines.append(f"{pad}{_yaml_scalar(key)}: {{}}")
            elif isinstance(item, list | tuple):
                lines.append(f"{pad}{_yaml_scalar(key)}: []")
            else:
                lines.append(f"{pad}{_yaml_scalar(key)}: {_yaml_scalar(item)}")
    else:
        for item in value:
            if isinstance(item, Mapping | list | tuple) and len(item) > 0:
                sub = _yaml_lines(item, indent + 2)
                lines.append(f"{pad}- {sub[0][indent + 2 :]}")
                lines.extend(sub[1:])
            elif isinstance(item, Mapping):
                lines.append(f"{pad}- {{}}")
            elif isinstance(item, list | tuple):
                lines.append(f"{pad}- []")
            else:
                lines.append(f"{pad}- {_yaml_scalar(item)}")
    return lines


def _yaml_dump(value: Any) -> str:
    """Like ``YAML::Dump`` of yaml-cpp: block style, no trailing newline."""
    if isinstance(value, Mapping | list | tuple) and len(value) == 0:
        return "{}" if isinstance(value, Mapping) else "[]"
    return "\n".join(_yaml_lines(value, 0))


# --------------------------------------------------------------------------------------------------
# QoS
# --------------------------------------------------------------------------------------------------


def _qos_time(key: str, value: Any) -> dict[str, int]:
    if isinstance(value, str) and value.lower() in ("infinite", "inf"):
        return dict(_INFINITE_TIME)
    if isinstance(value, Mapping):
        return {"sec": int(value["sec"]), "nsec": int(value["nsec"])}
    if isinstance(value, int) and not isinstance(value, bool) and value >= 0:
        return {"sec": value // 1_000_000_000, "nsec": value % 1_000_000_000}
    raise BagError(f"QoS {key}: expected {{sec, nsec}}, nanoseconds or 'infinite', got {value!r}")


def _normalize_qos(profile: Mapping[str, Any]) -> dict[str, Any]:
    unknown = set(profile) - set(DEFAULT_QOS_PROFILE)
    if unknown:
        raise BagError(f"unknown QoS keys {sorted(unknown)}; known: {list(DEFAULT_QOS_PROFILE)}")
    out = {key: (dict(val) if isinstance(val, dict) else val) for key, val in DEFAULT_QOS_PROFILE.items()}
    for key, val in profile.items():
        if key in _QOS_POLICY_VALUES:
            text = str(getattr(val, "name", val)).lower()
            if text not in _QOS_POLICY_VALUES[key]:
                raise BagError(f"QoS {key}: {val!r} is not one of {_QOS_POLICY_VALUES[key]}")
            out[key] = text
        elif key in _QOS_TIME_KEYS:
            out[key] = _qos_time(key, val)
        elif key == "depth":
            out[key] = int(val)
        else:
            out[key] = bool(val)
    return out


def _qos_profiles(qos_profile: Mapping[str, Any] | Sequence[Mapping[str, Any]] | None) -> list[dict]:
    if qos_profile is None:
        return [_normalize_qos({})]
    if isinstance(qos_profile, Mapping):
        return [_normalize_qos(qos_profile)]
    return [_normalize_qos(p) for p in qos_profile]


# --------------------------------------------------------------------------------------------------
# Writing
# --------------------------------------------------------------------------------------------------


class _UnbufferedSink:
    """File sink for mcap.Writer: every record batch goes straight to the OS (crash-recoverable)."""

    def __init__(self, raw: io.FileIO, fsync: bool) -> None:
        self._raw = raw
        self._fsync = fsync
        self._pos = 0

    def write(self, data: bytes | bytearray | memoryview) -> int:
        view = memoryview(data)
        total = len(view)
        while view:
            written = self._raw.write(view)
            if written is None:  # pragma: no cover - non-blocking files only
                continue
            view = view[written:]
        self._pos += total
        return total

    def tell(self) -> int:
        return self._pos

    def flush(self) -> None:
        if self._fsync:
            os.fsync(self._raw.fileno())

    def close(self) -> None:
        self.flush()
        self._raw.close()


@dataclass
class _Topic:
    name: str
    type_name: str
    channel_id: int
    qos: list[dict[str, Any]]
    type_hash: str
    canonicalize: bool = False
    count: int = 0


def _check_str_map(what: str, data: Mapping[str, str] | None) -> dict[str, str]:
    if data is None:
        return {}
    if not isinstance(data, Mapping):
        raise TypeError(f"{what} must be a mapping of str to str, got {type(data).__name__}")
    bad = [(k, v) for k, v in data.items() if not isinstance(k, str) or not isinstance(v, str)]
    if bad:
        raise TypeError(f"{what} must map str to str; offending entries: {bad[:5]!r}")
    return {k: data[k] for k in sorted(data)}


def _message_type_name(message: Any) -> str:
    cls = type(message)
    parts = cls.__module__.split(".")
    if len(parts) >= 2:
        return f"{parts[0]}/{parts[1]}/{cls.__name__}"
    return cls.__name__


@dataclass
class _Stats:
    count: int = 0
    start: int | None = None
    end: int | None = None

    def add(self, log_time: int) -> None:
        self.count += 1
        self.start = log_time if self.start is None else min(self.start, log_time)
        self.end = log_time if self.end is None else max(self.end, log_time)


class BagWriter:
    """Writes one rosbag2 Jazzy MCAP bag directory.

    ``BagWriter(bag_dir, metadata={...})`` creates ``bag_dir`` (and parents), refusing an existing
    non-empty directory (:class:`BagExistsError`) or a location that cannot be written
    (:class:`BagNotWritableError`) before anything is recorded.  ``metadata`` (str -> str, e.g. every
    resolved parameter, preset name, seed, git revision) is written at once as the
    ``ea_run_config`` MCAP metadata record, so even a crashed run keeps it.

    Then :meth:`add_topic`, :meth:`write` (rclpy message or CDR bytes), :meth:`add_metadata`, and
    :meth:`close` (summary + ``metadata.yaml``; idempotent; also on leaving a ``with`` block).
    Thread-safe (one lock around each call).
    """

    def __init__(
        self,
        bag_dir: Path | str,
        *,
        metadata: Mapping[str, str] | None = None,
        custom_data: Mapping[str, str] | None = None,
        chunk_size: int = DEFAULT_CHUNK_SIZE,
        fsync: bool = False,
        library: str = LIBRARY,
        canonicalize_payloads: bool = True,
        _mcap_name: str | None = None,
        _initial_metadata: bool = True,
    ) -> None:
        bag_dir = Path(bag_dir)
        run_config = _check_str_map("metadata", metadata)
        self._custom_data = _check_str_map("custom_data", custom_data)
        if chunk_size <= 0:
            raise ValueError(f"chunk_size must be positive, got {chunk_size}")
        if bag_dir.exists() or bag_dir.is_symlink():
            if not bag_dir.is_dir():
                raise BagExistsError(f"cannot write bag to {bag_dir}: the path exists and is not a directory")
            try:
                entries = sorted(p.name for p in bag_dir.iterdir())
            except OSError as err:
                raise BagNotWritableError(f"cannot write bag to {bag_dir}: {err.strerror or err}") from err
            if entries:
                shown = ", ".join(entries[:5]) + (", ..." if len(entries) > 5 else "")
                raise BagExistsError(
                    f"refusing to write bag to {bag_dir}: the directory is not empty ({shown}); "
                    "choose a new output directory"
                )
            created_dir = False
        else:
            try:
                bag_dir.mkdir(parents=True)
            except OSError as err:
                raise BagNotWritableError(
                    f"cannot create bag directory {bag_dir}: {err.strerror or err}"
                ) from err
            created_dir = True
        self._canonicalize = canonicalize_payloads
        self._dir = bag_dir
        self._mcap_name = _mcap_name or f"{bag_dir.name}_0.mcap"
        self._mcap_path = bag_dir / self._mcap_name
        if not os.access(bag_dir, os.W_OK | os.X_OK):
            self._undo_dir(created_dir)
            raise BagNotWritableError(f"cannot write bag to {bag_dir}: directory is not writable")
        try:
            raw = io.FileIO(self._mcap_path, "xb")
        except OSError as err:
            self._undo_dir(created_dir)
            raise BagNotWritableError(f"cannot create {self._mcap_path}: {err.strerror or err}") from err
        self._sink = _UnbufferedSink(raw, fsync)
        self._writer = Writer(self._sink, chunk_size=chunk_size, compression=CompressionType.ZSTD)
        self._lock = threading.RLock()
        self._topics: dict[str, _Topic] = {}
        self._schemas: dict[str, int] = {}
        self._stats = _Stats()
        self._closed = False
        try:
            self._writer.start(profile="ros2", library=library)
            if _initial_metadata:
                self._write_rosbag2_record()
            if metadata is not None:
                self._writer.add_metadata(RUN_CONFIG_METADATA_NAME, run_config)
        except OSError as err:
            self._sink.close()
            raise BagNotWritableError(f"cannot write {self._mcap_path}: {err.strerror or err}") from err

    def _undo_dir(self, created: bool) -> None:
        if created:
            with contextlib.suppress(OSError):
                self._dir.rmdir()

    # -- properties ---------------------------------------------------------------------------------
    @property
    def bag_dir(self) -> Path:
        return self._dir

    @property
    def mcap_path(self) -> Path:
        return self._mcap_path

    @property
    def message_count(self) -> int:
        return self._stats.count

    @property
    def closed(self) -> bool:
        return self._closed

    def topic_message_counts(self) -> dict[str, int]:
        return {t.name: t.count for t in self._topics.values()}

    # -- writing ------------------------------------------------------------------------------------
    def _check_open(self) -> None:
        if self._closed:
            raise BagError(f"bag {self._dir} is closed")

    def add_topic(
        self,
        name: str,
        type_name: str,
        qos_profile: Mapping[str, Any] | Sequence[Mapping[str, Any]] | None = None,
    ) -> None:
        """Declare a topic (``/odom``, ``nav_msgs/msg/Odometry``) before writing to it.

        ``qos_profile``: the offered QoS as a dict with any of the keys of
        :data:`DEFAULT_QOS_PROFILE` (policies by rmw name: ``reliable``, ``best_effort``,
        ``transient_local``, ...; durations as ``{sec, nsec}``, nanoseconds or ``'infinite'``),
        or a list of such dicts (one per publisher).  Default: rclpy's default offer.
        Re-adding a topic with the same type is a no-op; with another type it is an error.
        """
        if not isinstance(name, str) or not name:
            raise BagError(f"topic name must be a non-empty string, got {name!r}")
        _split_type(type_name)
        with self._lock:
            self._check_open()
            if name in self._topics:
                known = self._topics[name].type_name
                if known != type_name:
                    raise BagError(f"topic {name} already added with type {known}, not {type_name}")
                return
            qos = _qos_profiles(qos_profile)
            schema_id = self._schemas.get(type_name)
            if schema_id is None:
                definition = message_definition(type_name)
                schema_id = self._writer.register_schema(
                    name=type_name, encoding=_SCHEMA_ENCODING, data=definition.encode("utf-8")
                )
                self._schemas[type_name] = schema_id
            type_hash = type_description_hash(type_name)
            canonicalize = self._canonicalize
            if canonicalize:
                pkg, _, msg_name = _split_type(type_name)
                try:
                    _cdr_plan(pkg, msg_name)
                except _UnsupportedLayoutError:
                    canonicalize = False
            channel_metadata = {"offered_qos_profiles": _yaml_dump(qos), "topic_type_hash": type_hash}
            channel_id = self._writer.register_channel(
                topic=name, message_encoding=_MESSAGE_ENCODING, schema_id=schema_id, metadata=channel_metadata
            )
            self._topics[name] = _Topic(name, type_name, channel_id, qos, type_hash, canonicalize)

    def _add_raw_channel(self, schema: Schema | None, channel: Channel) -> None:
        """Copy a channel (and its schema) from another ros2 MCAP file (used by recover_bag)."""
        type_name = schema.name if schema is not None else ""
        schema_id = self._schemas.get(type_name, 0) if schema is not None else 0
        if schema is not None and type_name not in self._schemas:
            schema_id = self._writer.register_schema(
                name=schema.name, encoding=schema.encoding, data=schema.data
            )
            self._schemas[type_name] = schema_id
        try:
            qos = yaml.safe_load(channel.metadata.get("offered_qos_profiles", "")) or []
        except yaml.YAMLError:
            qos = []
        if not isinstance(qos, list):
            qos = []
        channel_id = self._writer.register_channel(
            topic=channel.topic,
            message_encoding=channel.message_encoding,
            schema_id=schema_id,
            metadata=dict(channel.metadata),
        )
        self._topics[channel.topic] = _Topic(
            channel.topic, type_name, channel_id, qos, channel.metadata.get("topic_type_hash", "")
        )

    def write(
        self,
        topic: str,
        message_or_bytes: Any,
        log_time_ns: int,
        publish_time_ns: int | None = None,
    ) -> None:
        """Record one message: an rclpy message object (CDR-serialized here) or CDR bytes.

        ``log_time_ns`` is the receive time (rosbag2's ``recv_timestamp``, the MCAP log time, the bag
        clock for playback); ``publish_time_ns`` defaults to it.
        """
        if isinstance(message_or_bytes, bytes | bytearray | memoryview):
            data = bytes(message_or_bytes)
            msg_type = None
        else:
            msg_type = _message_type_name(message_or_bytes)
            from rclpy.serialization import serialize_message

            data = serialize_message(message_or_bytes)
        log_time = _check_time("log_time_ns", log_time_ns)
        publish_time = (
            log_time if publish_time_ns is None else _check_time("publish_time_ns", publish_time_ns)
        )
        with self._lock:
            self._check_open()
            entry = self._topics.get(topic)
            if entry is None:
                raise BagError(f"unknown topic {topic!r} in bag {self._dir}; call add_topic() first")
            if msg_type is not None and msg_type != entry.type_name:
                raise TypeError(f"topic {topic} has type {entry.type_name}, got a {msg_type} message")
            if entry.canonicalize:
                data = _canonical_cdr(entry.type_name, data)
            self._writer.add_message(
                channel_id=entry.channel_id,
                log_time=log_time,
                data=data,
                publish_time=publish_time,
                sequence=0,
            )
            entry.count += 1
            self._stats.add(log_time)

    def _write_raw_message(self, topic: str, message: Message) -> None:
        entry = self._topics[topic]
        self._writer.add_message(
            channel_id=entry.channel_id,
            log_time=message.log_time,
            data=message.data,
            publish_time=message.publish_time,
            sequence=message.sequence,
        )
        entry.count += 1
        self._stats.add(message.log_time)

    def add_metadata(self, name: str, data: Mapping[str, str]) -> None:
        """Write an MCAP metadata record (flat str -> str map) now."""
        if not isinstance(name, str) or not name:
            raise BagError(f"metadata record name must be a non-empty string, got {name!r}")
        if name == ROSBAG2_METADATA_NAME:
            raise BagError(f"metadata record name {name!r} is reserved for rosbag2's own record")
        checked = _check_str_map(f"metadata record {name!r}", data)
        with self._lock:
            self._check_open()
            self._writer.add_metadata(name, checked)

    def flush(self) -> None:
        """Close the chunk being filled now (it reaches the OS; fsync too if ``fsync=True``)."""
        with self._lock:
            self._check_open()
            self._writer.flush()

    # -- metadata -----------------------------------------------------------------------------------
    def _bag_metadata(self) -> dict[str, Any]:
        stats = self._stats
        start = stats.start if stats.start is not None else _EMPTY_BAG_START_NS
        duration = (stats.end - stats.start) if stats.start is not None and stats.end is not None else 0
        return {
            "version": METADATA_VERSION,
            "storage_identifier": "mcap",
            "duration": {"nanoseconds": duration},
            "starting_time": {"nanoseconds_since_epoch": start},
            "message_count": stats.count,
            "topics_with_message_count": [
                {
                    "topic_metadata": {
                        "name": t.name,
                        "type": t.type_name,
                        "serialization_format": _MESSAGE_ENCODING,
                        "offered_qos_profiles": t.qos,
                        "type_description_hash": t.type_hash,
                    },
                    "message_count": t.count,
                }
                for t in self._topics.values()
            ],
            "compression_format": "",
            "compression_mode": "",
            "relative_file_paths": [self._mcap_name],
            "files": [
                {
                    "path": self._mcap_name,
                    "starting_time": {"nanoseconds_since_epoch": start},
                    "duration": {"nanoseconds": duration},
                    "message_count": stats.count,
                }
            ],
            "custom_data": self._custom_data or None,
            "ros_distro": ROS_DISTRO,
        }

    def _write_rosbag2_record(self) -> None:
        self._writer.add_metadata(
            ROSBAG2_METADATA_NAME, {"serialized_metadata": _yaml_dump(self._bag_metadata())}
        )

    def close(self) -> None:
        """Finish the MCAP file (rosbag2 record, summary, footer) and write ``metadata.yaml``."""
        with self._lock:
            if self._closed:
                return
            self._closed = True
            try:
                self._write_rosbag2_record()
                self._writer.finish()
            finally:
                self._sink.close()
            text = _yaml_dump({"rosbag2_bagfile_information": self._bag_metadata()})
            tmp = self._dir / ".metadata.yaml.tmp"
            tmp.write_text(text, encoding="utf-8")
            os.replace(tmp, self._dir / "metadata.yaml")

    def __enter__(self) -> BagWriter:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def _check_time(what: str, value: Any) -> int:
    if isinstance(value, bool) or not hasattr(value, "__index__"):
        raise TypeError(f"{what} must be an integer number of nanoseconds, got {value!r}")
    value = int(value)
    if not 0 <= value < 2**64:
        raise ValueError(f"{what} must be in [0, 2**64), got {value}")
    return value


# --------------------------------------------------------------------------------------------------
# Reading
# --------------------------------------------------------------------------------------------------


def _bag_files(bag_dir: Path | str) -> list[Path]:
    path = Path(bag_dir)
    if path.is_file():
        return [path]
    if not path.is_dir():
        raise BagError(f"no bag at {path}: not a directory or .mcap file")
    meta = path / "metadata.yaml"
    if meta.is_file():
        try:
            info = yaml.safe_load(meta.read_text(encoding="utf-8"))["rosbag2_bagfile_information"]
            files = [path / Path(p).name for p in info["relative_file_paths"]]
        except (yaml.YAMLError, KeyError, TypeError) as err:
            raise BagError(f"cannot parse {meta}: {err}") from err
        missing = [str(f) for f in files if not f.is_file()]
        if missing:
            raise BagError(f"bag {path}: files listed in metadata.yaml are missing: {missing}")
        return files
    files = sorted(path.glob("*.mcap"))
    if not files:
        raise BagError(f"no bag at {path}: neither metadata.yaml nor *.mcap files")
    return files


def _is_complete(stream: io.BufferedReader) -> bool:
    """True if the file ends with a valid footer and its summary (if it has one) is readable."""
    try:
        make_reader(stream).get_summary()
        return True
    except Exception:  # no footer at the end: the writer did not finish the file
        return False
    finally:
        stream.seek(0)


def bag_is_complete(bag_dir: Path | str) -> bool:
    """True if every file of the bag has its MCAP summary/footer (its writer closed it)."""
    for path in _bag_files(bag_dir):
        with open(path, "rb") as stream:
            if not _is_complete(stream):
                return False
    return True


def _decoder_factories() -> list[Any]:
    from mcap_ros2.decoder import DecoderFactory

    return [DecoderFactory()]


def read_bag(
    bag_dir: Path | str, *, tolerate_truncation: bool = False, topics: Iterable[str] | None = None
) -> Iterator[tuple[str, str, int, Any]]:
    """Yield ``(topic, type_name, log_time_ns, message)`` for every message, in log-time order.

    ``topics`` restricts the read to those topics; the others are not even decoded (decoding is
    most of the cost of reading a bag).

    Messages are mcap-ros2-support dynamic objects (attribute access like the rclpy message; no ROS
    runtime needed).  A file without summary (writer crashed) raises :class:`BagError` unless
    ``tolerate_truncation``: then it is read in file order with mcap's non-seeking reader up to the
    last complete chunk.
    """
    selected = None if topics is None else set(topics)
    for path in _bag_files(bag_dir):
        with open(path, "rb") as stream:
            if _is_complete(stream):
                reader = make_reader(stream, decoder_factories=_decoder_factories())
                for schema, channel, message, decoded in reader.iter_decoded_messages(
                        topics=None if selected is None else sorted(selected), log_time_order=True):
                    yield channel.topic, schema.name if schema else "", message.log_time, decoded
                continue
            if not tolerate_truncation:
                raise BagError(
                    f"{path} is incomplete: no MCAP footer/summary (the writer did not close it); use "
                    "recover_bag() or read_bag(..., tolerate_truncation=True)"
                )
            reader = NonSeekingReader(stream, decoder_factories=_decoder_factories())
            decoded_iter = reader.iter_decoded_messages(log_time_order=False)
            while True:
                try:
                    schema, channel, message, decoded = next(decoded_iter)
                except StopIteration:
                    break
                except Exception:  # truncated/corrupt tail: stop at the last readable record
                    break
                if selected is None or channel.topic in selected:
                    yield channel.topic, schema.name if schema else "", message.log_time, decoded


def _scan_records(stream: io.BufferedReader) -> Iterator[Any]:
    """All records in file order (chunks opened, CRCs checked), stopping at the first unreadable one."""
    records = StreamReader(stream, validate_crcs=True).records
    while True:
        try:
            record = next(records)
        except StopIteration:
            return
        except Exception:  # EndOfFile, CRC mismatch, bad zstd frame, garbage length...
            return
        yield record


def read_bag_metadata(bag_dir: Path | str) -> dict[str, dict[str, str]]:
    """MCAP metadata records by name (``ea_run_config``, ``rosbag2``, ...); the last one of a name wins."""
    out: dict[str, dict[str, str]] = {}
    for path in _bag_files(bag_dir):
        with open(path, "rb") as stream:
            if _is_complete(stream):
                records: Iterable[Metadata] = make_reader(stream).iter_metadata()
            else:
                records = (r for r in _scan_records(stream) if isinstance(r, Metadata))
            for record in records:
                out[record.name] = dict(record.metadata)
    return out


def topic_message_counts(bag_dir: Path | str) -> dict[str, int]:
    """Messages per topic (every channel, zero included), from the MCAP statistics record.

    Files without summary are counted by scanning them up to the last readable record.
    """
    counts: dict[str, int] = {}
    for path in _bag_files(bag_dir):
        with open(path, "rb") as stream:
            summary = make_reader(stream).get_summary() if _is_complete(stream) else None
            stream.seek(0)
            if summary is not None and summary.statistics is not None:
                for channel_id, channel in summary.channels.items():
                    n = summary.statistics.channel_message_counts.get(channel_id, 0)
                    counts[channel.topic] = counts.get(channel.topic, 0) + n
                continue
            channels: dict[int, str] = {}
            for record in _scan_records(stream):
                if isinstance(record, Channel):
                    channels[record.id] = record.topic
                    counts.setdefault(record.topic, 0)
                elif isinstance(record, Message) and record.channel_id in channels:
                    counts[channels[record.channel_id]] += 1
    return counts


# --------------------------------------------------------------------------------------------------
# Recovery
# --------------------------------------------------------------------------------------------------


def recover_bag(bag_dir: Path | str, *, keep_original: bool = True) -> dict[str, int]:
    """Rewrite a bag whose writer died into a complete MCAP file and ``metadata.yaml``.

    The file is read record by record (CRC-checked) up to the first incomplete or corrupt record;
    every schema, channel (with its QoS/type hash metadata), message (times and sequence kept) and
    metadata record before that point is written to a new, complete file of the same name; the
    ``rosbag2`` record and ``metadata.yaml`` are regenerated from what was recovered.  With
    ``keep_original`` the old file is kept beside it as ``<name>.orig`` (an existing ``.orig``, i.e.
    the first original, is never overwritten).  Also works on intact bags (rewrites the same content).
    Returns messages per topic in the recovered bag.
    """
    bag_dir = Path(bag_dir)
    if not bag_dir.is_dir():
        raise BagError(f"cannot recover {bag_dir}: not a directory")
    try:
        files = _bag_files(bag_dir)
    except BagError:
        files = sorted(bag_dir.glob("*.mcap"))
    if len(files) != 1:
        raise BagError(
            f"cannot recover {bag_dir}: expected exactly one .mcap file, found {[str(f) for f in files]}"
        )
    source = files[0]
    work = bag_dir / ".recover"
    if work.exists():
        shutil.rmtree(work)
    work.mkdir()
    try:
        with open(source, "rb") as stream:
            records = _scan_records(stream)
            header = next(records, None)
            if not isinstance(header, Header):
                raise BagError(f"cannot recover {source}: no MCAP header")
            if header.profile != "ros2":
                raise BagError(f"cannot recover {source}: MCAP profile {header.profile!r} is not 'ros2'")
            custom_data = None
            old_meta = bag_dir / "metadata.yaml"
            if old_meta.is_file():
                with contextlib.suppress(Exception):
                    info = yaml.safe_load(old_meta.read_text(encoding="utf-8"))["rosbag2_bagfile_information"]
                    custom_data = {str(k): str(v) for k, v in (info.get("custom_data") or {}).items()}
            writer = BagWriter(
                work / bag_dir.name,
                library=header.library,
                custom_data=custom_data,
                _mcap_name=source.name,
            )
            schemas: dict[int, Schema] = {}
            topics_by_channel: dict[int, str] = {}
            for record in records:
                if isinstance(record, Schema):
                    schemas[record.id] = record
                elif isinstance(record, Channel):
                    if record.topic not in writer._topics:
                        writer._add_raw_channel(schemas.get(record.schema_id), record)
                    topics_by_channel[record.id] = record.topic
                elif isinstance(record, Message):
                    topic = topics_by_channel.get(record.channel_id)
                    if topic is not None:
                        writer._write_raw_message(topic, record)
                elif isinstance(record, Metadata):
                    if record.name != ROSBAG2_METADATA_NAME:
                        writer._writer.add_metadata(record.name, dict(record.metadata))
                elif isinstance(record, Footer):
                    break
            writer.close()
            counts = writer.topic_message_counts()
        new_mcap = work / bag_dir.name / source.name
        if keep_original:
            backup = source.with_name(source.name + ".orig")
            if backup.exists():
                source.unlink()
            else:
                os.replace(source, backup)
        os.replace(new_mcap, source)
        os.replace(work / bag_dir.name / "metadata.yaml", bag_dir / "metadata.yaml")
    finally:
        shutil.rmtree(work, ignore_errors=True)
    return counts
