"""The compiled decoder of numeric topics against msgspec and Python's float()."""

import json
import math
import re
import struct
import subprocess
import sys

import msgspec
import numpy as np
import pytest

from ratings.recording import _decode
from ratings.recording._decode import decode_topic
from ratings.recording._numeric_json import _POWERS, _number, joined, numeric_template
from ratings.recording.reader import read_recording
from ratings.recording.topics import TOPICS, encode_message
from tests import REPO
from tests.ratings.trial_data import record_trial, trial_messages

NUMERIC = ["/vehicle/motion", "/sim/command", "/sim/cues", "/sim/actuators", "/rating/continuous"]


def test_the_numeric_topics_are_the_telemetry_and_the_continuous_rating():
    assert [name for name, topic in TOPICS.items() if numeric_template(topic)] == NUMERIC


@pytest.mark.parametrize(
    ("q", "high", "low"),  # entries of fast_float's published power_of_five_128 table
    [
        (-342, 0xEEF453D6923BD65A, 0x113FAA2906A13B3F),
        (-2, 0xA3D70A3D70A3D70A, 0x3D70A3D70A3D70A4),
        (-1, 0xCCCCCCCCCCCCCCCC, 0xCCCCCCCCCCCCCCCD),
        (0, 0x8000000000000000, 0x0),
        (28, 0x813F3978F8940984, 0x4000000000000000),
        (308, 0x8E679C2F5E44FF8F, 0x570F09EAA7EA7648),
    ],
)
def test_powers_of_five_equal_the_published_table(q, high, low):
    assert _POWERS[q + 342].tolist() == [high, low]


def _parse(text: str) -> float | None:
    """The compiled parser's value of a whole JSON number, None where it declines."""
    data = np.frombuffer(text.encode() + b"}", dtype=np.uint8)  # a message ends with }
    bits, end = _number(data, 0, _POWERS)
    if bits == -1 or end != len(data) - 1:
        return None
    return struct.unpack("<d", struct.pack("<q", bits))[0]


def _bits(value: float) -> int:
    return struct.unpack("<q", struct.pack("<d", value))[0]


def test_numbers_are_correctly_rounded_like_python_float():
    rng = np.random.default_rng(7)
    raw = rng.integers(0, 2**63, 60_000, dtype=np.int64) | (rng.integers(0, 2, 60_000) << 63)
    doubles = raw.view(np.float64)
    doubles = doubles[np.isfinite(doubles) & (np.abs(doubles) >= 2.2250738585072014e-308)]
    texts = [repr(float(x)) for x in doubles]  # shortest round trip, all exponents
    texts += [f"{float(x):.17g}" for x in doubles[:5000]]  # 17 digits: not the shortest form
    texts += [f"{float(x):.12e}" for x in doubles[:5000]]  # inexact: must round correctly
    scaled = rng.standard_normal(20_000) * 10.0 ** rng.integers(-5, 5, 20_000)
    texts += [repr(x) for x in scaled.tolist()]
    texts += [str(int(v)) for v in rng.integers(-(2**62), 2**62, 2000)]
    texts += [
        "9007199254740993",  # 2**53 + 1: half-way, rounds to even (down)
        "9007199254740995",  # 2**53 + 3: half-way, rounds to even (up)
        "1.7976931348623157e308", "2.2250738585072014e-308", "0.1", "1E2", "1e+2", "-1.5e-3",
        "0", "0.0", "-0.0", "123456.789e-10", "1e22", "1e23", "9999999999999999999",
    ]
    declined = []
    for text in texts:
        value = _parse(text)
        if value is None:
            declined.append(text)
        else:
            assert _bits(value) == _bits(float(text)), text
            assert _bits(value) == _bits(msgspec.json.decode(text, type=float)), text
    assert declined == []


