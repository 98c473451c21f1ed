import json
import warnings

import numpy as np
import pytest
from mcap.reader import make_reader
from mcap.well_known import MessageEncoding, SchemaEncoding
from mcap.writer import IndexType, Writer

from ratings.exceptions import RecordingError, RecordingFormatError, RecordingNotFoundError
from ratings.recording._checks import ProblemLog
from ratings.recording._decode import BATCH, check_message, decode_topic
from ratings.recording.metadata import TrialMetadata
from ratings.recording.reader import RecoveredRecordingWarning, read_recording, read_trials
from ratings.recording.recorder import Recorder
from ratings.recording.topics import TOPICS, encode_message, json_schema, t_to_ns
from tests.ratings.recording.golden.make_golden import GOLDEN_FORMAT_1
from tests.ratings.recording.roundtrip import assert_round_trip
from tests.ratings.trial_data import CALIBRATION, by_topic, trial_messages


@pytest.fixture(scope="module")
def trial(tmp_path_factory):
    path = tmp_path_factory.mktemp("trial") / "trial.mcap"
    messages = trial_messages(8.0, seed=2)
    with Recorder(path, TrialMetadata(participant="P1"), knob_calibration=CALIBRATION) as rec:
        for topic, message in messages:
            rec.write(topic, message)
    return path, messages


def _quiet_read(path, **options):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RecoveredRecordingWarning)
        return read_recording(path, **options)


@pytest.fixture(params=["format2", "format1"])
def either_format(request, trial):
    """The 8-second trial recorded now (format 2), and the format-1 golden file."""
    if request.param == "format2":
        return trial
    return GOLDEN_FORMAT_1, trial_messages(1.2, seed=11)


def test_truncated_files_never_crash_and_give_a_prefix_of_the_data(either_format, tmp_path):
    path, messages = either_format
    data = path.read_bytes()
    grouped = by_topic(messages)
    with open(path, "rb") as stream:
        first_chunk = make_reader(stream).get_summary().chunk_indexes[0].chunk_start_offset
    cuts = sorted([*np.random.default_rng(7).integers(0, len(data), 30).tolist(), 3, 8, 20, 40])
    for cut in cuts:
        piece = tmp_path / f"cut{cut}.mcap"
        piece.write_bytes(data[:cut])
        try:
            recording = _quiet_read(piece)
        except RecordingFormatError as error:
            assert cut < first_chunk, (cut, error)  # only a file cut before any data
            continue
        assert recording.problems and not recording.finished, cut
        assert recording.problems[0].kind == "unfinished"
        for name, frame in recording.topics.items():
            expected = grouped.get(name, [])[: len(frame)]
            assert_round_trip(recording, [(name, m) for m in expected], topics=[name])


