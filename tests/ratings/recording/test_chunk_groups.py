"""Chunk groups: the writer keeps groups of topics in chunks of their own, the reader skips them."""

import io

import numpy as np
import pytest
from mcap.reader import make_reader
from mcap.records import Channel, Message, Schema
from mcap.stream_reader import StreamReader

from ratings.recording._scan import scan_mcap
from ratings.recording._writer import McapWriter
from ratings.recording.reader import read_recording
from ratings.recording.topics import TOPICS
from tests.ratings.trial_data import record_trial

SIMULATOR = {name for name, topic in TOPICS.items() if topic.chunk_group == "simulator"}
TRIAL = tuple(name for name in TOPICS if name not in SIMULATOR)


def _grouped_file() -> bytes:
    """Channels /a, /b in group "a", /c in group "b" with a schema registered in group "a"."""
    stream = io.BytesIO()
    writer = McapWriter(stream, chunk_size=4 << 20)
    writer.start("", "test")
    shared = writer.register_schema("s.S", "jsonschema", b"{}", chunk_group="a")
    writer.register_channel("/a", "json", shared, {}, chunk_group="a")
    writer.register_channel("/b", "json", shared, {}, chunk_group="a")
    writer.register_channel("/c", "json", shared, {}, chunk_group="b")
    for second in range(3):
        for k in range(50):
            t = second * 10**9 + k * 2 * 10**7
            for channel in (1, 2, 3):
                writer.add_message(channel, t, b'{"t":%d}' % t, t, second * 50 + k)
        writer.flush()
    writer.finish()
    return stream.getvalue()


def test_each_chunk_holds_one_group_and_every_record_precedes_its_use():
    data = _grouped_file()
    summary = make_reader(io.BytesIO(data)).get_summary()
    groups = [sorted(index.message_index_offsets) for index in summary.chunk_indexes]
    assert groups == [[1, 2], [3]] * 3  # one chunk per group and flush, in order of first use
    schemas, channels, seen = 0, set(), set()
    for record in StreamReader(io.BytesIO(data), emit_chunks=False).records:
        if isinstance(record, Schema):
            schemas += 1
            seen.add(record.id)
        elif isinstance(record, Channel):
            assert record.schema_id in seen
            channels.add(record.id)
        elif isinstance(record, Message):
            assert record.channel_id in channels
    assert schemas == 1 + 1 + 1  # group a's chunk, repeated in group b's, and the summary
    messages = [(c.topic, m.log_time) for _, c, m in make_reader(io.BytesIO(data)).iter_messages()]
    assert len(messages) == 450 and sorted(messages) == sorted(
        (topic, s * 10**9 + k * 2 * 10**7) for topic in ("/a", "/b", "/c")
        for s in range(3) for k in range(50)
    )


class _CountingStream(io.BytesIO):
    writes = 0

    def write(self, data):
        self.writes += 1
        return super().write(data)


def test_a_flush_writes_the_chunks_of_all_groups_in_one_call():
    stream = _CountingStream()
    writer = McapWriter(stream)
    writer.start("", "test")
    schema = writer.register_schema("s.S", "jsonschema", b"{}")
    for name, group in (("/a", "a"), ("/b", "b"), ("/c", "c")):
        writer.register_channel(name, "json", schema, {}, chunk_group=group)
    for channel in (1, 2, 3):
        writer.add_message(channel, 5, b'{"t":0}', 5, 0)
    writer.flush()  # one call: a kill cannot fall between the groups' chunks
    before = stream.writes
    for channel in (1, 2, 3):
        writer.add_message(channel, 10**9, b'{"t":1}', 10**9, 1)
    writer.flush()
    assert stream.writes - before == 1
    writer.finish()
    summary = make_reader(io.BytesIO(stream.getvalue())).get_summary()
    assert [sorted(ix.message_index_offsets) for ix in summary.chunk_indexes] == [[1], [2], [3]] * 2


@pytest.fixture(scope="module")
def recorded(tmp_path_factory):
    return record_trial(tmp_path_factory.mktemp("groups") / "trial.mcap", seed=9)


def _messages(scan, topics):
    ids = {i for i, c in scan.channels.items() if c.topic in topics}
    return {i: (m.log_time.tolist(), m.sequence.tolist(), [bytes(d) for d in m.data])
            for i, m in scan.messages.items() if i in ids}


def test_skipped_topics_leave_the_other_topics_as_a_full_scan_reads_them(recorded):
    data = recorded.read_bytes()
    full = scan_mcap(data)
    part = scan_mcap(data, skip_topics=SIMULATOR)
    simulator = {i for i, c in full.channels.items() if c.topic in SIMULATOR}
    assert len(simulator) == 3 and part.unread_channels == simulator
    assert not set(part.messages) & simulator
    assert _messages(part, TRIAL) == _messages(full, TRIAL) and _messages(full, TRIAL)
    assert full.unread_channels == set() and part.damage == full.damage == []


def _corrupt_a_simulator_chunk(data: bytes) -> bytes:
    summary = make_reader(io.BytesIO(data)).get_summary()
    ids = {i for i, c in summary.channels.items() if c.topic in SIMULATOR}
    index = next(ix for ix in summary.chunk_indexes if set(ix.message_index_offsets) <= ids)
    broken = bytearray(data)
    middle = index.chunk_start_offset + index.chunk_length // 2
    broken[middle : middle + 8] = bytes(8)
    return bytes(broken)


def test_a_skipped_chunk_is_not_decompressed(recorded, tmp_path):
    path = tmp_path / "corrupt.mcap"
    path.write_bytes(_corrupt_a_simulator_chunk(recorded.read_bytes()))
    whole = read_recording(path, warn=False)
    assert [p.kind for p in whole.problems if p.kind == "corrupt_chunk"] == ["corrupt_chunk"]
    trial = read_recording(path, topics=TRIAL, warn=False)
    assert trial.clean, trial.problems  # the broken chunk was never opened; no count mismatch
    intact = read_recording(recorded, topics=TRIAL)
    for name in TRIAL:
        assert trial[name].equals(intact[name]) and len(intact[name]), name


def test_a_file_without_summary_is_read_whole(recorded):
    data = recorded.read_bytes()
    cut = data[: len(data) * 3 // 4]  # a crash: no summary, channels only inside the chunks
    full, part = scan_mcap(cut), scan_mcap(cut, skip_topics=SIMULATOR)
    assert not part.footer and part.statistics is None and part.unread_channels == set()
    assert _messages(part, set(TOPICS)) == _messages(full, set(TOPICS))
    assert any(c.topic in SIMULATOR for c in part.channels.values())


def test_content_read_by_the_caller_gives_the_same_recording(recorded):
    by_path = read_recording(recorded, topics=("/sim/cues", "/rating/continuous"))
    given = read_recording(recorded, topics=("/sim/cues", "/rating/continuous"),
                           content=recorded.read_bytes())
    assert by_path.clean and given.clean
    for name in ("/sim/cues", "/rating/continuous"):
        assert given[name].equals(by_path[name])
    np.testing.assert_array_equal(given.array("/sim/cues", "f"), by_path.array("/sim/cues", "f"))
