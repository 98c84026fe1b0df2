"""Read any recording of a flight into a FlightRecord: a run's bag (graph or core) or a core record file (record.zip).

Rows are the control instants: the stamps at which ground truth, /odom, /reference, /cmd and
/controller/diagnostics are all present, so a bag and the core record of the same flight give the
same FlightRecord (every array equal).

Besides the rows, a recording knows things about itself that analysis needs (scoring above all):
:class:`RecordingInfo` holds them — the path, backend, schema version and git revision, and for a
bag also the message count of every topic, the sim's done manifest (stop reason, real-time late
steps and largest lag, control steps) and the ``controller.mode`` changes of /parameter_events.
:func:`read_recording` returns both; :func:`load_recording` only the record. A core flight's bag
(``ea_bringup.flight``) is read like a graph's; its ``ea_run_config`` says ``backend: core``.

A bag is read in one pass over its messages (``ea_bag.read_bag_once``): a summary-only probe first
gives the run configuration (its namespace names the topics), then one indexed read returns every
wanted topic's payloads, the counts and the metadata together. The fixed-layout topics are decoded in
bulk (``ea_bag.codec``); the controller's diagnostics (DiagnosticArray of KeyValue strings) by
:func:`decode_controller_diagnostics`, and the few /parameter_events messages with mcap-ros2-support's
decoder, from the definition the bag's own schema holds. A bag whose recorder died (no MCAP summary) is
refused unless ``tolerate_truncation``; then it is read record by record, once, up to its last complete
chunk. A complete bag that cannot be read (a corrupt chunk, a payload or a topic type that is not what the
stack records) raises RecordingError naming the bag, the topic or chunk and what is wrong.

Bags of schema 1 (no ``schema_version`` in ``ea_run_config``: absolute topic names, wall-clock MCAP log
times, a manifest on /sim/step every step and a done manifest without control-step count) are read
alike: rows come from the header stamps, never from log times, only the done manifest counts, and its
control steps are the control instants of the steps it flew.
"""

from __future__ import annotations

import dataclasses
import gc
import json
import struct
import zipfile
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path
from typing import Any, NamedTuple, TypedDict

import numpy as np
from ea_bag import BagContents, BagError, bag_is_complete, read_bag_once
from ea_bag.arrays import topic_arrays
from ea_bag.codec import DIAGNOSTICS_TYPE, decode_diagnostics_many
from ea_bag.constants import RUN_CONFIG_METADATA_NAME
from ea_bag.interfaces import message_definition
from ea_controller.diagnostics import D_EA, DIAGNOSTIC_KEYS, DIAGNOSTICS_SIZE, FLAG_KEYS, diagnostics_vector
from ea_flight.flight_config import FlightConfig, config_from_params_text
from ea_flight.record import RECORD_SCHEMA_VERSION, Backend, FlightRecord, RecordingError, find_recording
from ea_model.config import ConfigError
from ea_model.mixer import wrench_from_vector
from ea_model.reference_state import SETPOINT_SIZE
from ea_model.state import INPUT_DIM, ODOM_SIZE, STATE_DIM, states_from_odometry
from ea_ros.protocol import Manifest, decode_manifest, layouts, step_ns
from ea_ros.topics import (
    APPLIED_WRENCH,
    CMD,
    CONTROLLER_DIAGNOSTICS,
    GROUND_TRUTH,
    ODOM,
    PARAMETER_EVENTS,
    REFERENCE,
    SIM_STEP,
    Topic,
    resolve,
)

RECORD_TOPICS = (GROUND_TRUTH, ODOM, REFERENCE, CMD, CONTROLLER_DIAGNOSTICS, APPLIED_WRENCH, SIM_STEP, PARAMETER_EVENTS)
#: Topics a row needs (applied wrench is optional: u_act is NaN without it).
ROW_TOPICS = (GROUND_TRUTH, ODOM, REFERENCE, CMD, CONTROLLER_DIAGNOSTICS)
#: Parameters whose in-flight changes :func:`parameter_changes` reports.
TRACKED_PARAMETERS = ("controller.mode",)
PARAMETER_EVENT_TYPE = "rcl_interfaces/msg/ParameterEvent"
#: The ``ea_run_config`` entries a bag's FlightRecord keeps in its ``metadata`` (besides the backend).
RECORD_METADATA_KEYS = ("git_revision", "schema_version", "namespace")
#: What a bag without ``schema_version`` in its run configuration is (schema 2 added the key).
UNVERSIONED_BAG_SCHEMA = "1"


