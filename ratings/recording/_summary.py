"""The summary section held against the file: CRCs, indexes, statistics, summary offsets.

A reader that trusts the summary (``mcap.reader``'s indexed reading) fails on a flipped byte
in a chunk index and reports wrong message counts from a flipped statistics record. The
cuelab reader reads the data section itself and is not misled, but a file whose summary says
something else than its data is damaged all the same. :func:`check_summary` reports, as
``summary`` problems, everything the format lets it verify:

* the data end record's CRC of the data section and the footer's CRC of the summary section
  (where the writer computed them: not 0), against the bytes;
* where the footer says the summary and its offsets start, and that every summary offset
  record spans a run of records of its opcode;
* the summary's schema and channel records against those of the data section;
* every chunk index against its chunk (offset, length, times, sizes, compression, the
  offsets and length of its message indexes), and every chunk having one;
* every attachment and metadata index against its record;
* every field of the statistics record against the file: messages per channel and in all,
  first and last log time, and the numbers of schemas, channels, chunks, attachments and
  metadata records.

Chunks left compressed (``skip_topics``) count with their message indexes and chunk headers.
"""

from __future__ import annotations

from collections.abc import Iterable
from typing import Any

from mcap.opcode import Opcode

from ratings.recording._checks import ProblemLog
from ratings.recording._scan import Scan, Summary, record_name

__all__ = ["check_summary"]


def check_summary(scan: Scan, problems: ProblemLog) -> None:
    """Report every way the summary section (and the CRCs) disagree with the file."""
    if not scan.footer:
        return  # unfinished: reported as such, there is no summary to hold against anything
    summary = scan.summary
    if scan.data_crc and scan.computed_data_crc != scan.data_crc:
        problems.add("summary", f"data section CRC {scan.data_crc:#010x} (data end record) "
                     f"does not match its bytes ({scan.computed_data_crc:#010x})")
    if not summary.start:
        return
    if summary.crc and summary.computed_crc != summary.crc:
        computed = "none" if summary.computed_crc is None else f"{summary.computed_crc:#010x}"
        problems.add("summary", f"summary section CRC {summary.crc:#010x} (footer) does not "
                     f"match its bytes ({computed})")
    _offsets(summary, problems)
    _records("schema", summary.schemas, scan.schemas, problems)
    _records("channel", summary.channels, scan.channels, problems)
    _chunk_indexes(scan, problems)
    _attachment_indexes(scan, problems)
    _metadata_indexes(scan, problems)
    _statistics(scan, problems)


def _offsets(summary: Summary, problems: ProblemLog) -> None:
    """Check the footer's offsets, and every summary offset's run of records."""
    first = summary.records[0][0] if summary.records else None
    if first != summary.start:
        problems.add("summary", f"footer says the summary starts at byte {summary.start}; "
                     f"the first record after the data end is at byte {first}")
    records = {offset: (opcode, size) for offset, opcode, size in summary.records}
    group_records = [o for o, op, _ in summary.records if op == Opcode.SUMMARY_OFFSET]
    if (group_records[0] if group_records else 0) != summary.offset_start:
        problems.add("summary", f"footer says the summary offsets start at byte "
                     f"{summary.offset_start}; the first summary offset record is at byte "
                     f"{group_records[0] if group_records else None}")
    for offset in summary.offsets:
        at, stop = offset.group_start, offset.group_start + offset.group_length
        while at < stop and records.get(at, (None,))[0] == offset.group_opcode:
            at += records[at][1]
        if at != stop:
            problems.add("summary", f"summary offset of the {record_name(offset.group_opcode)} "
                         f"records (bytes {offset.group_start}-{stop}) does not span records "
                         f"of that kind (stops matching at byte {at})")


def _records(kind: str, summary: dict[int, Any], data: dict[int, Any],
             problems: ProblemLog) -> None:
    for record_id, record in summary.items():
        if record_id in data and data[record_id] != record:
            problems.add("summary", f"summary {kind} record {record_id} differs from the data "
                         f"section's ({record!r} vs {data[record_id]!r})")


def _differences(pairs: Iterable[tuple[str, Any, Any]]) -> str:
    return ", ".join(f"{name} {said!r} (file: {found!r})" for name, said, found in pairs
                     if said != found)


