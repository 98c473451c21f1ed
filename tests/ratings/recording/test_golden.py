"""A recording written by format version 1 must stay readable, value for value."""

import json

import pytest
from mcap.reader import make_reader

from ratings.recording.reader import read_recording
from ratings.recording.topics import TOPICS, json_schema
from tests.ratings.recording.golden.make_golden import GOLDEN, METADATA, PROTOCOL
from tests.ratings.recording.roundtrip import assert_round_trip
from tests.ratings.trial_data import trial_messages

pytestmark = pytest.mark.stored_data  # also run with numpy's SIMD dispatch limited


def test_golden_recording_reads_back_exactly():
    recording = read_recording(GOLDEN, full_validation=True)
    assert recording.clean, recording.problems
    assert recording.metadata == METADATA and recording.attachments == (PROTOCOL,)
    assert_round_trip(recording, trial_messages(1.2, seed=11))


def test_schemas_have_not_drifted_from_format_1():
    """Changing a schema needs a new format version and a new golden file."""

    with open(GOLDEN, "rb") as stream:
        summary = make_reader(stream).get_summary()
    stored = {s.name: json.loads(s.data) for s in summary.schemas.values()}
    assert stored == {t.schema_name: json_schema(t) for t in TOPICS.values()}
    assert [c.topic for c in summary.channels.values()] == list(TOPICS)
