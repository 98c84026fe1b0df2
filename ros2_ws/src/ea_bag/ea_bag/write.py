"""BagWriter: one rosbag2 Jazzy MCAP bag directory, written without the rosbag2 C++ stack.

What is written (see the package docstring for the whole format): MCAP header (profile ``ros2``),
one Schema per message type (``ros2msg`` definition), one Channel per topic (``cdr``; QoS offer and
type hash as channel metadata), messages (canonical CDR, log and publish time, sequence 0), the
``rosbag2`` metadata record (on open and on close) and the run configuration record, zstd chunks
with a full summary, and on close ``metadata.yaml`` in yaml-cpp's block style. Messages go in one by one
(:meth:`BagWriter.write`, ~5 µs each) or a whole flight's at once (:meth:`BagWriter.write_batch`: numpy-built
records, the same file), through :class:`ea_bag.mcap_writer.McapWriter`.
"""

from __future__ import annotations

import contextlib
import functools
import io
import json
import operator
import os
import re
import threading
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import SupportsIndex, SupportsInt, cast

import numpy as np
import yaml
from mcap.records import Channel, Message, Schema

from ea_bag.canonical import canonical_cdr
from ea_bag.constants import (
    DEFAULT_CHUNK_SIZE,
    DEFAULT_COMPRESSION_LEVEL,
    LIBRARY,
    MESSAGE_ENCODING,
    METADATA_VERSION,
    ROS_DISTRO,
    ROSBAG2_METADATA_NAME,
    RUN_CONFIG_METADATA_NAME,
    SCHEMA_ENCODING,
)
from ea_bag.errors import BagError, BagExistsError, BagNotWritableError, UnsupportedLayoutError
from ea_bag.interfaces import _cdr_plan, _split_type, message_definition, type_description_hash
from ea_bag.mcap_writer import MESSAGE_HEADER_SIZE, McapWriter, message_headers
from ea_bag.metadata import (
    BagMetadata,
    Duration,
    FileInformation,
    MetadataFile,
    QosProfile,
    QosTime,
    StartingTime,
    TopicMetadata,
    TopicWithMessageCount,
)

__all__ = ["DEFAULT_QOS_PROFILE", "BagWriter", "TopicBatch"]

# rosbag2 writes an empty bag's start time as time_point::max().
_EMPTY_BAG_START_NS = 2**63 - 1
_INFINITE_TIME = QosTime(sec=9223372036, nsec=854775807)  # RMW_DURATION_INFINITE as rosbag2 dumps it

#: The offer rosbag2 records for a publisher with rclpy's default QoS (as reported by the graph:
#: history/depth are not part of an offer, hence ``unknown``/0).
DEFAULT_QOS_PROFILE = QosProfile(
    history="unknown",
    depth=0,
    reliability="reliable",
    durability="volatile",
    deadline=_INFINITE_TIME.copy(),
    lifespan=_INFINITE_TIME.copy(),
    liveliness="automatic",
    liveliness_lease_duration=_INFINITE_TIME.copy(),
    avoid_ros_namespace_conventions=False,
)

QosOffer = Mapping[str, object]
"""A QoS offer as a caller gives it: any of the keys of :data:`DEFAULT_QOS_PROFILE` (policies by rmw name or as
enums, durations as ``{sec, nsec}``, nanoseconds or ``'infinite'``)."""
_QOS_POLICY_VALUES = {
    "history": ("system_default", "keep_last", "keep_all", "unknown"),
    "reliability": ("system_default", "reliable", "best_effort", "unknown", "best_available"),
    "durability": ("system_default", "transient_local", "volatile", "unknown", "best_available"),
    "liveliness": ("system_default", "automatic", "manual_by_topic", "unknown", "best_available"),
}
_QOS_TIME_KEYS = ("deadline", "lifespan", "liveliness_lease_duration")


# --------------------------------------------------------------------------------------------------
# YAML in yaml-cpp's block style (what rosbag2 writes)
# --------------------------------------------------------------------------------------------------

_PLAIN_RE = re.compile(r"^[A-Za-z0-9_./+-](?:[A-Za-z0-9_./+ -]*[A-Za-z0-9_./+-])?$")


