"""Block encoding of the sampled topics: the per-message encoding, the schema, the cache."""

import math

import numpy as np
import pytest

from ratings.exceptions import MessageError
from ratings.recording.cdr import cdr_layout
from ratings.recording.samples import SAMPLED_TOPICS, EncodedSamples, sample_layout
from ratings.recording.topics import CONTINUOUS, TOPICS, VEHICLE
from tests.ratings.trial_data import by_topic, sample_columns, trial_messages

MESSAGES = by_topic(trial_messages(2.5, seed=3))
# The knob's raw None (no device value) is not representable in a block: leave those out.
MESSAGES[CONTINUOUS.name] = [m for m in MESSAGES[CONTINUOUS.name] if m["raw"] is not None]


@pytest.mark.parametrize("topic", SAMPLED_TOPICS, ids=lambda t: t.name)
def test_a_block_encodes_to_the_per_message_cdr_byte_for_byte(topic):
    messages = MESSAGES[topic.name]
    layout = sample_layout(topic)
    values = layout.matrix(sample_columns(topic.name, messages))
    layout.check(values)
    payloads, ends = layout.encode(values)
    single = [cdr_layout(topic).encode_message(m) for m in messages]
    assert payloads == b"".join(single)
    np.testing.assert_array_equal(ends, np.cumsum([len(s) for s in single]))
    assert {len(s) for s in single} == {cdr_layout(topic).size}


def test_a_missing_rating_is_flagged_and_non_finite_knob_values_are_kept():
    payloads, _ = sample_layout(CONTINUOUS).encode(np.array(
        [[0.0, math.nan, math.nan, 0], [0.01, math.nan, -math.inf, 1], [0.02, 2.5, 1.5e3, 2]]))
    rows = np.frombuffer(payloads, cdr_layout(CONTINUOUS).dtype)
    assert rows["has_value"].tolist() == [0, 0, 1]  # flagged missing, the number NaN (never 0)
    assert np.isnan(rows["value"][:2]).all() and rows["value"][2] == 2.5
    assert rows["has_raw"].tolist() == [1, 1, 1]  # NaN and -Inf are what the device gave
    np.testing.assert_array_equal(rows["raw"], [math.nan, -math.inf, 1500.0])
    assert rows["seq"].tolist() == [0, 1, 2]


def _set(path, index, value):
    """Change one value of a column (made float first, so that 1.5 is not truncated)."""

    def change(columns):
        columns[path] = columns[path].astype(float)
        columns[path][index] = value

    return change


def _bad(topic, change):
    messages = MESSAGES[topic.name][:20]
    columns = sample_columns(topic.name, messages)
    change(columns)
    layout = sample_layout(topic)
    layout.check(layout.matrix(columns))


@pytest.mark.parametrize(
    ("topic", "change", "match"),
    [
        ("/sim/command", _set("hexapod.vel", (7, 2), math.nan),
         r"sample 7 of the block \(t = 0.07 s\): field hexapod.vel\[2\] = nan is not finite"),
        ("/vehicle/motion", _set("t", 0, -0.01),
         r"sample 0 .*: field t = -0.01 is below 0"),
        ("/vehicle/motion", _set("section", 3, 1.5),
         "field section = 1.5 is not an integer"),
        ("/rating/continuous", _set("value", 4, 10.5),
         "field value = 10.5 is above 10"),
        ("/rating/continuous", _set("value", 4, math.inf),
         "field value = inf is not finite"),
        ("/sim/actuators", _set("in_limits", 2, 0.5),
         "field in_limits = 0.5 is not a boolean"),
        ("/sim/cues", lambda c: c.pop("omega"), r"missing \['omega'\]"),
        ("/sim/cues", lambda c: c.__setitem__("f", c["f"][:, :2]),
         r"block field f: expected shape \(20, 3\), got \(20, 2\)"),
    ],
)
def test_a_block_breaking_the_schema_is_refused_naming_sample_and_field(topic, change, match):
    with pytest.raises(MessageError, match=match):
        _bad(TOPICS[topic], change)


def test_topics_with_free_fields_are_not_written_in_blocks():
    with pytest.raises(MessageError, match="/trial/events: not written in blocks"):
        sample_layout(TOPICS["/trial/events"])


def test_cached_messages_are_taken_only_for_bit_identical_values():
    messages = MESSAGES[VEHICLE.name]
    columns = sample_columns(VEHICLE.name, messages)
    cache = EncodedSamples(VEHICLE, columns)
    layout = sample_layout(VEHICLE)
    block = layout.matrix({k: v[100:164] for k, v in columns.items()})
    payloads, ends = cache.take(100, block)
    fresh, fresh_ends = layout.encode(block)
    assert bytes(payloads) == fresh == b"".join(cdr_layout(VEHICLE).encode_message(m)
                                                for m in messages[100:164])
    np.testing.assert_array_equal(ends, fresh_ends)
    assert cache.take(99, block) is None  # another place in the drive
    assert cache.take(cache.n - 10, block) is None  # beyond its end
    one_ulp = block.copy()
    one_ulp[5, 2] = np.nextafter(one_ulp[5, 2], np.inf)
    assert cache.take(100, one_ulp) is None
    zero = layout.matrix({k: v[:64] for k, v in columns.items()})
    assert zero[0, 1] == 0.0 and math.copysign(1, zero[0, 1]) == -1  # f_x of sample 0 is -0.0
    zero[0, 1] = 0.0  # equal as a number, other bytes
    assert cache.take(0, zero) is None
