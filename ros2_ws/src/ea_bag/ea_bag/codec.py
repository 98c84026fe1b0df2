"""Fixed-layout CDR codecs: pre-built payloads for the 1 kHz topics, no rclpy message objects.

Once its frame ids (and the lengths of its sequences) are fixed, a message such as
nav_msgs/msg/Odometry always has the same CDR byte layout: the same strings at the same offsets and
its float64 fields at fixed offsets.  :class:`FixedLayout` computes that layout once from the
type's ``.msg`` files (the same field walk as :mod:`ea_bag.canonical`), keeps a template payload,
and then

* encodes a stamp and a float64 vector into a payload with a few memory copies (no per-field
  Python), ready for ``Publisher.publish(bytes)`` (rclpy publishes bytes raw) and for a bag topic
  added with ``canonical=True``;
* decodes one payload, or many at once with one ``np.frombuffer`` over their concatenation,
  refusing (with the payload's index) any payload whose frame ids, sequence lengths or other fixed
  bytes differ from the layout.

Encoding: plain CDR (XCDR1) little-endian, encapsulation header ``00 01 00 00``; alignment is
relative to the byte after that header (doubles align to 8); padding bytes are zero.  So payloads
are canonical: equal to ``canonical_cdr(type, serialize_message(msg))`` of the same message.
Decoding accepts what rclpy's serializer produces too: garbage in the padding, non-zero
encapsulation options and bytes past the message end are ignored.

The stamp (``header.stamp`` or, for rosgraph_msgs/msg/Clock, ``clock``) is one integer of
nanoseconds: ``sec = stamp_ns // 10**9`` (int32), ``nanosec = stamp_ns % 10**9``.

:func:`encode_diagnostics` / :func:`decode_diagnostics` / :func:`decode_diagnostics_many` are the
string-valued counterpart for diagnostic_msgs/msg/DiagnosticArray with one DiagnosticStatus of
KeyValue pairs (variable layout: struct-based, no message objects).
"""

from __future__ import annotations

import functools
import struct
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from ea_bag.errors import BagError, PayloadLayoutError
from ea_bag.interfaces import (
    FIXED,
    KIND_MESSAGE,
    KIND_PRIMITIVE,
    KIND_STRING,
    SCALAR,
    SEQUENCE,
    FieldLayout,
    message_fields,
)

__all__ = [
    "DIAGNOSTICS_TYPE",
    "FixedLayout",
    "clock_layout",
    "decode_diagnostics",
    "decode_diagnostics_many",
    "encode_diagnostics",
    "encode_diagnostics_many",
    "imu_layout",
    "odometry_layout",
    "pose_with_covariance_layout",
    "trajectory_point_layout",
    "twist_with_covariance_layout",
    "wrench_layout",
]

_ENCAPSULATION = b"\x00\x01\x00\x00"  # plain CDR, little-endian; options 0
_HEADER = len(_ENCAPSULATION)
_NS_PER_S = 1_000_000_000
_STAMP = struct.Struct("<iI")  # builtin_interfaces/Time: int32 sec, uint32 nanosec
_U32 = struct.Struct("<I")
_TIME_TYPE = "builtin_interfaces/msg/Time"

# byte roles in a layout's template
_CONST, _PAD, _STAMP_BYTE, _VALUE, _OPTIONS = 0, 1, 2, 3, 4

#: Fixed values of a layout's variable-length fields, by dotted path: a ``str`` for a string field,
#: a sequence of ``str`` for a string sequence (or ``string[N]``), an ``int`` length for any other
#: sequence.  Elements of sequences are addressed as ``points[0].transforms``.
FixedFields = Mapping[str, str | Sequence[str] | int]


def restamp(payload: bytes, stamp_ns: int) -> bytes:
    """A copy of the CDR payload of a message that starts with a std_msgs/Header (or is a Clock) with its
    stamp replaced: the 8 stamp bytes follow the 4-byte encapsulation header."""
    return payload[:4] + _stamp_bytes(stamp_ns) + payload[12:]


def _stamp_bytes(stamp_ns: int) -> bytes:
    """builtin_interfaces/Time bytes of an integer nanosecond stamp; ValueError if it does not fit."""
    sec, nanosec = divmod(stamp_ns, _NS_PER_S)
    try:
        return _STAMP.pack(sec, nanosec)
    except struct.error as err:
        raise ValueError(
            f"stamp_ns={stamp_ns!r}: must be an integer number of nanoseconds with "
            f"sec = stamp_ns // 10**9 in the int32 range [-2**31, 2**31) ({err})"
        ) from err


@dataclass(frozen=True)
class _Checked:
    """A run of template bytes that every payload must repeat (encapsulation, a string, a length...)."""

    label: str
    kind: str  # 'encapsulation' | 'string' | 'length' | 'primitive'
    start: int
    stop: int
    expected: bytes