class RunConfig(TypedDict, total=False):
    """The bag's MCAP metadata record ``ea_run_config`` (a flat str -> str map), as far as reading it needs."""

    params_file_text: str  # the resolved params file of the flight
    git_revision: str
    schema_version: str  # absent in schema-1 bags
    namespace: str  # the graph's namespace ('' or absent: the root)
    backend: str  # a Backend value: 'core' in a core flight's bag (absent: a graph's recorder wrote it)


def run_config(metadata: dict[str, dict[str, str]]) -> RunConfig:
    """The ``ea_run_config`` fields of a bag's metadata records (those it has)."""
    record = metadata.get(RUN_CONFIG_METADATA_NAME, {})
    out: RunConfig = {}
    if "params_file_text" in record:
        out["params_file_text"] = record["params_file_text"]
    if "git_revision" in record:
        out["git_revision"] = record["git_revision"]
    if "schema_version" in record:
        out["schema_version"] = record["schema_version"]
    if "namespace" in record:
        out["namespace"] = record["namespace"]
    if "backend" in record:
        out["backend"] = record["backend"]
    return out


class Track(NamedTuple):
    """One topic's messages as arrays: sorted unique header stamps and each stamp's values."""

    stamps: np.ndarray  # (N,) int64 ns
    values: np.ndarray  # (N, width) float64


@dataclass(frozen=True)
class ParameterChange:
    """One changed parameter of a /parameter_events message; ``stamp_s`` is the node's clock (sim time)."""

    node: str
    name: str
    value: str
    stamp_s: float


@dataclass(frozen=True)
class RecordingInfo:
    """What a recording knows about itself beyond the FlightRecord's rows (read in the same pass).

    ``message_counts``, ``manifest`` and ``parameter_changes`` exist in bags only (None / None / () for a
    record file); ``manifest`` is also None for a bag whose sim never published its done manifest.
    """

    path: Path  # the bag directory or the record file (record.zip)
    backend: Backend
    schema_version: str  # bag: ea_run_config schema_version; record file: its record schema version
    git_revision: str
    message_counts: dict[str, int] | None = None  # messages per topic (every channel of the bag)
    manifest: Manifest | None = None  # the sim's done manifest
    parameter_changes: tuple[ParameterChange, ...] = ()  # changes of TRACKED_PARAMETERS, in bag order
    complete: bool = True  # False: a bag without MCAP summary, read up to its last complete chunk


def read_recording(path: Path | str, *, tolerate_truncation: bool = False) -> tuple[FlightRecord, RecordingInfo]:
    """(FlightRecord, RecordingInfo) of a run dir, bag dir or record file (see the module docstring)."""
    found = find_recording(path)
    if found.is_file():
        return read_record_file(found)
    return read_bag_recording(found, tolerate_truncation=tolerate_truncation)


def load_recording(path: Path | str, *, tolerate_truncation: bool = False) -> FlightRecord:
    """The FlightRecord of a run dir, bag dir or record file."""
    return read_recording(path, tolerate_truncation=tolerate_truncation)[0]


def read_record_file(path: Path | str) -> tuple[FlightRecord, RecordingInfo]:
    """(FlightRecord, RecordingInfo) of a core run's record file (``ea_flight.record``)."""
    path = Path(path)
    try:
        record = FlightRecord.load(path)
        with zipfile.ZipFile(path) as archive:  # the small info.json entry only, for the schema version
            version = str(json.loads(archive.read("info.json")).get("schema_version", RECORD_SCHEMA_VERSION))
    except (OSError, ValueError, KeyError, zipfile.BadZipFile) as err:
        raise RecordingError(f"{path}: not a readable flight record ({err})") from err
    info = RecordingInfo(path=path, backend=Backend(record.metadata.get("backend", Backend.CORE.value)),
                         schema_version=version, git_revision=record.metadata.get("git_revision", "unrecorded"))
    return record, info


@lru_cache(maxsize=16)
def _config_of_text(text: str) -> FlightConfig:
    return config_from_params_text(text, "stored run configuration")