def _chunk_indexes(scan: Scan, problems: ProblemLog) -> None:
    chunks = {chunk.offset: chunk for chunk in scan.chunks}
    indexed = set()
    for k, index in enumerate(scan.summary.chunk_indexes):
        chunk = chunks.get(index.chunk_start_offset)
        if chunk is None:
            problems.add("summary", f"chunk index {k} points at byte "
                         f"{index.chunk_start_offset}, where no chunk record starts")
            continue
        indexed.add(chunk.offset)
        differs = _differences([
            ("chunk_length", index.chunk_length, chunk.length),
            ("message_start_time", index.message_start_time, chunk.start),
            ("message_end_time", index.message_end_time, chunk.end),
            ("compression", index.compression, chunk.compression),
            ("compressed_size", index.compressed_size, len(chunk.payload)),
            ("uncompressed_size", index.uncompressed_size, chunk.size),
            ("message_index_offsets", index.message_index_offsets, chunk.index_records),
            ("message_index_length", index.message_index_length, chunk.index_length),
        ])
        if differs:
            problems.add("summary", f"chunk index {k} (chunk at byte {chunk.offset}) differs "
                         f"from the chunk: {differs}")
    missing = [chunk.offset for chunk in scan.chunks if chunk.offset not in indexed]
    if missing and scan.summary.chunk_indexes:
        problems.add("summary", f"{len(missing)} chunks have no chunk index (the first at byte "
                     f"{missing[0]})")


def _attachment_indexes(scan: Scan, problems: ProblemLog) -> None:
    _indexed_records("attachment", scan.summary.attachment_indexes,
                     scan.attachment_records, scan.attachments, problems,
                     lambda index, length, a: [
                         ("length", index.length, length), ("name", index.name, a.name),
                         ("media_type", index.media_type, a.media_type),
                         ("create_time", index.create_time, a.create_time),
                         ("log_time", index.log_time, a.log_time),
                         ("data_size", index.data_size, len(a.data))])


def _metadata_indexes(scan: Scan, problems: ProblemLog) -> None:
    _indexed_records("metadata", scan.summary.metadata_indexes, scan.metadata_records,
                     scan.metadata, problems,
                     lambda index, length, m: [("length", index.length, length),
                                               ("name", index.name, m.name)])


def _indexed_records(kind: str, indexes: list, places: list[tuple[int, int]], records: list,
                     problems: ProblemLog, fields: Any) -> None:
    """Hold each index (``offset``, ``name``, ...) against the record at its offset.

    ``fields(index, length, record)`` gives (name, said by the index, found) to compare.
    """
    found = {offset: (length, record)
             for (offset, length), record in zip(places, records, strict=True)}
    for index in indexes:
        place = found.pop(index.offset, None)
        if place is None:
            problems.add("summary", f"{kind} index {index.name!r} points at byte "
                         f"{index.offset}, where no {kind} record starts")
            continue
        differs = _differences(fields(index, *place))
        if differs:
            problems.add("summary", f"{kind} index of byte {index.offset} differs from the "
                         f"record: {differs}")
    for offset, (_, record) in found.items() if indexes else ():
        problems.add("summary", f"{kind} record {record.name!r} (byte {offset}) has no index")


def _statistics(scan: Scan, problems: ProblemLog) -> None:
    statistics = scan.summary.statistics
    if statistics is None:
        return
    counts = {channel: len(messages) for channel, messages in scan.messages.items()}
    for channel, count in scan.unread_counts.items():
        counts[channel] = counts.get(channel, 0) + count
    channels = scan.all_channels()
    for channel in sorted(set(counts) | set(statistics.channel_message_counts)):
        said, found = statistics.channel_message_counts.get(channel, 0), counts.get(channel, 0)
        if said != found:
            topic = channels[channel].topic if channel in channels else None
            problems.add("summary", f"statistics count {said} messages on channel {channel}, "
                         f"the file has {found}", topic)
    starts = [int(m.log_time.min()) for m in scan.messages.values() if len(m)]
    ends = [int(m.log_time.max()) for m in scan.messages.values() if len(m)]
    starts += [chunk.start for chunk in scan.unread_chunks]
    ends += [chunk.end for chunk in scan.unread_chunks]
    schemas = set(scan.schemas) | set(scan.summary.schemas)
    differs = _differences([
        ("message_count", statistics.message_count, sum(counts.values())),
        ("message_start_time", statistics.message_start_time, min(starts, default=0)),
        ("message_end_time", statistics.message_end_time, max(ends, default=0)),
        ("schema_count", statistics.schema_count, len(schemas - {0})),
        ("channel_count", statistics.channel_count, len(channels)),
        ("chunk_count", statistics.chunk_count, len(scan.chunks)),
        ("attachment_count", statistics.attachment_count, len(scan.attachments)),
        ("metadata_count", statistics.metadata_count, len(scan.metadata)),
    ])
    if differs:
        problems.add("summary", f"statistics record differs from the file: {differs}")

