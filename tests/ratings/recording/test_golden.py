"""Recordings written by every format version must stay readable, value for value."""

import json

import pytest
from mcap.reader import make_reader

from ratings.recording.cdr import cdr_layout
from ratings.recording.reader import read_recording
from ratings.recording.topics import TOPICS, json_schema
from tests.ratings.recording.golden.make_golden import GOLDEN, GOLDEN_FORMAT_1, METADATA, PROTOCOL
from tests.ratings.recording.roundtrip import assert_round_trip
from tests.ratings.trial_data import trial_messages

pytestmark = pytest.mark.stored_data  # also run with numpy's SIMD dispatch limited


@pytest.mark.parametrize(("path", "version"), [(GOLDEN_FORMAT_1, "1"), (GOLDEN, "2")],
                         ids=["format1", "format2"])
def test_golden_recording_reads_back_exactly(path, version):
    recording = read_recording(path, full_validation=True)
    assert recording.clean, recording.problems
    assert recording.format_version == version
    assert recording.metadata == METADATA and recording.attachments == (PROTOCOL,)
    assert_round_trip(recording, trial_messages(1.2, seed=11))


def _stored(path):
    with open(path, "rb") as stream:
        summary = make_reader(stream).get_summary()
    schemas = {s.name: (s.encoding, s.data.decode()) for s in summary.schemas.values()}
    encodings = {c.topic: c.message_encoding for c in summary.channels.values()}
    return schemas, encodings, [c.topic for c in summary.channels.values()]


def test_schemas_have_not_drifted_from_format_1():
    """Changing a schema needs a new format version and a new golden file."""
    schemas, encodings, topics = _stored(GOLDEN_FORMAT_1)
    assert {name: json.loads(text) for name, (_, text) in schemas.items()} == {
        t.schema_name: json_schema(t) for t in TOPICS.values()}
    assert set(encodings.values()) == {"json"} and topics == list(TOPICS)


def test_schemas_have_not_drifted_from_format_2():
    """The ros2msg texts and JSON Schemas of format 2, as stored in its golden file."""
    schemas, encodings, topics = _stored(GOLDEN)
    expected = {}
    for topic in TOPICS.values():
        if topic.fixed_layout:
            layout = cdr_layout(topic)
            expected[layout.schema_name] = ("ros2msg", layout.schema_text)
        else:
            expected[topic.schema_name] = ("jsonschema", json.dumps(json_schema(topic),
                                                                    separators=(",", ":")))
    assert schemas == expected and topics == list(TOPICS)
    assert encodings == {t.name: "cdr" if t.fixed_layout else "json" for t in TOPICS.values()}
