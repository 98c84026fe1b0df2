"""McapWriter: the MCAP writer of :class:`ea_bag.write.BagWriter`, byte for byte mcap-python's ``mcap.writer.Writer``.

Why not mcap-python's own writer: it builds a ``Message`` object and walks four Python calls per message
(~20 µs each), which is more than a core flight's step. This one writes the same records in the same
order — the same file, byte for byte, for the same calls (tested against ``mcap.writer.Writer``) — with
one ``struct`` pack per message (:meth:`McapWriter.add_message`) and, for whole flights, none at all
(:meth:`McapWriter.add_records`: message records built by the caller with numpy, joined per chunk).

What is written (the configuration BagWriter uses, fixed here): the magic and a Header; Schema and
Channel records inside the chunk being filled when registered; messages in zstd chunks (level
``compression_level``; mcap-python's is 3) that close once their uncompressed records pass ``chunk_size``,
each chunk followed by one MessageIndex per channel it holds (in order of first message); Metadata
records between chunks with their index; at :meth:`McapWriter.finish` the open chunk, DataEnd (CRC 0),
the summary — every schema, every channel, Statistics, the chunk indexes, (no) attachment indexes, the
metadata indexes, their SummaryOffset records — and the Footer (summary CRC) and magic.
"""

from __future__ import annotations

import struct
import zlib
from collections.abc import Mapping, Sequence
from typing import Protocol

import numpy as np
import zstandard
from mcap.data_stream import RecordBuilder
from mcap.opcode import Opcode
from mcap.records import (
    Channel,
    Chunk,
    ChunkIndex,
    DataEnd,
    Footer,
    Header,
    Metadata,
    MetadataIndex,
    Schema,
    Statistics,
    SummaryOffset,
)

__all__ = ["MESSAGE_HEADER", "MESSAGE_HEADER_SIZE", "McapWriter", "message_headers"]

MAGIC = bytes((137, 77, 67, 65, 80, 48, 13, 10))
#: A Message record up to its payload: opcode, record length, channel id, sequence, log time, publish time.
MESSAGE_HEADER = struct.Struct("<BQHIQQ")
MESSAGE_HEADER_SIZE = MESSAGE_HEADER.size  # 31
_MESSAGE_FIELDS = MESSAGE_HEADER_SIZE - 9  # the record length counts from the channel id: 22 + payload
_INDEX_ENTRY = struct.Struct("<QQ")  # MessageIndex entry: log time, offset in the chunk's records
_INDEX_HEAD = struct.Struct("<BQHI")  # MessageIndex: opcode, record length, channel id, entries' byte length
#: numpy view of MESSAGE_HEADER (packed, little-endian), for building many message records at once.
_HEADER_DTYPE = np.dtype([("opcode", "u1"), ("length", "<u8"), ("channel", "<u2"), ("sequence", "<u4"),
                          ("log_time", "<u8"), ("publish_time", "<u8")])


class Sink(Protocol):
    """What the writer writes to: a binary stream that tells its position."""

    def write(self, data: bytes | bytearray | memoryview, /) -> int: ...

    def tell(self) -> int: ...

    def flush(self) -> None: ...


def message_headers(channel_id: int, log_times: np.ndarray, publish_times: np.ndarray,
                    payload_sizes: np.ndarray | int) -> np.ndarray:
    """(N, 31) uint8: the Message record headers of N messages of one channel (sequence 0), ready to be
    followed by their payloads (``payload_sizes`` bytes each)."""
    n = int(np.shape(log_times)[0])
    headers = np.zeros(n, dtype=_HEADER_DTYPE)
    headers["opcode"] = Opcode.MESSAGE
    headers["length"] = np.asarray(payload_sizes, dtype=np.uint64) + np.uint64(_MESSAGE_FIELDS)
    headers["channel"] = channel_id
    headers["log_time"] = log_times
    headers["publish_time"] = publish_times
    return headers.view(np.uint8).reshape(n, MESSAGE_HEADER_SIZE)


