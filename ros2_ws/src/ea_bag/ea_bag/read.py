"""Reading bags: everything in one pass (:func:`read_bag_once`), decoded messages (:func:`read_bag`), and
the thin helpers :func:`read_bag_metadata`, :func:`topic_message_counts`, :func:`bag_is_complete`.

No ROS runtime is needed: payloads stay CDR bytes (:func:`read_bag_once`; decode them with
:mod:`ea_bag.codec`) or are decoded by mcap-ros2-support's dynamic decoder (:func:`read_bag`).

A file whose writer died has no summary/footer.  It is read record by record up to the last
complete, CRC-valid chunk (what a killed :class:`~ea_bag.write.BagWriter` leaves); the functions
refuse it with :class:`BagError` unless told ``tolerate_truncation=True`` (the thin helpers always
tolerate it, as they did before).
"""

from __future__ import annotations

import io
import struct
import zlib
from collections import Counter
from collections.abc import Iterable, Iterator
from dataclasses import dataclass, field
from operator import itemgetter
from pathlib import Path
from typing import Any, BinaryIO

import yaml
import zstandard
from mcap.data_stream import ReadDataStream
from mcap.decoder import DecoderFactory as McapDecoderFactory
from mcap.exceptions import McapError
from mcap.reader import NonSeekingReader, make_reader
from mcap.records import Channel, Chunk, Footer, McapRecord, Message, Metadata, Schema, Statistics
from mcap.stream_reader import StreamReader
from mcap.summary import Summary

from ea_bag.errors import BagError

__all__ = [
    "BagContents",
    "bag_is_complete",
    "read_bag",
    "read_bag_metadata",
    "read_bag_once",
    "topic_message_counts",
]

_OP_SCHEMA, _OP_CHANNEL, _OP_MESSAGE, _OP_CHUNK, _OP_METADATA = 0x03, 0x04, 0x05, 0x06, 0x0C
_RECORD_HEAD = struct.Struct("<BQ")  # opcode, record length
_CHANNEL_ID = struct.Struct("<H")
_MESSAGE_HEAD = struct.Struct("<HIQQ")  # channel_id, sequence, log_time, publish_time
_MESSAGE_HEAD_SIZE = _MESSAGE_HEAD.size  # 22: the payload follows
#: What a torn or corrupt record raises: EndOfFile/InvalidMagic/limits (McapError), a CRC mismatch
#: (mcap's CRCValidationError is a ValueError), short header fields (struct.error), bad text
#: (UnicodeDecodeError is a ValueError), our own chunk checks (BagError), a bad zstd frame.
_UNREADABLE = (McapError, BagError, ValueError, struct.error, EOFError, zstandard.ZstdError)

DecodedMessage = Any
"""A message decoded by mcap-ros2-support (:func:`read_bag`): an instance of a class the decoder builds at run time
from the bag's schema (attribute access like the rclpy message), so no static type can describe it."""


# --------------------------------------------------------------------------------------------------
# Files of a bag
# --------------------------------------------------------------------------------------------------


def _bag_files(bag_dir: Path | str) -> list[Path]:
    """The .mcap files of a bag: those metadata.yaml lists, else every *.mcap; a .mcap path is itself."""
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


def _summary_of(stream: BinaryIO) -> tuple[bool, Summary | None]:
    """(file ends with a valid footer and readable summary, that summary or None if it has none)."""
    try:
        return True, make_reader(stream).get_summary()
    except Exception:  # no footer at the end: the writer did not finish the file
        return False, None
    finally:
        stream.seek(0)


def _is_complete(stream: BinaryIO) -> bool:
    """True if the file ends with a valid footer and its summary (if it has one) is readable."""
    return _summary_of(stream)[0]


def bag_is_complete(bag_dir: Path | str) -> bool:
    """True if every file of the bag has its MCAP summary/footer (its writer closed it)."""
    for path in _bag_files(bag_dir):
        with open(path, "rb") as stream:
            if not _is_complete(stream):
                return False
    return True


