"""Fast, damage-tolerant scan of an MCAP file into per-channel message lists.

``mcap.reader`` parses every message record in Python (about 3 µs each, 0.6 s for a
5-minute trial) and stops at the first torn record. This scanner walks only the top-level
records in Python; the messages inside a chunk are located with the chunk's message-index
records, checked against the decompressed chunk with numpy (opcode, length, channel, log
time, and that message records and other records tile the chunk exactly), and sliced out.
Chunks without a usable index are walked record by record. Rare records (schemas, channels,
metadata, attachments, statistics) are parsed with ``mcap.records``.

A chunk whose message indexes name only channels of ``skip_topics`` (known from the summary)
is left compressed and unchecked: its messages are not read (:attr:`Scan.unread_channels`).
Recordings keep the simulator topics in chunks of their own (``Topic.chunk_group``), so a
reader of the trial topics skips three quarters of the bytes. Without a summary (a file cut
by a crash) the channels are not known up front and every chunk is read.

The summary section (after the data end record) is kept apart (:class:`Summary`): its
schema and channel records, statistics, chunk, attachment and metadata indexes, summary
offsets, and the footer's CRC with the CRC computed over the bytes, so that
:mod:`ratings.recording._summary` can hold each of them against the data section.

Damage never raises: it is collected as :class:`Damage` entries (byte offset and what), and
the scan continues with the next record where the record framing is intact, or stops at a
torn record at the end of the file (a crash), noting how many bytes and which time span were
lost. Only a file that is not MCAP at all raises :class:`RecordingFormatError`.
"""

from __future__ import annotations

import struct
import zlib
from collections.abc import Collection, Sequence
from dataclasses import dataclass, field
from io import BytesIO
from typing import Any

import numpy as np
import zstandard
from mcap.data_stream import ReadDataStream
from mcap.opcode import Opcode
from mcap.records import (
    Attachment,
    AttachmentIndex,
    Channel,
    ChunkIndex,
    Footer,
    Header,
    Metadata,
    MetadataIndex,
    Schema,
    Statistics,
    SummaryOffset,
)

from ratings.exceptions import RecordingFormatError
from ratings.recording._index import index_entries, locate_messages
from ratings.recording._layout import (
    CHUNK_HEAD,
    INDEX_HEAD,
    MESSAGE_FIXED,
    MESSAGE_HEAD,
    RECORD,
)

__all__ = [
    "MAGIC",
    "ChannelMessages",
    "ChunkRecord",
    "Damage",
    "Payloads",
    "Scan",
    "Summary",
    "record_name",
    "scan_mcap",
]

MAGIC = b"\x89MCAP0\r\n"

@dataclass
class Damage:
    """Something unreadable in the file.

    Attributes
    ----------
    kind : str
        ``truncated`` (torn record at the end), ``corrupt_chunk``, ``bad_record``,
        ``bad_index`` (an index that does not match its chunk; the chunk was walked instead).
    offset : int
        Byte offset of the record concerned.
    message : str
        What is wrong, in words.
    lost_bytes : int
        Bytes that could not be used.
    lost_span_ns : tuple of int or None
        Log-time span [ns] of the messages that were lost, when known (a chunk header).
    """

    kind: str
    offset: int
    message: str
    lost_bytes: int = 0
    lost_span_ns: tuple[int, int] | None = None


@dataclass
class ChannelMessages:
    """Messages of one channel in file order: log times [ns], sequences, JSON bytes.

    The message bytes are sliced out of the decompressed chunks on first use of :attr:`data`,
    or batch by batch from :meth:`payloads` (a channel that is not decoded costs nothing).
    """

    log_time: np.ndarray
    sequence: np.ndarray
    _segments: Segments = field(repr=False)
    _where: np.ndarray = field(repr=False)  # rows: segment, start, stop
    _data: list[bytes] | None = field(default=None, repr=False)

    def __len__(self) -> int:
        return len(self.log_time)

    @property
    def data(self) -> list[bytes]:
        """The encoded messages."""
        if self._data is None:
            self._data = self.payloads()[:]
        return self._data

    def payloads(self) -> Payloads:
        """Return the encoded messages, sliced out of the chunks only when a range is read."""
        return Payloads(self._segments, self._where)