@pytest.mark.parametrize(
    "text",
    [
        # not JSON numbers (msgspec refuses them): must not parse to the end
        *["01", "1.", ".5", "+1", "1e", "1e+", "-", "--1", "1.2.3", "0x10", "NaN", "Infinity"],
        *[" 1", "1 ", "1_0", "١"],
        # JSON, but left to msgspec: subnormal, overflow, > 19 digits, the integer -0
        *["5e-324", "1e400", "12345678901234567890", "0.12345678901234567890", "-0"],
    ],
)
def test_what_the_parser_does_not_take_is_declined(text):
    assert _parse(text) is None


def _slow(topic, datas):
    """decode_topic with the compiled decoder switched off (msgspec only)."""
    original = _decode._numeric_columns
    _decode._numeric_columns = lambda topic, datas: None
    try:
        return decode_topic(topic, datas)
    finally:
        _decode._numeric_columns = original


def _assert_same(fast, slow):
    assert fast.rows.tolist() == slow.rows.tolist()
    assert fast.errors == slow.errors
    assert list(fast.columns) == list(slow.columns)
    for label, values in slow.columns.items():
        mine = fast.columns[label]
        assert type(mine) is type(values), label
        if isinstance(values, np.ndarray):
            assert mine.dtype == values.dtype, label
            if values.dtype == np.float64:  # bit for bit: -0.0 and NaN included
                assert mine.view(np.int64).tolist() == values.view(np.int64).tolist(), label
            else:
                assert mine.tolist() == values.tolist(), label
        else:
            assert list(mine) == list(values), label
    assert sorted(fast.nulls) == sorted(slow.nulls)
    for label, mask in slow.nulls.items():
        assert fast.nulls[label].tolist() == mask.tolist(), label


def _normal(value):
    """The message with subnormal floats (left to msgspec by design) replaced by 1.0."""
    if isinstance(value, dict):
        return {k: _normal(v) for k, v in value.items()}
    if isinstance(value, list):
        return [_normal(v) for v in value]
    subnormal = isinstance(value, float) and 0 < abs(value) < 2.2250738585072014e-308
    return 1.0 if subnormal else value


def _messages(name, n=300, seed=1):
    plain = [_normal(m) for t, m in trial_messages(n / 100 + 0.2, seed=seed) if t == name]
    return [encode_message(TOPICS[name], m) for m in plain[:n]]


@pytest.mark.slow
@pytest.mark.parametrize("name", NUMERIC)
def test_recorder_messages_take_the_compiled_path_with_msgspec_results(name):
    topic = TOPICS[name]
    datas = _messages(name)
    assert _decode._numeric_columns(topic, datas) is not None  # the compiled path is taken
    _assert_same(decode_topic(topic, datas), _slow(topic, datas))


MUTATIONS = [
    lambda d: d.replace(b":", b": ", 1),  # whitespace
    lambda d: d[:-1] + b',"extra":1}',  # unknown key
    lambda d: d.replace(b'{"t":', b'{"t": ', 1),
    lambda d: d.replace(b",", b",null,", 1),
    lambda d: d.replace(b'"t":', b'"t":-0', 1)[:-1] + b"}",
    lambda d: d.replace(b'"t":', b'"t":1e400,"u":', 1),
    lambda d: d.replace(b'"t":0.', b'"t":00.', 1),
    lambda d: d.replace(b"]", b",1.5]", 1),  # vector too long
    lambda d: d.replace(b'"value":', b'"value":null,"x":', 1),
    lambda d: d.replace(b'"raw":', b'"raw":"NaN","r":', 1),
    lambda d: d.replace(b'"in_limits":true', b'"in_limits":True', 1),
    lambda d: d.replace(b'"section":', b'"section":1.5,"s2":', 1),
    lambda d: d.replace(b'"seq":', b'"seq":-1,"q":', 1),
    # same layout, a value the slot must not take:
    lambda d: re.sub(rb'"value":[-0-9.eE+]+', b'"value":10.5', d, count=1),  # above maximum
    lambda d: re.sub(rb'"t":[-0-9.eE+]+', b'"t":-0.5', d, count=1),  # below minimum
    lambda d: re.sub(rb'"section":[0-9]+', b'"section":5.5', d, count=1),  # not integral
    lambda d: re.sub(rb'"t":[-0-9.eE+]+', b'"t":1.7976931348623159e308', d, count=1),  # inf
    lambda d: re.sub(rb'\[[-0-9.eE+]+', b"[null", d, count=1),  # null, not nullable
    lambda d: re.sub(rb'\[[-0-9.eE+]+', b'["NaN"', d, count=1),  # a spelling, not raw
    lambda d: d + b"}",  # text after the message's end
]


