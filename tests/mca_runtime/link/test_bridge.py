import math
import socket
import struct
import time

import numpy as np
import pytest

from mca_runtime.emulator.config import EmulatorConfig
from mca_runtime.exceptions import BridgeConfigError, BridgeError, BridgeTimeout, ProtocolError
from mca_runtime.link.bridge import Bridge, BridgeSink, BridgeSource
from mca_runtime.link.config import BridgeConfig
from mca_runtime.link.protocol import (
    HEADER,
    MAGIC,
    NO_SEQ,
    CommandMessage,
    ControlAction,
    ControlMessage,
    DriveState,
    FaultCode,
    FaultMessage,
    MessageType,
    SimulatorState,
    StatusMessage,
    VehicleStateMessage,
    decode,
    encode,
)
from mca_runtime.link.udp import LoopbackSocket
from mca_runtime.motion import SimCommand, VehicleSample
from tests.mca_runtime.bridge_helpers import FakePeer, quiet_command, short_drive

RNG = np.random.default_rng(20240607)
# Floats whose exact bits must survive: extremes, subnormals, signed zero, non-round values.
AWKWARD = [5e-324, -0.0, 1.7976931348623157e308, -2.2250738585072014e-308, math.pi, 1 / 3]


def _floats(n):
    values = RNG.normal(size=n) * 10.0 ** RNG.integers(-300, 300, n)
    values[: len(AWKWARD)] = AWKWARD[:n]
    return values


def _bits(values):
    return struct.pack(f"<{len(values)}d", *values)


def test_command_round_trip_is_bit_exact():
    values = _floats(27)
    command = SimCommand(-0.0, values[:9], values[9:18], values[18:])
    header, message = decode(encode(CommandMessage(command, vehicle_seq=41), 7, -123, nonce=0))
    assert (header.type, header.seq, header.sent_ns) == (MessageType.COMMAND, 7, -123)
    assert message.vehicle_seq == 41
    assert _bits([message.command.t]) == _bits([-0.0])
    got = np.concatenate((message.command.pos, message.command.vel, message.command.acc))
    assert _bits(got) == _bits(values)


def test_vehicle_state_round_trip_is_bit_exact_and_nan_means_no_knob():
    v = _floats(12)
    sample = VehicleSample(v[0], v[1:4], v[4:7], v[7:10], v[10], v[11], 1e-310, section=-3)
    for knob in (0.123456789, math.nan):
        datagram = encode(VehicleStateMessage(sample, knob), NO_SEQ - 1, 2**62, nonce=2**64 - 1)
        header, message = decode(datagram)
        assert (header.seq, header.sent_ns, header.nonce) == (NO_SEQ - 1, 2**62, 2**64 - 1)
        got = message.sample
        fields = [got.t, *got.f, *got.omega, *got.p, got.heading, got.speed, got.s]
        assert _bits(fields) == _bits([*v, 1e-310])
        assert got.section == -3
        assert (math.isnan(knob) and math.isnan(message.knob_raw)) or message.knob_raw == knob


def test_status_fault_and_control_round_trip():
    pose = tuple(_floats(9).tolist())
    status = StatusMessage(
        ack_type=MessageType.COMMAND,
        accepted=False,
        ack_seq=NO_SEQ - 2,
        ack_sent_ns=-(2**63),
        state=SimulatorState.HOLD,
        drive=DriveState.FINISHED,
        lockstep=True,
        last_vehicle_seq=12345,
        commands_received=2**32 - 1,
        faults=3,
        t=1 / 3,
        pose=pose,
    )
    assert decode(encode(status, 1, 2, nonce=0))[1] == status
    fault = FaultMessage(
        code=FaultCode.LIMIT,
        ref_type=MessageType.COMMAND,
        ref_seq=99,
        t=12.34,
        subject="hexapod.legs[3]",
        level="velocity",
        value=2.000000001,
        limit=-2.0,
        usage=1.0000000005,
        text="Grenzwert überschritten: ±2 m/s",
    )
    assert decode(encode(fault, 0, 0, nonce=0))[1] == fault
    no_level = FaultMessage(FaultCode.ESTOP, 0, NO_SEQ, 0.0, text="e-stop")
    decoded = decode(encode(no_level, 0, 0, nonce=0))[1]
    assert decoded.level == "" and math.isnan(decoded.value) and decoded.text == "e-stop"
    for control in (
        ControlMessage(ControlAction.START, lockstep=True, scenario="thesis-urban@3"),
        ControlMessage(ControlAction.STOP),
        ControlMessage(ControlAction.RESET),
    ):
        assert decode(encode(control, 5, 6, nonce=0))[1] == control


