"""The recorder's MCAP writer: the records of ``mcap.writer.Writer``, messages taken in runs.

``mcap.writer.Writer`` builds a ``Message`` object per message and serialises it field by
field, its message indexes entry by entry — about 20 µs per message in Python, the largest
cost of recording a 100 Hz trial. :class:`McapWriter` writes the same file: the same records
in the same order (schemas and channels in the first chunk, chunk → message indexes →
…, data end, the summary with schemas, channels, statistics, chunk, attachment and
metadata indexes, summary offsets, footer), byte for byte at the same zstd level
(``tests/ratings/recording/test_writer.py`` compares the two), but

* :meth:`McapWriter.add_messages` takes a run of messages of one channel at once: their
  31-byte record headers are built with numpy and the JSON payloads sliced from one joined
  buffer, so the cost per message is a few list operations;
* message indexes are packed with numpy when the chunk is written;
* channels may be put in *chunk groups* (``register_channel(..., chunk_group=...)``): each
  group has its own open chunk, so a chunk holds the messages of one group only and a reader
  of some topics decompresses only their group's chunks. :meth:`McapWriter.flush` writes the
  open chunk of every group, in the order the groups were first used. With one group (the
  default) the file is the official writer's.

Rare records (header, schema, channel, metadata, attachment, chunk, indexes, statistics,
summary offsets, footer) are serialised by ``mcap.records``. Chunks are zstd-compressed at
``compression_level``; the recorder chooses level 1 (faster, and smaller on trial data than
the library's default 3, measured by ``benchmarks/recorder_bench.py``).
"""

from __future__ import annotations

import struct
import zlib
from array import array
from collections.abc import Hashable
from typing import IO, Any