# --------------------------------------------------------------------------------------------------
# One pass: BagContents
# --------------------------------------------------------------------------------------------------


@dataclass
class BagContents:
    """What one pass over a bag gives: completeness, metadata records, per-topic counts and types,
    and the raw CDR messages of the wanted topics.

    ``messages[topic]`` is ``[(log_time_ns, publish_time_ns, payload)]`` in log-time order (ties in
    file order), for every wanted topic (empty list if the bag has none of it).  ``counts``,
    ``types`` and ``schemas`` (the schema's data: the message definition the bag was written with, e.g.
    for mcap-ros2-support's decoder) cover every channel of the bag, wanted or not (topic with no
    schema: type ``''``, no entry in ``schemas``).
    """

    bag_dir: Path
    complete: bool  # MCAP summary/footer present (in every file)
    metadata: dict[str, dict[str, str]]  # MCAP metadata records by name (last wins)
    counts: dict[str, int]  # messages per topic (every channel, 0 included)
    types: dict[str, str]  # topic -> 'pkg/msg/Type'
    messages: dict[str, list[tuple[int, int, bytes]]]  # wanted topic -> [(log_time, publish_time, payload)]
    schemas: dict[str, bytes] = field(default_factory=dict)  # topic -> its schema's data (ros2msg definition)