def test_long_texts_are_refused_or_visibly_truncated():
    with pytest.raises(ProtocolError, match="scenario: at most 64 bytes"):
        encode(ControlMessage(ControlAction.START, scenario="x" * 65), 0, 0, nonce=0)
    with pytest.raises(ProtocolError, match="subject: at most 32 bytes"):
        encode(FaultMessage(FaultCode.LIMIT, 0, 0, 0.0, subject="s" * 33), 0, 0, nonce=0)
    long_text = "ä" * 100  # 200 bytes of UTF-8
    fault = FaultMessage(FaultCode.LIMIT, 0, 0, 0.0, text=long_text)
    text = decode(encode(fault, 0, 0, nonce=0))[1].text
    assert text.endswith("…") and text[:-1] == "ä" * len(text[:-1]) and len(text.encode()) <= 128
    with pytest.raises(ProtocolError, match="seq: expected 0 <= seq"):
        encode(ControlMessage(ControlAction.STOP), NO_SEQ, 0, nonce=0)


def _good():
    return encode(ControlMessage(ControlAction.STOP), 3, 4, nonce=0)


@pytest.mark.parametrize(
    ("datagram", "reason", "match"),
    [
        (b"CUEL\x01", "short", "5 bytes is shorter than the 28-byte header"),
        (b"XUEL" + _good()[4:], "magic", r"expected b'CUEL', got b'XUEL'"),
        (_good()[:4] + b"\x02" + _good()[5:], "version", "version: expected 3, got 2"),
        (_good()[:5] + b"\x09" + _good()[6:], "type", "type: expected 1-7, got 9"),
        (_good()[:-1], "length", "CONTROL: expected a 68-byte payload, header says 68 and the"),
        (_good() + b"\0", "length", "carries 69"),
        (_good()[:28] + b"\x07" + _good()[29:], "field", "CONTROL action: expected one of"),
        (_good()[:32] + b"\xff\xfe" + _good()[34:], "field", "CONTROL scenario: not UTF-8"),
    ],
)
def test_malformed_datagrams_raise_protocol_errors_naming_the_check(datagram, reason, match):
    with pytest.raises(ProtocolError, match=match) as error:
        decode(datagram)
    assert error.value.reason == reason


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"simulator_port": 47300, "host": "192.168.1.20"}, r"only 127\.0\.0\.1 .* got '192"),
        ({"simulator_port": 47300, "host": "localhost"}, r"only 127\.0\.0\.1 .* 'localhost'"),
        ({"simulator_port": 0}, "simulator_port: expected a port 1-65535, got 0"),
        ({"simulator_port": 70000}, "simulator_port: expected a port 1-65535, got 70000"),
        ({"simulator_port": 47300, "local_port": -1}, "local_port: expected a port 0-65535"),
        ({"simulator_port": 47300, "timeout_cycles": 0}, "timeout_cycles: expected an integer"),
        ({"simulator_port": 1, "ack_timeout_s": math.inf}, "ack_timeout_s: expected a positive"),
    ],
)
def test_bridge_config_refuses_other_addresses_and_bad_values(kwargs, match):
    with pytest.raises(BridgeConfigError, match=match):
        BridgeConfig(**kwargs)


def test_emulator_config_refuses_other_addresses():
    with pytest.raises(BridgeConfigError, match=r"emulator address: only 127\.0\.0\.1.*'0\.0"):
        EmulatorConfig(host="0.0.0.0")
    with pytest.raises(BridgeConfigError, match="speed: applies to real-time mode only"):
        EmulatorConfig(lockstep=True, speed=4.0)


@pytest.fixture
def peer():
    fake = FakePeer()
    yield fake
    fake.close()


def _started(peer, **config):
    config = {"ack_timeout_s": 0.1, **config}  # the fake peer never acknowledges STOP
    bridge = Bridge(BridgeConfig(simulator_port=peer.port, **config)).open()
    answer = peer.answer_start_in_background()
    bridge.start("wiggle")
    answer.join()
    return bridge