def stored_config(params_text: str, source: str) -> FlightConfig:
    """The FlightConfig of a recording's resolved params file text (parsed once per text and process);
    ConfigError naming ``source`` if the text is missing or invalid."""
    if not params_text:
        raise ConfigError(f"{source}: no resolved params file stored (params_file_text is empty)")
    try:
        return _config_of_text(params_text)
    except ConfigError:
        return config_from_params_text(params_text, source)  # raises again, naming the recording


def record_from_bag(bag_dir: Path | str, *, tolerate_truncation: bool = False) -> FlightRecord:
    """The FlightRecord of a graph run's bag (one pass over the file)."""
    return read_bag_recording(bag_dir, tolerate_truncation=tolerate_truncation)[0]


@contextmanager
def _cyclic_gc_paused() -> Iterator[None]:
    """Pause Python's cyclic garbage collector (reference counting still frees everything): reading a bag
    allocates ~10^5 small acyclic containers (ea_bag's per-message tuples), and each batch of them would make
    the collector traverse the young heap for nothing (~10 % of reading a 20 s bag)."""
    enabled = gc.isenabled()
    gc.disable()
    try:
        yield
    finally:
        if enabled:
            gc.enable()


def read_bag_recording(bag_dir: Path | str, *, tolerate_truncation: bool = False
                       ) -> tuple[FlightRecord, RecordingInfo]:
    """(FlightRecord, RecordingInfo) of a run's bag (graph or core), from one pass over its messages."""
    with _cyclic_gc_paused():
        return _read_bag_recording(Path(bag_dir), tolerate_truncation)