class _LayoutBuilder:
    """Walks a message type's fields with the fixed values and lays out the template payload."""

    def __init__(self, type_name: str, fixed_fields: FixedFields, stamp_field: str | None) -> None:
        self.type_name = type_name
        self.fixed = dict(fixed_fields)
        self.used: set[str] = set()
        self.stamp_field = stamp_field
        self.buf = bytearray(_ENCAPSULATION)
        self.roles = [_CONST, _CONST, _OPTIONS, _OPTIONS]
        self.checked = [_Checked("encapsulation", "encapsulation", 0, 2, _ENCAPSULATION[:2])]
        self.names: list[str] = []
        self.offsets: list[int] = []
        self.stamp_offset: int | None = None

    def _align(self, size: int) -> None:
        pad = -(len(self.buf) - _HEADER) % size
        self.buf += bytes(pad)
        self.roles += [_PAD] * pad

    def _put(self, data: bytes, role: int, label: str = "", kind: str = "") -> None:
        start = len(self.buf)
        self.buf += data
        self.roles += [role] * len(data)
        if role == _CONST:
            self.checked.append(_Checked(label, kind, start, len(self.buf), bytes(data)))

    def _take(self, path: str, what: str) -> str | Sequence[str] | int:
        if path not in self.fixed:
            raise BagError(
                f"{self.type_name} field {path!r} is {what}: a fixed layout needs its value in fixed_fields "
                f"(given: {sorted(self.fixed)})"
            )
        self.used.add(path)
        return self.fixed[path]

    def _sequence_length(self, path: str, fld: FieldLayout) -> int:
        if fld.kind == KIND_STRING:
            strings = self._take(path, "a string sequence")
            if isinstance(strings, str | int) or not all(isinstance(s, str) for s in strings):
                raise BagError(f"fixed_fields[{path!r}] must be a sequence of str, got {strings!r}")
            return len(strings)
        length = self._take(path, "a sequence")
        if isinstance(length, bool) or not isinstance(length, int) or length < 0:
            raise BagError(f"fixed_fields[{path!r}] must be a sequence length (int >= 0), got {length!r}")
        return length

    def _string_value(self, path: str, index: int | None) -> str:
        if index is None:
            value = self._take(path, "a string")
            if not isinstance(value, str):
                raise BagError(f"fixed_fields[{path!r}] must be a str, got {value!r}")
            return value
        values = self._take(path, "a string array")
        if isinstance(values, str | int) or not isinstance(values[index], str):
            raise BagError(f"fixed_fields[{path!r}] must be a sequence of str, got {values!r}")
        return values[index]

    def walk(self, fields: tuple[FieldLayout, ...], prefix: str) -> None:
        for fld in fields:
            path = prefix + fld.name
            if fld.arity == SEQUENCE:
                count = self._sequence_length(path, fld)
                self._align(4)
                self._put(_U32.pack(count), _CONST, f"{path} (sequence length)", "length")
            elif fld.arity == FIXED:
                count = fld.fixed_count
                if fld.kind == KIND_STRING:
                    given = self._take(path, f"a string[{count}]")
                    if isinstance(given, str | int) or len(given) != count:
                        raise BagError(f"fixed_fields[{path!r}] must hold {count} strings, got {given!r}")
            else:
                count = 1
            for i in range(count):
                element = path if fld.arity == SCALAR else f"{path}[{i}]"
                if fld.kind == KIND_PRIMITIVE:
                    self._align(fld.element_size)
                    if fld.base == "float64":
                        self.names.append(element)
                        self.offsets.append(len(self.buf))
                        self._put(bytes(8), _VALUE)
                    else:  # other primitives are fixed at zero (and checked on decode)
                        self._put(bytes(fld.element_size), _CONST, element, "primitive")
                elif fld.kind == KIND_STRING:
                    text = self._string_value(path, None if fld.arity == SCALAR else i)
                    self._align(4)
                    self._put(cdr_string(text, f"fixed_fields[{element!r}]"), _CONST, element, "string")
                elif fld.kind == KIND_MESSAGE and element == self.stamp_field:
                    if fld.base != _TIME_TYPE or [(f.name, f.base) for f in fld.nested] != [
                        ("sec", "int32"),
                        ("nanosec", "uint32"),
                    ]:
                        raise BagError(f"{self.type_name}.{element} is a {fld.base}, not a {_TIME_TYPE} stamp")
                    self._align(4)
                    self.stamp_offset = len(self.buf)
                    self._put(bytes(8), _STAMP_BYTE)
                elif fld.kind == KIND_MESSAGE:
                    self.walk(fld.nested, element + ".")
                else:
                    raise BagError(f"{self.type_name}.{element} is a {fld.base}: not supported by fixed layouts")

    def finish(self) -> None:
        unused = sorted(set(self.fixed) - self.used)
        if unused:
            raise BagError(f"fixed_fields {unused} are not variable-length fields of {self.type_name}")
        if self.stamp_field is not None and self.stamp_offset is None:
            raise BagError(f"{self.type_name} has no field {self.stamp_field!r} to hold the stamp")