class _Pass:
    """Accumulates one bag's contents over its files (channel ids are per file, topics are not)."""

    def __init__(self, wanted: set[str] | None) -> None:
        self.wanted = wanted
        self.metadata: dict[str, dict[str, str]] = {}
        self.counts: dict[str, int] = {}
        self.types: dict[str, str] = {}
        self.schema_data: dict[str, bytes] = {}
        self.messages: dict[str, list[tuple[int, int, bytes]]] = {t: [] for t in sorted(wanted or ())}
        self._zstd = zstandard.ZstdDecompressor()
        self.new_file()

    def new_file(self) -> None:
        self.schemas: dict[int, Schema] = {}
        self.topic_of: dict[int, str] = {}  # channel id -> topic (this file)

    # -- channels -----------------------------------------------------------------------------------
    def add_schema(self, schema: Schema) -> None:
        self.schemas[schema.id] = schema

    def wants(self, topic: str) -> bool:
        return self.wanted is None or topic in self.wanted

    def add_channel(self, channel: Channel) -> None:
        if channel.id in self.topic_of:
            return
        topic = channel.topic
        self.topic_of[channel.id] = topic
        self.counts.setdefault(topic, 0)
        schema = self.schemas.get(channel.schema_id)
        self.types.setdefault(topic, schema.name if schema is not None else "")
        if schema is not None:
            self.schema_data.setdefault(topic, bytes(schema.data))
        if self.wanted is None:
            self.messages.setdefault(topic, [])

    def wanted_lists(self) -> dict[int, list[tuple[int, int, bytes]]]:
        """Channel id -> a fresh list, for the wanted channels known now (filled per chunk, then merged)."""
        return {cid: [] for cid, topic in self.topic_of.items() if self.wants(topic)}

    def merge(self, found: dict[int, list[tuple[int, int, bytes]]], counted: Counter[int] | None) -> None:
        """Add a chunk's messages (per channel) and counts to the topics."""
        for cid, items in found.items():
            if items:
                self.messages[self.topic_of[cid]].extend(items)
        if counted is not None:
            for cid, n in counted.items():
                topic = self.topic_of.get(cid)
                if topic is not None:
                    self.counts[topic] += n

    # -- chunks -------------------------------------------------------------------------------------
    def chunk_records(self, chunk: Chunk) -> bytes:
        """The decompressed, CRC-checked records of a chunk (BagError if it is torn or corrupt)."""
        if chunk.compression == "zstd":
            try:
                data = self._zstd.decompress(chunk.data, max_output_size=chunk.uncompressed_size)
            except zstandard.ZstdError as err:
                raise BagError(f"chunk does not decompress: {err}") from err
        elif chunk.compression == "lz4":
            try:
                import lz4.frame  # optional, like mcap's own reader
            except ImportError as err:
                raise BagError("chunk is lz4-compressed and the lz4 package is not installed") from err
            data = lz4.frame.decompress(chunk.data)
        elif chunk.compression == "":
            data = chunk.data
        else:
            raise BagError(f"chunk compression {chunk.compression!r} is not one of 'zstd', 'lz4', ''")
        if len(data) != chunk.uncompressed_size:
            raise BagError(f"chunk holds {len(data)} bytes, its header says {chunk.uncompressed_size}")
        if chunk.uncompressed_crc != 0 and zlib.crc32(data) != chunk.uncompressed_crc:
            raise BagError("chunk CRC mismatch")
        return data

    def scan_chunk(self, data: bytes, *, count: bool) -> None:
        """Messages (and, if ``count``, schema/channel definitions and message counts) of a chunk's records.

        The hot loop of bag reading: only the wanted channels' payloads are sliced out; the other
        messages cost one header unpack.  Nothing is kept if the chunk turns out malformed.
        """
        found = self.wanted_lists()
        cids: list[int] = []
        new_schemas: list[Schema] = []
        new_channels: list[Channel] = []
        head, channel_id, message_head = _RECORD_HEAD.unpack_from, _CHANNEL_ID.unpack_from, _MESSAGE_HEAD.unpack_from
        get, note = found.get, cids.append
        pos, end = 0, len(data)
        try:
            while pos < end:
                opcode, length = head(data, pos)
                start = pos + 9
                pos = start + length
                if pos > end:
                    raise BagError("record runs past the end of its chunk")
                if opcode == _OP_MESSAGE:
                    (cid,) = channel_id(data, start)
                    if count:
                        note(cid)
                    items = get(cid)
                    if items is not None:
                        _cid, _seq, log_time, publish_time = message_head(data, start)
                        items.append((log_time, publish_time, data[start + _MESSAGE_HEAD_SIZE : pos]))
                elif count and opcode == _OP_SCHEMA:
                    new_schemas.append(Schema.read(ReadDataStream(io.BytesIO(data[start:pos]))))
                elif count and opcode == _OP_CHANNEL:
                    channel = Channel.read(ReadDataStream(io.BytesIO(data[start:pos])))
                    new_channels.append(channel)
                    if self.wants(channel.topic) and channel.id not in self.topic_of:
                        found.setdefault(channel.id, [])
        except (struct.error, McapError, ValueError) as err:
            raise BagError(f"malformed record in chunk: {err}") from err
        for schema in new_schemas:
            self.add_schema(schema)
        for channel in new_channels:
            self.add_channel(channel)
        self.merge(found, Counter(cids) if count else None)

    def add_message(self, message: Message, *, count: bool) -> None:
        """A message record outside chunks (unchunked files)."""
        topic = self.topic_of.get(message.channel_id)
        if topic is None:
            return
        if count:
            self.counts[topic] += 1
        if topic in self.messages:
            self.messages[topic].append((message.log_time, message.publish_time, bytes(message.data)))

    # -- the two ways through a file ---------------------------------------------------------------
    def read_indexed(self, stream: BinaryIO, summary: Summary, statistics: Statistics) -> None:
        """Complete file with summary: counts from the statistics, metadata and wanted chunks by index."""
        for schema in summary.schemas.values():
            self.add_schema(schema)
        for channel in summary.channels.values():
            self.add_channel(channel)
        for cid, n in statistics.channel_message_counts.items():
            topic = self.topic_of.get(cid)
            if topic is not None:
                self.counts[topic] += n
        for metadata_index in sorted(summary.metadata_indexes, key=lambda m: m.offset):
            stream.seek(metadata_index.offset)
            opcode, _length = _RECORD_HEAD.unpack(stream.read(_RECORD_HEAD.size))
            if opcode != _OP_METADATA:
                raise BagError(f"metadata index points at offset {metadata_index.offset}, which is not a metadata "
                               "record")
            record = Metadata.read(ReadDataStream(stream))
            self.metadata[record.name] = dict(record.metadata)
        wanted_ids = {cid for cid, topic in self.topic_of.items() if topic in self.messages}
        if not wanted_ids:
            return
        already = {topic: len(items) for topic, items in self.messages.items()}  # from earlier files
        for index in sorted(summary.chunk_indexes, key=lambda c: c.chunk_start_offset):
            offsets = index.message_index_offsets
            if offsets and wanted_ids.isdisjoint(offsets):
                continue  # without message indexes, membership is unknown: read the chunk
            where = f"chunk at offset {index.chunk_start_offset}"
            stream.seek(index.chunk_start_offset)
            opcode, length = _RECORD_HEAD.unpack(stream.read(_RECORD_HEAD.size))
            if opcode != _OP_CHUNK or _RECORD_HEAD.size + length != index.chunk_length:
                raise BagError(f"{where}: the chunk index points at a record with opcode 0x{opcode:02x} of {length} "
                               f"bytes, not at its chunk (opcode 0x{_OP_CHUNK:02x}, "
                               f"{index.chunk_length - _RECORD_HEAD.size} bytes)")
            try:
                try:
                    chunk = Chunk.read(ReadDataStream(stream))
                except _UNREADABLE as err:
                    raise BagError(f"malformed chunk record ({type(err).__name__}: {err})") from err
                if (chunk.compression, chunk.uncompressed_size) != (index.compression, index.uncompressed_size):
                    raise BagError(f"compression {chunk.compression!r}, {chunk.uncompressed_size} bytes "
                                   f"uncompressed; its index says {index.compression!r}, {index.uncompressed_size}")
                self.scan_chunk(self.chunk_records(chunk), count=False)
            except _UNREADABLE as err:
                raise BagError(f"{where}: {err}") from err
        stated: Counter[str] = Counter()  # a chunk missing from the index would otherwise be lost silently
        for cid in wanted_ids & set(statistics.channel_message_counts):
            stated[self.topic_of[cid]] += statistics.channel_message_counts[cid]
        for topic, n in sorted(stated.items()):
            found = len(self.messages[topic]) - already[topic]
            if found != n:
                raise BagError(f"topic {topic!r}: its chunks hold {found} messages, the summary's statistics "
                               f"count {n}")

    def read_linear(self, stream: BinaryIO, *, strict: bool) -> bool:
        """Every record in file order (counting messages); True if the footer was reached.

        ``strict``: an unreadable record raises BagError; otherwise reading stops there (torn tail).
        """
        records = StreamReader(stream, emit_chunks=True, validate_crcs=True).records
        while True:
            try:
                record = next(records)
                if isinstance(record, Chunk):
                    self.scan_chunk(self.chunk_records(record), count=True)
                elif isinstance(record, Message):
                    self.add_message(record, count=True)
                elif isinstance(record, Schema):
                    self.add_schema(record)
                elif isinstance(record, Channel):
                    self.add_channel(record)
                elif isinstance(record, Metadata):
                    self.metadata[record.name] = dict(record.metadata)
                elif isinstance(record, Footer):
                    return True
            except StopIteration:
                return False
            except _UNREADABLE as err:
                if strict:
                    raise BagError(f"unreadable record: {err}") from err
                return False