def _read_bag_recording(bag_dir: Path, tolerate_truncation: bool) -> tuple[FlightRecord, RecordingInfo]:
    contents, names = _read_bag(bag_dir, tolerate_truncation)
    stored = run_config(contents.metadata)
    params_text = stored.get("params_file_text", "")
    try:
        dt = stored_config(params_text, str(bag_dir)).settings.dt
    except ConfigError as err:
        raise RecordingError(f"{bag_dir}: bag has no usable run configuration ({err})") from err
    wire = layouts()
    tracks: dict[str, Track] = {}  # relative topic name -> its track
    for topic in (GROUND_TRUTH, ODOM, REFERENCE, CMD, APPLIED_WRENCH):
        if contents.messages.get(names[topic.name]):
            _log, stamps, values = topic_arrays(contents, names[topic.name], wire[topic.name])
            tracks[topic.name] = _last_per_stamp(stamps, values)
    diagnostics_topic = names[CONTROLLER_DIAGNOSTICS.name]
    if contents.messages.get(diagnostics_topic):
        _check_type(contents, diagnostics_topic, DIAGNOSTICS_TYPE)
        try:
            stamps, values = decode_controller_diagnostics([m[2] for m in contents.messages[diagnostics_topic]])
        except (BagError, ValueError) as err:
            raise _undecodable(bag_dir, diagnostics_topic, err) from err
        tracks[CONTROLLER_DIAGNOSTICS.name] = _last_per_stamp(stamps, values)
    record = _rows(tracks, dt, bag_dir)
    schema_version = stored.get("schema_version") or UNVERSIONED_BAG_SCHEMA
    manifest = _done_manifest(contents, names[SIM_STEP.name], bag_dir)
    if manifest is not None and schema_version == UNVERSIONED_BAG_SCHEMA and not manifest.control_steps:
        period = stored_config(params_text, str(bag_dir)).controller.period_steps  # schema 1 did not count them
        manifest = dataclasses.replace(manifest, control_steps=-(-manifest.steps // period))
    events_topic = names[PARAMETER_EVENTS.name]
    changes: tuple[ParameterChange, ...] = ()
    if contents.messages.get(events_topic):
        _check_type(contents, events_topic, PARAMETER_EVENT_TYPE)
        try:
            schema = contents.schemas.get(events_topic)
            changes = parameter_changes([m[2] for m in contents.messages[events_topic]],
                                        namespace=stored.get("namespace", ""),
                                        definition=None if schema is None else schema.decode("utf-8"))
        except ValueError as err:
            raise _undecodable(bag_dir, events_topic, err) from err
    record.params_text = params_text
    record.stopped_reason = manifest.reason if manifest is not None else ""
    raw = contents.metadata.get(RUN_CONFIG_METADATA_NAME, {})
    try:
        backend = Backend(stored.get("backend", Backend.GRAPH.value))
    except ValueError as err:
        raise RecordingError(f"{bag_dir}: ea_run_config backend {stored.get('backend')!r} is not one of "
                             f"{', '.join(b.value for b in Backend)}") from err
    record.metadata = {"backend": backend.value, **{k: v for k, v in raw.items() if k in RECORD_METADATA_KEYS}}
    info = RecordingInfo(path=bag_dir, backend=backend, schema_version=schema_version,
                         git_revision=stored.get("git_revision", "unrecorded"),
                         message_counts=dict(contents.counts), manifest=manifest, parameter_changes=changes,
                         complete=contents.complete)
    return record, info


def _undecodable(bag_dir: Path, topic: str, detail: object) -> RecordingError:
    """The error of a payload that does not decode as its topic's type (``detail``: which one and why)."""
    return RecordingError(f"{bag_dir}: topic {topic!r} holds a payload that is not a valid message of its type: "
                          f"{detail}")


def _done_manifest(contents: BagContents, topic: str, bag_dir: Path) -> Manifest | None:
    """The last done manifest on the sim's step topic (None if there is none: the sim did not finish)."""
    messages = contents.messages.get(topic, [])
    if messages:
        _check_type(contents, topic, DIAGNOSTICS_TYPE)
    manifest = None
    for index, (_log_time, _publish_time, payload) in enumerate(messages):
        try:
            decoded = decode_manifest(payload)
        except (BagError, ValueError) as err:
            raise _undecodable(bag_dir, topic, f"message {index} of {len(messages)}: {err}") from err
        if decoded is not None:
            manifest = decoded
    return manifest


def _read_bag(bag_dir: Path, tolerate_truncation: bool) -> tuple[BagContents, dict[str, str]]:
    """The bag's contents (wanted topics only, when it is complete) and {relative name: bag topic name}."""
    files = sorted(bag_dir.glob("*.mcap"))
    source = files[0] if len(files) == 1 else bag_dir  # one file (what we record): read it without metadata.yaml
    try:
        probe = read_bag_once(source, ())  # summary and metadata records only: no chunk is read
    except BagError as err:
        if bag_is_complete(source):
            raise RecordingError(f"{bag_dir}: unreadable bag: {err}") from err
        if not tolerate_truncation:
            raise RecordingError(f"{bag_dir}: the bag is incomplete (its recorder did not close it: no MCAP "
                                 f"summary); make it whole first with: ./scripts/repair.py {bag_dir}") from err
        contents = read_bag_once(source, None, tolerate_truncation=True)  # one linear pass over everything
        return contents, _topic_names(contents.metadata)
    names = _topic_names(probe.metadata)
    try:
        return read_bag_once(source, tuple(names.values())), names
    except BagError as err:
        raise RecordingError(f"{bag_dir}: unreadable bag: {err}") from err


def _topic_names(metadata: dict[str, dict[str, str]]) -> dict[str, str]:
    """{relative topic name: the bag's topic name} of RECORD_TOPICS under the run's namespace."""
    namespace = run_config(metadata).get("namespace", "")
    return {topic.name: resolve(topic.name, namespace) for topic in RECORD_TOPICS}


def _check_type(contents: BagContents, topic: str, type_name: str) -> None:
    recorded = contents.types.get(topic)
    if recorded and recorded != type_name:
        raise RecordingError(f"{contents.bag_dir}: topic {topic!r} has type {recorded}, expected {type_name}")


def _last_per_stamp(stamps: np.ndarray, values: np.ndarray) -> Track:
    """The track of messages in bag order: sorted unique stamps, the values of each stamp's last message (a
    re-sent stamp counts once)."""
    if stamps.size < 2 or np.all(stamps[1:] > stamps[:-1]):  # the usual case: every stamp once, in order
        return Track(stamps, values)
    reversed_unique, first_from_end = np.unique(stamps[::-1], return_index=True)
    return Track(reversed_unique, values[len(stamps) - 1 - first_from_end])


def _rows(tracks: dict[str, Track], dt: float, bag_dir: Path) -> FlightRecord:
    """The FlightRecord of the stamps every row topic has (u_act NaN where /sim/applied_wrench is missing)."""
    stamps: np.ndarray | None = None
    for topic in ROW_TOPICS:
        present = tracks[topic.name].stamps if topic.name in tracks else np.empty(0, dtype=np.int64)
        if stamps is None or np.array_equal(stamps, present):
            stamps = present
        else:
            stamps = np.intersect1d(stamps, present, assume_unique=True)
    assert stamps is not None
    grid = step_ns(dt)
    off_grid = np.flatnonzero(stamps % grid)
    if off_grid.size:
        raise RecordingError(f"{bag_dir}: header.stamp = {int(stamps[off_grid[0]])} ns is not on the dt = {dt} s "
                             "grid (row topics must be stamped t_k = k dt)")

    def values(topic: Topic) -> np.ndarray:
        own_stamps, own_values = tracks[topic.name]
        if np.array_equal(own_stamps, stamps):  # the usual case: the topic has every row's stamp and no other
            return np.ascontiguousarray(own_values)
        return np.ascontiguousarray(own_values[np.searchsorted(own_stamps, stamps)])

    n = int(stamps.size)
    u_act = np.full((n, INPUT_DIM), np.nan)
    if APPLIED_WRENCH.name in tracks:
        wrench_stamps, wrench_values = tracks[APPLIED_WRENCH.name]
        where = np.minimum(np.searchsorted(wrench_stamps, stamps), max(wrench_stamps.size - 1, 0))
        found = wrench_stamps[where] == stamps
        u_act[found] = wrench_from_vector(wrench_values[where[found]])
    return FlightRecord(
        dt=dt,
        step=(stamps // grid).astype(np.int64),
        x_true=np.ascontiguousarray(states_from_odometry(values(GROUND_TRUTH)) if n else np.empty((0, STATE_DIM))),
        odometry=values(ODOM) if n else np.empty((0, ODOM_SIZE)),
        setpoint=values(REFERENCE) if n else np.empty((0, SETPOINT_SIZE)),
        u_cmd=np.ascontiguousarray(wrench_from_vector(values(CMD))) if n else np.empty((0, INPUT_DIM)),
        u_act=u_act,
        diagnostics=values(CONTROLLER_DIAGNOSTICS) if n else np.empty((0, DIAGNOSTICS_SIZE)),
    )


# ------------------------------------------------------------------------------------ controller/diagnostics


#: The KeyValue keys of controller/diagnostics in the order ``ea_ros.protocol.encode_controller_diagnostics``
#: writes them: the float keys with ``mode`` third, then the flags.
ENCODED_KEYS = (*(key for key, _ in DIAGNOSTIC_KEYS[:2]), "mode", *(key for key, _ in DIAGNOSTIC_KEYS[2:]),
                *(key for key, _ in FLAG_KEYS))


def decode_controller_diagnostics(payloads: Sequence[bytes]) -> tuple[np.ndarray, np.ndarray]:
    """(stamps (N,) int64 ns, diagnostics vectors (N, 15)) of controller/diagnostics payloads.

    Same result as ``ea_ros.protocol.diagnostics_vector`` of ``ea_bag.codec.decode_diagnostics`` on each
    payload, in bulk: the CDR of every payload is walked in lockstep with numpy (:class:`_CdrCursor`), which
    finds each KeyValue's strings, and numpy parses the value strings (its string to float64 cast rounds
    correctly, like ``float()``; tested). Payloads in another layout (keys missing, reordered or added: an
    older or foreign bag) fall back to the per-message decoder.
    """
    n = len(payloads)
    if n == 0:
        return np.empty(0, dtype=np.int64), np.empty((0, DIAGNOSTICS_SIZE))
    fast = _decode_diagnostics_bulk(payloads)
    if fast is not None:
        return fast
    stamps, rows = decode_diagnostics_many(list(payloads))
    return stamps, np.array([diagnostics_vector(row) for row in rows]).reshape(n, DIAGNOSTICS_SIZE)


_WORD = np.dtype("<u4")
_HEADER_WORDS = 1  # the encapsulation (00 01: plain little-endian CDR, then two option bytes)


class _CdrCursor:
    """One read position in each of N CDR payloads, advanced in lockstep (numpy, no per-message loop).

    The payloads are joined with each one padded to a multiple of 4 bytes, so that CDR's 4-byte alignment
    (relative to each payload's start) is the buffer's and every aligned field is a whole uint32 word. A
    read past its payload's end clears that payload's ``ok`` (its values are then meaningless).
    """

    def __init__(self, payloads: Sequence[bytes]) -> None:
        sizes = np.fromiter(map(len, payloads), dtype=np.int64, count=len(payloads))
        padded = -(-sizes // 4)
        self.words = np.frombuffer(b"".join(p + bytes(-len(p) % 4) for p in payloads), dtype=_WORD)
        self.starts = np.cumsum(padded) - padded  # in words
        self.ends = self.starts * 4 + sizes  # in bytes
        self.position = (self.starts + _HEADER_WORDS) * 4  # in bytes
        self.ok = (sizes >= 4 * _HEADER_WORDS) & (self.word_at(self.starts * 4) & 0xFFFF == 0x0100)

    def word_at(self, positions: np.ndarray) -> np.ndarray:
        """The uint32 at each (aligned) byte position, as int64 (clipped to the buffer: check ``ok``)."""
        return np.take(self.words, positions >> 2, mode="clip").astype(np.int64)

    def align(self) -> None:
        """Skip the padding before the next 4-byte field."""
        self.position = -(-self.position // 4) * 4

    def u32(self) -> np.ndarray:
        """The next (aligned) uint32 of every payload."""
        self.align()
        self.ok &= self.position + 4 <= self.ends
        out = self.word_at(self.position)
        self.position = self.position + 4
        return out

    def skip(self, size: int) -> None:
        """Skip ``size`` bytes (e.g. a byte field)."""
        self.position = self.position + size
        self.ok &= self.position <= self.ends

    def string(self) -> tuple[np.ndarray, np.ndarray]:
        """(byte position, length with its NUL) of the next CDR string of every payload (its characters start
        on a word: right after the aligned length)."""
        length = self.u32()
        start = self.position
        self.position = start + length
        self.ok &= (length >= 1) & (self.position <= self.ends)
        return start, length

    def string_words(self, start: np.ndarray, length: np.ndarray, width: int) -> np.ndarray:
        """(N, width) words from each string's start, the bytes past the string (its NUL included) zeroed."""
        words = np.take(self.words, (start >> 2)[:, None] + np.arange(width), mode="clip")
        chars = words.view(np.uint8)  # (N, 4 width), little-endian: byte b of word w at 4 w + b
        chars[np.arange(4 * width) >= (length - 1)[:, None]] = 0
        return words

    def expect_string(self, text: bytes) -> None:
        """The next CDR string must be ``text``, followed by zero padding (``ok`` cleared where it is not)."""
        start, length = self.string()
        width = (len(text) + 4) // 4  # words of the characters and the NUL, padding included
        expected = np.frombuffer(text.ljust(4 * width, b"\x00"), dtype=_WORD)
        found = np.take(self.words, (start >> 2)[:, None] + np.arange(width), mode="clip")
        self.ok &= (length == len(text) + 1) & np.all(found == expected, axis=1)

    def text(self) -> np.ndarray:
        """(N,) the next CDR string of every payload, as numpy bytes (NUL and padding stripped; empty where the
        payload is not ``ok``)."""
        start, length = self.string()
        length = np.where(self.ok, length, 1)
        width = max(int(-(-length.max() // 4)), 1)
        return self.string_words(start, length, width).view(f"S{4 * width}")[:, 0]


def _decode_diagnostics_bulk(payloads: Sequence[bytes]) -> tuple[np.ndarray, np.ndarray] | None:
    """The fast path of :func:`decode_controller_diagnostics`; None unless every payload is a DiagnosticArray
    of one status whose KeyValues are exactly :data:`ENCODED_KEYS`, in order, with zero padding.

    The walk follows ``ea_bag.codec.encode_diagnostics``: header (stamp, frame_id), one status (level byte,
    name, message, hardware_id), the KeyValue sequence.
    """
    n = len(payloads)
    cursor = _CdrCursor(payloads)
    sec, nanosec = cursor.u32(), cursor.u32()  # header.stamp
    cursor.string()  # header.frame_id
    cursor.ok &= cursor.u32() == 1  # one DiagnosticStatus
    cursor.skip(1)  # level
    for _field in ("name", "message", "hardware_id"):
        cursor.string()
    cursor.ok &= cursor.u32() == len(ENCODED_KEYS)
    text: dict[str, np.ndarray] = {}
    for key in ENCODED_KEYS:
        cursor.expect_string(key.encode("ascii"))
        if not np.all(cursor.ok):
            return None
        text[key] = cursor.text()
    if not np.all(cursor.ok):
        return None
    stamps = sec.astype(np.int32).astype(np.int64) * 1_000_000_000 + nanosec  # sec is a signed int32
    out = np.empty((n, DIAGNOSTICS_SIZE))
    for key, index in DIAGNOSTIC_KEYS:
        out[:, index] = text[key].astype(np.float64)  # exact parse
    for key, index in FLAG_KEYS:
        out[:, index] = text[key] == b"true"
    out[:, D_EA] = text["mode"] == b"ea"
    return stamps, out


# ------------------------------------------------------------------------------------ /parameter_events


def _parameter_value_text(value: Any) -> str:  # mcap-ros2-support's dynamic messages are untyped
    """A ParameterValue as text: the string itself for strings, Python's str() of the value otherwise."""
    fields = {1: "bool_value", 2: "integer_value", 3: "double_value", 4: "string_value", 5: "byte_array_value",
              6: "bool_array_value", 7: "integer_array_value", 8: "double_array_value", 9: "string_array_value"}
    name = fields.get(int(value.type))
    if name is None:
        return ""
    return str(value.string_value) if name == "string_value" else str(getattr(value, name))


def parameter_changes(payloads: Sequence[bytes], names: Sequence[str] = TRACKED_PARAMETERS,
                      namespace: str | None = None, definition: str | None = None) -> tuple[ParameterChange, ...]:
    """The changes of the parameters ``names`` in rcl_interfaces/ParameterEvent CDR payloads (bag order).

    ``namespace``: keep only the events of nodes directly in it (``""``: the root namespace; None: every
    node). /parameter_events is one topic for the whole domain, so a bag of one vehicle also holds the
    events of the others.

    Decoded with mcap-ros2-support's dynamic decoder from ``definition`` (the text a rosbag2 schema holds: a
    bag's own; None: ``ea_bag.interfaces.message_definition``, which loads rosbags' type store); ValueError
    naming the message index for a payload it cannot decode.
    """
    if not payloads:
        return ()
    from mcap.records import Schema  # mcap (ea_bag's reader) and mcap-ros2-support's dynamic decoder: only bags
    from mcap_ros2.decoder import DecoderFactory  # with /parameter_events messages need them

    if definition is None:
        definition = message_definition(PARAMETER_EVENT_TYPE)
    schema = Schema(id=1, name=PARAMETER_EVENT_TYPE, encoding="ros2msg", data=definition.encode("utf-8"))
    decode = DecoderFactory().decoder_for("cdr", schema)
    assert decode is not None
    wanted = set(names)
    own = None if namespace is None else "/" + namespace.strip("/")
    out = []
    for index, payload in enumerate(payloads):
        try:
            event = decode(payload)
        except (struct.error, ValueError, IndexError, EOFError) as err:  # what mcap-ros2's CDR reader raises
            raise ValueError(f"message {index} of {len(payloads)} is not a {PARAMETER_EVENT_TYPE} "
                             f"({type(err).__name__}: {err})") from err
        if own is not None and (str(event.node).rsplit("/", 1)[0] or "/") != own:
            continue
        stamp_s = int(event.stamp.sec) + int(event.stamp.nanosec) * 1e-9
        out += [ParameterChange(str(event.node), str(p.name), _parameter_value_text(p.value), stamp_s)
                for p in event.changed_parameters if p.name in wanted]
    return tuple(out)


__all__ = [
    "RECORD_TOPICS",
    "TRACKED_PARAMETERS",
    "BagError",
    "ParameterChange",
    "RecordingError",
    "RecordingInfo",
    "decode_controller_diagnostics",
    "find_recording",
    "load_recording",
    "parameter_changes",
    "read_bag_recording",
    "read_record_file",
    "read_recording",
    "record_from_bag",
    "stored_config",
]