class FixedLayout:
    """CDR (XCDR1 little-endian, 4-byte encapsulation header 00 01 00 00) of one message type whose only
    variable-length fields are strings/sequences fixed at construction (frame ids, joint names, 1-element arrays).

    ``FixedLayout('nav_msgs/msg/Odometry', {'header.frame_id': 'world', 'child_frame_id': 'base_link'})``.
    ``fixed_fields`` gives every string (a ``str``), string sequence (``Sequence[str]``) and other
    sequence (its length, ``int``) by dotted path, elements as ``points[0].transforms``; other
    non-float64 primitives (e.g. ``time_from_start``) are fixed at 0.  ``stamp_field``: the
    builtin_interfaces/Time field written from ``stamp_ns`` (None: no stamp, ``stamp_ns`` ignored, 0).

    ``values`` are the float64 fields in encoding order (``field_names``; fixed arrays expanded as
    ``pose.covariance[0]`` ... ``pose.covariance[35]``).
    """

    type_name: str
    field_names: tuple[str, ...]  # the float64 fields in encoding order, dotted
    size: int  # number of float64 values
    nbytes: int  # payload length in bytes (encapsulation header included)
    fixed_fields: dict[str, str | Sequence[str] | int]
    stamp_field: str | None

    def __init__(self, type_name: str, fixed_fields: FixedFields, stamp_field: str | None = "header.stamp") -> None:
        builder = _LayoutBuilder(type_name, fixed_fields, stamp_field)
        builder.walk(message_fields(type_name), "")
        builder.finish()
        self.type_name = type_name
        self.field_names = tuple(builder.names)
        self.size = len(builder.names)
        self.nbytes = len(builder.buf)
        self.fixed_fields = dict(fixed_fields)
        self.stamp_field = stamp_field
        self._template = bytes(builder.buf)
        self._stamp_offset = builder.stamp_offset
        self._checked = tuple(builder.checked)
        roles = np.array(builder.roles, dtype=np.uint8)
        # fast checks: contiguous runs of checked bytes (single decode), their byte positions (many)
        self._check_runs = tuple((s, e, self._template[s:e]) for s, e in _runs_of(roles == _CONST))
        self._check_index = np.flatnonzero(roles == _CONST)
        self._check_bytes = np.frombuffer(self._template, dtype=np.uint8)[self._check_index]
        # float64 runs: (byte offset, first value, end value)
        runs: list[tuple[int, int, int]] = []
        for k, offset in enumerate(builder.offsets):
            if runs and runs[-1][0] + 8 * (runs[-1][2] - runs[-1][1]) == offset:
                runs[-1] = (runs[-1][0], runs[-1][1], k + 1)
            else:
                runs.append((offset, k, k + 1))
        self._runs = tuple(runs)
        # template pieces for encode: constant bytes with holes for the stamp and the value runs
        cuts = sorted(
            [(offset, offset + 8 * (stop - start), ("values", start, stop)) for offset, start, stop in runs]
            + ([] if self._stamp_offset is None else [(self._stamp_offset, self._stamp_offset + 8, ("stamp", 0, 0))])
        )
        pieces: list[bytes] = []
        self._stamp_piece = -1
        value_pieces: list[tuple[int, int, int]] = []
        position = 0
        for start, stop, (what, first, end) in cuts:
            pieces.append(self._template[position:start])
            if what == "stamp":
                self._stamp_piece = len(pieces)
            else:
                value_pieces.append((len(pieces), 8 * first, 8 * end))
            pieces.append(b"")
            position = stop
        pieces.append(self._template[position:])
        self._pieces = pieces
        self._whole_values = len(value_pieces) == 1 and value_pieces[0][1:] == (0, 8 * self.size)
        self._value_pieces = tuple(value_pieces)

    # -- introspection ------------------------------------------------------------------------------
    def __repr__(self) -> str:
        fixed = ", ".join(f"{k}={v!r}" for k, v in self.fixed_fields.items())
        return f"FixedLayout({self.type_name}, {fixed}; {self.size} float64, {self.nbytes} bytes)"

    def index(self, field_name: str) -> int:
        """Position of a float64 field in ``values`` (``'pose.pose.position.x'`` -> 0)."""
        try:
            return self.field_names.index(field_name)
        except ValueError:
            raise KeyError(f"{self.type_name} layout has no float64 field {field_name!r}") from None

    def span(self, prefix: str) -> slice:
        """The contiguous slice of ``values`` whose names start with ``prefix`` (``'pose.covariance'`` -> 7:43)."""
        under = (prefix + ".", prefix + "[")
        hits = [k for k, name in enumerate(self.field_names) if name == prefix or name.startswith(under)]
        if not hits:
            raise KeyError(f"{self.type_name} layout has no float64 field under {prefix!r}")
        if hits != list(range(hits[0], hits[-1] + 1)):
            raise KeyError(f"the {self.type_name} fields under {prefix!r} are not contiguous in values")
        return slice(hits[0], hits[-1] + 1)

    @property
    def template(self) -> bytes:
        """The payload with stamp 0 and all values 0.0."""
        return self._template

    def new_buffer(self) -> bytearray:
        """A writable copy of the template, for :meth:`encode_into`."""
        return bytearray(self._template)

    # -- encoding -----------------------------------------------------------------------------------
    def _values(self, values: np.ndarray) -> np.ndarray:
        array = np.ascontiguousarray(values, dtype="<f8")
        if array.shape != (self.size,):
            raise ValueError(f"{self.type_name} layout takes values of shape ({self.size},), got {array.shape}")
        return array

    def encode(self, stamp_ns: int, values: np.ndarray) -> bytes:
        """The CDR payload of the message stamped ``stamp_ns`` with float64 fields ``values`` ((size,))."""
        data = self._values(values).tobytes()
        pieces = self._pieces.copy()
        if self._stamp_piece >= 0:
            pieces[self._stamp_piece] = _stamp_bytes(stamp_ns)
        if self._whole_values:
            pieces[self._value_pieces[0][0]] = data
        else:
            for piece, start, stop in self._value_pieces:
                pieces[piece] = data[start:stop]
        return b"".join(pieces)

    def encode_many(self, stamps_ns: np.ndarray, values: np.ndarray) -> np.ndarray:
        """(N, nbytes) uint8: the payloads of N messages at once, row i = ``encode(stamps_ns[i], values[i])``.

        The template repeated, then the stamps and the float64 runs written through strided views (no per-message
        Python): what :meth:`ea_bag.write.BagWriter.write_batch` takes. ValueError for a stamp that does not fit
        builtin_interfaces/Time or values not of shape (N, size).
        """
        stamps = np.asarray(stamps_ns, dtype=np.int64).reshape(-1)
        n = stamps.size
        array = np.asarray(values, dtype=np.float64)
        if array.shape != (n, self.size) and not (self.size == 0 and array.size == 0):
            raise ValueError(f"{self.type_name} layout takes values of shape ({n}, {self.size}) for {n} stamps, "
                             f"got {array.shape}")
        out = np.empty((n, self.nbytes), dtype=np.uint8)
        out[:] = np.frombuffer(self._template, dtype=np.uint8)
        if self._stamp_offset is not None and n:
            sec, nanosec = np.divmod(stamps, _NS_PER_S)
            if sec.min() < -(2**31) or sec.max() >= 2**31:
                bad = int(stamps[(sec < -(2**31)) | (sec >= 2**31)][0])
                raise ValueError(f"stamp_ns={bad}: must be an integer number of nanoseconds with sec = stamp_ns // "
                                 "10**9 in the int32 range [-2**31, 2**31)")
            offset = self._stamp_offset
            out[:, offset:offset + 4] = sec.astype("<i4").view(np.uint8).reshape(n, 4)
            out[:, offset + 4:offset + 8] = nanosec.astype("<u4").view(np.uint8).reshape(n, 4)
        if n and self.size:
            data = np.ascontiguousarray(array, dtype="<f8").view(np.uint8).reshape(n, 8 * self.size)
            for offset, start, stop in self._runs:
                out[:, offset:offset + 8 * (stop - start)] = data[:, 8 * start:8 * stop]
        return out

    def encode_into(self, buffer: bytearray, stamp_ns: int, values: np.ndarray) -> None:
        """Write stamp and values into ``buffer`` (from :meth:`new_buffer`; its fixed bytes are not rewritten).

        rclpy's ``Publisher.publish`` takes ``bytes`` only (a bytearray raises TypeError), so publishing
        needs ``bytes(buffer)``; :meth:`encode` is as fast and returns bytes directly.
        """
        if len(buffer) != self.nbytes:
            raise ValueError(f"{self.type_name} layout writes {self.nbytes}-byte buffers, got {len(buffer)} bytes")
        data = self._values(values).tobytes()  # faster than a memoryview cast for these sizes
        if self._stamp_offset is not None:
            buffer[self._stamp_offset : self._stamp_offset + 8] = _stamp_bytes(stamp_ns)
        for offset, start, stop in self._runs:
            buffer[offset : offset + 8 * (stop - start)] = data[8 * start : 8 * stop]

    # -- decoding -----------------------------------------------------------------------------------
    def _mismatch(self, payload: bytes) -> str:
        """Why ``payload`` is not of this layout (the first differing fixed field, or its length)."""
        view = bytes(payload)
        for item in self._checked:
            got = view[item.start : item.stop]
            if got == item.expected:
                continue
            if item.kind == "encapsulation":
                return f"encapsulation {got.hex()} is not 0001 (plain little-endian CDR)"
            if item.kind == "string" and len(view) >= item.start + 4:
                (length,) = _U32.unpack_from(view, item.start)
                actual = view[item.start + 4 : item.start + 4 + max(length - 1, 0)].decode("utf-8", "replace")
                expected = item.expected[4:-1].decode("utf-8")
                return f"{item.label} is {actual!r}, the layout has {expected!r}"
            if item.kind == "length" and len(got) == 4:
                return f"{item.label} is {_U32.unpack(got)[0]}, the layout has {_U32.unpack(item.expected)[0]}"
            if len(got) < len(item.expected):
                break
            return f"{item.label} is 0x{got.hex()}, the layout has 0x{item.expected.hex()}"
        if len(view) < self.nbytes:
            return f"payload has {len(view)} bytes, the layout has {self.nbytes}"
        return "payload differs from the layout"  # pragma: no cover - every checked byte belongs to an item

    def _error(self, payload: bytes, where: str = "") -> PayloadLayoutError:
        fixed = ", ".join(f"{k}={v!r}" for k, v in self.fixed_fields.items()) or "no variable fields"
        return PayloadLayoutError(
            f"{where}{self.type_name} payload does not match the layout ({fixed}): {self._mismatch(payload)}"
        )

    def decode(self, payload: bytes) -> tuple[int, np.ndarray]:
        """(stamp_ns, values copy) of one payload; PayloadLayoutError if it is not of this layout."""
        if not isinstance(payload, bytes | bytearray):
            payload = bytes(payload)
        if len(payload) < self.nbytes:
            raise self._error(payload)
        for start, _stop, expected in self._check_runs:
            if not payload.startswith(expected, start):  # compares in place, no slice copy
                raise self._error(payload)
        stamp = 0
        if self._stamp_offset is not None:
            sec, nanosec = _STAMP.unpack_from(payload, self._stamp_offset)
            stamp = sec * _NS_PER_S + nanosec
        if len(self._runs) == 1:
            offset, start, stop = self._runs[0]
            return stamp, np.frombuffer(payload, dtype="<f8", count=stop - start, offset=offset).astype(np.float64)
        values = np.empty(self.size, dtype=np.float64)
        for offset, start, stop in self._runs:
            values[start:stop] = np.frombuffer(payload, dtype="<f8", count=stop - start, offset=offset)
        return stamp, values

    def decode_many(self, payloads: Sequence[bytes]) -> tuple[np.ndarray, np.ndarray]:
        """(stamps (N,) int64, values (N, size) float64) of many payloads, vectorized.

        The payloads are concatenated once (those longer than the layout, as rclpy's serializer
        makes them, are cut first) and read with strided ``np.frombuffer`` views.  Raises
        PayloadLayoutError naming the index of the first payload that is too short or whose fixed
        bytes (frame ids, sequence lengths, encapsulation) differ.
        """
        n = len(payloads)
        size = self.nbytes
        lengths = np.fromiter(map(len, payloads), dtype=np.int64, count=n)
        short = np.flatnonzero(lengths < size)
        if short.size:
            i = int(short[0])
            raise self._error(payloads[i], f"payload {i} of {n}: ")
        if np.all(lengths == size):
            blob = b"".join(payloads)
        else:
            blob = b"".join(p if len(p) == size else bytes(p[:size]) for p in payloads)
        table = np.frombuffer(blob, dtype=np.uint8).reshape(n, size)
        bad = np.flatnonzero((table[:, self._check_index] != self._check_bytes).any(axis=1))
        if bad.size:
            i = int(bad[0])
            raise self._error(payloads[i], f"payload {i} of {n}: ")
        stamps = np.zeros(n, dtype=np.int64)
        if self._stamp_offset is not None and n:
            sec = np.ndarray((n,), dtype="<i4", buffer=blob, offset=self._stamp_offset, strides=(size,))
            nanosec = np.ndarray((n,), dtype="<u4", buffer=blob, offset=self._stamp_offset + 4, strides=(size,))
            stamps = sec.astype(np.int64) * _NS_PER_S + nanosec.astype(np.int64)
        values = np.empty((n, self.size), dtype=np.float64)
        if n:
            for offset, start, stop in self._runs:
                values[:, start:stop] = np.ndarray(
                    (n, stop - start), dtype="<f8", buffer=blob, offset=offset, strides=(size, 8)
                )
        return stamps, values


