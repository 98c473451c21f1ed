import math
import socket
import threading
import time

import numpy as np
import pytest

from ratings.exceptions import CalibrationError, RatingInputError
from ratings.inputs.knob.keyboard import KeyboardKnobSource
from ratings.inputs.knob.sampler import Knob
from ratings.inputs.knob.synthetic import SyntheticKnobSource
from ratings.inputs.knob.udp import (
    MAX_STEP,
    SAMPLE,
    UdpKnobDevice,
    UdpKnobSource,
    decode_sample,
    encode_hello,
    encode_sample,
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


def test_keyboard_source_steps_between_end_stops_in_the_protocols_units():
    calibration = KnobCalibration(0.0, 1023.0)
    keys = KeyboardKnobSource(calibration, steps=20, start=10)
    knob = Knob(keys, calibration)
    keys.press("up")
    sample = knob.sample(0.0)
    assert sample.value == pytest.approx(5.5, abs=1e-12) and sample.raw == calibration.raw(5.5)
    for key in ("down", "down", "down", "page_down"):
        keys.press(key)
    assert knob.sample(0.01).value == pytest.approx(2.0, abs=1e-12)
    keys.press("end")
    keys.press("up")  # end stop of the device, as the physical knob
    assert knob.sample(0.02).value == 10.0
    keys.press("home")
    assert knob.sample(0.03).value == 0.0
    with pytest.raises(RatingInputError, match="unknown key 'left'"):
        keys.press("left")


def test_the_keyboard_position_is_shared_with_a_forked_process():
    import multiprocessing

    keys = KeyboardKnobSource(KnobCalibration(0.0, 10.0), steps=10)
    context = multiprocessing.get_context("fork")
    parent, child = context.Pipe()

    def read_twice(conn):
        conn.send(keys.read(0.0))
        conn.recv()  # the parent pressed a key meanwhile
        conn.send(keys.read(0.01))

    process = context.Process(target=read_twice, args=(child,))
    process.start()
    assert parent.recv() == 0.0
    keys.press("end")
    parent.send("go")
    assert parent.recv() == 10.0
    process.join(10)


def test_sample_datagram_layout_is_big_endian_as_documented():
    data = encode_sample(0x0102030405060708, 2**32 + 5, 1.5)
    assert SAMPLE.size == 28 and data == (b"CRK2" + bytes([3, 0, 0, 0])
                                          + bytes.fromhex("0102030405060708")
                                          + bytes.fromhex("00000005")
                                          + bytes.fromhex("3ff8000000000000"))
    assert decode_sample(data) == (0x0102030405060708, 5, 1.5)
    assert decode_sample(data[:27]) is None and decode_sample(b"XRK2" + data[4:]) is None
    assert encode_hello() == b"CRK2" + bytes([1, 0, 0, 0])


def _wait(source, t, accepted):
    """Read until ``accepted`` datagrams were taken or refused in all; return the value."""
    deadline = time.monotonic() + 5.0
    while time.monotonic() < deadline:
        value = source.read(t)
        seen = (source.received + source.duplicates + source.late + sum(source.refused.values()))
        if seen >= accepted:
            return value
        time.sleep(0.001)
    raise AssertionError("datagrams did not arrive")


@pytest.fixture
def linked():
    """A source and a device that completed the handshake (the device still sends nothing)."""
    source = UdpKnobSource()
    device = UdpKnobDevice(source.address[1], lambda t: 0.0)

    def answer_hellos():  # the session reads the knob while the device connects
        deadline = time.monotonic() + 5.0
        while device.nonce is None and time.monotonic() < deadline:
            source.read(0.0)
            time.sleep(0.005)

    answering = threading.Thread(target=answer_hellos)
    answering.start()
    device.connect()
    answering.join()
    yield source, device
    device.close()
    source.close()


def _send(device, seq, raw):
    device._socket.sendto(encode_sample(device.nonce, seq, raw), ("127.0.0.1", device.port))


def test_the_handshake_pins_the_device_and_nothing_else_changes_the_value(linked):
    source, device = linked
    assert device.nonce == source.nonce and source.peer == device._socket.getsockname()
    _send(device, 10, 1000.0)
    assert _wait(source, 0.0, 1) == 1000.0
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as spoofer:
        spoofer.sendto(encode_sample(source.nonce, 11, 9.0), source.address)  # another port
        spoofer.sendto(encode_hello(), source.address)  # the device is not silent: refused
        device._socket.sendto(encode_sample(source.nonce ^ 1, 11, 9.0), source.address)
        device._socket.sendto(b"CRK2 short", source.address)
        assert _wait(source, 0.1, 5) == 1000.0
    assert dict(source.refused) == {"foreign_port": 1, "hello_busy": 1, "wrong_nonce": 1,
                                    "malformed": 1}
    (summary,) = [e for e in source.take_events() if e[1] == "knob_datagrams_refused"]
    assert summary[2]["total"] == 4


def test_gaps_are_events_and_late_or_duplicate_datagrams_are_ignored(linked):
    source, device = linked
    for seq, raw in [(10, 1000.0), (11, 1100.0), (15, 1500.0)]:
        _send(device, seq, raw)
    assert _wait(source, 0.5, 3) == 1500.0
    assert source.take_events() == [(0.5, "knob_datagram_gap", {"first_missing": 12,
                                                                 "count": 3})]
    _send(device, 14, 9.0)  # late
    _send(device, 15, 9.0)  # duplicate
    assert _wait(source, 0.6, 5) == 1500.0
    assert (source.late, source.duplicates, source.lost) == (1, 1, 3)
    _send(device, 16, math.nan)
    assert math.isnan(_wait(source, 0.7, 6))
    assert Knob(source, KnobCalibration(0.0, 4000.0)).sample(0.7).flag == "not_finite"


@pytest.mark.parametrize("jump", [10**6, -(10**6), -15])
def test_a_jump_or_a_restart_of_the_counter_resynchronises_within_one_datagram(linked, jump):
    source, device = linked
    _send(device, 100, 1.0)
    _send(device, 100 + jump, 2.0)  # e.g. a device that restarted (-100) or a wild number
    _send(device, 101 + jump, 3.0)
    value = _wait(source, 1.0, 3)
    expected_late = jump == -15  # within MAX_STEP behind: a late datagram, not a restart
    if expected_late:
        assert value == 1.0 and source.late == 2 and source.resyncs == 0
    else:
        assert value == 3.0 and source.resyncs == 1  # the next datagram was accepted at once
        resync = [e for e in source.take_events() if e[1] == "knob_seq_resync"]
        assert resync == [(1.0, "knob_seq_resync", {"from": 100, "to": (100 + jump) % 2**32})]
    assert MAX_STEP < 10**6


def test_sequence_wraps_around_and_a_new_drive_starts_without_a_gap(linked):
    source, device = linked
    _send(device, 2**32 - 1, 1.0)
    _send(device, 0, 2.0)
    assert _wait(source, 0.0, 2) == 2.0
    assert source.lost == 0 and source.take_events() == []
    for seq in range(1, 300, 7):  # between two drives: nobody reads, datagrams pile up
        _send(device, seq, float(seq))
    time.sleep(0.05)
    source.begin_drive()
    assert source.take_events() == [] and source.read(0.0) == 295.0
    _send(device, 296, 5.0)
    assert _wait(source, 0.01, 2 + 43 + 1) == 5.0 and source.take_events() == []


def test_stale_values_expire():
    with UdpKnobSource(stale_after=0.05) as source:
        device = UdpKnobDevice(source.address[1], lambda t: 7.0)
        source.read(0.0)
        device._socket.sendto(encode_hello(), source.address)
        time.sleep(0.02)
        source.read(0.0)
        device.nonce = source.nonce
        device.send(0.0)
        assert _wait(source, 0.0, 1) == 7.0
        time.sleep(0.1)
        assert source.read(0.1) is None  # the device went silent
        device.close()


def test_udp_source_reports_a_port_in_use():
    with UdpKnobSource() as first, pytest.raises(RatingInputError, match="cannot bind UDP"):
        UdpKnobSource(first.address[1])
