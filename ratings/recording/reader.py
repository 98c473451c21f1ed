"""Read trial recordings into pandas DataFrames, check them, and recover damaged files.

``read_recording(path)`` returns a :class:`Recording`: one DataFrame per topic, the trial
metadata, the attachments, and a list of :class:`Problem` s. Both format versions are read
(docs/recording.md), each channel by its message encoding: CDR messages of the fixed-layout
topics (format 2) by their layout (:mod:`ratings.recording.cdr`: size, header, finite numbers,
bounds, flags), JSON messages (every topic of format 1, the others of format 2) against their
topic's schema (:mod:`ratings.recording._decode`; with ``full_validation=True`` additionally
with the JSON Schema stored in the file, via fastjsonschema). Time stamps are checked
(``log_time`` equals ``t``, time never runs backwards), and so are gaps in 100 Hz topics,
record numbers (MCAP sequence) and the knob's sample numbers, the knob calibration,
section-rating correction chains, and the summary section against the file
(:mod:`ratings.recording._summary`). A crashed or truncated file gives every message up to the
last complete chunk plus a problem and a :class:`RecoveredRecordingWarning` saying how much was
lost; only a file with nothing recoverable raises
(:class:`~ratings.exceptions.RecordingFormatError`).

DataFrame convention
--------------------
* Index ``record``: the record number of the message on its topic (MCAP sequence, 0-based);
  a missing number is a lost message.
* Columns: the leaf fields flattened, JSON path joined with ``.``, vector components
  appended with ``_`` and the unit in brackets: ``t [s]``, ``f_x [m/s^2]``,
  ``tripod.pos_psi [rad]``, ``hexapod.length_4 [m]``; dimensionless fields without unit
  (``section``, ``value``, ``seq``). ``df.attrs["fields"]`` maps every field path to its
  columns, ``df.attrs["units"]`` every column to its unit; :meth:`Recording.array` returns a
  field as an array (``rec.array("/sim/cues", "f")`` is (N, 3)).
* Null numbers are NaN; nullable integers use pandas ``Int64``. ``/rating/continuous`` has a
  derived column ``flag``: ``ok``, ``no_value`` (raw null), ``not_finite``, ``out_of_range``.
* ``/mca/diagnostics`` gets one column per key present (numeric keys as float64, NaN where
  absent); ``/trial/events`` keeps ``detail`` as dicts.
"""

from __future__ import annotations

import warnings
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
from mcap.records import Channel, Schema
from mcap.well_known import MessageEncoding, SchemaEncoding

from mca_runtime.process_tuning import frozen_gc
from ratings.exceptions import (
    MetadataError,
    RecordingError,
    RecordingFormatError,
    RecordingNotFoundError,
)
from ratings.recording._checks import (
    Problem,
    ProblemLog,
    check_knob,
    check_records,
    check_sections,
    check_times,
    validate_fully,
)
from ratings.recording._decode import DecodedTopic, decode_topic
from ratings.recording._handover import discard_unpacked, run_packed, unpack
from ratings.recording._scan import ChannelMessages, Scan, scan_mcap
from ratings.recording._summary import check_summary
from ratings.recording.cdr import cdr_layout
from ratings.recording.metadata import TRIAL_RECORD, Attachment, TrialMetadata
from ratings.recording.topics import CONTINUOUS, SECTION, TOPICS, Topic
from ratings.recording.trial_recording import Loss, Recording, RecoveredRecordingWarning, TopicStats

__all__ = [
    "Loss",
    "Problem",
    "Recording",
    "RecoveredRecordingWarning",
    "TopicStats",
    "read_recording",
    "read_trials",
]


def read_recording(
    path: str | Path,
    *,
    topics: Iterable[str] | None = None,
    full_validation: bool = False,
    warn: bool = True,
    content: bytes | None = None,
) -> Recording:
    """Read a trial recording (also an unfinished or damaged one).

    Parameters
    ----------
    path : str or Path
        The MCAP file.
    topics : iterable of str, optional
        Decode and check only these topics (default: all of the format).
    full_validation : bool
        Also validate every message with the JSON Schema stored in the file (fastjsonschema;
        slower, used by ``cuelab recording check``).
    warn : bool
        Emit a :class:`RecoveredRecordingWarning` when data was lost.
    content : bytes, optional
        The file's bytes, when the caller has read them already (e.g. to hash them); the
        file is not read again.

    Returns
    -------
    Recording

    Raises
    ------
    RecordingNotFoundError
        The file does not exist.
    RecordingFormatError
        The file is not MCAP, or nothing in it is recoverable.
    """
    path, selected = Path(path), _selection(topics)
    recording = _read(path, selected, full_validation, {}, _scan(path, selected, content))
    if warn:
        _warn_recovered(recording)
    return recording