def _runs_of(mask: np.ndarray) -> list[tuple[int, int]]:
    """[start, stop) of the runs of True in a boolean vector."""
    edges = np.diff(np.concatenate(([0], mask.astype(np.int8), [0])))
    return list(zip(np.flatnonzero(edges == 1).tolist(), np.flatnonzero(edges == -1).tolist(), strict=True))


# --------------------------------------------------------------------------------------------------
# The layouts of the node graph's topics
# --------------------------------------------------------------------------------------------------


@functools.cache
def odometry_layout(frame_id: str = "world", child_frame_id: str = "base_link") -> FixedLayout:
    """nav_msgs/msg/Odometry: pose.pose.position (3), orientation xyzw (4), pose.covariance (36),
    twist.twist.linear (3), angular (3), twist.covariance (36): 85 values."""
    return FixedLayout("nav_msgs/msg/Odometry", {"header.frame_id": frame_id, "child_frame_id": child_frame_id})


@functools.cache
def imu_layout(frame_id: str = "base_link") -> FixedLayout:
    """sensor_msgs/msg/Imu: orientation xyzw (4) + covariance (9), angular_velocity (3) + covariance (9),
    linear_acceleration (3) + covariance (9): 37 values."""
    return FixedLayout("sensor_msgs/msg/Imu", {"header.frame_id": frame_id})