def test_lost_duplicated_and_out_of_order_vehicle_states_are_detected_and_counted(peer):
    motion = short_drive(20)
    bridge = _started(peer, lockstep=True)
    for seq in (0, 1, 3, 2, 1, 6, 7):
        peer.send_vehicle(seq, motion)
    peer.send_status(DriveState.FINISHED, last_vehicle_seq=9)  # 8 and 9 never arrive
    delivered = [received.seq for received in bridge.vehicle_samples()]
    assert delivered == [0, 1, 3, 6, 7]
    stats = bridge.statistics().vehicle
    # 4, 5, 8, 9 are missing; 2 arrived late, one 1 twice.
    assert (stats.received, stats.lost, stats.late, stats.duplicated) == (6, 4, 1, 1)
    assert stats.max_gap == 2
    events = [
        (e.kind, e.detail.get("seq", e.detail.get("first_seq"))) for e in bridge.drain_events()
    ]
    assert ("datagram_lost", 2) in events and ("datagram_late", 2) in events
    assert ("datagram_duplicate", 1) in events
    assert ("datagram_lost", 4) in events and ("datagram_lost", 8) in events
    assert bridge.drain_events() == []  # drained once
    stats = bridge.stop()  # unanswered: recorded, not raised
    assert stats.vehicle.lost == 4 and not bridge.running
    assert [e.kind for e in bridge.drain_events()] == ["stop_unacknowledged"]
    bridge.close()


def test_received_samples_carry_exact_values_and_host_receive_times(peer):
    motion = short_drive(5)
    bridge = _started(peer, lockstep=True)
    before_mono, before_wall = time.monotonic_ns(), time.time_ns()
    peer.send_vehicle(0, motion)
    received = bridge.receive_vehicle()
    after_mono, after_wall = time.monotonic_ns(), time.time_ns()
    assert received.sample.t == motion.t[0] and received.sample.section == motion.section[0]
    np.testing.assert_array_equal(received.sample.f, motion.f[0])
    np.testing.assert_array_equal(received.sample.p, motion.p[0])
    assert received.knob_raw == 0.0
    assert before_mono <= received.sent_ns <= received.received_ns <= after_mono
    assert before_wall - 10**6 <= received.received_wall_ns <= after_wall + 10**6
    bridge.close()


def test_datagrams_not_of_the_drive_are_counted_summarised_and_never_obeyed(peer):
    motion = short_drive(5)
    bridge = _started(peer, lockstep=True)
    good = encode(VehicleStateMessage(motion.sample(0)), 0, 0, nonce=peer.nonce)
    peer.send(b"\x00" * 7)
    peer.send(b"ZZZZ" + good[4:])
    peer.send(good[:4] + b"\x07" + good[5:])
    peer.send(good[:-8])
    peer.send(encode(CommandMessage(quiet_command(0.0, 0)), 0, 0, nonce=peer.nonce))
    peer.send(encode(VehicleStateMessage(motion.sample(0)), 0, 0, nonce=peer.nonce ^ 1))
    finished = StatusMessage(0, True, NO_SEQ, 0, SimulatorState.FOLLOWING, DriveState.FINISHED,
                             True, 0, 0, 0, 0.0, (0.0,) * 9)
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as foreign:
        foreign.bind(("127.0.0.2", 0))  # loopback net, but not 127.0.0.1
        foreign.sendto(good, ("127.0.0.1", bridge.local_port))
    with LoopbackSocket() as spoofer:  # another local port, even with the right nonce
        spoofer.send(good, bridge.local_port)
        spoofer.send(encode(finished, 5, 0, nonce=peer.nonce), bridge.local_port)
    peer.send_vehicle(0, motion)
    assert bridge.receive_vehicle().seq == 0
    time.sleep(0.05)
    bridge.poll()
    assert not bridge.drive_finished  # the spoofed STATUS FINISHED was not obeyed
    stats = bridge.statistics()
    assert stats.bad_datagrams == {
        "short": 1, "magic": 1, "version": 1, "length": 1, "direction": 1, "wrong_nonce": 1,
        "foreign": 1, "foreign_port": 2,
    }  # fmt: skip
    assert stats.vehicle.received == 1
    summaries = [e for e in bridge.drain_events() if e.kind == "datagrams_refused"]
    assert len(summaries) == 1 and summaries[0].detail["total"] == 9  # one event, all counts
    bridge.close()