def _scan(path: Path, selected: tuple[str, ...], content: bytes | None = None) -> Scan:
    """Scan the file, or its ``content``; chunks of unselected format topics stay compressed."""
    if content is None:
        if not path.is_file():
            raise RecordingNotFoundError(f"{path}: recording not found")
        content = path.read_bytes()
    try:
        return scan_mcap(content, skip_topics=set(TOPICS) - set(selected))
    except RecordingFormatError as error:
        raise RecordingFormatError(f"{path}: {error}") from None


def _read(
    path: Path,
    selected: tuple[str, ...],
    full_validation: bool,
    done: Mapping[int, _TopicResult],
    scan: Scan,
) -> Recording:
    """Read a recording from its ``scan``; the channels in ``done`` are decoded already."""
    problems = ProblemLog(str(path))
    loss = _damage(scan, problems)
    frames, channel_metadata, other, stats = _topics(
        scan, problems, selected, full_validation, done
    )
    if not scan.channels and not scan.metadata and (loss or scan.damage):
        raise RecordingFormatError(
            f"{path}: nothing recoverable ({'; '.join(p.message for p in problems.items)})"
        )
    if loss is not None:
        stopped = [df["t [s]"].max() for df in frames.values() if len(df)]
        loss = Loss(float(max(stopped)) if stopped else None, loss[0], loss[1])
        kind, prefix = (
            ("truncated", "")
            if scan.footer
            else ("unfinished", "recording not finished (no summary/footer): ")
        )
        problems.items.insert(0, Problem(str(path), kind, prefix + loss.describe()))
    check_summary(scan, problems)
    return Recording(
        path=path,
        topics=frames,
        metadata=_metadata(scan, problems),
        attachments=tuple(
            Attachment(a.name, a.media_type, a.data, a.create_time, a.log_time)
            for a in scan.attachments
        ),
        problems=problems.summarise(),
        finished=scan.footer and scan.data_end,
        loss=loss,
        channel_metadata=channel_metadata,
        other_topics=other,
        stats=stats,
        chunks=scan.chunk_count,
        format_version=_format_version(scan),
    )


def _warn_recovered(recording: Recording) -> None:
    if recording.loss is not None:
        warnings.warn(
            f"{recording.path}: {recording.loss.describe()}",
            RecoveredRecordingWarning,
            stacklevel=3,
        )


def _damage(scan: Scan, problems: ProblemLog) -> tuple[int, float | None] | None:
    """Report damage; return (unreadable bytes, unreadable seconds) or None if intact."""
    lost_bytes, lost_ns = 0, 0
    spans = False
    for damage in scan.damage:
        problems.add(damage.kind, f"byte {damage.offset}: {damage.message}")
        lost_bytes += damage.lost_bytes
        if damage.lost_span_ns is not None:
            spans = True
            lost_ns += max(0, damage.lost_span_ns[1] - damage.lost_span_ns[0])
    if scan.footer and not scan.damage:
        return None
    if not scan.footer or lost_bytes:
        return lost_bytes, (lost_ns * 1e-9 if spans else None)
    return None


def _selection(topics: Iterable[str] | None) -> tuple[str, ...]:
    if topics is None:
        return tuple(TOPICS)
    selected = tuple(topics)
    unknown = [name for name in selected if name not in TOPICS]
    if unknown:
        raise RecordingError(f"unknown topic {unknown[0]!r}; expected one of {', '.join(TOPICS)}")
    return selected


@dataclass(frozen=True)
class _TopicResult:
    """One topic of one file decoded and checked: what :func:`_topics` merges."""

    frame: pd.DataFrame
    stats: TopicStats
    problems: ProblemLog