@functools.cache
def pose_with_covariance_layout(frame_id: str = "world") -> FixedLayout:
    """geometry_msgs/msg/PoseWithCovarianceStamped: position (3), orientation xyzw (4), covariance (36): 43."""
    return FixedLayout("geometry_msgs/msg/PoseWithCovarianceStamped", {"header.frame_id": frame_id})


@functools.cache
def twist_with_covariance_layout(frame_id: str = "base_link") -> FixedLayout:
    """geometry_msgs/msg/TwistWithCovarianceStamped: linear (3), angular (3), covariance (36): 42."""
    return FixedLayout("geometry_msgs/msg/TwistWithCovarianceStamped", {"header.frame_id": frame_id})


@functools.cache
def wrench_layout(frame_id: str = "base_link") -> FixedLayout:
    """geometry_msgs/msg/WrenchStamped: force (3), torque (3): 6 values."""
    return FixedLayout("geometry_msgs/msg/WrenchStamped", {"header.frame_id": frame_id})


@functools.cache
def clock_layout() -> FixedLayout:
    """rosgraph_msgs/msg/Clock: no values; the stamp is ``clock``."""
    return FixedLayout("rosgraph_msgs/msg/Clock", {}, stamp_field="clock")


@functools.cache
def trajectory_point_layout(frame_id: str = "world", joint_name: str = "base_link") -> FixedLayout:
    """trajectory_msgs/msg/MultiDOFJointTrajectory with one joint and one point of one transform, one
    velocity and one acceleration twist, time_from_start 0: translation (3), rotation xyzw (4),
    velocities[0].linear (3), .angular (3), accelerations[0].linear (3), .angular (3): 19 values."""
    return FixedLayout(
        "trajectory_msgs/msg/MultiDOFJointTrajectory",
        {
            "header.frame_id": frame_id,
            "joint_names": (joint_name,),
            "points": 1,
            "points[0].transforms": 1,
            "points[0].velocities": 1,
            "points[0].accelerations": 1,
        },
    )


