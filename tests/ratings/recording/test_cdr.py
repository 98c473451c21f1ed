"""Format 2's CDR topics against an independent ROS 2 decoder and encoder (mcap-ros2-support)."""

import json
import math
import struct

import numpy as np
import pytest
from mcap.reader import make_reader
from mcap.well_known import MessageEncoding, SchemaEncoding
from mcap.writer import Writer
from mcap_ros2._dynamic import serialize_dynamic
from mcap_ros2.decoder import DecoderFactory

from ratings.recording.cdr import HEADER, cdr_layout
from ratings.recording.metadata import TrialMetadata
from ratings.recording.reader import read_recording
from ratings.recording.topics import NONFINITE_SPELLINGS, TOPICS, json_schema, t_to_ns
from tests.ratings.recording.roundtrip import assert_round_trip
from tests.ratings.trial_data import CALIBRATION, by_topic, record_trial, trial_messages

FIXED = [topic for topic in TOPICS.values() if topic.fixed_layout]


@pytest.fixture(scope="module")
def recorded(tmp_path_factory):
    path = record_trial(tmp_path_factory.mktemp("cdr") / "trial.mcap", 2.5, seed=21)
    return path, trial_messages(2.5, seed=21)


def _ros(fields, message):
    """The message as a ROS 2 message: missing values as NaN plus has_<name> = False."""
    out = {}
    for field in fields:
        value = message[field.name]
        if field.kind == "object":
            out[field.name] = _ros(field.fields, value)
        elif field.kind == "raw" or field.nullable:
            missing = value is None
            spelled = NONFINITE_SPELLINGS.get(value) if isinstance(value, str) else None
            out[field.name] = math.nan if missing else (value if spelled is None else spelled)
            out[f"has_{field.name}"] = not missing
        else:
            out[field.name] = value
    return out


def _same(a, b) -> bool:
    """Equal bit for bit (NaN equal to NaN, -0.0 not equal to 0.0)."""
    return struct.pack("<d", a) == struct.pack("<d", b) if isinstance(a, float) else a == b


def _flat(value, prefix=""):
    """Leaves of a decoded ROS message (an object with __slots__) or a dict, by dotted path."""
    items = (value.items() if isinstance(value, dict) else
             ((name, getattr(value, name)) for name in value.__slots__))
    for name, item in items:
        if isinstance(item, dict) or hasattr(item, "__slots__"):
            yield from _flat(item, f"{prefix}{name}.")
        elif isinstance(item, list):
            for i, x in enumerate(item):
                yield f"{prefix}{name}[{i}]", x
        else:
            yield prefix + name, item


def test_the_recorder_writes_the_fixed_layout_topics_as_ros2msg_and_cdr(recorded):
    path, _ = recorded
    with open(path, "rb") as stream:
        summary = make_reader(stream).get_summary()
    for channel in summary.channels.values():
        topic, schema = TOPICS[channel.topic], summary.schemas[channel.schema_id]
        if topic.fixed_layout:
            layout = cdr_layout(topic)
            assert (channel.message_encoding, schema.encoding) == ("cdr", "ros2msg")
            assert schema.name == layout.schema_name == f"cuelab/msg/{topic.schema_name[7:]}"
            assert schema.data.decode() == layout.schema_text
        else:
            assert (channel.message_encoding, schema.encoding) == ("json", "jsonschema")
            assert json.loads(schema.data) == json_schema(topic)
    assert read_recording(path).format_version == "2"


def test_every_message_decodes_equal_through_an_independent_decoder_and_ours(recorded):
    path, messages = recorded
    ours = read_recording(path, full_validation=True)
    assert ours.clean, ours.problems
    assert_round_trip(ours, messages)  # ours equals what was written, value for value
    theirs: dict[str, list] = {}
    with open(path, "rb") as stream:
        reader = make_reader(stream, decoder_factories=[DecoderFactory()])
        for _, channel, message, decoded in reader.iter_decoded_messages(
                topics=[t.name for t in FIXED], log_time_order=False):
            theirs.setdefault(channel.topic, []).append((message.sequence, dict(_flat(decoded))))
    written = by_topic(messages)
    for topic in FIXED:
        frame = ours[topic.name]
        assert [seq for seq, _ in theirs[topic.name]] == frame.index.tolist()
        columns = {c.label: frame[c.label].to_numpy() for c in topic.columns}
        for k, ((_, values), message) in enumerate(zip(theirs[topic.name], written[topic.name],
                                                       strict=True)):
            for column in topic.columns:
                where = column.path if column.index is None else f"{column.path}[{column.index}]"
                assert _same(values[where], columns[column.label][k].item()), (topic.name, where)
                if column.field.kind == "raw" or column.field.nullable:
                    present = values[f"has_{column.field.name}"]
                    assert present == (message[column.path] is not None), (topic.name, k)


def test_an_independent_encoder_writes_the_same_bytes(recorded):
    _, messages = recorded
    for topic in FIXED:
        layout = cdr_layout(topic)
        encode = serialize_dynamic(layout.schema_name, layout.schema_text)[layout.schema_name]
        for message in by_topic(messages)[topic.name][:150]:
            ours = layout.encode_message(message)
            assert ours[:4] == HEADER and len(ours) == layout.size
            assert encode(_ros(topic.fields, message)) == ours, topic.name