def _format_version(scan: Scan) -> str | None:
    """Return the ``format_version`` of the (last) ``trial`` record, None without one."""
    records = [m for m in scan.metadata if m.name == TRIAL_RECORD]
    return records[-1].metadata.get("format_version") if records else None


def _encoding(topic: Topic, format_version: str | None) -> str:
    """Return the message encoding of a topic's messages in a format version of cuelab's."""
    cdr = topic.fixed_layout and format_version not in (None, "1")
    return MessageEncoding.CDR if cdr else MessageEncoding.JSON


def _channels(scan: Scan, problems: ProblemLog) -> dict[int, Channel]:
    """Return the channels, with lost channel records of cuelab files reconstructed."""
    channels = scan.all_channels()
    unknown = sorted(set(scan.messages) - set(channels))
    library = scan.header.library if scan.header else ""
    if unknown and library.startswith("cuelab"):
        names = list(TOPICS)
        version = _format_version(scan)
        for channel_id in unknown:
            if 1 <= channel_id <= len(names):
                topic = TOPICS[names[channel_id - 1]]
                channels[channel_id] = Channel(channel_id, topic.name,
                                               _encoding(topic, version), {}, 0)
        problems.add(
            "channel",
            f"channel records lost; channel ids mapped to cuelab's fixed topic order (format "
            f"{version or 1})",
        )
    return channels


def _topics(
    scan: Scan,
    problems: ProblemLog,
    selected: tuple[str, ...],
    full_validation: bool,
    done: Mapping[int, _TopicResult],
):
    channels = _channels(scan, problems)
    frames: dict[str, pd.DataFrame] = {}
    stats: dict[str, TopicStats] = {}
    channel_metadata: dict[str, Mapping[str, str]] = {}
    other: dict[str, int] = {}
    for channel_id, messages in scan.messages.items():
        if channel_id not in channels:
            problems.add(
                "channel",
                f"{len(messages)} messages on unknown channel {channel_id} (no channel record)",
            )
    for channel_id, channel in sorted(channels.items()):
        topic = TOPICS.get(channel.topic)
        if topic is None:
            messages = scan.messages.get(channel_id)
            other[channel.topic] = len(messages) if messages else 0
            continue
        if topic.name not in selected:
            continue
        channel_metadata[topic.name] = dict(channel.metadata)
        result = done.get(channel_id) or _topic(
            problems.path, scan, channel_id, channel, topic, full_validation
        )
        problems.extend(result.problems)
        frames[topic.name] = result.frame
        stats[topic.name] = result.stats
    for name in selected:
        frames.setdefault(name, _frame(TOPICS[name], DecodedTopic({}, np.zeros(0, np.int64)), []))
        stats.setdefault(name, TopicStats())
    frames = {name: frames[name] for name in selected}
    return frames, channel_metadata, other, {name: stats[name] for name in selected}


def _topic(
    path: str, scan: Scan, channel_id: int, channel: Channel, topic: Topic, full_validation: bool
) -> _TopicResult:
    """Decode and check the messages of one channel; its problems in a log of their own."""
    problems = ProblemLog(path)
    messages = scan.messages.get(channel_id)
    schema = scan.schema(channel.schema_id)
    decodable = _check_channel(scan, channel, schema, topic, problems)
    if messages is None or not decodable:
        empty = _frame(topic, DecodedTopic({}, np.zeros(0, np.int64)), [])
        n = len(messages) if messages is not None else 0
        return _TopicResult(empty, TopicStats(n, n), problems)
    decoded = _decode(topic, channel, messages)
    for position, reason in decoded.errors:
        problems.add("schema", reason, topic.name, int(messages.sequence[position]))
    if full_validation and schema is not None and channel.message_encoding == "json":
        validate_fully(topic, schema, messages, problems)
    record = messages.sequence[decoded.rows]
    frame = _frame(topic, decoded, record)
    gaps = check_times(topic, frame, messages.log_time[decoded.rows], problems)
    check_records(topic, messages.sequence, problems)
    if topic is CONTINUOUS:
        gaps = check_knob(frame, channel.metadata, problems)
    if topic is SECTION:
        check_sections(frame, problems)
    return _TopicResult(frame, TopicStats(len(messages), len(decoded.errors), *gaps), problems)