class Segments:
    """The decompressed chunks (and unchunked record runs) of a scan, shared by its channels."""

    def __init__(self, buffers: list[bytes]) -> None:
        self._buffers = buffers
        self._arena: tuple[np.ndarray, np.ndarray] | None = None

    def __getitem__(self, index: int) -> bytes:
        return self._buffers[index]

    def arena(self) -> tuple[np.ndarray, np.ndarray]:
        """All buffers copied into one uint8 array (on first use), and where each starts.

        A numpy array rather than ``bytes.join``: numpy backs it with huge pages, which
        halves the copy's time (page faults).
        """
        if self._arena is None:
            sizes = np.array([len(b) for b in self._buffers], dtype=np.int64)
            starts = np.cumsum(sizes) - sizes
            arena = np.empty(int(sizes.sum()), dtype=np.uint8)
            for buffer, start, size in zip(self._buffers, starts.tolist(), sizes.tolist(),
                                           strict=True):
                arena[start : start + size] = np.frombuffer(buffer, dtype=np.uint8)
            self._arena = arena, starts
        return self._arena


class Payloads(Sequence):
    """Messages sliced out of decompressed chunks on access (``payloads[a:b]`` is a list).

    Slicing a batch at a time keeps only that batch's copies alive, instead of a copy of
    every message of a topic.
    """

    def __init__(self, segments: Segments, where: np.ndarray) -> None:
        self._segments = segments
        self._where = where
        self._lists: tuple[list, list, list] | None = None  # for slicing, made on first use

    def located(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Return the joined chunks (uint8) and the start and stop offset of every message."""
        arena, offsets = self._segments.arena()
        shift = offsets[self._where[:, 0]]
        return arena, shift + self._where[:, 1], shift + self._where[:, 2]

    def views(self) -> list[memoryview]:
        """Return every message as a view into the joined chunks (no copies)."""
        arena, starts, stops = self.located()
        view = memoryview(arena)
        return [view[a:b] for a, b in zip(starts.tolist(), stops.tolist(), strict=True)]

    def __len__(self) -> int:
        return len(self._where)

    def __getitem__(self, index):
        if not isinstance(index, slice):
            g, a, b = self._where[index].tolist()
            return self._segments[g][a:b]
        if self._lists is None:
            self._lists = tuple(column.tolist() for column in self._where.T)
        segment, start, stop = self._lists
        segments = self._segments
        return [
            segments[g][a:b]
            for g, a, b in zip(segment[index], start[index], stop[index], strict=True)
        ]


@dataclass
class ChunkRecord:
    """A chunk record of the data section: where it is, its header, its message indexes.

    Attributes
    ----------
    offset, length : int
        File offset and size of the record (opcode and length included) [bytes].
    start, end : int
        Message start and end time of the header [ns].
    size, crc : int
        Uncompressed size [bytes] and CRC of the records, as the header says.
    compression : str
    payload : memoryview
        The compressed records.
    indexes : list of (int, int, int)
        Its message index records: channel, file offset of the entries, number of entries.
    index_records : dict
        Channel → file offset of its message index record.
    index_length : int
        Bytes of all its message index records.
    """

    offset: int
    length: int
    start: int
    end: int
    size: int
    crc: int
    compression: str
    payload: memoryview = field(repr=False)
    indexes: list[tuple[int, int, int]] = field(default_factory=list)
    index_records: dict[int, int] = field(default_factory=dict)
    index_length: int = 0


@dataclass
class Summary:
    """The summary section and the footer, as found (empty for a file without them).

    Attributes
    ----------
    start, offset_start : int
        Where the footer says the summary and its summary offsets start (0: none).
    crc : int
        The footer's summary CRC (0: not computed by the writer).
    computed_crc : int or None
        CRC-32 of the bytes it covers (from ``start`` to the footer's ``summary_crc``).
    records : list of (int, int, int)
        Every record after the data end: file offset, opcode, size [bytes].
    """

    start: int = 0
    offset_start: int = 0
    crc: int = 0
    computed_crc: int | None = None
    schemas: dict[int, Schema] = field(default_factory=dict)
    channels: dict[int, Channel] = field(default_factory=dict)
    statistics: Statistics | None = None
    chunk_indexes: list[ChunkIndex] = field(default_factory=list)
    attachment_indexes: list[AttachmentIndex] = field(default_factory=list)
    metadata_indexes: list[MetadataIndex] = field(default_factory=list)
    offsets: list[SummaryOffset] = field(default_factory=list)
    records: list[tuple[int, int, int]] = field(default_factory=list)


@dataclass
class Scan:
    """Everything recovered from one MCAP file.

    ``schemas`` and ``channels`` are the records of the data section (also those inside
    chunks); the summary's are in :attr:`summary`. ``attachment_records`` and
    ``metadata_records`` give the file offset and size of each of ``attachments`` and
    ``metadata``.
    """

    header: Header | None = None
    schemas: dict[int, Schema] = field(default_factory=dict)
    channels: dict[int, Channel] = field(default_factory=dict)
    messages: dict[int, ChannelMessages] = field(default_factory=dict)
    metadata: list[Metadata] = field(default_factory=list)
    metadata_records: list[tuple[int, int]] = field(default_factory=list)
    attachments: list[Attachment] = field(default_factory=list)
    attachment_records: list[tuple[int, int]] = field(default_factory=list)
    damage: list[Damage] = field(default_factory=list)
    data_end: bool = False
    data_crc: int = 0
    """The data end record's CRC of the data section (0: not computed by the writer)."""
    computed_data_crc: int | None = None
    """CRC-32 of the data section's bytes, computed where ``data_crc`` is not 0."""
    footer: bool = False
    chunks: list[ChunkRecord] = field(default_factory=list)
    summary: Summary = field(default_factory=Summary)
    unread_counts: dict[int, int] = field(default_factory=dict)
    """Messages per channel in chunks that were skipped (``skip_topics``), by their indexes."""
    unread_chunks: list[ChunkRecord] = field(default_factory=list)
    """The chunks that were skipped (left compressed)."""

    @property
    def unread_channels(self) -> set[int]:
        """Channels with messages in chunks that were skipped (``skip_topics``)."""
        return set(self.unread_counts)

    @property
    def chunk_count(self) -> int:
        """Chunk records in the data section."""
        return len(self.chunks)

    @property
    def statistics(self) -> Statistics | None:
        """The summary's statistics record."""
        return self.summary.statistics

    def all_channels(self) -> dict[int, Channel]:
        """Return the channels of the data section, with those only the summary has."""
        return self.summary.channels | self.channels

    def schema(self, schema_id: int) -> Schema | None:
        """Return the schema record of an id: the data section's, else the summary's."""
        return self.schemas.get(schema_id) or self.summary.schemas.get(schema_id)


def _parse(reader: Any, content: memoryview) -> Any:
    return reader(ReadDataStream(BytesIO(content)))


def scan_mcap(data: bytes, verify_crc: bool = True, skip_topics: Collection[str] = ()) -> Scan:
    """Scan MCAP bytes; return what is readable and the damage found.

    Parameters
    ----------
    data : bytes
        The file.
    verify_crc : bool
        Check the CRC of every decompressed chunk.
    skip_topics : collection of str
        Topics that need not be read: chunks holding only these are not decompressed.

    Raises
    ------
    RecordingFormatError
        The bytes do not start with the MCAP magic (not an MCAP file).
    """
    if len(data) < len(MAGIC) or data[: len(MAGIC)] != MAGIC:
        what = "is empty" if not data else f"does not start with the MCAP magic ({data[:8]!r})"
        if data and MAGIC.startswith(data):
            what = f"truncated inside the MCAP magic after {len(data)} bytes"
        raise RecordingFormatError(f"not an MCAP recording: the file {what}")
    scan = Scan()
    view = memoryview(data)
    segments: list[tuple[int, memoryview, bool]] = []  # (file offset, records, chunked)
    pos, n = len(MAGIC), len(data)
    current: ChunkRecord | None = None
    while pos < n:
        if n - pos < RECORD.size:
            scan.damage.append(
                Damage("truncated", pos, "file ends inside a record header", n - pos)
            )
            break
        op, length = RECORD.unpack_from(data, pos)
        body, end = pos + RECORD.size, pos + RECORD.size + length
        if end > n:
            scan.damage.append(_torn(data, op, pos, body, n))
            break
        content = view[body:end]
        if scan.data_end:
            scan.summary.records.append((pos, op, end - pos))
        try:
            if op != Opcode.MESSAGE_INDEX:
                current = None  # message indexes belong to the chunk right before them
            if op == Opcode.FOOTER:
                _footer(scan, view, pos, content)
                if data[end : end + len(MAGIC)] != MAGIC:
                    scan.damage.append(
                        Damage("truncated", end, "closing MCAP magic missing", n - end)
                    )
                break
            _record(scan, view, op, pos, end, content, segments)
            if op == Opcode.CHUNK:
                current = scan.chunks[-1]
            elif op == Opcode.MESSAGE_INDEX and current is not None:
                channel, count = INDEX_HEAD.unpack_from(content, 0)
                if count % 16 or 6 + count > length:
                    raise ValueError(f"{count} bytes of entries in a {length}-byte record")
                current.indexes.append((channel, body + 6, count // 16))
                current.index_records[channel] = pos
                current.index_length += end - pos
        except Exception as error:  # mcap parsers raise EndOfFile, struct.error, ValueError
            scan.damage.append(
                Damage(
                    "bad_record",
                    pos,
                    f"unreadable {record_name(op)} record: {type(error).__name__}: {error}",
                    length + RECORD.size,
                )
            )
        pos = end
    channels = scan.all_channels()
    skip = {i for i, channel in channels.items() if channel.topic in skip_topics}
    chunks = {c.offset: c for c in scan.chunks}
    _collect_messages(scan, data, segments, chunks, verify_crc, skip)
    return scan


def _chunk_index(content: memoryview) -> ChunkIndex:
    """Parse a chunk index record (what ``ChunkIndex.read`` gives, with ``struct``: 10x faster)."""
    start, end, offset, length, map_length = _CHUNK_INDEX_HEAD.unpack_from(content, 0)
    at = _CHUNK_INDEX_HEAD.size
    if at + map_length + 12 > len(content) or map_length % 10:
        raise ValueError(f"message index offsets of {map_length} bytes in a {len(content)}-byte "
                         "chunk index")
    offsets = dict(struct.unpack_from("<HQ", content, at + k) for k in range(0, map_length, 10))
    at += map_length
    index_length, name_length = struct.unpack_from("<QI", content, at)
    at += 12
    compression = bytes(content[at : at + name_length]).decode()
    compressed, uncompressed = struct.unpack_from("<QQ", content, at + name_length)
    return ChunkIndex(message_start_time=start, message_end_time=end, chunk_start_offset=offset,
                      chunk_length=length, message_index_offsets=offsets,
                      message_index_length=index_length, compression=compression,
                      compressed_size=compressed, uncompressed_size=uncompressed)


def _reader(kind: Any):
    return lambda content: _parse(kind.read, content)


_CHUNK_INDEX_HEAD = struct.Struct("<QQQQI")
_SUMMARY_RECORDS = {  # opcode -> attribute of Summary, parser
    Opcode.STATISTICS: ("statistics", _reader(Statistics)),
    Opcode.CHUNK_INDEX: ("chunk_indexes", _chunk_index),
    Opcode.ATTACHMENT_INDEX: ("attachment_indexes", _reader(AttachmentIndex)),
    Opcode.METADATA_INDEX: ("metadata_indexes", _reader(MetadataIndex)),
    Opcode.SUMMARY_OFFSET: ("offsets", _reader(SummaryOffset)),
}


def _record(scan: Scan, view: memoryview, op: int, pos: int, end: int, content: memoryview,
            segments: list) -> None:
    """Take one top-level record (other than a footer or a message index) into the scan."""
    if op == Opcode.CHUNK:
        chunk = _chunk(content, pos, end - pos)
        scan.chunks.append(chunk)
        segments.append((pos, chunk.payload, True))
    elif op == Opcode.MESSAGE:
        segments.append((pos, view[pos:end], False))
    elif op in (Opcode.SCHEMA, Opcode.CHANNEL):
        record = _parse(Schema.read if op == Opcode.SCHEMA else Channel.read, content)
        owner = scan.summary if scan.data_end else scan
        (owner.schemas if op == Opcode.SCHEMA else owner.channels)[record.id] = record
    elif op in _SUMMARY_RECORDS:
        name, read = _SUMMARY_RECORDS[op]
        record = read(content)
        if name == "statistics":
            scan.summary.statistics = record
        else:
            getattr(scan.summary, name).append(record)
    elif op == Opcode.METADATA:
        scan.metadata.append(_parse(Metadata.read, content))
        scan.metadata_records.append((pos, end - pos))
    elif op == Opcode.ATTACHMENT:
        scan.attachments.append(_attachment(content, pos))
        scan.attachment_records.append((pos, end - pos))
    elif op == Opcode.HEADER:
        scan.header = _parse(Header.read, content)
    elif op == Opcode.DATA_END:
        scan.data_end = True
        (scan.data_crc,) = struct.unpack_from("<I", content, 0)
        if scan.data_crc:
            scan.computed_data_crc = zlib.crc32(view[:pos])


def _footer(scan: Scan, view: memoryview, pos: int, content: memoryview) -> None:
    """Take the footer, and compute the CRC of the summary section it covers."""
    footer = _parse(Footer.read, content)
    scan.footer = True
    summary = scan.summary
    summary.start, summary.offset_start = footer.summary_start, footer.summary_offset_start
    summary.crc = footer.summary_crc
    if footer.summary_start and footer.summary_start <= pos:
        covered = view[footer.summary_start : pos + RECORD.size + 16]
        summary.computed_crc = zlib.crc32(covered)


def record_name(op: int) -> str:
    """Return the name of a record's opcode (``chunk``, ``unknown (opcode 0x42)``)."""
    try:
        return Opcode(op).name.lower()
    except ValueError:
        return f"unknown (opcode 0x{op:02x})"


def _torn(data: bytes, op: int, pos: int, body: int, n: int) -> Damage:
    span = None
    if op == Opcode.CHUNK and n - body >= 16:
        span = struct.unpack_from("<QQ", data, body)
    (length,) = struct.unpack_from("<Q", data, pos + 1)
    return Damage(
        "truncated",
        pos,
        f"file ends inside a {record_name(op)} record ({length} bytes claimed, {n - body} left: "
        "torn by a crash, or a corrupt length)",
        n - pos,
        span,
    )


def _chunk(content: memoryview, offset: int, length: int) -> ChunkRecord:
    start, end, size, crc, name_length = CHUNK_HEAD.unpack_from(content, 0)
    at = CHUNK_HEAD.size
    compression = bytes(content[at : at + name_length]).decode()
    at += name_length
    (records_length,) = struct.unpack_from("<Q", content, at)
    at += 8
    if at + records_length > len(content):
        raise ValueError(f"records length {records_length} exceeds the chunk record")
    return ChunkRecord(offset, length, start, end, size, crc, compression,
                       content[at : at + records_length])


def _attachment(content: memoryview, offset: int) -> Attachment:
    attachment = _parse(Attachment.read, content)
    (stored,) = struct.unpack_from("<I", content, len(content) - 4)
    if stored and zlib.crc32(content[:-4]) != stored:
        raise ValueError(f"attachment {attachment.name!r}: CRC mismatch")
    return attachment


def _decompress(chunk: ChunkRecord, verify_crc: bool, zstd: zstandard.ZstdDecompressor) -> bytes:
    if chunk.compression == "zstd":
        records = zstd.decompress(chunk.payload, max_output_size=chunk.size)
    elif chunk.compression == "lz4":
        import lz4.frame

        records = lz4.frame.decompress(chunk.payload)
    elif chunk.compression == "":
        records = bytes(chunk.payload)
    else:
        raise ValueError(f"unsupported compression {chunk.compression!r}")
    if len(records) != chunk.size:
        raise ValueError(f"decompressed to {len(records)} bytes, header says {chunk.size}")
    if verify_crc and chunk.crc and zlib.crc32(records) != chunk.crc:
        raise ValueError("CRC mismatch of the decompressed records")
    return records


def _collect_messages(scan: Scan, data: bytes, segments: list, chunks: dict[int, ChunkRecord],
                      verify_crc: bool, skip: set[int]):
    """Decompress each segment, then locate the message records of all of them.

    Chunks indexed as holding only channels of ``skip`` are left out. Chunks with a message
    index are located in one pass over all of them (:func:`_indexed`); other segments are
    walked record by record.
    """
    buffers: list[bytes] = []
    found: list[np.ndarray] = []  # rows: channel, sequence, log time, segment, start, stop
    indexed: list[tuple[int, ChunkRecord]] = []  # (segment number, chunk)
    zstd = zstandard.ZstdDecompressor()  # one per scan: not to be shared between threads
    for number, (offset, records, chunked) in enumerate(segments):
        chunk = chunks.get(offset) if chunked else None
        if chunk is not None and chunk.indexes and skip.issuperset(c for c, _, _ in chunk.indexes):
            for channel, _, count in chunk.indexes:
                if count:
                    scan.unread_counts[channel] = scan.unread_counts.get(channel, 0) + count
            scan.unread_chunks.append(chunk)
            buffers.append(b"")
            continue
        if chunk is not None:
            try:
                records = _decompress(chunk, verify_crc, zstd)
            except Exception as error:  # zstd/lz4 raise their own error types
                scan.damage.append(
                    Damage(
                        "corrupt_chunk",
                        offset,
                        f"chunk unreadable: {error}",
                        len(chunk.payload),
                        (chunk.start, chunk.end),
                    )
                )
                records = b""
        else:
            records = bytes(records)
        buffers.append(records)
        if chunk is not None and chunk.indexes and records:
            indexed.append((number, chunk))
        else:
            rows = _walk(scan, records, 0, len(records), offset)
            rows[:, 3] = number
            found.append(rows)
    segments = Segments(buffers)
    located, walked = _indexed(scan, data, segments, indexed)
    found += walked
    if any(len(rows) for rows in found):  # messages outside the located ones: into file order
        rows = np.concatenate([located, *found])
        rows = rows[np.lexsort((rows[:, 4], rows[:, 3]))]
    else:
        rows = located
    for channel in np.unique(rows[:, 0]).tolist():
        mine = rows[rows[:, 0] == channel]
        scan.messages[channel] = ChannelMessages(
            mine[:, 2].copy(), mine[:, 1].copy(), segments, mine[:, 3:].copy()
        )


def _indexed(scan: Scan, data: bytes, segments: Segments,
             indexed: list[tuple[int, ChunkRecord]]):
    """Locate the messages of the ``indexed`` chunks with their message indexes.

    Returns the located rows (channel, sequence, log time, segment, start, stop; in file
    order) and the rows found by walking: chunks whose index does not match them (reported as
    ``bad_index``), and byte ranges between indexed messages (schemas, channels, ...).
    """
    if not indexed:
        return np.empty((0, 6), np.int64), []
    arena, offsets = segments.arena()
    numbers = np.array([number for number, _ in indexed], np.int64)
    sizes = np.array([len(segments[number]) for number in numbers.tolist()], np.int64)
    records = np.array([r for _, chunk in indexed for r in chunk.indexes], np.int64)
    counts = records[:, 2]
    offset, log = index_entries(np.frombuffer(data, np.uint8), records[:, 1], counts)
    per_chunk = [len(chunk.indexes) for _, chunk in indexed]
    chunk_of_record = np.repeat(np.arange(len(indexed), dtype=np.int64), per_chunk)
    located = locate_messages(arena, offsets[numbers], sizes, np.repeat(chunk_of_record, counts),
                              offset, np.repeat(records[:, 0], counts), log)
    rows = located.rows
    rows[:, 3] = numbers[rows[:, 3]]
    walked = []
    for j in np.flatnonzero(located.bad).tolist():
        number, chunk = indexed[j]
        scan.damage.append(Damage("bad_index", chunk.offset,
                                  "message index does not match the chunk; chunk walked"))
        walked.append(_numbered(_walk(scan, segments[number], 0, int(sizes[j]), chunk.offset),
                                number))
    for j, a, b in located.holes.tolist():
        number, chunk = indexed[j]
        walked.append(_numbered(_walk(scan, segments[number], a, b, chunk.offset), number))
    return rows, walked


def _numbered(rows: np.ndarray, number: int) -> np.ndarray:
    rows[:, 3] = number
    return rows


def _walk(scan: Scan, blob: bytes, start: int, stop: int, file_offset: int) -> np.ndarray:
    """Walk the records in ``blob[start:stop]``; register schemas/channels, return messages."""
    found = []
    view = memoryview(blob)
    pos = start
    while pos < stop:
        if stop - pos < RECORD.size:
            scan.damage.append(
                Damage("bad_record", file_offset, "chunk ends inside a record header", stop - pos)
            )
            break
        op, length = RECORD.unpack_from(blob, pos)
        end = pos + RECORD.size + length
        if end > stop:
            scan.damage.append(
                Damage(
                    "bad_record", file_offset, f"{record_name(op)} record overruns its chunk",
                    stop - pos,
                )
            )
            break
        content = view[pos + RECORD.size : end]
        try:
            if op == Opcode.MESSAGE:
                channel, sequence, log_time, _ = MESSAGE_HEAD.unpack_from(blob, pos + 9)
                found.append((channel, sequence, log_time, 0, pos + MESSAGE_FIXED, end))
            elif op == Opcode.SCHEMA:
                schema = _parse(Schema.read, content)
                scan.schemas[schema.id] = schema
            elif op == Opcode.CHANNEL:
                channel_record = _parse(Channel.read, content)
                scan.channels[channel_record.id] = channel_record
        except Exception as error:  # malformed record content
            scan.damage.append(
                Damage(
                    "bad_record",
                    file_offset,
                    f"unreadable {record_name(op)} record in a chunk: {error}",
                    end - pos,
                )
            )
        pos = end
    return np.array(found, np.int64).reshape(-1, 6)
