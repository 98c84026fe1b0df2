"""Canonical CDR payloads: rclpy's CDR with the alignment padding zeroed and the over-estimated tail cut.

rclpy.serialization.serialize_message (rmw_fastrtps in Jazzy) sizes its output with the type
support's *estimated* serialized size and never writes alignment padding, so its bytes carry stale
heap memory in the padding and, for messages with strings/sequences, up to a few dozen garbage bytes
past the end (rosbags refuses those payloads: "CDR message size mismatch").  The payload is therefore
walked once along the type's layout (plain CDR / XCDR1, the encoding rmw_fastrtps uses): padding is
zeroed and the tail cut at the real end.  Field bytes are untouched, so any CDR reader decodes the
same values, and identical messages give identical payloads.
"""

from __future__ import annotations

import struct

from ea_bag.errors import BagError, UnsupportedLayoutError
from ea_bag.interfaces import FIXED, KIND_PRIMITIVE, KIND_STRING, SEQUENCE, CdrPlan, _cdr_plan, _split_type

__all__ = ["canonical_cdr"]

_U32 = {True: struct.Struct("<I"), False: struct.Struct(">I")}


def _cdr_walk(
    plan: CdrPlan,
    body: memoryview,
    pos: int,
    pads: list[tuple[int, int]],
    u32: struct.Struct,
) -> int:
    """Walk ``body`` (CDR after the encapsulation header) from ``pos``; note padding spans; return the end."""
    for kind, size, nested, arity, fixed in plan:
        if arity == SEQUENCE:
            aligned = (pos + 3) & ~3
            if aligned != pos:
                pads.append((pos, aligned))
            (count,) = u32.unpack_from(body, aligned)
            pos = aligned + 4
        else:
            count = fixed if arity == FIXED else 1
        if count == 0:
            continue
        if kind == KIND_PRIMITIVE:
            aligned = (pos + size - 1) & ~(size - 1)
            if aligned != pos:
                pads.append((pos, aligned))
            pos = aligned + size * count
            if pos > len(body):
                raise BagError("payload shorter than its type")
        elif kind == KIND_STRING:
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
                pos = _cdr_walk(nested, body, pos, pads, u32)
    return pos


def canonical_cdr(type_name: str, data: bytes) -> bytes:
    """CDR ``data`` of a ``type_name`` message with zeroed alignment padding, options 0, no bytes past its end.

    Payloads that are not plain CDR (XCDR2 encapsulations) and types the walker does not handle
    (wstring fields) are returned as given.  Raises BagError if ``data`` is too short for the type.
    """
    if len(data) < 4 or data[0] != 0 or data[1] not in (0, 1):
        return data  # not plain CDR (e.g. XCDR2): keep as given
    pkg, _, name = _split_type(type_name)
    try:
        plan = _cdr_plan(pkg, name)
    except UnsupportedLayoutError:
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