def _check_channel(scan: Scan, channel: Channel, schema: Schema | None, topic: Topic,
                   problems: ProblemLog) -> bool:
    """Check a channel's encoding and schema against the format; whether it can be decoded.

    JSON messages are decoded with the topic's fields whatever their schema's name; CDR
    messages only where the stored ros2msg definition has the format's layout.
    """
    encoding = channel.message_encoding
    version = _format_version(scan)
    if encoding not in (MessageEncoding.JSON, MessageEncoding.CDR) or (
            encoding == MessageEncoding.CDR and not topic.fixed_layout):
        problems.add("channel", f"message encoding {encoding!r} is not one the format uses "
                     f"for {topic.name} ({_encoding(topic, '2')!r}); messages not decoded",
                     topic.name)
        return False
    if encoding != _encoding(topic, version):
        problems.add("channel", f"message encoding {encoding!r}; format {version or 1} writes "
                     f"{topic.name} as {_encoding(topic, version)!r}", topic.name)
    if encoding == MessageEncoding.JSON:
        if schema is not None and schema.name != topic.schema_name:
            problems.add(
                "channel", f"schema {schema.name!r}, expected {topic.schema_name!r}", topic.name
            )
        return True
    layout = cdr_layout(topic)
    if schema is not None and not (schema.encoding == SchemaEncoding.ROS2
                                   and schema.name == layout.schema_name
                                   and layout.matches(schema.data)):
        problems.add("channel", f"schema {schema.name!r} ({schema.encoding}) is not format 2's "
                     f"{layout.schema_name} layout; messages not decoded", topic.name)
        return False
    return True


def _decode(topic: Topic, channel: Channel, messages: ChannelMessages) -> DecodedTopic:
    payloads = messages.payloads()
    if channel.message_encoding == MessageEncoding.CDR:
        return cdr_layout(topic).decode(*payloads.located())
    return decode_topic(topic, payloads)


def _frame(topic: Topic, decoded: DecodedTopic, record: Any) -> pd.DataFrame:
    columns = decoded.columns or _empty_columns(topic)
    frame = pd.DataFrame(columns, index=pd.Index(np.asarray(record, np.int64), name="record"))
    fields: dict[str, list[str]] = {}
    units: dict[str, str] = {}
    for column in topic.columns:
        if column.label in frame.columns:
            fields.setdefault(column.path, []).append(column.label)
            units[column.label] = column.field.unit_of(column.index or 0)
    for label in frame.columns:
        if label not in units:
            fields.setdefault(label, [label])
            units[label] = ""
    if topic is CONTINUOUS:
        frame["flag"] = _flags(frame, decoded)
    frame.attrs = {"topic": topic.name, "fields": fields, "units": units}
    return frame


def _empty_columns(topic: Topic) -> dict[str, Any]:
    kinds = {"number": float, "integer": np.int64, "boolean": bool, "raw": float}
    return {
        c.label: np.zeros(0, kinds.get(c.field.kind, object))
        for c in topic.columns
        if c.field.required
    }


def _flags(frame: pd.DataFrame, decoded: DecodedTopic) -> np.ndarray:
    n = len(frame)
    value_null = decoded.nulls.get("value", np.zeros(n, bool))
    raw_null = decoded.nulls.get("raw", np.zeros(n, bool))
    raw = frame["raw"].to_numpy(dtype=float)
    flags = np.full(n, "ok", dtype=object)
    flags[value_null & raw_null] = "no_value"
    flags[value_null & ~raw_null & ~np.isfinite(raw)] = "not_finite"
    flags[value_null & ~raw_null & np.isfinite(raw)] = "out_of_range"
    return flags


def _metadata(scan: Scan, problems: ProblemLog) -> TrialMetadata | None:
    records = [m for m in scan.metadata if m.name == TRIAL_RECORD]
    if not records:
        problems.add("metadata", f"no '{TRIAL_RECORD}' metadata record")
        return None
    try:
        return TrialMetadata.from_record(records[-1].metadata)
    except MetadataError as error:
        problems.add("metadata", str(error))
        return None


def _read_quietly(path: Path, topics: tuple[str, ...], full_validation: bool) -> Recording:
    return read_recording(path, topics=topics, full_validation=full_validation, warn=False)


