"""Recorder.write_block: the same file content as message-by-message writes, crash-safe."""

import math
import textwrap

import numpy as np
import pandas as pd
import pytest
from mcap.reader import make_reader

from ratings.exceptions import MessageError
from ratings.recording.reader import read_recording
from ratings.recording.recorder import Recorder
from ratings.recording.samples import EncodedSamples
from ratings.recording.topics import ACTUATORS, COMMAND, CONTINUOUS, CUES, TOPICS, VEHICLE
from tests.ratings.recording.killed_child import kill_while_recording
from tests.ratings.recording.test_recorder import METADATA
from tests.ratings.trial_data import CALIBRATION, by_topic, sample_columns, trial_messages

BLOCKED = (VEHICLE.name, COMMAND.name, CUES.name, ACTUATORS.name)
MESSAGES = trial_messages(3.5, seed=9)


def _by_message(path):
    with Recorder(path, METADATA, knob_calibration=CALIBRATION) as recorder:
        for topic, message in MESSAGES:
            recorder.write(topic, message)


def _in_blocks(path, size, cached=None, writer_thread=False):
    """Four telemetry topics in blocks of ``size`` samples, the rest message by message.

    Each block is written when the per-message stream reaches its first sample, so every
    topic gets its messages in the same order as in :func:`_by_message`.
    """
    grouped = by_topic(MESSAGES)
    columns = {name: sample_columns(name, grouped[name]) for name in BLOCKED}
    n = len(grouped[VEHICLE.name])
    written = 0
    with Recorder(path, METADATA, knob_calibration=CALIBRATION,
                  writer_thread=writer_thread) as recorder:
        for topic, message in MESSAGES:
            if topic not in BLOCKED:
                recorder.write(topic, message)
            elif topic == VEHICLE.name and written * size <= round(message["t"] * 100) < n:
                start = written * size
                blocks = {name: {k: v[start:start + size] for k, v in columns[name].items()}
                          for name in BLOCKED}
                recorder.write_block(blocks, {name: (cache, start) for name, cache in
                                              (cached or {}).items()})
                written += 1
    return columns


def _messages(path):
    with open(path, "rb") as stream:
        found = {}
        for _, channel, m in make_reader(stream).iter_messages():
            found.setdefault(channel.topic, []).append((m.sequence, m.log_time, m.publish_time,
                                                        m.data))
    return found


@pytest.mark.parametrize(("size", "writer_thread"), [(64, False), (100, True), (256, False)])
def test_blocks_give_the_same_messages_as_writing_them_one_by_one(tmp_path, size,
                                                                    writer_thread):
    _by_message(tmp_path / "one.mcap")
    _in_blocks(tmp_path / "blocks.mcap", size, writer_thread=writer_thread)
    one, blocks = _messages(tmp_path / "one.mcap"), _messages(tmp_path / "blocks.mcap")
    assert one.keys() == blocks.keys() == set(TOPICS)  # every topic has messages
    for topic in one:  # the official reader: same sequence, times and JSON text per topic
        assert blocks[topic] == one[topic], topic
    a = read_recording(tmp_path / "one.mcap", full_validation=True)
    b = read_recording(tmp_path / "blocks.mcap", full_validation=True)
    assert a.clean and b.clean, (a.problems, b.problems)
    for topic in TOPICS:
        pd.testing.assert_frame_equal(b[topic], a[topic], obj=topic)
    if size == 100:  # blocks of whole seconds, the rest of each second after its block
        chunks = {}
        for name in ("one", "blocks"):
            with open(tmp_path / f"{name}.mcap", "rb") as stream:
                chunks[name] = make_reader(stream).get_summary().chunk_indexes
        assert len(chunks["blocks"]) == len(chunks["one"])  # seconds, + flushes at ratings
        for chunk in chunks["blocks"]:  # never across a second
            assert chunk.message_start_time // 10**9 == chunk.message_end_time // 10**9