def _yaml_scalar(value: object) -> str:
    """A scalar as yaml-cpp emits it: plain when it reads back as the same string, else double-quoted."""
    if value is None:
        return "~"
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        return repr(value)
    return _yaml_string(str(value))


@functools.lru_cache(maxsize=4096)
def _yaml_string(text: str) -> str:
    """A string as yaml-cpp emits it (cached: a bag's metadata repeats the same few strings per topic)."""
    if text and _PLAIN_RE.match(text) and not text.startswith("- "):
        try:
            if yaml.safe_load(text) == text:
                return text
        except yaml.YAMLError:
            pass
    return json.dumps(text, ensure_ascii=True)


def _yaml_lines(value: Mapping[str, object] | Sequence[object], indent: int) -> list[str]:
    """Block-style lines of a mapping or sequence at ``indent`` spaces."""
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


def _yaml_dump(value: Mapping[str, object] | Sequence[object]) -> str:
    """Like ``YAML::Dump`` of yaml-cpp: block style, no trailing newline."""
    if isinstance(value, Mapping | list | tuple) and len(value) == 0:
        return "{}" if isinstance(value, Mapping) else "[]"
    return "\n".join(_yaml_lines(value, 0))


# --------------------------------------------------------------------------------------------------
# QoS
# --------------------------------------------------------------------------------------------------


