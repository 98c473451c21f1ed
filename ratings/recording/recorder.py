"""Crash-safe MCAP recorder of one trial.

The :class:`Recorder` writes every message as it arrives into zstd-compressed MCAP chunks that
hold at most ``chunk_seconds`` (1 s) of simulation time: when a message's time enters the next
second, the open chunks are written (``McapWriter.flush``) and the file is ``fsync``-ed. There
is one open chunk per chunk group (``Topic.chunk_group``): the trial topics and the simulator
topics go into chunks of their own, so the analysis decompresses only a quarter of the file.
A process killed with SIGKILL therefore loses at most the last second of data;
``ratings.recording.reader`` recovers everything before it with a warning. Post-hoc and section
ratings (entered by hand, irreplaceable) are made durable immediately. The file is written under its
final name — a partial file is recoverable where it is expected — and an existing file is
never overwritten.

The file is format 2 (:data:`FORMAT_VERSION`, docs/recording.md): the topics of fixed layout
as CDR messages with ros2msg schemas (:mod:`ratings.recording.cdr`), the others as JSON with
JSON Schemas; every message is checked against its topic's fields before it is written.
The 100 Hz topics can also be written a block of samples at a time from arrays
(:meth:`Recorder.write_block`, :mod:`ratings.recording.samples`): the block is checked against the
schema and encoded in a few numpy calls — or, for a drive whose messages were encoded
beforehand (:class:`ratings.recording.samples.EncodedSamples`), taken from them after a
bit-for-bit comparison of the values — and added to the chunk as runs of messages
(:class:`ratings.recording._writer.McapWriter`). Either way the file holds the same messages as
writing them one by one.

With ``writer_thread=True`` the MCAP work (chunking, compression, write, fsync) runs in a
background thread fed by a bounded queue, and a write call only encodes, checks and enqueues
the message (``benchmarks/recorder_bench.py`` measures both modes). A full queue blocks the
caller rather than dropping data; messages still queued when the process is killed are lost
in addition to the open chunk.
"""

from __future__ import annotations

import json
import math
import os
import queue
import threading
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from mcap import __version__ as mcap_version
from mcap.well_known import MessageEncoding, SchemaEncoding
from numpy.typing import ArrayLike

from ratings.exceptions import (
    MessageError,
    RecordingError,
    RecordingExistsError,
    RecordingNotFoundError,
    RecordingWriteError,
)
from ratings.recording._decode import check_message
from ratings.recording._writer import McapWriter
from ratings.recording.cdr import cdr_layout
from ratings.recording.messages import event_message
from ratings.recording.metadata import TRIAL_RECORD, Attachment, TrialMetadata, software_version
from ratings.recording.samples import EncodedSamples, sample_layout
from ratings.recording.topics import (
    CONTINUOUS,
    EVENTS,
    POSTHOC,
    SECTION,
    TOPICS,
    Topic,
    encode_message,
    json_schema,
    nonfinite_paths,
    t_to_ns,
)
from ratings.scale import KnobCalibration

__all__ = ["FORMAT_VERSION", "Recorder", "fsync_directory"]

FORMAT_VERSION = "2"
"""Version of the recording format written, stored as ``format_version`` in the ``trial``
record (1: every topic JSON; 2: the fixed-layout topics CDR)."""

_DURABLE_AT_ONCE = frozenset({POSTHOC.name, SECTION.name})
_CHUNK_SIZE_LIMIT = 4 << 20  # [bytes] safety bound; 1 s of all topics is ~0.2 MB
_COMPRESSION_LEVEL = 1  # zstd; faster than 3 and no larger on trial data (recorder_bench.py)
_FLUSH, _STOP = object(), object()

_Run = tuple[int, np.ndarray, Any, np.ndarray, np.ndarray]
"""Messages of one channel: channel id, log times, joined payloads, end offsets, sequences."""


class _Sink:
    """The MCAP writer with time-based chunk boundaries and fsync (single-threaded use)."""

    def __init__(self, stream: Any, chunk_seconds: float) -> None:
        self.stream = stream
        self.chunk_seconds = chunk_seconds
        self.writer = McapWriter(stream, chunk_size=_CHUNK_SIZE_LIMIT,
                                 compression_level=_COMPRESSION_LEVEL)
        self._chunk = -math.inf
        self._pending = 0

    def _enter(self, chunk: float) -> None:
        if chunk > self._chunk:
            if self._pending:
                self.flush()
            self._chunk = chunk

    def add(self, channel_id: int, log_time: int, data: bytes, sequence: int) -> None:
        self._enter(math.floor(log_time * 1e-9 / self.chunk_seconds))
        self.writer.add_message(channel_id, log_time, data, log_time, sequence)
        self._pending += 1

    def add_runs(self, segments: list[tuple[int, list[_Run]]]) -> None:
        """Add runs of messages, grouped by the chunk (second) they belong to, in order."""
        for chunk, runs in segments:
            self._enter(chunk)
            for run in runs:
                self.writer.add_messages(*run)
                self._pending += run[1].shape[0]

    def flush(self) -> None:
        self.writer.flush()
        os.fsync(self.stream.fileno())
        self._pending = 0

    def finish(self) -> None:
        self.writer.finish()
        self.stream.flush()
        os.fsync(self.stream.fileno())