def test_cached_messages_are_written_only_where_they_encode_the_values_given(tmp_path):
    grouped = by_topic(MESSAGES)
    caches = {name: EncodedSamples(TOPICS[name], sample_columns(name, grouped[name]))
              for name in BLOCKED}
    _by_message(tmp_path / "one.mcap")
    _in_blocks(tmp_path / "cached.mcap", 100, caches)
    assert _messages(tmp_path / "cached.mcap") == _messages(tmp_path / "one.mcap")
    # A cache of other values is not used: what is written is what was given.
    other = sample_columns(COMMAND.name, grouped[COMMAND.name])
    other["hexapod.acc"][150, 4] += 1e-9
    stale = {COMMAND.name: EncodedSamples(COMMAND, other)}
    _in_blocks(tmp_path / "stale.mcap", 100, stale)
    assert _messages(tmp_path / "stale.mcap") == _messages(tmp_path / "one.mcap")


def test_a_block_breaking_the_schema_writes_nothing(tmp_path):
    grouped = by_topic(MESSAGES)
    cues = sample_columns(CUES.name, grouped[CUES.name][:10])
    vehicle = sample_columns(VEHICLE.name, grouped[VEHICLE.name][:10])
    cues["f"][6, 1] = math.inf
    path = tmp_path / "t.mcap"
    with Recorder(path, METADATA) as recorder:
        with pytest.raises(MessageError, match=r"/sim/cues: sample 6 .* field f\[1\] = inf"):
            recorder.write_block({VEHICLE: vehicle, CUES: cues})
        assert recorder.counts[VEHICLE.name] == recorder.counts[CUES.name] == 0
        backwards = {k: v[::-1] for k, v in vehicle.items()}
        with pytest.raises(MessageError, match="block times run backwards at sample 1"):
            recorder.write_block({VEHICLE: backwards})
        recorder.write_block({VEHICLE: vehicle})
        assert recorder.counts[VEHICLE.name] == 10 and recorder.last_t == vehicle["t"][-1]
    recording = read_recording(path)
    assert len(recording[VEHICLE.name]) == 10 and len(recording[CUES.name]) == 0


def test_the_knob_in_blocks_spells_non_finite_device_values(tmp_path):
    knob = [m for m in by_topic(MESSAGES)[CONTINUOUS.name] if m["raw"] is not None][:120]
    path = tmp_path / "knob.mcap"
    with Recorder(path, METADATA, knob_calibration=CALIBRATION) as recorder:
        recorder.write_block({CONTINUOUS: sample_columns(CONTINUOUS.name, knob)})
    frame = read_recording(path, full_validation=True)[CONTINUOUS.name]
    raw = np.array([m["raw"] for m in knob])
    np.testing.assert_array_equal(frame["raw"], raw)
    assert set(frame["flag"]) == {"ok", "not_finite", "out_of_range"}


CHILD = textwrap.dedent(
    """
    import sys, time
    from ratings.recording.metadata import TrialMetadata
    from ratings.recording.recorder import Recorder
    from ratings.recording.topics import VEHICLE, COMMAND
    from tests.ratings.trial_data import CALIBRATION, by_topic, sample_columns, trial_messages
    grouped = by_topic(trial_messages(12.0, seed=5))
    columns = {n: sample_columns(n, grouped[n]) for n in (VEHICLE.name, COMMAND.name)}
    with Recorder(sys.argv[1], TrialMetadata(participant="K")) as recorder:
        for start in range(0, 1200, 50):
            recorder.write_block({n: {k: v[start:start + 50] for k, v in c.items()}
                                  for n, c in columns.items()})
            print(columns[VEHICLE.name]["t"][start + 49], flush=True)
            time.sleep(0.02)
    """
)


def test_a_recorder_writing_blocks_killed_with_sigkill_is_recovered_up_to_the_last_second(
        tmp_path):
    recording, reported = kill_while_recording(CHILD, tmp_path / "killed.mcap")
    assert not recording.finished and recording.metadata.participant == "K"
    grouped = by_topic(trial_messages(12.0, seed=5))
    for name in (VEHICLE.name, COMMAND.name):
        frame = recording[name]
        expected = grouped[name]
        # every second before the last one the recorder had started is on disk, in order
        assert len(frame) >= sum(m["t"] < math.floor(reported) for m in expected), name
        assert frame["t [s]"].tolist() == [m["t"] for m in expected[: len(frame)]], name
    command = recording.array(COMMAND.name, "hexapod.acc")
    want = np.array([m["hexapod"]["acc"] for m in grouped[COMMAND.name][: len(command)]])
    assert command.tobytes() == want.tobytes()