_SAMPLES = {name: _messages(name, n=40) for name in NUMERIC}
CASES = [  # the mutations that change a message of the topic
    (name, k) for name in NUMERIC for k, mutate in enumerate(MUTATIONS)
    if mutate(_SAMPLES[name][17]) != _SAMPLES[name][17]
]


@pytest.mark.parametrize(("name", "mutation"), CASES)
def test_messages_outside_the_template_give_msgspec_results(name, mutation):
    topic = TOPICS[name]
    datas = list(_SAMPLES[name])
    datas[17] = MUTATIONS[mutation](datas[17])
    assert _decode._numeric_columns(topic, datas) is None  # declined: msgspec decodes
    _assert_same(decode_topic(topic, datas), _slow(topic, datas))


def test_nulls_and_spellings_of_the_continuous_rating():
    topic = TOPICS["/rating/continuous"]
    values = [
        {"t": 0.0, "value": 1.5, "raw": 200.0, "seq": 0},
        {"t": 0.01, "value": None, "raw": None, "seq": 1},
        {"t": 0.02, "value": None, "raw": math.inf, "seq": 2},
        {"t": 0.03, "value": None, "raw": -math.inf, "seq": 3},
        {"t": 0.04, "value": None, "raw": math.nan, "seq": 4},
    ]
    datas = [encode_message(topic, m) for m in values]
    fast = decode_topic(topic, datas)
    assert _decode._numeric_columns(topic, datas) is not None
    _assert_same(fast, _slow(topic, datas))
    assert fast.nulls["raw"].tolist() == [False, True, False, False, False]


def test_a_recorded_trial_reads_the_same_with_and_without_the_compiled_path(tmp_path):
    path = record_trial(tmp_path / "trial.mcap", 6.0, seed=4)
    fast = read_recording(path)
    original = _decode._numeric_columns
    _decode._numeric_columns = lambda topic, datas: None
    try:
        slow = read_recording(path)
    finally:
        _decode._numeric_columns = original
    assert list(fast.topics) == list(slow.topics)
    for name, frame in slow.topics.items():
        assert fast.topics[name].equals(frame), name
    assert [str(p) for p in fast.problems] == [str(p) for p in slow.problems]


def test_joined_locates_every_message():
    datas = [b'{"a":1}', b"", json.dumps({"b": [1, 2]}).encode()]
    data, starts, stops = joined(datas)
    assert [bytes(data[a:b]) for a, b in zip(starts, stops, strict=True)] == datas


def _diagnostics(n=40):
    return [
        encode_message(
            TOPICS["/mca/diagnostics"],
            {"t": k / 100, "step_ms": 0.1 + k / 7, "iterations": k, "status": "solved",
             "converged": k % 2 == 0},
        )
        for k in range(n)
    ]


def test_diagnostics_take_the_compiled_path_in_the_first_message_layout():
    topic = TOPICS["/mca/diagnostics"]
    datas = _diagnostics()
    fast = _decode._numeric_columns(topic, datas)
    assert fast is not None
    _assert_same(fast, _slow(topic, datas))
    assert fast.columns["status"] == ["solved"] * 40
    assert fast.columns["converged"] == [k % 2 == 0 for k in range(40)]