# --------------------------------------------------------------------------------------------------
# diagnostic_msgs/msg/DiagnosticArray with one DiagnosticStatus of KeyValue pairs
# --------------------------------------------------------------------------------------------------
#
# DiagnosticArray: Header header (Time stamp, string frame_id), DiagnosticStatus[] status;
# DiagnosticStatus: byte level, string name, string message, string hardware_id, KeyValue[] values;
# KeyValue: string key, string value.  Every field aligns to 4 at most (alignment relative to the
# byte after the encapsulation header, which is 4 bytes long, so absolute offsets align the same).

DIAGNOSTICS_TYPE = "diagnostic_msgs/msg/DiagnosticArray"
_STAMP_AND_LENGTH = struct.Struct("<iII")  # header.stamp sec, nanosec, header.frame_id length


def cdr_string(text: str, what: str) -> bytes:
    """A CDR string without alignment: u32 length with NUL, UTF-8 bytes, NUL. ValueError naming ``what`` for a
    text with a NUL character (a ROS string ends at its first NUL: every reader would cut it there)."""
    if "\x00" in text:
        raise ValueError(f"{what} = {text!r}: a ROS string cannot hold a NUL character (readers cut it there)")
    data = text.encode("utf-8")
    return _U32.pack(len(data) + 1) + data + b"\x00"


#: The status sequence's length (one) and the status's level byte, padded to 4 (the name string follows).
_ONE_STATUS = tuple(_U32.pack(1) + bytes((level, 0, 0, 0)) for level in range(256))
#: Padded string blocks (see :func:`_block`) of the texts seen, for the ones that repeat (keys, names, flags).
_BLOCKS: dict[str, bytes] = {}
_BLOCKS_MAX = 4096
#: The string's NUL and the zeros up to the next multiple of 4 bytes, by (length with the NUL) mod 4.
_TAILS = (b"\x00", b"\x00\x00\x00\x00", b"\x00\x00\x00", b"\x00\x00")


def _block(text: str, what: str) -> bytes:
    """A CDR string (u32 length with NUL, UTF-8 bytes, NUL) followed by the zeros up to the next multiple of 4.

    Every string of a DiagnosticArray starts 4-aligned (relative to the byte after the encapsulation header, which
    is 4 bytes long, so absolute offsets align alike) and so does whatever follows it; so a message is its blocks
    laid end to end, the last one without its padding (canonical: nothing past the end)."""
    block = _BLOCKS.get(text)
    if block is None:
        if "\x00" in text:
            raise ValueError(f"{what} = {text!r}: a ROS string cannot hold a NUL character (readers cut it there)")
        data = text.encode("utf-8")
        size = len(data) + 1
        block = _U32.pack(size) + data + _TAILS[size & 3]
        if len(_BLOCKS) < _BLOCKS_MAX:
            _BLOCKS[text] = block
    return block