class McapWriter:
    """Writes one MCAP file to ``stream`` (see the module docstring); the calls of ``mcap.writer.Writer``."""

    def __init__(self, stream: Sink, chunk_size: int, compression_level: int = 3) -> None:
        self._stream = stream
        self._chunk_size = chunk_size
        self._compressor = zstandard.ZstdCompressor(level=compression_level)
        self._records = RecordBuilder()  # records outside chunks, written at each flush
        self._schemas: dict[int, Schema] = {}
        self._channels: dict[int, Channel] = {}
        self._chunk_indexes: list[ChunkIndex] = []
        self._metadata_indexes: list[MetadataIndex] = []
        self._statistics = Statistics(attachment_count=0, channel_count=0, channel_message_counts={},
                                      chunk_count=0, message_count=0, metadata_count=0, message_start_time=0,
                                      message_end_time=0, schema_count=0)
        # the chunk being filled: its records, message count and span, index entries per channel
        self._chunk = bytearray()
        self._chunk_messages = 0
        self._chunk_start = 0
        self._chunk_end = 0
        self._chunk_index: dict[int, bytearray] = {}

    # -- records outside messages ---------------------------------------------------------------------------
    def _flush_records(self) -> None:
        self._stream.write(self._records.end())

    def start(self, profile: str, library: str) -> None:
        """Magic and Header."""
        self._stream.write(MAGIC)
        Header(profile, library).write(self._records)
        self._flush_records()

    def _chunk_record(self, record: Schema | Channel) -> None:
        builder = RecordBuilder()
        record.write(builder)
        self._chunk += builder.end()
        if len(self._chunk) > self._chunk_size:
            self._finish_chunk()

    def register_schema(self, name: str, encoding: str, data: bytes) -> int:
        """A new schema (ids from 1), written into the chunk being filled."""
        schema = Schema(id=len(self._schemas) + 1, name=name, encoding=encoding, data=data)
        self._schemas[schema.id] = schema
        self._statistics.schema_count += 1
        self._chunk_record(schema)
        return schema.id

    def register_channel(self, topic: str, message_encoding: str, schema_id: int,
                         metadata: Mapping[str, str]) -> int:
        """A new channel (ids from 1), written into the chunk being filled."""
        channel = Channel(id=len(self._channels) + 1, topic=topic, message_encoding=message_encoding,
                          schema_id=schema_id, metadata=dict(metadata))
        self._channels[channel.id] = channel
        self._statistics.channel_count += 1
        self._chunk_record(channel)
        return channel.id

    def add_metadata(self, name: str, data: Mapping[str, str]) -> None:
        """A Metadata record now (between chunks), and its index."""
        self._flush_records()
        offset = self._stream.tell()
        self._statistics.metadata_count += 1
        Metadata(name=name, metadata=dict(data)).write(self._records)
        self._metadata_indexes.append(MetadataIndex(offset=offset, length=self._records.count, name=name))
        self._flush_records()

    # -- messages -------------------------------------------------------------------------------------------
    def _count(self, channel_id: int, n: int) -> None:
        counts = self._statistics.channel_message_counts
        counts[channel_id] = counts.get(channel_id, 0) + n

    def add_message(self, channel_id: int, log_time: int, data: bytes, publish_time: int, sequence: int = 0) -> None:
        """One message into the chunk being filled (the chunk closes once its records pass chunk_size)."""
        stats = self._statistics
        stats.message_start_time = log_time if stats.message_count == 0 else min(log_time, stats.message_start_time)
        stats.message_end_time = max(log_time, stats.message_end_time)
        self._count(channel_id, 1)
        stats.message_count += 1
        chunk = self._chunk
        self._chunk_start = log_time if self._chunk_messages == 0 else min(self._chunk_start, log_time)
        self._chunk_end = max(self._chunk_end, log_time)
        entries = self._chunk_index.get(channel_id)
        if entries is None:
            entries = self._chunk_index[channel_id] = bytearray()
        entries += _INDEX_ENTRY.pack(log_time, len(chunk))
        self._chunk_messages += 1
        chunk += MESSAGE_HEADER.pack(Opcode.MESSAGE, _MESSAGE_FIELDS + len(data), channel_id, sequence, log_time,
                                     publish_time)
        chunk += data
        if len(chunk) > self._chunk_size:
            self._finish_chunk()

    def add_records(self, records: Sequence[bytes | memoryview], sizes: np.ndarray, channel_ids: np.ndarray,
                    log_times: np.ndarray) -> None:
        """Many messages at once, in file order: ``records[i]`` is message i's whole Message record (header of
        :func:`message_headers` + payload), ``sizes[i]`` its length, with its channel and log time.

        The same file as :meth:`add_message` per message (same chunk boundaries, indexes and statistics).
        """
        n = len(records)
        if n == 0:
            return
        sizes = np.asarray(sizes, dtype=np.int64)
        channel_ids = np.asarray(channel_ids, dtype=np.int64)
        log_times = np.asarray(log_times, dtype=np.uint64)
        stats = self._statistics
        low, high = int(log_times.min()), int(log_times.max())
        stats.message_start_time = low if stats.message_count == 0 else min(low, stats.message_start_time)
        stats.message_end_time = max(high, stats.message_end_time)
        firsts = np.unique(channel_ids, return_index=True)[1]
        for first in np.sort(firsts):  # the counts map in order of each channel's first message
            channel = int(channel_ids[first])
            self._count(channel, int(np.count_nonzero(channel_ids == channel)))
        stats.message_count += n
        ends = np.cumsum(sizes)  # end of message i's record, counted from the batch's first record
        begin = 0
        while begin < n:
            base = int(ends[begin - 1]) if begin else 0
            filled = len(self._chunk)
            # mcap closes the chunk after the first record that takes it past chunk_size
            last = max(int(np.searchsorted(ends, self._chunk_size - filled + base, side="right")), begin)
            stop = min(last + 1, n)
            offsets = (ends[begin:stop] - sizes[begin:stop] - base + filled).astype(np.uint64)
            times = log_times[begin:stop]
            span_low, span_high = int(times.min()), int(times.max())
            self._chunk_start = span_low if self._chunk_messages == 0 else min(self._chunk_start, span_low)
            self._chunk_end = max(self._chunk_end, span_high)
            channels = channel_ids[begin:stop]
            for first in np.sort(np.unique(channels, return_index=True)[1]):
                channel = int(channels[first])
                mask = channels == channel
                entries = np.empty((int(mask.sum()), 2), dtype="<u8")
                entries[:, 0] = times[mask]
                entries[:, 1] = offsets[mask]
                self._chunk_index.setdefault(channel, bytearray()).extend(entries.tobytes())
            self._chunk_messages += stop - begin
            self._chunk += b"".join(records[begin:stop])
            if len(self._chunk) > self._chunk_size:
                self._finish_chunk()
            begin = stop

    def _finish_chunk(self) -> None:
        """Write the chunk being filled (if it holds a message) and its message indexes."""
        if self._chunk_messages == 0:
            return
        self._statistics.chunk_count += 1
        data = bytes(self._chunk)
        compressed = self._compressor.compress(data)
        chunk = Chunk(compression="zstd", data=compressed, message_start_time=self._chunk_start,
                      message_end_time=self._chunk_end, uncompressed_crc=zlib.crc32(data),
                      uncompressed_size=len(data))
        self._flush_records()
        chunk_start = self._stream.tell()
        chunk.write(self._records)
        chunk_length = self._records.count
        self._flush_records()
        index_start = self._stream.tell()
        offsets: dict[int, int] = {}
        indexes = bytearray()
        for channel, entries in self._chunk_index.items():
            offsets[channel] = index_start + len(indexes)
            indexes += _INDEX_HEAD.pack(Opcode.MESSAGE_INDEX, 6 + len(entries), channel, len(entries))
            indexes += entries
        self._stream.write(bytes(indexes))
        self._chunk_indexes.append(ChunkIndex(
            message_start_time=chunk.message_start_time, message_end_time=chunk.message_end_time,
            chunk_start_offset=chunk_start, chunk_length=chunk_length, message_index_offsets=offsets,
            message_index_length=len(indexes), compression="zstd", compressed_size=len(compressed),
            uncompressed_size=len(data)))
        self._chunk = bytearray()
        self._chunk_messages = 0
        self._chunk_start = self._chunk_end = 0
        self._chunk_index = {}

    def flush(self) -> None:
        """Close the chunk being filled now and flush the stream."""
        self._finish_chunk()
        self._flush_records()
        self._stream.flush()

    # -- the end --------------------------------------------------------------------------------------------
    def finish(self) -> None:
        """The open chunk, DataEnd, the summary, the Footer and the closing magic (the stream stays open)."""
        self._finish_chunk()
        DataEnd(0).write(self._records)
        self._flush_records()
        summary_start = self._stream.tell()
        summary = RecordBuilder()
        offsets: list[SummaryOffset] = []

        def group(opcode: int, records: Sequence[Schema | Channel | Statistics | ChunkIndex | MetadataIndex]) -> None:
            start = summary.count
            for record in records:
                record.write(summary)
            offsets.append(SummaryOffset(group_opcode=opcode, group_start=summary_start + start,
                                         group_length=summary.count - start))

        group(Opcode.SCHEMA, list(self._schemas.values()))
        group(Opcode.CHANNEL, list(self._channels.values()))
        group(Opcode.STATISTICS, [self._statistics])
        group(Opcode.CHUNK_INDEX, self._chunk_indexes)
        group(Opcode.ATTACHMENT_INDEX, [])
        group(Opcode.METADATA_INDEX, self._metadata_indexes)
        offset_start = summary_start + summary.count
        for offset in offsets:
            offset.write(summary)
        data = summary.end()
        summary_crc = zlib.crc32(struct.pack("<BQQQ", Opcode.FOOTER, 20, summary_start if data else 0, offset_start),
                                 zlib.crc32(data))
        self._stream.write(data)
        Footer(summary_start=summary_start if data else 0, summary_offset_start=offset_start,
               summary_crc=summary_crc).write(self._records)
        self._flush_records()
        self._stream.write(MAGIC)