class Recorder:
    """Record one trial into an MCAP file, crash-safe (see the module docstring).

    Use as a context manager (``finish`` runs on exit, also after an exception, so an aborted
    trial keeps its recording) or call :meth:`start` and :meth:`finish` explicitly.

    Parameters
    ----------
    path : str or Path
        The file to create; it must not exist.
    metadata : TrialMetadata
        Written as the metadata record ``trial`` before any message.
    attachments : sequence of Attachment
        Files to store in the recording (e.g. the protocol).
    knob_calibration : KnobCalibration or None
        Stored as metadata of the ``/rating/continuous`` channel.
    chunk_seconds : float
        Simulation time per chunk [s]; the most a kill -9 loses.
    writer_thread : bool
        Do the MCAP work in a background thread.
    queue_size : int
        Bound of the writer thread's queue [messages].

    Examples
    --------
    >>> with Recorder(path, TrialMetadata(participant="P01")) as rec:  # doctest: +SKIP
    ...     rec.write("/sim/cues", cues_message(0.0, [0, 0, 9.81], [0, 0, 0]))
    """

    def __init__(
        self,
        path: str | Path,
        metadata: TrialMetadata,
        *,
        attachments: Sequence[Attachment] = (),
        knob_calibration: KnobCalibration | None = None,
        chunk_seconds: float = 1.0,
        writer_thread: bool = False,
        queue_size: int = 1024,
    ) -> None:
        if not (chunk_seconds > 0 and math.isfinite(chunk_seconds)):
            raise RecordingError(f"chunk_seconds must be > 0 s, got {chunk_seconds!r}")
        self.path = Path(path)
        self.metadata = metadata
        self.attachments = tuple(attachments)
        self.knob_calibration = knob_calibration
        self.chunk_seconds = chunk_seconds
        self.writer_thread = writer_thread
        self.queue_size = queue_size
        self.counts: dict[str, int] = dict.fromkeys(TOPICS, 0)
        """Messages written per topic (the next record number)."""
        self.last_t = 0.0
        """Largest trial time written so far [s]."""
        self._channels: dict[str, int] = {}
        self._stream: Any = None
        self._sink: _Sink | None = None
        self._queue: queue.Queue | None = None
        self._thread: threading.Thread | None = None
        self._thread_error: BaseException | None = None
        self._finished = False

    # --- lifecycle -----------------------------------------------------------------------

    def start(self) -> Recorder:
        """Create the file and write header, schemas, channels, metadata and attachments.

        Raises
        ------
        RecordingExistsError
            The file exists (it is never overwritten).
        RecordingNotFoundError
            The folder does not exist.
        """
        if self._sink is not None:
            raise RecordingError(f"{self.path}: recorder already started")
        # Everything is prepared before the file is created, and its first bytes go out in one
        # write right after: a process killed in between leaves an empty file, so that window
        # is kept to the few records' serialisation (the directory is fsync-ed after).
        schemas = [(topic, *_schema(topic)) for topic in TOPICS.values()]
        library = f"{software_version()} (mcap-python {mcap_version})"
        record = self.metadata.to_record() | {"format_version": FORMAT_VERSION}
        try:
            self._stream = open(self.path, "xb")  # noqa: SIM115  (closed in finish)
        except FileExistsError:
            raise RecordingExistsError(
                f"{self.path}: file exists; a recording is never overwritten (choose a new name)"
            ) from None
        except FileNotFoundError:
            raise RecordingNotFoundError(
                f"{self.path}: folder {self.path.parent} does not exist"
            ) from None
        sink = _Sink(self._stream, self.chunk_seconds)
        sink.writer.start(profile="", library=library)
        for topic, schema, encoding in schemas:
            schema_id = sink.writer.register_schema(*schema, chunk_group=topic.chunk_group)
            self._channels[topic.name] = sink.writer.register_channel(
                topic.name, encoding, schema_id, self._channel_metadata(topic),
                chunk_group=topic.chunk_group,
            )
        sink.writer.add_metadata(TRIAL_RECORD, record)
        for attachment in self.attachments:
            sink.writer.add_attachment(
                attachment.create_time_ns,
                attachment.log_time_ns,
                attachment.name,
                attachment.media_type,
                attachment.data,
            )
        sink.flush()
        fsync_directory(self.path.parent)
        self._sink = sink
        if self.writer_thread:
            self._queue = queue.Queue(maxsize=self.queue_size)
            self._thread = threading.Thread(
                target=self._run_thread, name="mcap-writer", daemon=True
            )
            self._thread.start()
        return self

    def _channel_metadata(self, topic: Topic) -> dict[str, str]:
        metadata = {"rate_hz": f"{topic.rate_hz:g}"} if topic.rate_hz else {}
        if topic is CONTINUOUS and self.knob_calibration is not None:
            metadata |= self.knob_calibration.channel_metadata()
        return metadata

    def __enter__(self) -> Recorder:
        return self.start()

    def __exit__(self, exc_type: type | None, exc: BaseException | None, tb: object) -> None:
        if exc is not None and self._sink is not None and not self._finished:
            try:
                detail = {"reason": "technical", "error": f"{exc_type.__name__}: {exc}"}
                self.write(EVENTS, event_message(self.last_t, "abort", detail))
            except RecordingError:
                pass  # the original exception is the one to report
        self.finish()

    def finish(self) -> None:
        """Write the last chunk, the summary and the footer; fsync and close (idempotent)."""
        if self._finished or self._sink is None:
            return
        self._finished = True
        try:
            if self._thread is not None:
                self._put(_STOP)
                self._thread.join()
                self._raise_thread_error()
            self._sink.finish()
        except OSError as error:
            raise RecordingWriteError(
                f"{self.path}: finishing the recording failed: {error}"
            ) from None
        finally:
            self._stream.close()

    @property
    def finished(self) -> bool:
        """Whether :meth:`finish` has run."""
        return self._finished

    # --- writing -------------------------------------------------------------------------

    def write(self, topic: str | Topic, message: Mapping[str, Any]) -> int:
        """Write one message; return its record number on the topic (MCAP sequence).

        Parameters
        ----------
        topic : str or Topic
            One of :data:`ratings.recording.topics.TOPICS`.
        message : Mapping
            The message (see :mod:`ratings.recording.messages`, :mod:`ratings.inputs.knob`,
            :mod:`ratings.inputs.leader_ratings` for builders).

        Raises
        ------
        MessageError
            The message does not match the topic's schema (nothing is written).
        RecordingWriteError
            The file cannot be written.
        """
        topic = _topic(topic)
        if self._sink is None or self._finished:
            raise RecordingError(f"{self.path}: recorder is not running (start() it first)")
        if topic.fixed_layout:
            data = cdr_layout(topic).encode_message(message)
        else:
            data = _json_message(topic, message)
        t = float(message["t"])
        record = self.counts[topic.name]
        item = (self._channels[topic.name], t_to_ns(t), data, record)
        if self._queue is not None:
            self._put(item)
        else:
            self._guard_io(self._sink.add, *item)
        self.counts[topic.name] = record + 1
        self.last_t = max(self.last_t, t)
        if topic.name in _DURABLE_AT_ONCE:
            self.flush()
        return record

    def write_block(
        self,
        blocks: Mapping[str | Topic, Mapping[str, ArrayLike]],
        cached: Mapping[str, tuple[EncodedSamples, int]] | None = None,
    ) -> None:
        """Write n consecutive samples of one or more 100 Hz topics from arrays.

        The same messages as n :meth:`write` calls per topic (record numbers, log times,
        message bytes), split into the chunks of their seconds.

        Parameters
        ----------
        blocks : Mapping
            Topic (one of :data:`ratings.recording.samples.SAMPLED_TOPICS`) → its columns, keyed by
            :attr:`ratings.recording.samples.SampleLayout.paths` (``t`` (n,) [s] non-decreasing,
            ``f`` (n, 3), …).
        cached : Mapping, optional
            Topic name → (:class:`~ratings.recording.samples.EncodedSamples`, index of the block's
            first sample in it): its messages are written where the block's values are bit
            for bit the cached ones; anything else is encoded afresh.

        Raises
        ------
        MessageError
            A block does not match its topic's schema (names sample and field; nothing of
            any topic is written), or its times run backwards within the block.
        RecordingWriteError
            The file cannot be written.
        """
        if self._sink is None or self._finished:
            raise RecordingError(f"{self.path}: recorder is not running (start() it first)")
        cached = cached or {}
        encoded = []
        for key, columns in blocks.items():
            topic = _topic(key)
            layout = sample_layout(topic)
            values = layout.matrix(columns)
            hit = cached.get(topic.name)
            payloads = None if hit is None else hit[0].take(hit[1], values)
            if payloads is None:
                layout.check(values)
                payloads = layout.encode(values)
            t = values[:, 0]
            if np.any(np.diff(t) < 0):
                k = int(np.argmax(np.diff(t) < 0))
                raise MessageError(f"{topic.name}: block times run backwards at sample {k + 1} "
                                   f"({t[k]!r} s, then {t[k + 1]!r} s)")
            encoded.append((topic, t, *payloads))
        segments: dict[int, list[_Run]] = {}
        for topic, t, payloads, ends in encoded:
            n = t.shape[0]
            if n == 0:
                continue
            log_times = np.rint(t * 1e9).astype(np.int64)  # t_to_ns, ties to even
            chunks = np.floor(log_times * 1e-9 / self.chunk_seconds).astype(np.int64)
            cuts = np.flatnonzero(np.diff(chunks)) + 1
            sequences = np.arange(self.counts[topic.name], self.counts[topic.name] + n)
            body = memoryview(payloads)
            for a, b in zip([0, *cuts.tolist()], [*cuts.tolist(), n], strict=True):
                first = int(ends[a - 1]) if a else 0
                run = (self._channels[topic.name], log_times[a:b],
                       body[first:int(ends[b - 1])], ends[a:b] - first, sequences[a:b])
                segments.setdefault(int(chunks[a]), []).append(run)
            self.counts[topic.name] += n
            self.last_t = max(self.last_t, float(t[-1]))
        ordered = sorted(segments.items())
        if self._queue is not None:
            self._put(("runs", ordered))
        else:
            self._guard_io(self._sink.add_runs, ordered)

    def flush(self) -> None:
        """Write the open chunk and fsync now (blocks until done in writer-thread mode)."""
        if self._sink is None or self._finished:
            return
        if self._queue is None:
            self._guard_io(self._sink.flush)
            return
        done = threading.Event()
        self._put((_FLUSH, done))
        while not done.wait(0.1):
            self._raise_thread_error()
        self._raise_thread_error()

    def _guard_io(self, function: Any, *args: Any) -> None:
        try:
            function(*args)
        except OSError as error:
            raise RecordingWriteError(f"{self.path}: write failed: {error}") from None

    # --- writer thread -------------------------------------------------------------------

    def _put(self, item: Any) -> None:
        while True:
            self._raise_thread_error()
            try:
                self._queue.put(item, timeout=0.1)
                return
            except queue.Full:
                if not self._thread.is_alive():
                    self._raise_thread_error()
                    raise RecordingWriteError(f"{self.path}: writer thread stopped") from None

    def _raise_thread_error(self) -> None:
        if self._thread_error is not None:
            raise RecordingWriteError(
                f"{self.path}: writer thread failed: {self._thread_error}"
            ) from self._thread_error

    def _run_thread(self) -> None:
        get, sink = self._queue.get, self._sink
        try:
            while True:
                item = get()
                if item is _STOP:
                    return
                if item[0] is _FLUSH:
                    sink.flush()
                    item[1].set()
                elif item[0] == "runs":
                    sink.add_runs(item[1])
                else:
                    sink.add(*item)
        except BaseException as error:  # reported to the caller by _raise_thread_error
            self._thread_error = error


