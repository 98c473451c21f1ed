import math
import textwrap
from types import SimpleNamespace

import numpy as np
import pytest
from mcap.reader import make_reader

from mca_runtime.motion import SimMotion, VehicleMotion
from ratings.exceptions import (
    MessageError,
    RecordingExistsError,
    RecordingNotFoundError,
    RecordingWriteError,
)
from ratings.recording.messages import TrialEvent
from ratings.recording.metadata import Attachment, TrialMetadata
from ratings.recording.reader import read_recording
from ratings.recording.recorder import Recorder
from ratings.recording.run_recording import record_run
from ratings.recording.topics import TOPICS
from tests.ratings.recording.killed_child import kill_while_recording
from tests.ratings.recording.roundtrip import assert_round_trip
from tests.ratings.trial_data import CALIBRATION, trial_messages

METADATA = TrialMetadata(
    study="thesis-ch7",
    participant="P07",
    session=1,
    trial_index=4,
    condition="mpc",
    blinded_code="B",
    repetition=2,
    protocol_sha256="a" * 64,
    simulator_sha256="b" * 64,
    wall_clock_start="2025-03-01T09:00:00+00:00",
    synthetic=True,
    extra={"mca": "mpc"},
)


def _record(path, messages, **options):
    with Recorder(path, METADATA, knob_calibration=CALIBRATION, **options) as recorder:
        for topic, message in messages:
            recorder.write(topic, message)
    return recorder


@pytest.mark.parametrize("writer_thread", [False, True])
def test_every_topic_round_trips_exactly(tmp_path, writer_thread):
    messages = trial_messages(3.0)
    protocol = Attachment("protocol.toml", "application/toml", b"[study]\nid = 'x'\n", 5, 0)
    path = tmp_path / "trial.mcap"
    with Recorder(
        path,
        METADATA,
        knob_calibration=CALIBRATION,
        attachments=[protocol],
        writer_thread=writer_thread,
    ) as recorder:
        records = [recorder.write(topic, message) for topic, message in messages]
    recording = read_recording(path, full_validation=True)
    assert recording.clean, recording.problems
    assert recording.finished and recording.loss is None
    assert_round_trip(recording, messages)
    assert recording.metadata == METADATA
    assert recording.attachments == (protocol,)
    assert records[:2] == [0, 0] and recorder.counts["/sim/cues"] == 300
    assert recording.channel_metadata["/rating/continuous"] == {
        "rate_hz": "100",
        "raw_min": "100.0",
        "raw_max": "4000.0",
    }


def test_knob_values_are_flagged_not_clipped(tmp_path):
    messages = trial_messages(1.0)
    _record(tmp_path / "t.mcap", messages)
    frame = read_recording(tmp_path / "t.mcap")["/rating/continuous"]
    raw = frame["raw"].to_numpy()
    out = np.isfinite(raw) & ((raw > 4000.0) | (raw < 100.0))
    assert out.any()
    assert frame["flag"][out].eq("out_of_range").all()
    assert frame["value"][out].isna().all()  # recorded raw, no clipped value
    assert frame["flag"].iloc[3] == "not_finite" and math.isnan(frame["raw"].iloc[3])
    ok = frame["flag"] == "ok"
    np.testing.assert_array_equal(frame["value"][ok], 10 * (frame["raw"][ok] - 100.0) / 3900.0)


def test_chunks_hold_at_most_one_second_of_data(tmp_path):
    path = tmp_path / "t.mcap"
    _record(path, trial_messages(4.5))
    with open(path, "rb") as stream:
        chunks = make_reader(stream).get_summary().chunk_indexes
    assert len(chunks) >= 5
    for chunk in chunks:
        assert chunk.compression == "zstd"
        start, end = chunk.message_start_time, chunk.message_end_time
        assert end - start < 1_000_000_000
        assert start // 1_000_000_000 == end // 1_000_000_000  # never across a second


def test_refuses_to_overwrite(tmp_path):
    path = tmp_path / "t.mcap"
    path.write_bytes(b"precious")
    with pytest.raises(RecordingExistsError, match="file exists; a recording is never overwritten"):
        Recorder(path, METADATA).start()
    assert path.read_bytes() == b"precious"
    with pytest.raises(RecordingNotFoundError, match="does not exist"):
        Recorder(tmp_path / "no" / "t.mcap", METADATA).start()