def _read_part(path: Path, topics: tuple[str, ...], full_validation: bool) -> dict:
    """Decode and check the channels of ``topics`` only; return the results by channel id."""
    return _decode_part(path, _scan(path, topics), topics, full_validation)


def _decode_part(path: Path, scan: Scan, topics: tuple[str, ...], full_validation: bool) -> dict:
    channels = _channels(scan, ProblemLog(str(path)))
    return {
        channel_id: _topic(
            str(path), scan, channel_id, channel, TOPICS[channel.topic], full_validation
        )
        for channel_id, channel in sorted(channels.items())
        if channel.topic in topics
    }


def _halves(topics: tuple[str, ...]) -> tuple[tuple[str, ...], tuple[str, ...]]:
    """Split topics in two parts of about equal decoding work (columns x rate, greedy)."""
    parts: tuple[list[str], list[str]] = ([], [])
    work = [0.0, 0.0]
    weight = {name: len(TOPICS[name].columns) * (TOPICS[name].rate_hz or 1.0) for name in topics}
    for name in sorted(topics, key=weight.get, reverse=True):
        lighter = int(work[1] < work[0])
        parts[lighter].append(name)
        work[lighter] += weight[name]
    return tuple(parts[0]), tuple(parts[1])


def read_trials(
    paths: Iterable[str | Path],
    *,
    processes: int = 2,
    topics: Iterable[str] | None = None,
    full_validation: bool = False,
) -> list[Recording]:
    """Read several recordings (e.g. a participant's trials), in ``processes`` processes.

    The calling process reads its share too; results come back in the order of ``paths``.
    With two processes and an odd number of files, the topics of the last file are split
    between the two, so that both have the same work. Warnings about recovered recordings
    are emitted here, in the calling process. Other parameters as :func:`read_recording`.
    """
    paths = [Path(p) for p in paths]
    selected = _selection(topics)
    if processes <= 1 or len(paths) <= 1:
        recordings = [_read_quietly(p, selected, full_validation) for p in paths]
    else:
        recordings = _read_parallel(paths, processes, selected, full_validation)
    for recording in recordings:
        _warn_recovered(recording)
    return recordings


def _read_parallel(paths: Sequence[Path], processes: int, topics: tuple, full_validation: bool):
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor

    method = "fork" if "fork" in multiprocessing.get_all_start_methods() else "spawn"
    context = multiprocessing.get_context(method)
    split = processes == 2 and len(paths) % 2 == 1 and len(topics) > 1
    whole = len(paths) - 1 if split else len(paths)
    mine = list(range(0, whole, processes))
    theirs = [k for k in range(whole) if k % processes]
    results: dict[int, Recording] = {}
    waiting: list = []  # futures whose results (in shared memory) are not unpacked yet
    try:  # forked children must not touch (and so copy) the parent's objects in a GC pass
        with frozen_gc(), ProcessPoolExecutor(processes - 1, mp_context=context) as pool:
            futures = {  # results come back through shared memory (ratings.recording._handover)
                k: pool.submit(run_packed, _read_quietly, paths[k], topics, full_validation)
                for k in theirs}
            waiting.extend(futures.values())
            if split:  # the other process decodes one half of the last file's topics
                local, remote = _halves(topics)
                part = pool.submit(run_packed, _read_part, paths[-1], remote, full_validation)
                waiting.append(part)
            for k in mine:
                results[k] = _read_quietly(paths[k], topics, full_validation)
            if split:
                results[whole] = _read_split(paths[-1], topics, local, full_validation, part)
                waiting.remove(part)
            for k, future in futures.items():
                results[k] = unpack(future.result())
                waiting.remove(future)
    finally:
        discard_unpacked(waiting)  # after an error: the pool has finished, free their blocks
    return [results[k] for k in range(len(paths))]


def _read_split(
    path: Path, topics: tuple, local: tuple, full_validation: bool, part: Any
) -> Recording:
    """Read a file, decoding the ``local`` topics here and taking the others from ``part``.

    ``part`` is the future of the packed :func:`_read_part` of the other topics elsewhere.
    """
    scan = _scan(path, topics)
    done = _decode_part(path, scan, local, full_validation)
    return _read(path, topics, full_validation, done | unpack(part.result()), scan)