def _qos_time(key: str, value: object) -> QosTime:
    """A QoS duration as ``{sec, nsec}`` from ``{sec, nsec}``, nanoseconds or ``'infinite'``."""
    if isinstance(value, str) and value.lower() in ("infinite", "inf"):
        return _INFINITE_TIME.copy()
    if isinstance(value, Mapping):
        return QosTime(sec=int(value["sec"]), nsec=int(value["nsec"]))
    if isinstance(value, int) and not isinstance(value, bool) and value >= 0:
        return QosTime(sec=value // 1_000_000_000, nsec=value % 1_000_000_000)
    raise BagError(f"QoS {key}: expected {{sec, nsec}}, nanoseconds or 'infinite', got {value!r}")


def _qos_policy(key: str, value: object) -> str:
    """A QoS policy by its rmw name, lower-case, from a name or an enum member (rclpy's policies)."""
    text = str(getattr(value, "name", value)).lower()
    if text not in _QOS_POLICY_VALUES[key]:
        raise BagError(f"QoS {key}: {value!r} is not one of {_QOS_POLICY_VALUES[key]}")
    return text


def _qos_depth(value: object) -> int:
    """A QoS history depth as an integer."""
    if isinstance(value, str | SupportsInt):
        return int(value)
    raise BagError(f"QoS depth: expected an integer, got {value!r}")


def _normalize_qos(profile: QosOffer) -> QosProfile:
    """A full offer (every key of DEFAULT_QOS_PROFILE, in its order) from a partial one; policy names lower-case."""
    unknown = set(profile) - set(DEFAULT_QOS_PROFILE)
    if unknown:
        raise BagError(f"unknown QoS keys {sorted(unknown)}; known: {list(DEFAULT_QOS_PROFILE)}")
    merged: dict[str, object] = {**DEFAULT_QOS_PROFILE, **profile}
    return QosProfile(
        history=_qos_policy("history", merged["history"]),
        depth=_qos_depth(merged["depth"]),
        reliability=_qos_policy("reliability", merged["reliability"]),
        durability=_qos_policy("durability", merged["durability"]),
        deadline=_qos_time("deadline", merged["deadline"]),
        lifespan=_qos_time("lifespan", merged["lifespan"]),
        liveliness=_qos_policy("liveliness", merged["liveliness"]),
        liveliness_lease_duration=_qos_time("liveliness_lease_duration", merged["liveliness_lease_duration"]),
        avoid_ros_namespace_conventions=bool(merged["avoid_ros_namespace_conventions"]),
    )


def _qos_profiles(qos_profile: QosOffer | Sequence[QosOffer] | None) -> list[QosProfile]:
    """The list of offers recorded for a topic (one per publisher; rclpy's default offer if None)."""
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
    qos: list[QosProfile]
    type_hash: str
    canonicalize: bool = False  # walk payloads through canonical_cdr
    canonical_bytes: bool = False  # bytes written to this topic are canonical already: no walk
    count: int = 0


def _check_str_map(what: str, data: Mapping[str, str] | None) -> dict[str, str]:
    """A str -> str mapping, sorted by key; TypeError naming the offending entries otherwise."""
    if data is None:
        return {}
    if not isinstance(data, Mapping):
        raise TypeError(f"{what} must be a mapping of str to str, got {type(data).__name__}")
    bad = [(k, v) for k, v in data.items() if not isinstance(k, str) or not isinstance(v, str)]
    if bad:
        raise TypeError(f"{what} must map str to str; offending entries: {bad[:5]!r}")
    return {k: data[k] for k in sorted(data)}


def _message_type_name(message: object) -> str:
    """``pkg/msg/Type`` of an rclpy message object (from its class's module)."""
    cls = type(message)
    parts = cls.__module__.split(".")
    if len(parts) >= 2:
        return f"{parts[0]}/{parts[1]}/{cls.__name__}"
    return cls.__name__


@dataclass(frozen=True)
class TopicBatch:
    """Many messages of one topic for :meth:`BagWriter.write_batch`: canonical CDR payloads and their times.

    ``payloads``: an (N, size) uint8 array (fixed-size payloads, e.g. ``FixedLayout.encode_many``) or N
    ``bytes`` (e.g. ``encode_diagnostics``); written as given, so they must already be canonical CDR.
    ``log_times`` (N,) integer nanoseconds; ``publish_times`` defaults to them.
    """

    topic: str
    log_times: np.ndarray
    payloads: np.ndarray | Sequence[bytes]
    publish_times: np.ndarray | None = None

    def __len__(self) -> int:
        return len(self.log_times)


def _batch_records(batch: TopicBatch, channel_id: int) -> tuple[list[bytes | memoryview], np.ndarray]:
    """The whole MCAP Message records of a batch (header + payload, one per message) and their sizes."""
    n = len(batch)
    log_times = np.asarray(batch.log_times, dtype=np.int64)
    publish_times = log_times if batch.publish_times is None else np.asarray(batch.publish_times, dtype=np.int64)
    payloads = batch.payloads
    if isinstance(payloads, np.ndarray):
        if payloads.ndim != 2 or payloads.dtype != np.uint8 or payloads.shape[0] != n:
            raise BagError(f"topic {batch.topic}: payloads must be an ({n}, size) uint8 array, got "
                           f"{payloads.dtype} {payloads.shape}")
        width = MESSAGE_HEADER_SIZE + payloads.shape[1]
        rows = np.empty((n, width), dtype=np.uint8)
        rows[:, :MESSAGE_HEADER_SIZE] = message_headers(channel_id, log_times, publish_times, payloads.shape[1])
        rows[:, MESSAGE_HEADER_SIZE:] = payloads
        flat = rows.reshape(-1).data  # a memoryview over the rows, sliced per message without copies
        return [flat[i * width:(i + 1) * width] for i in range(n)], np.full(n, width, dtype=np.int64)
    if len(payloads) != n:
        raise BagError(f"topic {batch.topic}: {len(payloads)} payloads for {n} log times")
    sizes = np.fromiter(map(len, payloads), dtype=np.int64, count=n)
    heads = message_headers(channel_id, log_times, publish_times, sizes)
    records: list[bytes | memoryview] = [heads[i].tobytes() + bytes(payloads[i]) for i in range(n)]
    return records, sizes + MESSAGE_HEADER_SIZE


@dataclass
class _Stats:
    count: int = 0
    start: int | None = None
    end: int | None = None

    def add(self, log_time: int) -> None:
        self.count += 1
        self.start = log_time if self.start is None else min(self.start, log_time)
        self.end = log_time if self.end is None else max(self.end, log_time)

    def add_many(self, log_times: np.ndarray) -> None:
        low, high = int(log_times.min()), int(log_times.max())
        self.count += int(log_times.size)
        self.start = low if self.start is None else min(self.start, low)
        self.end = high if self.end is None else max(self.end, high)


def _check_time(what: str, value: object) -> int:
    """An integer number of nanoseconds in [0, 2**64); TypeError/ValueError naming ``what`` otherwise."""
    if type(value) is int and 0 <= value < 2**64:  # the usual case, without the protocol check (~5 µs)
        return value
    if isinstance(value, bool) or not isinstance(value, SupportsIndex):
        raise TypeError(f"{what} must be an integer number of nanoseconds, got {value!r}")
    nanoseconds = operator.index(value)
    if not 0 <= nanoseconds < 2**64:
        raise ValueError(f"{what} must be in [0, 2**64), got {nanoseconds}")
    return nanoseconds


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
        compression_level: int = DEFAULT_COMPRESSION_LEVEL,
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
                raise BagNotWritableError(f"cannot create bag directory {bag_dir}: {err.strerror or err}") from err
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
        self._writer = McapWriter(self._sink, chunk_size, compression_level)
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
        """Messages written so far per topic (every added topic, zero included)."""
        return {t.name: t.count for t in self._topics.values()}

    # -- writing ------------------------------------------------------------------------------------
    def _check_open(self) -> None:
        if self._closed:
            raise BagError(f"bag {self._dir} is closed")

    def add_topic(
        self,
        name: str,
        type_name: str,
        qos_profile: QosOffer | Sequence[QosOffer] | None = None,
        *,
        canonical: bool = False,
    ) -> None:
        """Declare a topic (``/odom``, ``nav_msgs/msg/Odometry``) before writing to it.

        ``qos_profile``: the offered QoS as a dict with any of the keys of
        :data:`DEFAULT_QOS_PROFILE` (policies by rmw name: ``reliable``, ``best_effort``,
        ``transient_local``, ...; durations as ``{sec, nsec}``, nanoseconds or ``'infinite'``),
        or a list of such dicts (one per publisher).  Default: rclpy's default offer.

        ``canonical=True``: CDR *bytes* written to this topic are canonical already (e.g. built by an
        :class:`ea_bag.codec.FixedLayout`), so they are stored without the canonicalization walk
        (the fast path at 1 kHz).  rclpy message objects written to it are still canonicalized,
        since rclpy's serializer leaves heap bytes in the padding.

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
                    name=type_name, encoding=SCHEMA_ENCODING, data=definition.encode("utf-8")
                )
                self._schemas[type_name] = schema_id
            type_hash = type_description_hash(type_name)
            canonicalize = self._canonicalize
            if canonicalize:
                pkg, _, msg_name = _split_type(type_name)
                try:
                    _cdr_plan(pkg, msg_name)
                except UnsupportedLayoutError:
                    canonicalize = False
            channel_metadata = {"offered_qos_profiles": _yaml_dump(qos), "topic_type_hash": type_hash}
            channel_id = self._writer.register_channel(
                topic=name, message_encoding=MESSAGE_ENCODING, schema_id=schema_id, metadata=channel_metadata
            )
            self._topics[name] = _Topic(name, type_name, channel_id, qos, type_hash, canonicalize, bool(canonical))

    def _add_raw_channel(self, schema: Schema | None, channel: Channel) -> None:
        """Copy a channel (and its schema) from another ros2 MCAP file (used by recover_bag)."""
        type_name = schema.name if schema is not None else ""
        schema_id = self._schemas.get(type_name, 0) if schema is not None else 0
        if schema is not None and type_name not in self._schemas:
            schema_id = self._writer.register_schema(name=schema.name, encoding=schema.encoding, data=schema.data)
            self._schemas[type_name] = schema_id
        try:
            loaded = yaml.safe_load(channel.metadata.get("offered_qos_profiles", "")) or []
        except yaml.YAMLError:
            loaded = []
        # the offers as the recorded file holds them (written by rosbag2 or by this writer): copied as they are
        qos = cast(list[QosProfile], loaded if isinstance(loaded, list) else [])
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
        message_or_bytes: object,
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
            from rclpy.serialization import serialize_message  # only for message objects (lazy: ROS-free import)

            data = serialize_message(message_or_bytes)
        log_time = _check_time("log_time_ns", log_time_ns)
        publish_time = log_time if publish_time_ns is None else _check_time("publish_time_ns", publish_time_ns)
        with self._lock:
            self._check_open()
            entry = self._topics.get(topic)
            if entry is None:
                raise BagError(f"unknown topic {topic!r} in bag {self._dir}; call add_topic() first")
            if msg_type is not None and msg_type != entry.type_name:
                raise TypeError(f"topic {topic} has type {entry.type_name}, got a {msg_type} message")
            if entry.canonicalize and not (entry.canonical_bytes and msg_type is None):
                data = canonical_cdr(entry.type_name, data)
            self._writer.add_message(
                channel_id=entry.channel_id,
                log_time=log_time,
                data=data,
                publish_time=publish_time,
                sequence=0,
            )
            entry.count += 1
            self._stats.add(log_time)

    def write_batch(self, batches: Sequence[TopicBatch]) -> None:
        """Record many messages of several topics at once, in log-time order (ties: batch order, then index).

        The file is the one :meth:`write` gives for the same messages written one by one in that order (bytes
        given as they are: see :class:`TopicBatch`), built with numpy: no per-message Python beyond one slice,
        so a whole flight (10^5 messages) takes a fraction of a second.
        """
        with self._lock:
            self._check_open()
            records: list[bytes | memoryview] = []
            sizes, channels, times = [], [], []
            written: list[tuple[_Topic, int]] = []
            for batch in batches:
                entry = self._topics.get(batch.topic)
                if entry is None:
                    raise BagError(f"unknown topic {batch.topic!r} in bag {self._dir}; call add_topic() first")
                n = len(batch)
                if n == 0:
                    continue
                log_times = np.asarray(batch.log_times, dtype=np.int64)
                if log_times.min() < 0:
                    raise ValueError(f"topic {batch.topic}: log_times must be >= 0 ns, got {int(log_times.min())}")
                batch_records, batch_sizes = _batch_records(batch, entry.channel_id)
                records += batch_records
                sizes.append(batch_sizes)
                channels.append(np.full(n, entry.channel_id, dtype=np.int64))
                times.append(log_times)
                written.append((entry, n))
            if not records:
                return
            all_times = np.concatenate(times)
            order = np.argsort(all_times, kind="stable")
            ordered = [records[i] for i in order.tolist()]
            self._writer.add_records(ordered, np.concatenate(sizes)[order], np.concatenate(channels)[order],
                                     all_times[order])
            for entry, n in written:
                entry.count += n
            self._stats.add_many(all_times)

    def _write_raw_message(self, topic: str, message: Message) -> None:
        """Copy a message record as it is (times and sequence kept; used by recover_bag)."""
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
    def _bag_metadata(self) -> BagMetadata:
        """The rosbag2_bagfile_information mapping (version 9) of what was written so far."""
        stats = self._stats
        start = stats.start if stats.start is not None else _EMPTY_BAG_START_NS
        duration = (stats.end - stats.start) if stats.start is not None and stats.end is not None else 0
        return BagMetadata(
            version=METADATA_VERSION,
            storage_identifier="mcap",
            duration=Duration(nanoseconds=duration),
            starting_time=StartingTime(nanoseconds_since_epoch=start),
            message_count=stats.count,
            topics_with_message_count=[
                TopicWithMessageCount(
                    topic_metadata=TopicMetadata(
                        name=t.name,
                        type=t.type_name,
                        serialization_format=MESSAGE_ENCODING,
                        offered_qos_profiles=t.qos,
                        type_description_hash=t.type_hash,
                    ),
                    message_count=t.count,
                )
                for t in self._topics.values()
            ],
            compression_format="",
            compression_mode="",
            relative_file_paths=[self._mcap_name],
            files=[
                FileInformation(
                    path=self._mcap_name,
                    starting_time=StartingTime(nanoseconds_since_epoch=start),
                    duration=Duration(nanoseconds=duration),
                    message_count=stats.count,
                )
            ],
            custom_data=self._custom_data or None,
            ros_distro=ROS_DISTRO,
        )

    def _write_rosbag2_record(self) -> None:
        self._writer.add_metadata(ROSBAG2_METADATA_NAME, {"serialized_metadata": _yaml_dump(self._bag_metadata())})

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
            text = _yaml_dump(MetadataFile(rosbag2_bagfile_information=self._bag_metadata()))
            tmp = self._dir / ".metadata.yaml.tmp"
            tmp.write_text(text, encoding="utf-8")
            os.replace(tmp, self._dir / "metadata.yaml")

    def __enter__(self) -> BagWriter:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