def test_bad_messages_are_refused_with_the_field_named(tmp_path):
    with Recorder(tmp_path / "t.mcap", METADATA) as recorder:
        with pytest.raises(MessageError, match=r"/sim/cues: field f\[1\] is not finite"):
            recorder.write("/sim/cues", {"t": 0.0, "f": [0.0, math.nan, 0.0], "omega": [0.0] * 3})
        with pytest.raises(MessageError, match=r"/sim/cues: field omega: expected 3 numbers, "
                           r"got \[0.0, 0.0\]"):
            recorder.write("/sim/cues", {"t": 0.0, "f": [0.0] * 3, "omega": [0.0] * 2})
        with pytest.raises(MessageError, match=r"missing fields \['omega'\], unknown fields "
                           r"\['g'\]"):
            recorder.write("/sim/cues", {"t": 0.0, "f": [0.0] * 3, "g": [0.0] * 3})
        with pytest.raises(MessageError, match="field in_limits: expected true or false, got 1"):
            recorder.write("/sim/actuators", {
                "t": 0.0, "tripod": {"length": [1.0] * 3, "vel": [0.0] * 3, "acc": [0.0] * 3},
                "hexapod": {"length": [1.0] * 6, "vel": [0.0] * 6, "acc": [0.0] * 6},
                "in_limits": 1})
        with pytest.raises(MessageError, match=r"field value = 10.5 is above 10"):
            recorder.write("/rating/continuous", {"t": 0.0, "value": 10.5, "raw": 1.0, "seq": 0})
        with pytest.raises(MessageError, match=r"field seq = 4294967296 does not fit format 2's "
                           r"uint32"):
            recorder.write("/rating/continuous", {"t": 0.0, "value": None, "raw": None,
                                                  "seq": 2**32})
        with pytest.raises(MessageError, match=r"field section = 1.5 is not an integer"):
            recorder.write("/vehicle/motion", {"t": 0.0, "f": [0.0] * 3, "omega": [0.0] * 3,
                                               "p": [0.0] * 3, "heading": 0.0, "speed": 0.0,
                                               "s": 0.0, "section": 1.5})
        with pytest.raises(MessageError, match=r"/trial/events: .*`\$.kind`"):
            recorder.write("/trial/events", {"t": 0.0, "kind": "Not Snake", "detail": {}})
        with pytest.raises(MessageError, match="unknown topic '/sim/other'"):
            recorder.write("/sim/other", {"t": 0.0})
        recorder.write("/sim/cues", {"t": 0.0, "f": [0.0] * 3, "omega": [0.0] * 3})
    assert len(read_recording(tmp_path / "t.mcap")["/sim/cues"]) == 1


def test_an_exception_keeps_the_partial_recording_and_notes_the_abort(tmp_path):
    path = tmp_path / "t.mcap"
    messages = trial_messages(2.0)
    with pytest.raises(ZeroDivisionError), Recorder(path, METADATA) as recorder:
        for topic, message in messages[:600]:
            recorder.write(topic, message)
        1 / 0  # noqa: B018
    recording = read_recording(path)
    assert recording.finished and recording.clean
    assert_round_trip(recording, messages[:600], topics=["/sim/cues", "/vehicle/motion"])
    events = recording["/trial/events"]
    assert events["kind"].iloc[-1] == "abort"
    assert events["detail"].iloc[-1] == {
        "reason": "technical",
        "error": "ZeroDivisionError: division by zero",
    }


def test_record_run_writes_a_computed_run_in_time_order(tmp_path):
    rng = np.random.default_rng(1)
    n = 250
    t = np.arange(n) * 0.01
    vehicle = VehicleMotion(
        t=t,
        f=rng.standard_normal((n, 3)),
        omega=rng.standard_normal((n, 3)),
        p=rng.standard_normal((n, 3)),
        heading=rng.standard_normal(n),
        speed=np.full(n, 10.0),
        s=np.arange(n) * 0.1,
        section=(np.arange(n) >= 100).astype(int),
        section_names=("A",),
    )
    sim = SimMotion(
        t=t,
        pos=rng.standard_normal((n, 9)),
        vel=rng.standard_normal((n, 9)),
        acc=rng.standard_normal((n, 9)),
    )
    cues = SimpleNamespace(f=rng.standard_normal((n, 3)), omega=rng.standard_normal((n, 3)))
    legs = {
        f"{part}_{q}": rng.standard_normal((n, w))
        for part, w in (("tripod", 3), ("hexapod", 6))
        for q in ("length", "vel", "acc")
    }
    actuators = SimpleNamespace(**legs)
    in_limits = np.arange(n) % 5 != 0
    events = [
        TrialEvent(2.0, "supervision_stop", {"subsystem": "hexapod"}),
        {"t": 1.0, "kind": "section_enter", "detail": {"section": 1}},
    ]
    diagnostics = [{"step_ms": 0.1 * k, "status": "solved", "iterations": k} for k in range(n)]
    path = record_run(
        tmp_path / "run.mcap",
        METADATA,
        vehicle,
        sim,
        cues,
        actuators,
        in_limits,
        events,
        diagnostics,
    )
    recording = read_recording(path, full_validation=True)
    assert recording.clean, recording.problems
    np.testing.assert_array_equal(recording.array("/sim/command", "tripod.pos"), sim.pos[:, :3])
    np.testing.assert_array_equal(recording.array("/sim/command", "hexapod.acc"), sim.acc[:, 3:])
    np.testing.assert_array_equal(recording.array("/vehicle/motion", "f"), vehicle.f)
    np.testing.assert_array_equal(recording.array("/vehicle/motion", "section"), vehicle.section)
    np.testing.assert_array_equal(recording.array("/sim/cues", "omega"), cues.omega)
    np.testing.assert_array_equal(
        recording.array("/sim/actuators", "hexapod.length"), legs["hexapod_length"]
    )
    np.testing.assert_array_equal(recording.array("/sim/actuators", "in_limits"), in_limits)
    np.testing.assert_array_equal(
        recording.array("/mca/diagnostics", "step_ms"), [d["step_ms"] for d in diagnostics]
    )
    assert recording["/trial/events"]["kind"].tolist() == ["section_enter", "supervision_stop"]
    with open(path, "rb") as stream:  # file order is time order within each topic
        by_topic: dict[str, list[int]] = {}
        for _, channel, message in make_reader(stream).iter_messages(log_time_order=False):
            by_topic.setdefault(channel.topic, []).append(message.log_time)
    assert all(times == sorted(times) for times in by_topic.values()) and len(by_topic) == 6
    with open(path, "rb") as stream:  # every chunk holds the topics of one chunk group
        summary = make_reader(stream).get_summary()
    groups = [{TOPICS[summary.channels[c].topic].chunk_group for c in index.message_index_offsets}
              for index in summary.chunk_indexes]
    assert sorted(g for (g,) in groups) == ["simulator"] * 3 + ["trial"] * 3  # 2.5 s: 3 seconds
    with pytest.raises(MessageError, match=r"cues.f: expected shape \(250, 3\)"):
        record_run(
            tmp_path / "bad.mcap",
            METADATA,
            vehicle,
            sim,
            SimpleNamespace(f=cues.f[:-1], omega=cues.omega),
            actuators,
            in_limits,
        )


