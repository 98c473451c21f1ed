import math
import socket
import time

import numpy as np
import pytest

from ratings.exceptions import CalibrationError, RatingInputError
from ratings.inputs.knob import (
    DATAGRAM,
    KeyboardKnobSource,
    Knob,
    SyntheticKnobSource,
    UdpKnobSource,
    decode_knob_datagram,
    encode_knob_datagram,
)
from ratings.scale import KnobCalibration


def test_calibration_is_the_linear_map_of_the_protocol():
    calibration = KnobCalibration(raw_min=100, raw_max=4100)
    assert calibration.rating(100.0) == 0.0
    assert calibration.rating(4100.0) == 10.0
    assert calibration.rating(2100.0) == 5.0
    assert calibration.rating(1100.0) == 2.5
    reversed_knob = KnobCalibration(raw_min=4100, raw_max=100)
    assert reversed_knob.rating(100.0) == 10.0 and reversed_knob.rating(3100.0) == 2.5
    assert calibration.raw(7.5) == 3100.0
    raw = np.array([100.0, 2100.0, 4100.0, 99.0, 4101.0, np.nan, np.inf])
    np.testing.assert_array_equal(
        calibration.ratings(raw), [0.0, 5.0, 10.0, np.nan, np.nan, np.nan, np.nan]
    )
    scalar = [calibration.rating(float(r)) for r in raw]
    assert scalar[:3] == calibration.ratings(raw)[:3].tolist()  # the same arithmetic


@pytest.mark.parametrize(
    ("raw_min", "raw_max", "match"),
    [
        (1.0, 1.0, "must differ"),
        (math.nan, 1.0, "raw_min: must be finite"),
        ("0", 1.0, "raw_min: expected a number"),
    ],
)
def test_unusable_calibrations_are_refused(raw_min, raw_max, match):
    with pytest.raises(CalibrationError, match=match):
        KnobCalibration(raw_min, raw_max)


def test_out_of_range_and_nan_values_are_kept_raw_and_flagged_never_clipped():
    values = iter([50.0, 4200.0, math.nan, None, 2100.0, -math.inf])
    knob = Knob(SyntheticKnobSource(lambda t: next(values)), KnobCalibration(100.0, 4100.0))
    samples = [knob.sample(k * 0.01) for k in range(6)]
    assert [s.value for s in samples] == [None, None, None, None, 5.0, None]
    assert [s.flag for s in samples] == [
        "out_of_range",
        "out_of_range",
        "not_finite",
        "no_value",
        "ok",
        "not_finite",
    ]
    assert samples[0].raw == 50.0 and samples[1].raw == 4200.0  # raw as measured
    assert samples[2].message() == {"t": 0.02, "value": None, "raw": "NaN", "seq": 2}
    assert samples[5].message()["raw"] == "-Infinity"


def test_knob_samples_on_the_100_hz_grid_with_sequence_numbers():
    knob = Knob(SyntheticKnobSource(lambda t: 2100.0), KnobCalibration(100.0, 4100.0))
    assert knob.sample(0.0).seq == 0
    assert knob.sample(0.01).seq == 1
    assert knob.sample(0.05).seq == 5  # a skipped step leaves a gap in seq
    with pytest.raises(RatingInputError, match="not after the last sample 5"):
        knob.sample(0.05)
    with pytest.raises(RatingInputError, match="not a sample time of the 100 Hz grid"):
        knob.sample(0.0651)


def test_a_block_of_samples_is_the_samples_taken_one_by_one():
    raw = np.array([50.0, 4200.0, math.nan, 2100.0, -math.inf, 100.0, 4100.0, 3333.3])
    t = np.arange(raw.size) * 0.01 + 0.3

    def by_time(times):
        return raw[np.rint(np.asarray(times) / 0.01).astype(int) - 30]

    calibration = KnobCalibration(100.0, 4100.0)
    one = Knob(SyntheticKnobSource(lambda t: float(by_time(t))), calibration)
    samples = [one.sample(float(x)) for x in t]
    block = Knob(SyntheticKnobSource(None, by_time), calibration).sample_block(t)
    assert block["seq"].tolist() == [s.seq for s in samples] == list(range(30, 38))
    np.testing.assert_array_equal(block["raw"], [s.raw for s in samples])
    np.testing.assert_array_equal(block["value"], [math.nan if s.value is None else s.value
                                                   for s in samples])