def _cdr_file(path, topic, payloads, schema_text=None):
    """A format-2 file with one CDR channel of ``topic`` holding ``payloads`` at 100 Hz."""
    layout = cdr_layout(topic)
    with open(path, "wb") as stream:
        writer = Writer(stream)
        writer.start(library="cuelab test")
        schema = writer.register_schema(layout.schema_name, SchemaEncoding.ROS2,
                                        (schema_text or layout.schema_text).encode())
        metadata = {"rate_hz": "100"} | (CALIBRATION.channel_metadata()
                                          if topic.name == "/rating/continuous" else {})
        channel = writer.register_channel(topic.name, MessageEncoding.CDR, schema, metadata)
        writer.add_metadata("trial", TrialMetadata(participant="X").to_record()
                            | {"format_version": "2"})
        for k, data in enumerate(payloads):
            writer.add_message(channel, t_to_ns(k / 100), data, t_to_ns(k / 100), k)
        writer.finish()
    return path


def _cues(k):
    return {"t": k / 100, "f": [0.0, 0.0, 9.81], "omega": [0.0, 0.0, float(k)]}


def _patched(data: bytes, offset: int, fmt: str, value) -> bytes:
    out = bytearray(data)
    struct.pack_into(fmt, out, offset, value)
    return bytes(out)


def test_bad_cdr_messages_are_named_and_the_others_kept(tmp_path):
    cues, knob = TOPICS["/sim/cues"], TOPICS["/rating/continuous"]
    layout = cdr_layout(cues)
    good = [layout.encode_message(_cues(k)) for k in range(10)]
    offset = {slot.name: slot.offset for slot in layout.slots}
    bad = dict(enumerate(good))
    bad[2] = good[2][:-8]  # short
    bad[4] = b"\x00\x00\x00\x00" + good[4][4:]  # big-endian header
    bad[6] = _patched(good[6], offset["f_y [m/s^2]"], "<d", math.inf)
    bad[8] = _patched(good[8], offset["t [s]"], "<d", -0.5)
    path = _cdr_file(tmp_path / "cues.mcap", cues, [bad[k] for k in range(10)])
    recording = read_recording(path)
    found = {p.index: p.message for p in recording.problems if p.kind == "schema"}
    assert found == {
        2: "message of 52 bytes; format 2's cuelab/msg/SimCues has 60",
        4: "CDR encapsulation header 00 00 00 00; expected 00 01 00 00 (CDR, little-endian)",
        6: "field f[1] = inf is not finite",
        8: "field t = -0.5 is below 0",
    }
    frame = recording["/sim/cues"]
    assert frame.index.tolist() == [0, 1, 3, 5, 7, 9] and recording.stats["/sim/cues"].invalid == 4
    assert frame["omega_z [rad/s]"].tolist() == [0.0, 1.0, 3.0, 5.0, 7.0, 9.0]

    knob_layout = cdr_layout(knob)
    offset = {slot.name: slot.offset for slot in knob_layout.slots}
    messages = [{"t": k / 100, "value": 1.0, "raw": 490.0, "seq": k} for k in range(6)]
    messages[1] = {**messages[1], "value": None, "raw": None}  # no device value
    data = [knob_layout.encode_message(m) for m in messages]
    data[2] = _patched(data[2], offset["has_value"], "<B", 0)  # a number marked missing
    data[3] = _patched(data[3], offset["has_raw"], "<B", 2)
    data[4] = _patched(data[4], offset["value"], "<d", math.nan)  # missing, not flagged
    path = _cdr_file(tmp_path / "knob.mcap", knob, data)
    recording = read_recording(path)
    found = {p.index: p.message for p in recording.problems if p.kind == "schema"}
    assert found == {2: "field value = 1.0 is given, but has_value is false",
                     3: "field has_raw = 2 is not a boolean (0 or 1)",
                     4: "field value = nan is not finite"}
    frame = recording["/rating/continuous"]
    assert frame.index.tolist() == [0, 1, 5]
    assert frame["flag"].tolist() == ["ok", "no_value", "ok"]
    assert np.isnan(frame["value"].iloc[1]) and np.isnan(frame["raw"].iloc[1])


def test_a_cdr_channel_of_another_layout_is_not_decoded(tmp_path):
    cues = TOPICS["/sim/cues"]
    layout = cdr_layout(cues)
    payloads = [layout.encode_message(_cues(k)) for k in range(5)]
    other = layout.schema_text.replace("float64[3] omega", "float32[3] omega")
    recording = read_recording(_cdr_file(tmp_path / "other.mcap", cues, payloads, other))
    (problem,) = [p for p in recording.problems if p.kind == "channel"]
    assert problem.topic == "/sim/cues" and "is not format 2's cuelab/msg/SimCues layout" in \
        problem.message
    assert len(recording["/sim/cues"]) == 0 and recording.stats["/sim/cues"].invalid == 5
    # comments are not part of the layout: a description may change without breaking files
    reworded = layout.schema_text.replace("Time since trial start", "Trial time")
    assert reworded != layout.schema_text and layout.matches(reworded.encode())
    recording = read_recording(_cdr_file(tmp_path / "reworded.mcap", cues, payloads, reworded))
    assert recording.clean and len(recording["/sim/cues"]) == 5