def read_bag_once(
    bag_dir: Path | str, topics: Iterable[str] | None = None, *, tolerate_truncation: bool = False
) -> BagContents:
    """Read a bag in one pass per file: completeness, metadata records, counts, types and raw messages.

    ``topics``: the topics whose payloads to return (None: all; ``()``: none, e.g. for counts and
    metadata only).  Each file is opened once.  A complete file is read through its summary: counts
    from the statistics record, metadata records and only the chunks holding wanted channels (by
    the chunk indexes).  A file without summary/footer raises :class:`BagError` unless
    ``tolerate_truncation``; then it is read record by record up to the first torn or corrupt record
    (CRC-checked) and the counts are those of the messages read.
    """
    if isinstance(topics, str):
        raise TypeError(f"topics must be an iterable of topic names, not the string {topics!r}")
    state = _Pass(None if topics is None else set(topics))
    complete = True
    for path in _bag_files(bag_dir):
        state.new_file()
        with open(path, "rb") as stream:
            has_footer, summary = _summary_of(stream)
            if not has_footer and not tolerate_truncation:
                raise BagError(
                    f"{path} is incomplete: no MCAP footer/summary (the writer did not close it); use "
                    "recover_bag() or read_bag_once(..., tolerate_truncation=True)"
                )
            try:
                if not has_footer:
                    complete = False
                    state.read_linear(stream, strict=False)
                elif (
                    summary is not None
                    and summary.statistics is not None
                    and (summary.chunk_indexes or summary.statistics.message_count == 0)
                ):
                    state.read_indexed(stream, summary, summary.statistics)
                else:  # complete, but no summary/statistics/chunk indexes to go by
                    state.read_linear(stream, strict=True)
            except _UNREADABLE as err:
                raise BagError(f"{path}: {err}") from err
    by_log_time = itemgetter(0)
    for items in state.messages.values():
        items.sort(key=by_log_time)  # stable: ties keep file order; linear time when already sorted
    return BagContents(
        bag_dir=Path(bag_dir),
        complete=complete,
        metadata=state.metadata,
        counts=state.counts,
        types=state.types,
        messages=state.messages,
        schemas=state.schema_data,
    )