def test_a_block_off_the_grid_or_not_after_the_last_sample_is_refused():
    knob = Knob(SyntheticKnobSource(None, lambda t: np.zeros(len(t))), KnobCalibration(0, 1))
    knob.sample_block([0.0, 0.01, 0.02])
    with pytest.raises(RatingInputError, match=r"sample 2 .* not after the last sample 2"):
        knob.sample_block([0.02, 0.03])
    with pytest.raises(RatingInputError, match=r"t = 0\.0351 s is not a sample time"):
        knob.sample_block([0.03, 0.0351])
    with pytest.raises(RatingInputError, match="one sample at a time"):
        Knob(SyntheticKnobSource(lambda t: 1.0), KnobCalibration(0, 1)).sample_block([0.0])


def test_keyboard_source_steps_between_end_stops():
    keys = KeyboardKnobSource(steps=20, start=10)
    knob = Knob(keys, keys.calibration)
    keys.press("up")
    assert knob.sample(0.0).value == 5.5
    keys.wheel(-3)
    keys.press("page_down")
    assert knob.sample(0.01).value == 2.0
    keys.press("end")
    keys.press("up")  # end stop of the device, as the physical knob
    assert knob.sample(0.02).value == 10.0
    keys.press("home")
    assert knob.sample(0.03).value == 0.0
    with pytest.raises(RatingInputError, match="unknown key 'left'"):
        keys.press("left")


def test_datagram_format_is_big_endian_uint32_and_float64():
    data = encode_knob_datagram(2**32 + 5, 1.5)
    assert DATAGRAM.size == 12 and data == bytes.fromhex("00000005") + bytes.fromhex(
        "3ff8000000000000"
    )
    assert decode_knob_datagram(data) == (5, 1.5)
    assert decode_knob_datagram(data[:11]) is None


def _wait_for(source, t, count):
    deadline = time.monotonic() + 5.0
    value = None
    while time.monotonic() < deadline:
        value = source.read(t)
        if source.received + source.duplicates + source.malformed >= count:
            return value
        time.sleep(0.001)
    raise AssertionError("datagrams did not arrive")


def test_udp_source_over_loopback_detects_sequence_gaps():
    with UdpKnobSource() as source, socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sender:
        assert source.read(0.0) is None  # nothing received yet
        address = source.address
        assert address[0] == "127.0.0.1"
        for seq, raw in [(10, 1000.0), (11, 1100.0), (15, 1500.0)]:
            sender.sendto(encode_knob_datagram(seq, raw), address)
        assert _wait_for(source, 0.5, 3) == 1500.0
        gaps = source.take_gaps()
        assert [(g.first_missing, g.count, g.t) for g in gaps] == [(12, 3, 0.5)]
        assert gaps[0].event_detail() == {"first_missing": 12, "count": 3}
        assert source.lost == 3 and source.take_gaps() == []
        sender.sendto(encode_knob_datagram(14, 9.0), address)  # late: ignored
        sender.sendto(encode_knob_datagram(15, 9.0), address)  # duplicate: ignored
        sender.sendto(b"short", address)  # malformed: ignored
        assert _wait_for(source, 0.6, 6) == 1500.0
        assert (source.duplicates, source.malformed) == (2, 1)
        sender.sendto(encode_knob_datagram(16, math.nan), address)
        assert math.isnan(_wait_for(source, 0.7, 7))
        knob = Knob(source, KnobCalibration(0.0, 4000.0))
        assert knob.sample(0.7).flag == "not_finite"


def test_udp_sequence_wraps_around_and_stale_values_expire():
    with (
        UdpKnobSource(stale_after=0.05) as source,
        socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sender,
    ):
        sender.sendto(encode_knob_datagram(2**32 - 1, 1.0), source.address)
        sender.sendto(encode_knob_datagram(0, 2.0), source.address)
        assert _wait_for(source, 0.0, 2) == 2.0
        assert source.lost == 0 and source.duplicates == 0
        time.sleep(0.1)
        assert source.read(0.1) is None  # the device went silent


def test_udp_source_reports_a_port_in_use():
    with UdpKnobSource() as first, pytest.raises(RatingInputError, match="cannot bind UDP"):
        UdpKnobSource(first.address[1])