def test_a_flood_of_bad_datagrams_is_one_summary_per_second(peer):
    bridge = _started(peer, lockstep=True)
    with LoopbackSocket() as spoofer:
        for _ in range(2000):
            spoofer.send(b"junk", bridge.local_port)
        time.sleep(0.05)
        bridge.poll()
        for _ in range(500):
            spoofer.send(b"junk", bridge.local_port)
        time.sleep(0.05)
        bridge.poll()  # within the same second: counted, no second event yet
    events = [e for e in bridge.drain_events() if e.kind == "datagrams_refused"]
    assert len(events) == 1 and events[0].detail == {"total": 2000, "foreign_port": 2000}
    statistics = bridge.stop()  # the rest is summarised when the run ends
    assert statistics.bad_datagrams == {"foreign_port": 2500}
    rest = [e for e in bridge.drain_events() if e.kind == "datagrams_refused"]
    assert [e.detail["total"] for e in rest] == [500]
    bridge.close()


def test_vehicle_states_outside_a_run_are_counted_stale(peer):
    motion = short_drive(5)
    bridge = _started(peer, lockstep=True)
    finish = peer.answer_start_in_background()  # acknowledges the STOP below
    bridge.stop()
    finish.join()
    bridge.drain_events()
    peer.send_vehicle(0, motion)  # the drive's nonce, but after its end
    time.sleep(0.05)
    bridge.poll()
    assert bridge.statistics().stale == 1
    assert [e.kind for e in bridge.drain_events()] == ["datagram_stale"]
    with pytest.raises(BridgeError, match="receive_vehicle: no run started"):
        bridge.receive_vehicle()
    bridge.close()


def test_silence_raises_bridge_timeout_within_the_configured_cycles(peer):
    motion = short_drive(5)
    bridge = _started(peer, timeout_cycles=5)  # real time: 50 ms
    started = time.monotonic()  # before the state is sent: the silence starts after this
    peer.send_vehicle(0, motion)
    give_up = started + 30.0  # only a timeout that never fires gets here
    with pytest.raises(BridgeTimeout, match=r"no vehicle state .* \(limit 50 ms; last seq 0\)"):
        while time.monotonic() < give_up:
            assert bridge.latest_vehicle_sample().seq == 0
            time.sleep(0.002)
    assert time.monotonic() - started > 0.05  # never early; how late depends on the load
    assert bridge.drain_events()[-1].kind == "bridge_timeout"
    with pytest.raises(BridgeTimeout, match="limit 30 ms; last seq 0"):
        bridge.receive_vehicle(timeout=0.03)
    bridge.close()


def test_latest_sample_supersedes_older_ones_and_counts_them(peer):
    motion = short_drive(10)
    bridge = _started(peer)
    for seq in range(4):
        peer.send_vehicle(seq, motion)
    time.sleep(0.05)
    source = BridgeSource(bridge)
    latest = source.latest()
    assert latest.t == motion.t[3] and source.last_received.seq == 3
    assert bridge.statistics().superseded == 3
    assert [e.detail for e in bridge.drain_events()] == [{"seqs": [0, 1, 2]}]
    BridgeSink(bridge).send(quiet_command(latest.t, 3))
    header, command = peer.receive(MessageType.COMMAND)
    assert (header.seq, command.vehicle_seq) == (0, 3)
    np.testing.assert_array_equal(command.command.pos, quiet_command(latest.t, 3).pos)
    bridge.close()


def test_start_without_an_answer_times_out_and_unopened_bridges_say_so():
    free = LoopbackSocket()  # bound, never answers
    bridge = Bridge(BridgeConfig(simulator_port=free.port, ack_timeout_s=0.05))
    with pytest.raises(BridgeError, match="not open: use it as a context manager"):
        bridge.start()
    with bridge, pytest.raises(BridgeTimeout, match="CONTROL START: no acknowledgement"):
        bridge.start()
    free.close()


def test_header_layout_is_little_endian_as_documented():
    datagram = encode(ControlMessage(ControlAction.RESET), 0x01020304, 0x05060708090A0B0C,
                      nonce=0x1112131415161718)
    assert datagram[:4] == MAGIC and HEADER.size == 28
    assert datagram[4:8] == bytes([3, MessageType.CONTROL, 68, 0])
    assert datagram[8:12] == bytes([4, 3, 2, 1])
    assert datagram[12:20] == bytes([12, 11, 10, 9, 8, 7, 6, 5])
    assert datagram[20:28] == bytes([0x18, 0x17, 0x16, 0x15, 0x14, 0x13, 0x12, 0x11])
    assert len(datagram) == 28 + 68