CHILD = textwrap.dedent(
    """
    import sys
    from ratings.recording.metadata import TrialMetadata
    from ratings.recording.recorder import Recorder
    from tests.ratings.trial_data import CALIBRATION, trial_messages
    import time
    path, threaded = sys.argv[1], sys.argv[2] == "1"
    messages = trial_messages(12.0, seed=5)
    with Recorder(path, TrialMetadata(participant="K"), knob_calibration=CALIBRATION,
                  writer_thread=threaded) as recorder:
        for topic, message in messages:
            recorder.write(topic, message)
            if topic == "/mca/diagnostics":
                print(message["t"], flush=True)
                time.sleep(0.001)
    """
)


@pytest.mark.parametrize("writer_thread", [False, True])
def test_recorder_killed_with_sigkill_is_recovered_up_to_the_last_second(tmp_path, writer_thread):
    path = tmp_path / "killed.mcap"
    recording, reported = kill_while_recording(CHILD, path, str(int(writer_thread)))
    assert not recording.finished and recording.problems[0].kind == "unfinished"
    assert "trial stopped at t = " in recording.problems[0].message
    assert recording.metadata.participant == "K"
    stopped = recording.loss.stopped_at
    assert reported - 1.0 <= stopped < 12.0
    # everything before the last second boundary the recorder had crossed is on disk
    durable = math.floor(reported) - (1 if writer_thread else 0)
    messages = trial_messages(12.0, seed=5)
    for name, frame in recording.topics.items():
        expected = [m for topic, m in messages if topic == name]
        assert len(frame) >= sum(m["t"] < durable for m in expected), name
        assert frame["t [s]"].tolist() == [m["t"] for m in expected[: len(frame)]], name
    for name in ("/sim/command", "/rating/continuous", "/mca/diagnostics"):
        n = len(recording[name])
        prefix = [(topic, m) for topic, m in messages if topic == name][:n]
        assert_round_trip(recording, prefix, topics=[name])


@pytest.mark.parametrize("writer_thread", [False, True])
def test_a_failing_disk_is_reported_not_swallowed(tmp_path, monkeypatch, writer_thread):
    def disk_full(self, *args):
        raise OSError(28, "No space left on device")

    recorder = Recorder(tmp_path / "t.mcap", METADATA, writer_thread=writer_thread).start()
    monkeypatch.setattr("ratings.recording.recorder._Sink.add", disk_full)
    message = {"t": 0.0, "f": [0.0] * 3, "omega": [0.0] * 3}
    with pytest.raises(RecordingWriteError, match="No space left on device"):
        for _ in range(3):  # the writer thread reports on a later call
            recorder.write("/sim/cues", message)
            recorder.flush()
    monkeypatch.undo()
    if writer_thread:  # the thread is gone: finishing says so again
        with pytest.raises(RecordingWriteError, match="writer thread failed"):
            recorder.finish()
    else:  # the failed write left nothing half-done: the file is finished normally
        recorder.finish()
        assert read_recording(tmp_path / "t.mcap").finished