def encode_diagnostics(
    stamp_ns: int,
    name: str,
    message: str,
    hardware_id: str,
    level: int | bytes,
    pairs: Sequence[tuple[str, str]],
    *,
    frame_id: str = "",
) -> bytes:
    """Canonical CDR of a DiagnosticArray holding one DiagnosticStatus with ``pairs`` as KeyValues.

    ``level`` is the status byte (0 OK, 1 WARN, 2 ERROR, 3 STALE; an int or rclpy's 1-byte bytes).
    Layout (every string aligned to 4): header (stamp, frame_id), one status (level byte, name, message,
    hardware_id, the KeyValue sequence).
    """
    if isinstance(level, bytes | bytearray):
        if len(level) != 1:
            raise ValueError(f"level must be one byte, got {level!r}")
        level = level[0]
    if isinstance(level, bool) or not isinstance(level, int) or not 0 <= level <= 255:
        raise ValueError(f"level must be a byte value 0..255 (0 OK, 1 WARN, 2 ERROR, 3 STALE), got {level!r}")
    parts = [_ENCAPSULATION, _stamp_bytes(stamp_ns), _block(frame_id, "header.frame_id"), _ONE_STATUS[level],
             _block(name, "status.name"), _block(message, "status.message"),
             _block(hardware_id, "status.hardware_id"), _U32.pack(len(pairs))]
    append, known, pack, tails = parts.append, _BLOCKS.get, _U32.pack, _TAILS
    for key, value in pairs:  # the hot loop of the controller's 1 kHz diagnostics: blocks inline
        append(known(key) or _block(key, "KeyValue key"))
        block = known(value)
        if block is None:
            if "\x00" in value:
                raise ValueError(f"KeyValue {key!r} = {value!r}: a ROS string cannot hold a NUL character "
                                 "(readers cut it there)")
            data = value.encode("utf-8")
            size = len(data) + 1
            block = pack(size) + data + tails[size & 3]
        append(block)
    if pairs:  # the last string ends the message: its padding goes
        last = parts[-1]
        parts[-1] = last[:4 + _U32.unpack_from(last)[0]]
    return b"".join(parts)


def _string_column(texts: Sequence[str], what: str) -> tuple[bytes, np.ndarray]:
    """(the UTF-8 bytes of every text, end to end; each text's byte length) of one column of strings."""
    joined = "".join(texts)
    if "\x00" in joined:
        index = next(i for i, text in enumerate(texts) if "\x00" in text)
        raise ValueError(f"{what} of message {index} = {texts[index]!r}: a ROS string cannot hold a NUL character "
                         "(readers cut it there)")
    if joined.isascii():  # the usual case (numbers, flags): characters are bytes
        return joined.encode("ascii"), np.fromiter(map(len, texts), dtype=np.int64, count=len(texts))
    encoded = [text.encode("utf-8") for text in texts]
    return b"".join(encoded), np.fromiter(map(len, encoded), dtype=np.int64, count=len(encoded))