import numpy as np
import zstandard
from mcap.data_stream import RecordBuilder
from mcap.opcode import Opcode
from mcap.records import (
    Attachment,
    AttachmentIndex,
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

__all__ = ["MAGIC", "McapWriter"]

MAGIC = b"\x89MCAP0\r\n"
_MESSAGE_HEAD = np.dtype(
    [("op", "u1"), ("length", "<u8"), ("channel", "<u2"), ("sequence", "<u4"), ("log", "<u8"),
     ("publish", "<u8")]
)
_HEAD_SIZE = _MESSAGE_HEAD.itemsize  # 31 bytes: opcode, record length, the fixed fields
_HEAD_STRUCT = struct.Struct("<BQHIQQ")
_INDEX_HEAD = struct.Struct("<BQHI")  # opcode, record length, channel, entries' byte length


class _ChannelIndex:
    """Log times and chunk offsets of one channel's messages in the open chunk."""

    def __init__(self) -> None:
        self.log_times = array("Q")
        self.offsets = array("Q")

    def record(self, channel_id: int) -> bytes:
        entries = np.empty((len(self.log_times), 2), "<u8")
        entries[:, 0] = np.frombuffer(self.log_times, "<u8")
        entries[:, 1] = np.frombuffer(self.offsets, "<u8")
        body = entries.tobytes()
        return _INDEX_HEAD.pack(Opcode.MESSAGE_INDEX, 6 + len(body), channel_id, len(body)) + body


class _OpenChunk:
    """The records of one chunk group's open chunk, with their message indexes and times."""

    def __init__(self) -> None:
        self.pieces: list[Any] = []
        self.size = 0  # [bytes] of records
        self.messages = 0
        self.times = (0, 0)  # first and last log time [ns]
        self.indexes: dict[int, _ChannelIndex] = {}

    def index(self, channel_id: int) -> _ChannelIndex:
        index = self.indexes.get(channel_id)
        if index is None:
            index = self.indexes[channel_id] = _ChannelIndex()
        return index

    def note_times(self, n: int, first: int, last: int) -> None:
        if self.messages == 0:
            self.times = (first, last)
        self.times = (min(self.times[0], first), max(self.times[1], last))
        self.messages += n


class McapWriter:
    """Write an MCAP file: chunked, zstd, all indexes, statistics, summary offsets, CRCs.

    Parameters
    ----------
    stream : binary file
        Open for writing, positioned at 0 (``tell`` gives offsets).
    chunk_size : int
        A chunk is written once its records exceed this many bytes [bytes] (the recorder
        also writes one at each second boundary, :meth:`flush`).
    compression_level : int
        zstd level of the chunks (``mcap.writer.Writer`` uses 3).
    """

    def __init__(self, stream: IO[bytes], chunk_size: int = 1 << 20,
                 compression_level: int = 3) -> None:
        self._stream = stream
        self._chunk_size = chunk_size
        self._compressor = zstandard.ZstdCompressor(level=compression_level)
        self._builder = RecordBuilder()
        self._schemas: list[Schema] = []
        self._channels: list[Channel] = []
        self._chunk_indexes: list[ChunkIndex] = []
        self._attachment_indexes: list[AttachmentIndex] = []
        self._metadata_indexes: list[MetadataIndex] = []
        self._message_counts: dict[int, int] = {}
        self._counts = {"message": 0, "attachment": 0, "metadata": 0, "chunk": 0}
        self._start_time = 0
        self._end_time = 0
        self._open: dict[Hashable, _OpenChunk] = {}  # per chunk group, in order of first use
        self._group_of: dict[int, Hashable] = {}  # channel id -> chunk group
        self._schema_groups: dict[int, set[Hashable]] = {}  # groups holding a schema record

    # -- records outside chunks ---------------------------------------------------------

    def start(self, profile: str = "", library: str = "") -> None:
        """Write the magic and the header record."""
        self._stream.write(MAGIC)
        Header(profile, library).write(self._builder)
        self._write_builder()

    def register_schema(self, name: str, encoding: str, data: bytes,
                        chunk_group: Hashable = None) -> int:
        """Register a schema (written into the group's next chunk); return its id (1, 2, …)."""
        schema = Schema(id=len(self._schemas) + 1, data=data, encoding=encoding, name=name)
        self._schemas.append(schema)
        self._schema_groups[schema.id] = {chunk_group}
        self._chunk_record(chunk_group, schema)
        return schema.id

    def register_channel(self, topic: str, message_encoding: str, schema_id: int,
                         metadata: dict[str, str], chunk_group: Hashable = None) -> int:
        """Register a channel (written into its group's next chunk); return its id (1, 2, …).

        Its messages go into the chunks of ``chunk_group``. The schema record is repeated in
        that group's chunk if the schema was registered in another group (MCAP allows
        identical repeats), so each group's chunks are complete on their own.
        """
        channel = Channel(id=len(self._channels) + 1, topic=topic,
                          message_encoding=message_encoding, schema_id=schema_id,
                          metadata=metadata)
        self._channels.append(channel)
        self._group_of[channel.id] = chunk_group
        groups = self._schema_groups.get(schema_id)
        if groups is not None and chunk_group not in groups:
            groups.add(chunk_group)
            self._chunk_record(chunk_group, self._schemas[schema_id - 1])
        self._chunk_record(chunk_group, channel)
        return channel.id

    def add_metadata(self, name: str, data: dict[str, str]) -> None:
        """Write a metadata record (outside chunks, indexed)."""
        self._write_builder()
        offset = self._stream.tell()
        self._counts["metadata"] += 1
        Metadata(name=name, metadata=data).write(self._builder)
        self._metadata_indexes.append(MetadataIndex(offset=offset, length=self._builder.count,
                                                    name=name))
        self._write_builder()

    def add_attachment(self, create_time: int, log_time: int, name: str, media_type: str,
                       data: bytes) -> None:
        """Write an attachment record (outside chunks, indexed)."""
        self._write_builder()
        offset = self._stream.tell()
        self._counts["attachment"] += 1
        Attachment(create_time=create_time, log_time=log_time, name=name,
                   media_type=media_type, data=data).write(self._builder)
        self._attachment_indexes.append(AttachmentIndex(
            offset=offset, length=self._builder.count, create_time=create_time,
            log_time=log_time, data_size=len(data), name=name, media_type=media_type))
        self._write_builder()

    # -- messages -------------------------------------------------------------------------

    def add_message(self, channel_id: int, log_time: int, data: bytes, publish_time: int,
                    sequence: int) -> None:
        """Add one message to the open chunk of its channel's group."""
        group = self._group_of.get(channel_id)
        chunk = self._chunk(group)
        self._note_times(channel_id, 1, log_time, log_time)
        chunk.note_times(1, log_time, log_time)
        index = chunk.index(channel_id)
        index.log_times.append(log_time)
        index.offsets.append(chunk.size)
        head = _HEAD_STRUCT.pack(Opcode.MESSAGE, 22 + len(data), channel_id, sequence,
                                 log_time, publish_time)
        chunk.pieces += (head, data)
        chunk.size += _HEAD_SIZE + len(data)
        self._maybe_finish_chunk(group)

    def add_messages(self, channel_id: int, log_times: np.ndarray, payloads: Any,
                     ends: np.ndarray, sequences: np.ndarray) -> None:
        """Add a run of messages of one channel to its group's open chunk (publish = log time).

        Parameters
        ----------
        channel_id : int
        log_times : numpy.ndarray
            Shape (n,), int64 [ns].
        payloads : bytes-like
            The n message payloads, joined.
        ends : numpy.ndarray
            Shape (n,), int64: end offset of each payload in ``payloads``.
        sequences : numpy.ndarray
            Shape (n,): MCAP sequence of each message.
        """
        n = log_times.shape[0]
        if n == 0:
            return
        lengths = np.diff(ends, prepend=0)
        heads = np.empty(n, _MESSAGE_HEAD)
        heads["op"] = Opcode.MESSAGE
        heads["length"] = lengths + 22
        heads["channel"] = channel_id
        heads["sequence"] = sequences
        heads["log"] = log_times
        heads["publish"] = log_times
        sizes = lengths + _HEAD_SIZE
        records = np.cumsum(sizes)
        group = self._group_of.get(channel_id)
        chunk = self._chunk(group)
        index = chunk.index(channel_id)
        index.log_times.frombytes(log_times.astype("<u8").tobytes())
        index.offsets.frombytes((records - sizes + chunk.size).astype("<u8").tobytes())
        first, last = int(log_times.min()), int(log_times.max())
        self._note_times(channel_id, n, first, last)
        chunk.note_times(n, first, last)
        head_bytes = memoryview(heads.tobytes())
        body = memoryview(payloads)
        starts = (ends - lengths).tolist()
        pieces: list[Any] = [None] * (2 * n)
        pieces[::2] = [head_bytes[i:i + _HEAD_SIZE] for i in range(0, n * _HEAD_SIZE, _HEAD_SIZE)]
        pieces[1::2] = [body[a:b] for a, b in zip(starts, ends.tolist(), strict=True)]
        chunk.pieces += pieces
        chunk.size += int(records[-1])
        self._maybe_finish_chunk(group)

    def flush(self) -> None:
        """Write every group's open chunk (if it has messages); flush the stream (no fsync)."""
        self._finish_chunks()
        self._write_builder()
        self._stream.flush()

    def finish(self) -> None:
        """Write the last chunks, the data end, the summary and the footer (stream stays open)."""
        self._finish_chunks()
        DataEnd(0).write(self._builder)
        self._write_builder()
        summary_start = self._stream.tell()
        summary = RecordBuilder()
        offsets: list[SummaryOffset] = []
        groups = (
            (Opcode.SCHEMA, self._schemas),
            (Opcode.CHANNEL, self._channels),
            (Opcode.STATISTICS, [self._statistics()]),
            (Opcode.CHUNK_INDEX, self._chunk_indexes),
            (Opcode.ATTACHMENT_INDEX, self._attachment_indexes),
            (Opcode.METADATA_INDEX, self._metadata_indexes),
        )
        for opcode, records in groups:
            start = summary.count
            for record in records:
                record.write(summary)
            offsets.append(SummaryOffset(group_opcode=opcode, group_start=summary_start + start,
                                         group_length=summary.count - start))
        offset_start = summary_start + summary.count
        for offset in offsets:
            offset.write(summary)
        data = summary.end()
        crc = zlib.crc32(struct.pack("<BQQQ", Opcode.FOOTER, 20, summary_start, offset_start),
                         zlib.crc32(data))
        self._stream.write(data)
        Footer(summary_start=summary_start, summary_offset_start=offset_start,
               summary_crc=crc).write(self._builder)
        self._write_builder()
        self._stream.write(MAGIC)

    # -- internals --------------------------------------------------------------------------

    def _chunk(self, group: Hashable) -> _OpenChunk:
        chunk = self._open.get(group)
        if chunk is None:
            chunk = self._open[group] = _OpenChunk()
        return chunk

    def _chunk_record(self, group: Hashable, record: Schema | Channel) -> None:
        builder = RecordBuilder()
        record.write(builder)
        data = builder.end()
        chunk = self._chunk(group)
        chunk.pieces.append(data)
        chunk.size += len(data)
        self._maybe_finish_chunk(group)

    def _note_times(self, channel_id: int, n: int, first: int, last: int) -> None:
        if self._counts["message"] == 0:
            self._start_time = first
        self._start_time = min(self._start_time, first)
        self._end_time = max(self._end_time, last)
        self._counts["message"] += n
        self._message_counts[channel_id] = self._message_counts.get(channel_id, 0) + n

    def _maybe_finish_chunk(self, group: Hashable) -> None:
        if self._open[group].size > self._chunk_size:
            self._write_chunks([group])

    def _finish_chunks(self) -> None:
        self._write_chunks(list(self._open))

    def _write_chunks(self, groups: list[Hashable]) -> None:
        """Write the open chunks of ``groups`` (those with messages) in one write call.

        All of them are compressed first, so that a process killed meanwhile leaves none of
        them in the file rather than one group's second without the other's.
        """
        self._write_builder()
        position = self._stream.tell()
        pieces = []
        for group in groups:
            if self._open[group].messages:
                records = self._chunk_records(self._open[group], position)
                self._open[group] = _OpenChunk()  # (same key: the groups keep their order)
                pieces.append(records)
                position += len(records)
        if pieces:
            self._stream.write(b"".join(pieces))

    def _chunk_records(self, open_chunk: _OpenChunk, position: int) -> bytes:
        """Return the chunk record and its message indexes, to be written at ``position``."""
        self._counts["chunk"] += 1
        data = b"".join(open_chunk.pieces)
        compressed = self._compressor.compress(data)
        start, end = open_chunk.times
        chunk = Chunk(compression="zstd", data=compressed, message_start_time=start,
                      message_end_time=end, uncompressed_crc=zlib.crc32(data),
                      uncompressed_size=len(data))
        builder = RecordBuilder()
        chunk.write(builder)
        chunk_record = builder.end()
        index_offset = position + len(chunk_record)
        index_records = []
        offsets: dict[int, int] = {}
        length = 0
        for channel_id, index in open_chunk.indexes.items():
            offsets[channel_id] = index_offset + length
            record = index.record(channel_id)
            index_records.append(record)
            length += len(record)
        self._chunk_indexes.append(ChunkIndex(
            message_start_time=start, message_end_time=end, chunk_start_offset=position,
            chunk_length=len(chunk_record), message_index_offsets=offsets,
            message_index_length=length, compression="zstd",
            compressed_size=len(compressed), uncompressed_size=len(data)))
        return b"".join([chunk_record, *index_records])

    def _write_builder(self) -> None:
        records = self._builder.end()
        if records:
            self._stream.write(records)

    def _statistics(self) -> Statistics:
        c = self._counts
        return Statistics(
            attachment_count=c["attachment"], channel_count=len(self._channels),
            channel_message_counts=dict(self._message_counts), chunk_count=c["chunk"],
            message_count=c["message"], message_end_time=self._end_time,
            message_start_time=self._start_time, metadata_count=c["metadata"],
            schema_count=len(self._schemas))