def _topic(topic: str | Topic) -> Topic:
    if isinstance(topic, Topic):
        return topic
    try:
        return TOPICS[topic]
    except KeyError:
        raise MessageError(
            f"unknown topic {topic!r}; expected one of {', '.join(TOPICS)}"
        ) from None


def _schema(topic: Topic) -> tuple[tuple[str, str, bytes], str]:
    """Return a topic's schema (name, encoding, data) and message encoding in format 2."""
    if topic.fixed_layout:
        layout = cdr_layout(topic)
        return (layout.schema_name, SchemaEncoding.ROS2,
                layout.schema_text.encode()), MessageEncoding.CDR
    return (topic.schema_name, SchemaEncoding.JSONSchema,
            _json_bytes(json_schema(topic))), MessageEncoding.JSON


def _json_message(topic: Topic, message: Mapping[str, Any]) -> bytes:
    """Encode a message of a JSON topic and check it (``_decode.check_message``).

    Raises
    ------
    MessageError
        The message does not match the topic's schema (names the field).
    """
    data = encode_message(topic, message)
    reason = check_message(topic, data)
    if reason is not None:
        where = next(nonfinite_paths(message), None)
        if where is not None:
            reason = (
                f"field {where} is not finite; NaN/Infinity are allowed only in the knob's "
                "raw value, diagnostics and event details"
            )
        raise MessageError(f"{topic.name}: {reason}")
    return data


def _json_bytes(value: Any) -> bytes:
    return json.dumps(value, separators=(",", ":")).encode()


def fsync_directory(folder: Path) -> None:
    """Fsync a directory so that a new entry or a rename in it survives a crash or power cut."""
    fd = os.open(folder, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)