def encode_diagnostics_many(
    stamps_ns: np.ndarray,
    name: str,
    messages: Sequence[str],
    hardware_id: str,
    level: int,
    keys: Sequence[str],
    values: Sequence[Sequence[str]],
    *,
    frame_id: str = "",
) -> list[bytes]:
    """N DiagnosticArray payloads at once: payload i is ``encode_diagnostics(stamps_ns[i], name, messages[i],
    hardware_id, level, [(key, column[i]) for key, column in zip(keys, values)], frame_id=frame_id)``.

    ``values`` holds one column of N strings per key. The payloads are assembled in one numpy buffer (the blocks
    of :func:`_block`: constant runs broadcast, each column's lengths and characters scattered), so the cost per
    message is a few numpy element operations, not ~40 Python calls (what a core flight's bag of 10^4 control
    steps needs). ValueError for a string holding a NUL (naming its column and message) or a bad level.
    """
    stamps = np.asarray(stamps_ns, dtype=np.int64).reshape(-1)
    n = stamps.size
    if len(keys) != len(values) or len(messages) != n or any(len(column) != n for column in values):
        raise ValueError(f"encode_diagnostics_many: {n} stamps, {len(messages)} messages, {len(keys)} keys and "
                         f"value columns of {sorted({len(c) for c in values})} entries: every column needs one "
                         "entry per stamp, one column per key")
    if isinstance(level, bool) or not isinstance(level, int) or not 0 <= level <= 255:
        raise ValueError(f"level must be a byte value 0..255 (0 OK, 1 WARN, 2 ERROR, 3 STALE), got {level!r}")
    if n == 0:
        return []
    sec, nanosec = np.divmod(stamps, _NS_PER_S)
    if sec.min() < -(2**31) or sec.max() >= 2**31:
        raise ValueError(f"stamp_ns={int(stamps[(sec < -(2**31)) | (sec >= 2**31)][0])}: sec = stamp_ns // 10**9 "
                         "must be in the int32 range [-2**31, 2**31)")
    stamp_bytes = np.empty((n, 8), dtype=np.uint8)
    stamp_bytes[:, :4] = sec.astype("<i4").view(np.uint8).reshape(n, 4)
    stamp_bytes[:, 4:] = nanosec.astype("<u4").view(np.uint8).reshape(n, 4)
    # the message as segments: constant runs (bytes), the stamps (raw bytes per message), string columns
    head = _block(frame_id, "header.frame_id") + _ONE_STATUS[level] + _block(name, "status.name")
    segments: list[bytes | np.ndarray | tuple[Sequence[str], str]] = [
        _ENCAPSULATION, stamp_bytes, head, (messages, "status.message"),
        _block(hardware_id, "status.hardware_id") + _U32.pack(len(keys))]
    for key, column in zip(keys, values, strict=True):
        segments += [_block(key, "KeyValue key"), (column, f"KeyValue {key!r}")]
    columns: dict[int, tuple[bytes, np.ndarray]] = {}
    lengths = []  # bytes of each segment, per message (or one int for all)
    last = len(segments) - 1 if keys else -1  # the last string is not padded
    for j, segment in enumerate(segments):
        if isinstance(segment, bytes):
            lengths.append(np.full(n, len(segment), dtype=np.int64))
        elif isinstance(segment, np.ndarray):
            lengths.append(np.full(n, segment.shape[1], dtype=np.int64))
        else:
            data, sizes = _string_column(*segment)
            columns[j] = (data, sizes)
            lengths.append(4 + sizes + 1 if j == last else 4 + (sizes + 4) // 4 * 4)
    table = np.stack(lengths)  # (segments, N)
    ends = np.cumsum(table.T.reshape(-1)).reshape(n, len(segments))
    starts = ends - table.T  # (N, segments): where each segment of each message starts
    out = np.zeros(int(ends[-1, -1]), dtype=np.uint8)
    for j, segment in enumerate(segments):
        where = starts[:, j]
        if isinstance(segment, bytes):
            constant = np.frombuffer(segment, dtype=np.uint8)
            out[where[:, None] + np.arange(constant.size)] = constant
        elif isinstance(segment, np.ndarray):
            out[where[:, None] + np.arange(segment.shape[1])] = segment
        else:
            data, sizes = columns[j]
            out[where[:, None] + np.arange(4)] = (sizes + 1).astype("<u4").view(np.uint8).reshape(n, 4)
            if data:
                first = np.cumsum(sizes) - sizes  # where each text starts in ``data``
                index = np.repeat(where + 4 - first, sizes) + np.arange(len(data))
                out[index] = np.frombuffer(data, dtype=np.uint8)
    buffer = out.tobytes()
    bounds = zip(starts[:, 0].tolist(), ends[:, -1].tolist(), strict=True)
    return [buffer[a:b] for a, b in bounds]


def _decode_diagnostics_into(payload: bytes, u32: struct.Struct, head: struct.Struct) -> tuple[int, dict[str, str]]:
    """Parse one DiagnosticArray payload (one status); struct.error / ValueError on malformed input."""
    if payload[0:2] != b"\x00\x01":
        raise ValueError(f"encapsulation {bytes(payload[0:2]).hex()} is not 0001 (plain little-endian CDR)")
    unpack = u32.unpack_from
    sec, nanosec, length = head.unpack_from(payload, 4)
    pos = 16 + length
    pos += -pos & 3
    (count,) = unpack(payload, pos)
    if count != 1:
        raise ValueError(f"status has {count} entries; this codec reads exactly one DiagnosticStatus")
    pos += 5  # count, level byte
    for _ in range(3):  # name, message, hardware_id
        pos += -pos & 3
        (length,) = unpack(payload, pos)
        pos += 4 + length
    pos += -pos & 3
    (n_pairs,) = unpack(payload, pos)
    pos += 4
    values: dict[str, str] = {}
    end = pos
    for _ in range(n_pairs):
        pos += -pos & 3
        (length,) = unpack(payload, pos)
        key = payload[pos + 4 : pos + 3 + length].decode("utf-8")
        pos += 4 + length
        pos += -pos & 3
        (length,) = unpack(payload, pos)
        values[key] = payload[pos + 4 : pos + 3 + length].decode("utf-8")
        pos += 4 + length
        end = pos
    if end > len(payload):
        raise ValueError(f"the last string runs past the payload end ({end} > {len(payload)} bytes)")
    return sec * _NS_PER_S + nanosec, values


def decode_diagnostics(payload: bytes) -> tuple[int, dict[str, str]]:
    """(header stamp in ns, {key: value}) of a DiagnosticArray payload with one DiagnosticStatus."""
    try:
        return _decode_diagnostics_into(payload, _U32, _STAMP_AND_LENGTH)
    except (struct.error, ValueError, UnicodeDecodeError) as err:
        raise PayloadLayoutError(f"{DIAGNOSTICS_TYPE} payload of {len(payload)} bytes: {err}") from err


def decode_diagnostics_many(payloads: Sequence[bytes]) -> tuple[np.ndarray, list[dict[str, str]]]:
    """(stamps (N,) int64, [{key: value}] per payload); PayloadLayoutError naming the bad payload's index."""
    stamps = np.empty(len(payloads), dtype=np.int64)
    out: list[dict[str, str]] = []
    append, u32, head = out.append, _U32, _STAMP_AND_LENGTH
    for i, payload in enumerate(payloads):
        try:
            stamp, values = _decode_diagnostics_into(payload, u32, head)
        except (struct.error, ValueError, UnicodeDecodeError) as err:
            raise PayloadLayoutError(
                f"payload {i} of {len(payloads)}: {DIAGNOSTICS_TYPE} payload of {len(payload)} bytes: {err}"
            ) from err
        stamps[i] = stamp
        append(values)
    return stamps, out