DIAGNOSTICS_MUTATIONS = [
    lambda d: d.replace(b'"solved"', b'"sol\\u0076ed"'),  # an escape: msgspec's
    lambda d: d.replace(b'"solved"', b'"NaN"'),  # a spelling: becomes a float
    lambda d: d.replace(b'"solved"', b"null"),
    lambda d: d.replace(b'"solved"', b"1.5"),  # another type in the slot
    lambda d: d.replace(b'"step_ms":', b'"step_ms":-'),  # below its minimum, same layout
    lambda d: d.replace(b',"iterations":', b',"extra":0,"iterations":'),  # another layout
    lambda d: d.replace(b'"converged":', b'"converged":0,"c":'),
    lambda d: b'{"step_ms":1.0,' + d[1:].replace(b',"step_ms":', b',"s":'),  # key order
    lambda d: re.sub(rb'"step_ms":[-0-9.eE+]+', b'"step_ms":true', d),  # required: a number
]


@pytest.mark.parametrize("mutation", range(len(DIAGNOSTICS_MUTATIONS)))
@pytest.mark.parametrize("position", [0, 17])  # the first message sets the layout
def test_diagnostics_outside_the_layout_give_msgspec_results(mutation, position):
    topic = TOPICS["/mca/diagnostics"]
    datas = _diagnostics()
    changed = DIAGNOSTICS_MUTATIONS[mutation](datas[position])
    assert changed != datas[position]
    datas[position] = changed
    _assert_same(decode_topic(topic, datas), _slow(topic, datas))


def test_a_string_slot_of_only_spellings_is_msgspec_s_float_column():
    topic = TOPICS["/mca/diagnostics"]
    datas = [d.replace(b'"solved"', b'"Infinity"') for d in _diagnostics()]
    slow = _slow(topic, datas)
    assert slow.columns["status"].tolist() == [math.inf] * 40
    _assert_same(decode_topic(topic, datas), slow)


def test_a_required_field_of_booleans_is_left_to_msgspec():
    topic = TOPICS["/mca/diagnostics"]
    datas = [re.sub(rb'"step_ms":[-0-9.eE+]+', b'"step_ms":true', d) for d in _diagnostics()]
    assert _decode._numeric_columns(topic, datas) is None
    slow = _slow(topic, datas)
    assert len(slow.errors) == 40  # msgspec: step_ms must be a number
    _assert_same(decode_topic(topic, datas), slow)


def test_recorder_diagnostics_with_spellings_and_nulls_give_msgspec_results():
    topic = TOPICS["/mca/diagnostics"]
    datas = [encode_message(topic, m) for t, m in trial_messages(2.0) if t == topic.name]
    _assert_same(decode_topic(topic, datas), _slow(topic, datas))


def test_recording_does_not_load_numba(tmp_path):
    script = (
        "import sys\n"
        "from ratings.recording.recorder import Recorder\n"
        "from ratings.recording.metadata import TrialMetadata\n"
        "from tests.ratings.trial_data import CALIBRATION, trial_messages\n"
        f"with Recorder({str(tmp_path / 't.mcap')!r}, TrialMetadata(participant='P1'),\n"
        "              knob_calibration=CALIBRATION) as rec:\n"
        "    for topic, message in trial_messages(1.0):\n"
        "        rec.write(topic, message)\n"
        "print('numba' in sys.modules)\n"
    )
    result = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True,
                            cwd=REPO, timeout=120)
    assert result.stdout.strip() == "False", result.stderr


def test_a_strided_buffer_decodes_like_a_contiguous_one():
    topic = TOPICS["/sim/cues"]
    data, starts, stops = joined(_messages("/sim/cues", n=20))
    doubled = np.repeat(data, 2)[::2]  # the same bytes, not contiguous
    assert not doubled.flags.c_contiguous
    template = numeric_template(topic)
    assert np.array_equal(template.decode(doubled, starts, stops).values,
                          template.decode(data, starts, stops).values)