def read_bag_metadata(bag_dir: Path | str) -> dict[str, dict[str, str]]:
    """MCAP metadata records by name (``ea_run_config``, ``rosbag2``, ...); the last one of a name wins.

    Files without summary are scanned up to the last readable record.
    """
    return read_bag_once(bag_dir, (), tolerate_truncation=True).metadata


def topic_message_counts(bag_dir: Path | str) -> dict[str, int]:
    """Messages per topic (every channel, zero included), from the MCAP statistics record.

    Files without summary are counted by scanning them up to the last readable record.
    """
    return read_bag_once(bag_dir, (), tolerate_truncation=True).counts


# --------------------------------------------------------------------------------------------------
# Decoded messages (mcap-ros2-support dynamic objects)
# --------------------------------------------------------------------------------------------------


def _decoder_factories() -> list[McapDecoderFactory]:
    """mcap-ros2-support's decoder of ros2msg/cdr messages."""
    from mcap_ros2.decoder import DecoderFactory  # ~35 ms to import, and only read_bag decodes messages

    return [DecoderFactory()]


def read_bag(
    bag_dir: Path | str, *, tolerate_truncation: bool = False, topics: Iterable[str] | None = None
) -> Iterator[tuple[str, str, int, DecodedMessage]]:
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
                    topics=None if selected is None else sorted(selected), log_time_order=True
                ):
                    yield channel.topic, schema.name if schema else "", message.log_time, decoded
                continue
            if not tolerate_truncation:
                raise BagError(
                    f"{path} is incomplete: no MCAP footer/summary (the writer did not close it); use "
                    "recover_bag() or read_bag(..., tolerate_truncation=True)"
                )
            non_seeking = NonSeekingReader(stream, decoder_factories=_decoder_factories())
            decoded_iter = non_seeking.iter_decoded_messages(log_time_order=False)
            while True:
                try:
                    schema, channel, message, decoded = next(decoded_iter)
                except StopIteration:
                    break
                except Exception:  # truncated/corrupt tail: stop at the last readable record
                    break
                if selected is None or channel.topic in selected:
                    yield channel.topic, schema.name if schema else "", message.log_time, decoded


def _scan_records(stream: BinaryIO) -> Iterator[McapRecord]:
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