def test_truncation_warns_how_much_was_lost(trial, tmp_path):
    path, _ = trial
    data = path.read_bytes()
    piece = tmp_path / "cut.mcap"
    piece.write_bytes(data[: len(data) // 2])
    with pytest.warns(
        RecoveredRecordingWarning,
        match=r"trial stopped at t = \d+\.\d+ s; "
        r"0\.\d\d s of chunk data unreadable",
    ):
        recording = read_recording(piece)
    assert 0 < recording.loss.unreadable_seconds < 1.0
    assert recording.loss.unreadable_bytes > 1000
    assert 1.0 < recording.loss.stopped_at < 8.0


def test_diagnostics_in_one_layout_decode_as_in_several():
    """Structs of the first message's layout give the columns the dicts give."""
    topic = TOPICS["/mca/diagnostics"]
    same = [{"t": k / 100, "step_ms": 0.5 + k, "iterations": k % 4, "status": "solved",
             "objective": "NaN" if k == 3 else 1.5, "fallback": k == 2} for k in range(40)]
    mixed = [*same, {"t": 0.4, "step_ms": 0.1, "extra": None}]
    a = decode_topic(topic, [encode_message(topic, m) for m in same])
    b = decode_topic(topic, [encode_message(topic, m) for m in mixed])
    assert list(a.columns) == [c for c in b.columns if c != "extra"] and not a.errors
    for label, column in a.columns.items():
        assert np.array_equal(column, b.columns[label][:40], equal_nan=True) if isinstance(
            column, np.ndarray) else column == b.columns[label][:40], label
    assert a.columns["iterations"].dtype == float and np.isnan(a.columns["objective"][3])
    assert a.columns["status"] == ["solved"] * 40 and a.columns["fallback"][2] is True
    bad = [*same[:5], {"t": 0.05, "iterations": 1}, *same[6:]]  # no step_ms
    c = decode_topic(topic, [encode_message(topic, m) for m in bad])
    assert [i for i, _ in c.errors] == [5] and "step_ms" in c.errors[0][1]


def test_a_corrupt_chunk_in_the_middle_loses_only_that_chunk(trial, tmp_path):
    path, messages = trial
    data = bytearray(path.read_bytes())
    middle = len(data) // 2
    data[middle : middle + 64] = bytes(64)  # zero a piece of a compressed chunk
    piece = tmp_path / "corrupt.mcap"
    piece.write_bytes(bytes(data))
    recording = _quiet_read(piece)
    kinds = {p.kind for p in recording.problems}
    assert "corrupt_chunk" in kinds and {"gap", "sequence", "knob_seq"} <= kinds
    cues = recording["/sim/cues"]
    assert 700 <= len(cues) < 800  # at most one second of 8 lost
    assert cues["t [s]"].iloc[-1] == pytest.approx(7.99)  # chunks after the damage are read
    expected = by_topic(messages)["/sim/cues"]
    assert cues["t [s]"].tolist() == [expected[k]["t"] for k in cues.index]


def _raw_file(path, items, **writer_options):
    """A file written without the recorder: items are (topic, message or bytes, log_time, seq)."""
    with open(path, "wb") as stream:
        writer = Writer(stream, **writer_options)
        writer.start(library="cuelab test")
        channels = {}
        for topic in TOPICS.values():
            schema = writer.register_schema(
                topic.schema_name,
                SchemaEncoding.JSONSchema,
                json.dumps(json_schema(topic)).encode(),
            )
            metadata = {"rate_hz": "100"} if topic.rate_hz else {}
            if topic.name == "/rating/continuous":
                metadata |= CALIBRATION.channel_metadata()
            channels[topic.name] = writer.register_channel(
                topic.name, MessageEncoding.JSON, schema, metadata
            )
        writer.add_metadata("trial", TrialMetadata(participant="X").to_record())
        for topic, message, log_time, sequence in items:
            data = message if isinstance(message, bytes) else json.dumps(message).encode()
            writer.add_message(channels[topic], log_time, data, log_time, sequence)
        writer.finish()


def _cues(k, t=None):
    t = k / 100 if t is None else t
    return {"t": t, "f": [0.0, 0.0, 9.81], "omega": [0.0, 0.0, float(k)]}


def test_invalid_messages_are_reported_with_topic_and_record(tmp_path):
    items = [("/sim/cues", _cues(k), t_to_ns(k / 100), k) for k in range(10)]
    items[3] = ("/sim/cues", {"t": 0.03, "f": [0.0, 0.0], "omega": [0.0] * 3}, t_to_ns(0.03), 3)
    items[6] = ("/sim/cues", b"{not json", t_to_ns(0.06), 6)
    path = tmp_path / "bad.mcap"
    _raw_file(path, items)
    recording = read_recording(path, full_validation=True)
    schema = [p for p in recording.problems if p.kind == "schema"]
    assert [(p.topic, p.index) for p in schema] == [("/sim/cues", 3), ("/sim/cues", 6)] * 2
    assert "Expected `array` of length 3 - at `$.f`" in schema[0].message
    assert (
        "JSON Schema" in schema[2].message and "must contain at least 3 items" in schema[2].message
    )
    assert "3" in str(schema[0]) and str(path) in str(schema[0])
    cues = recording["/sim/cues"]
    assert cues.index.tolist() == [0, 1, 2, 4, 5, 7, 8, 9]
    assert recording.stats["/sim/cues"].invalid == 2
    assert recording.finished  # a well-formed file with bad content


def test_invalid_messages_in_later_batches_are_named_like_the_single_message_check(tmp_path):
    """Batched decoding rejects what the one-message check rejects, with the same reason."""
    n = BATCH * 2 + 10
    items = [("/vehicle/motion", _vehicle(k), t_to_ns(k / 100), k) for k in range(n)]
    bad = {
        5: {**_vehicle(5), "speed": True},  # a boolean is not a number
        BATCH + 1: {k: v for k, v in _vehicle(BATCH + 1).items() if k != "heading"},
        BATCH + 7: {**_vehicle(BATCH + 7), "section": 1.5},  # integer field
        2 * BATCH + 3: {**_vehicle(2 * BATCH + 3), "extra": 0.0},  # unknown key
        2 * BATCH + 4: {**_vehicle(2 * BATCH + 4), "omega": [0.0, 1.0]},  # vector length
        2 * BATCH + 5: {**_vehicle(2 * BATCH + 5), "section": -1},  # below the minimum
    }
    for k, message in bad.items():
        items[k] = ("/vehicle/motion", message, t_to_ns(k / 100), k)
    path = tmp_path / "bad.mcap"
    _raw_file(path, items)
    recording = read_recording(path)
    schema = [p for p in recording.problems if p.kind == "schema"]
    topic = TOPICS["/vehicle/motion"]
    expected = [check_message(topic, json.dumps(bad[k]).encode()) for k in sorted(bad)]
    assert [(p.path, p.topic, p.index, p.message) for p in schema] == [
        (str(path), "/vehicle/motion", k, reason)
        for k, reason in zip(sorted(bad), expected, strict=True)
    ]
    fields = ["$.speed", "`heading`", "$.section", "`extra`", "$.omega", "$.section"]
    assert all(f in reason for f, reason in zip(fields, expected, strict=True)), expected
    frame = recording["/vehicle/motion"]
    assert frame.index.tolist() == [k for k in range(n) if k not in bad]
    assert frame["omega_z [rad/s]"].tolist() == [float(k) for k in range(n) if k not in bad]
    assert frame["section"].dtype == np.int64


def _vehicle(k):
    return {
        "t": k / 100,
        "f": [0.0, 0.0, 9.81],
        "omega": [0.0, 0.0, float(k)],
        "p": [float(k), 0.0, 0.0],
        "heading": 0.0,
        "speed": 10.0,
        "s": float(k),
        "section": k % 3,
    }


def test_time_gaps_sequences_knob_calibration_and_section_chains_are_checked(tmp_path):
    cues = [("/sim/cues", _cues(k), t_to_ns(k / 100), k) for k in range(20) if k not in (5, 6, 7)]
    cues[10] = ("/sim/cues", _cues(13), t_to_ns(0.1305), 13)  # log time != t
    knob = [
        (
            "/rating/continuous",
            {
                "t": k / 100,
                "value": 10 * (k - 100.0) / 3900.0 if k >= 100 else None,
                "raw": float(k),
                "seq": k,
            },
            t_to_ns(k / 100),
            i,
        )
        for i, k in enumerate([98, 99, 100, 101, 104, 105])
    ]
    knob[5][1]["value"] = 0.5  # does not match its raw value
    section = [
        {
            "t": 1.0,
            "section": 1,
            "value": 2.0,
            "entered_by": "EL",
            "wall_time": "2025-03-01T09:00:00Z",
            "replaces": None,
        }
    ]
    section.append({**section[0], "t": 2.0, "value": 3.0, "replaces": 0})
    section.append({**section[0], "t": 3.0, "value": 4.0, "replaces": 0})  # 0 already corrected
    section.append({**section[0], "t": 4.0, "section": 2, "replaces": 1})  # other section
    sections = [("/rating/section", m, t_to_ns(m["t"]), i) for i, m in enumerate(section)]
    backwards = [
        ("/trial/events", {"t": t, "kind": "note", "detail": {}}, t_to_ns(t), i)
        for i, t in enumerate([1.0, 0.5])
    ]
    path = tmp_path / "checks.mcap"
    _raw_file(path, cues + knob + sections + backwards)
    recording = read_recording(path)
    found = {(p.kind, p.topic, p.index): p.message for p in recording.problems}
    assert found[("gap", "/sim/cues", 8)] == "3 samples missing between t = 0.04 s and 0.08 s"
    assert recording.stats["/sim/cues"].gaps == 1 and recording.stats["/sim/cues"].missing == 3
    assert "does not match t = 0.13" in found[("time", "/sim/cues", 13)]
    assert found[("sequence", "/sim/cues", 8)] == "records 5-7 missing"
    assert found[("knob_seq", "/rating/continuous", 4)].startswith("knob samples 102-103 missing")
    assert "calibration gives" in found[("calibration", "/rating/continuous", 5)]
    assert "already corrected by record 1" in found[("section_chain", "/rating/section", 2)]
    assert "of section 1, not of section 2" in found[("section_chain", "/rating/section", 3)]
    assert "time runs backwards" in found[("time", "/trial/events", 1)]
    assert recording["/rating/continuous"]["flag"].tolist()[:2] == ["out_of_range"] * 2


def test_record_numbers_and_summary_are_checked(tmp_path):
    items = [("/sim/cues", _cues(k), t_to_ns(k / 100), s) for k, s in enumerate([0, 1, 2, 5, 6])]
    path = tmp_path / "seq.mcap"
    _raw_file(path, items)
    recording = read_recording(path)
    assert [(p.kind, p.index, p.message) for p in recording.problems] == [
        ("sequence", 5, "records 3-4 missing")
    ]
    assert recording["/sim/cues"].index.tolist() == [0, 1, 2, 5, 6]


@pytest.mark.parametrize(
    "options", [{"index_types": IndexType.NONE}, {"use_chunking": False}, {"chunk_size": 200}]
)
def test_files_without_indexes_or_chunks_read_the_same(tmp_path, options):
    messages = trial_messages(1.2, seed=4)
    counts: dict[str, int] = {}
    items = []
    for topic, message in messages:
        items.append(
            (
                topic,
                encode_message(TOPICS[topic], message),
                t_to_ns(message["t"]),
                counts.get(topic, 0),
            )
        )
        counts[topic] = counts.get(topic, 0) + 1
    path = tmp_path / "plain.mcap"
    _raw_file(path, items, **options)
    recording = read_recording(path)
    assert recording.clean, recording.problems
    assert_round_trip(recording, messages)


def test_lost_channel_records_fall_back_to_the_fixed_topic_order(trial, tmp_path):
    path, _ = trial
    with open(path, "rb") as stream:
        chunks = make_reader(stream).get_summary().chunk_indexes
    first = chunks[0]  # holds the schema and channel records
    data = bytearray(path.read_bytes()[: chunks[5].chunk_start_offset])  # no summary either
    middle = first.chunk_start_offset + first.chunk_length // 2
    data[middle : middle + 30] = bytes(30)
    piece = tmp_path / "nochannels.mcap"
    piece.write_bytes(bytes(data))
    recording = _quiet_read(piece)
    assert any(p.kind == "channel" and "fixed topic order" in p.message for p in recording.problems)
    cues = recording["/sim/cues"]
    assert len(cues) >= 100 and cues["t [s]"].min() >= 0.99  # chunk 0 lost, later ones read


def test_read_trials_in_two_processes_equals_reading_one_by_one(trial, tmp_path):
    path, _ = trial
    paths = [path] * 3
    parallel = read_trials(paths, processes=2)
    serial = [read_recording(p) for p in paths]
    for a, b in zip(parallel, serial, strict=True):
        for name in TOPICS:
            assert a[name].equals(b[name])
        assert a.metadata == b.metadata and a.problems == b.problems
    subset = read_trials([path], topics=["/sim/cues"])[0]
    assert list(subset.topics) == ["/sim/cues"] and subset["/sim/cues"].equals(
        serial[0]["/sim/cues"]
    )
    with pytest.raises(RecordingError, match="unknown topic '/x'"):
        read_trials([path], topics=["/x"])


def test_a_damaged_last_file_split_between_two_processes_reads_as_one_by_one(trial, tmp_path):
    """With an odd number of files the last one's topics are decoded in two processes."""
    items = [("/sim/cues", _cues(k), t_to_ns(k / 100), k) for k in range(300)]
    for k in range(20, 35):  # 15 invalid messages: 10 listed, the rest summarised
        items[k] = (
            "/sim/cues",
            {"t": k / 100, "f": [0.0], "omega": [0.0] * 3},
            t_to_ns(k / 100),
            k,
        )
    vehicle = [_vehicle(k) for k in range(300) if not 100 <= k < 110]  # a gap
    items += [("/vehicle/motion", m, t_to_ns(m["t"]), k) for k, m in enumerate(vehicle)]
    knob = [{"t": k / 100, "value": None, "raw": None, "seq": k + k // 50} for k in range(300)]
    items += [("/rating/continuous", m, t_to_ns(m["t"]), k) for k, m in enumerate(knob)]
    items.sort(key=lambda item: item[2])
    damaged = tmp_path / "damaged.mcap"
    _raw_file(damaged, items, chunk_size=4096)
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(damaged.read_bytes()[: int(damaged.stat().st_size * 0.8)])
    path, _ = trial
    for last in (damaged, cut):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RecoveredRecordingWarning)
            parallel = read_trials([path, path, last], processes=2)[-1]
            serial = read_recording(last)
        assert len(serial.problems) > 15 and {p.topic for p in serial.problems} >= {
            "/sim/cues",
            "/vehicle/motion",
            "/rating/continuous",
        }
        assert parallel.problems == serial.problems
        assert parallel.stats == serial.stats and parallel.loss == serial.loss
        assert parallel.channel_metadata == serial.channel_metadata
        for name in TOPICS:
            assert parallel[name].equals(serial[name]), name


def test_unreadable_files_raise_clean_errors(tmp_path):
    with pytest.raises(RecordingNotFoundError, match="recording not found"):
        read_recording(tmp_path / "none.mcap")
    text = tmp_path / "text.mcap"
    text.write_text("hello")
    with pytest.raises(RecordingFormatError, match="does not start with the MCAP magic"):
        read_recording(text)
    empty = tmp_path / "empty.mcap"
    empty.write_bytes(b"")
    with pytest.raises(RecordingFormatError, match="file is empty"):
        read_recording(empty)


def test_dataframe_conventions(trial):
    path, _ = trial
    recording = read_recording(path)
    command = recording["/sim/command"]
    assert command.index.name == "record"
    assert command.attrs["fields"]["tripod.pos"] == [
        "tripod.pos_x [m]",
        "tripod.pos_y [m]",
        "tripod.pos_psi [rad]",
    ]
    assert command.attrs["units"]["hexapod.vel_phi [rad/s]"] == "rad/s"
    assert recording.array("/sim/command", "hexapod.pos").shape == (800, 6)
    assert recording.array("/rating/continuous", "value").shape == (800,)
    assert str(recording["/rating/section"]["replaces"].dtype) == "Int64"
    effective = recording.effective_section_ratings()
    assert effective.loc[1, "value"] == 11.25  # the correction, not the first entry
    assert recording.effective_posthoc_rating() == 12.5
    assert recording.duration == pytest.approx(8.0)
    with pytest.raises(KeyError, match="no field 'g'"):
        recording.array("/sim/cues", "g")


def test_problem_logs_merged_per_topic_equal_one_log():
    adds = [("schema", "/a"), ("time", "/a")] * 7 + [("gap", "/b")] * 12
    adds += [("schema", "/a")] * 5  # the same topic again (a second channel of it)
    one = ProblemLog("f.mcap")
    for k, (kind, topic) in enumerate(adds):
        one.add(kind, f"problem {k}", topic, k)
    merged, part = ProblemLog("f.mcap"), None
    for k, (kind, topic) in enumerate(adds):
        if part is None or k in (14, 26):  # a new log where another channel starts
            if part is not None:
                merged.extend(part)
            part = ProblemLog("f.mcap")
        part.add(kind, f"problem {k}", topic, k)
    merged.extend(part)
    assert merged.summarise() == one.summarise()
    assert len(one.summarise()) == 10 + 7 + 10 + 2  # listed, then two summaries
