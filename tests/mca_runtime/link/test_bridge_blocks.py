"""Lockstep blocks (protocol version 2): codec, a whole drive, loss, limit faults, timeouts."""

import math
import time

import numpy as np
import pytest

from mca_runtime.emulator.config import EmulatorConfig
from mca_runtime.emulator.server import Emulator
from mca_runtime.exceptions import BridgeConfigError, BridgeError, BridgeTimeout, ProtocolError
from mca_runtime.link.bridge import Bridge
from mca_runtime.link.config import BridgeConfig
from mca_runtime.link.protocol import (
    HEADER,
    MAX_BLOCK,
    CommandBlockMessage,
    CommandMessage,
    ControlAction,
    ControlMessage,
    DriveState,
    FaultCode,
    MessageType,
    SimulatorState,
    VehicleBlockMessage,
    VehicleStateMessage,
    command_records,
    decode,
    encode,
    vehicle_records,
)
from mca_runtime.motion import SimCommand
from mca_runtime.simulator.actuators import actuator_sample
from mca_runtime.simulator.workspace import check_sample
from tests.mca_runtime.bridge_helpers import DIM, FakePeer, quiet_command, short_drive

MOTION = short_drive(250)


def _commands(first: int, n: int) -> tuple[np.ndarray, ...]:
    """Commands ``first`` … ``first + n − 1`` (quiet, distinct), as arrays."""
    commands = [quiet_command(MOTION.t[k], k) for k in range(first, first + n)]
    return (np.array([c.t for c in commands]), *(np.array([getattr(c, a) for c in commands])
                                                 for a in ("pos", "vel", "acc")))


def test_block_records_are_the_per_sample_payloads_bit_for_bit():
    knob = np.linspace(-1.5, 2.5, 7)
    knob[3] = math.nan
    records = vehicle_records(MOTION, 10, 17, knob)
    datagram = encode(VehicleBlockMessage(records), 10, 123, nonce=0)
    header, message = decode(datagram)
    assert (header.type, header.seq, header.sent_ns) == (MessageType.VEHICLE_BLOCK, 10, 123)
    assert message.records.tobytes() == records.tobytes()
    for i in range(7):  # record i is exactly the VEHICLE_STATE payload of sample 10 + i
        single = encode(VehicleStateMessage(MOTION.sample(10 + i), float(knob[i])), 0, 0, nonce=0)
        assert datagram[HEADER.size + 4 + 116 * i: HEADER.size + 4 + 116 * (i + 1)] == (
            single[HEADER.size:])
    t, pos, vel, acc = _commands(5, 3)
    datagram = encode(CommandBlockMessage(command_records(t, pos, vel, acc, 40)), 7, 0, nonce=0)
    _, message = decode(datagram)
    np.testing.assert_array_equal(message.records["vehicle_seq"], [40, 41, 42])
    for i in range(3):
        command = CommandMessage(SimCommand(t[i], pos[i], vel[i], acc[i]), 40 + i)
        single = encode(command, 0, 0, nonce=0)
        assert datagram[HEADER.size + 4 + 228 * i: HEADER.size + 4 + 228 * (i + 1)] == (
            single[HEADER.size:])


def _block(n: int = 3) -> bytes:
    return encode(VehicleBlockMessage(vehicle_records(MOTION, 0, n)), 0, 0, nonce=0)


@pytest.mark.parametrize(
    ("datagram", "reason", "match"),
    [
        (_block()[:28] + b"\0\0" + _block()[30:], "length", r"n = 1-256 samples \(n = 0\)"),
        (_block()[:-1], "length", "header says 352 and the datagram carries 351"),
        (_block()[:6] + (4 + 116 * 2).to_bytes(2, "little") + _block()[8:], "length",
         "header says 236 and the datagram carries 352"),
    ],
)
def test_malformed_blocks_raise_protocol_errors_naming_the_check(datagram, reason, match):
    with pytest.raises(ProtocolError, match=match) as error:
        decode(datagram)
    assert error.value.reason == reason


def test_blocks_outside_1_to_256_samples_or_with_gaps_in_the_answers_are_refused():
    with pytest.raises(ProtocolError, match="expected 1-256 samples, got 257"):
        encode(VehicleBlockMessage(vehicle_records(short_drive(300), 0, 257)), 0, 0, nonce=0)
    t, pos, vel, acc = _commands(0, 3)
    records = command_records(t, pos, vel, acc, 0)
    records["vehicle_seq"] = [0, 1, 3]
    with pytest.raises(ProtocolError, match="vehicle_seq: expected consecutive sample numbers"):
        decode(encode(CommandBlockMessage(records), 0, 0, nonce=0))
    with pytest.raises(ProtocolError, match="CONTROL block: expected 1-256 samples, got 0"):
        encode(ControlMessage(ControlAction.START, True, "", 0), 0, 0, nonce=0)


@pytest.fixture
def blocks():
    """A lockstep emulator and a bridge started with blocks of 64 samples."""
    emulator = Emulator(EmulatorConfig(lockstep=True), DIM, MOTION).start_background()
    bridge = Bridge(BridgeConfig(simulator_port=emulator.port, lockstep=True)).open()
    bridge.start(block=64)
    yield emulator, bridge
    bridge.close()
    emulator.stop()


def test_a_block_drive_delivers_every_sample_once_in_order_and_every_command_is_followed(blocks):
    emulator, bridge = blocks
    seen = []
    while (block := bridge.receive_block()) is not None:
        k = block.seq
        seen.append((k, block.n))
        for name in ("t", "f", "omega", "p", "heading", "speed", "s", "section"):
            np.testing.assert_array_equal(block.records[name], getattr(MOTION, name)[k:k + block.n])
        assert np.isnan(block.records["knob_raw"]).all()
        assert block.sample(1).s == MOTION.s[k + 1]
        t, pos, vel, acc = _commands(k, block.n)
        assert bridge.send_commands(t, pos, vel, acc, vehicle_seq=k) == k
    assert seen == [(0, 64), (64, 64), (128, 64), (192, 58)] and bridge.drive_finished
    stats = bridge.stop()
    assert (stats.vehicle.received, stats.vehicle.lost, stats.vehicle.duplicated) == (250, 0, 0)
    assert stats.commands_sent == stats.commands_acknowledged == 250
    assert stats.commands_refused == 0 and stats.faults == 0
    assert len(bridge.round_trip_times_ns()) == 4  # one STATUS per block
    assert bridge.last_status.pose == tuple(quiet_command(0.0, 249).pos.tolist())
    summary = emulator.stop()
    assert (summary.samples_sent, summary.commands_received, summary.commands_accepted) == (
        250, 250, 250)
    (link,) = summary.command_links
    assert (link.received, link.lost, link.duplicated) == (250, 0, 0)


def test_the_largest_block_carries_a_whole_drive_in_one_exchange():
    assert MAX_BLOCK == 256 > MOTION.n
    emulator = Emulator(EmulatorConfig(lockstep=True), DIM, MOTION).start_background()
    with Bridge(BridgeConfig(simulator_port=emulator.port, lockstep=True)) as bridge:
        bridge.start(block=MAX_BLOCK)
        block = bridge.receive_block()
        assert (block.seq, block.n) == (0, MOTION.n)
        np.testing.assert_array_equal(block.records["t"], MOTION.t)
        t, pos, vel, acc = _commands(0, block.n)
        assert bridge.send_commands(t, pos, vel, acc, vehicle_seq=0) == 0
        assert bridge.receive_block() is None and bridge.drive_finished
        stats = bridge.stop()
    assert stats.commands_sent == stats.commands_acknowledged == MOTION.n
    assert emulator.stop().commands_accepted == MOTION.n


def test_per_sample_calls_are_refused_in_a_block_run_and_blocks_in_real_time(blocks):
    _, bridge = blocks
    with pytest.raises(BridgeError, match=r"blocks of 64 sample.*use receive_block"):
        bridge.receive_vehicle()
    with pytest.raises(BridgeConfigError, match="lockstep only"):
        Bridge(BridgeConfig(simulator_port=1)).start(block=2)
    with pytest.raises(BridgeConfigError, match="expected 1-256 samples, got 300"):
        bridge.start(block=300)
    with pytest.raises(BridgeConfigError, match="expected 1-256 samples, got 0"):
        bridge.start(block=0)


def test_a_real_time_emulator_refuses_a_start_asking_for_blocks():
    emulator = Emulator(EmulatorConfig(), DIM, MOTION).start_background()
    peer = FakePeer()
    peer.bridge_port = emulator.port
    peer.send(encode(ControlMessage(ControlAction.START, False, "", 8), 0, 0, nonce=0))
    _, fault = peer.receive(MessageType.FAULT)
    _, status = peer.receive(MessageType.STATUS)
    assert fault.code == FaultCode.MODE_MISMATCH and "lockstep only" in fault.text
    assert not status.accepted and status.drive == DriveState.IDLE
    emulator.stop()
    peer.close()


def test_a_command_beyond_a_limit_inside_a_block_is_named_by_its_sample_and_holds(blocks):
    emulator, bridge = blocks
    block = bridge.receive_block()
    t, pos, vel, acc = _commands(0, block.n)
    bad = 37
    pos[bad, 3:] = 0.95 * DIM.dof_limits.position[3:]  # each DoF allowed, a leg is not
    reference = check_sample(DIM, pos[bad], vel[bad], acc[bad],
                             actuator_sample(DIM, pos[bad], vel[bad], acc[bad])).violation
    assert reference.subject.startswith("hexapod.legs[")
    bridge.send_commands(t, pos, vel, acc, vehicle_seq=0)
    second = bridge.receive_block()  # the drive goes on; the motion system holds
    (fault,) = bridge.faults
    assert fault.code == FaultCode.LIMIT and fault.ref_type == MessageType.COMMAND_BLOCK
    assert (fault.ref_seq, fault.t) == (bad, t[bad])
    assert (fault.subject, fault.level) == (reference.subject, "position")
    assert fault.value == pytest.approx(reference.value, rel=1e-12)
    assert fault.usage == pytest.approx(reference.usage, rel=1e-12) and fault.usage > 1
    assert f"command {bad}: sample {bad}: {reference.subject} length" in fault.text
    status = bridge.last_status
    assert status.state == SimulatorState.HOLD and not status.accepted
    assert (status.ack_count, status.ack_executed) == (64, bad)
    assert status.pose == tuple(pos[bad - 1].tolist())  # followed up to the one before
    event = next(e for e in bridge.drain_events() if e.kind == "simulator_fault")
    assert event.detail["command_seq"] == bad and event.detail["subject"] == reference.subject
    t, pos, vel, acc = _commands(64, second.n)
    bridge.send_commands(t, pos, vel, acc, vehicle_seq=64)
    bridge.receive_block()
    stats = bridge.statistics()
    assert stats.commands_acknowledged == 128 and stats.commands_refused == 128 - bad
    summary = emulator.stop()
    assert (summary.commands_accepted, summary.commands_rejected, summary.commands_ignored) == (
        bad, 1, 128 - bad - 1)
    assert f"command {bad}: sample {bad}" in summary.first_limit_fault


def test_a_non_finite_command_inside_a_block_is_a_limit_fault_at_that_sample(blocks):
    emulator, bridge = blocks
    bridge.receive_block()
    t, pos, vel, acc = _commands(0, 64)
    vel[5, 7] = math.nan
    bridge.send_commands(t, pos, vel, acc, vehicle_seq=0)
    bridge.receive_block()
    (fault,) = bridge.faults
    assert (fault.ref_seq, fault.subject, fault.level) == (5, "hexapod_theta", "velocity")
    assert math.isnan(fault.value) and "sample 5: hexapod_theta velocity is nan" in fault.text
    assert bridge.last_status.pose == tuple(pos[4].tolist())
    assert emulator.state == SimulatorState.HOLD


@pytest.fixture
def peer():
    fake = FakePeer()
    yield fake
    fake.close()


def test_lost_duplicated_and_late_blocks_are_counted_per_sample(peer):
    bridge = Bridge(BridgeConfig(simulator_port=peer.port, lockstep=True,
                                 ack_timeout_s=0.1)).open()
    answer = peer.answer_start_in_background()
    bridge.start("wiggle", block=10)
    answer.join()
    for first in (0, 20, 10, 20, 40):
        block = VehicleBlockMessage(vehicle_records(MOTION, first, first + 10))
        peer.send(encode(block, first, time.monotonic_ns(), nonce=peer.nonce))
    peer.send_status(DriveState.FINISHED, last_vehicle_seq=59)  # 50-59 never arrive
    delivered = []
    while (block := bridge.receive_block()) is not None:
        delivered.append(block.seq)
        assert block.records["t"][0] == MOTION.t[block.seq]
    assert delivered == [0, 20, 40]
    stats = bridge.statistics().vehicle
    # 10-19 arrived late (after 20-29), 20-29 twice, 30-39 and 50-59 never.
    assert (stats.received, stats.lost, stats.late, stats.duplicated) == (40, 20, 10, 10)
    events = [(e.kind, e.detail.get("first_seq", e.detail.get("seq")), e.detail.get("count"))
              for e in bridge.drain_events()]
    assert ("datagram_lost", 10, 10) in events and ("datagram_lost", 30, 10) in events
    assert ("datagram_lost", 50, 10) in events
    assert ("datagram_late", 10, None) in events and ("datagram_duplicate", 20, None) in events
    bridge.close()


def test_an_unanswered_block_times_out_on_both_ends():
    config = EmulatorConfig(lockstep=True, lockstep_timeout_s=0.1)
    emulator = Emulator(config, DIM, MOTION).start_background()
    with Bridge(BridgeConfig(simulator_port=emulator.port, lockstep=True,
                             lockstep_timeout_s=0.3)) as bridge:
        bridge.start(block=50)
        first = bridge.receive_block()
        t, pos, vel, acc = _commands(0, 49)  # the answer to the block's last sample is missing
        bridge.send_commands(t, pos, vel, acc, vehicle_seq=first.seq)
        with pytest.raises(BridgeTimeout, match=r"\(limit 300 ms; last seq 49\)"):
            bridge.receive_block()
        # Silence since the block arrived (its kernel timestamp): never shorter than the
        # bridge's 0.3 s (the message names the limit that applied; how late depends on load).
        assert (time.monotonic_ns() - first.received_ns) * 1e-9 > 0.3
        assert [f.code for f in bridge.faults] == [FaultCode.COMMAND_TIMEOUT]
        assert "awaiting the answer to sample 49" in bridge.faults[0].text
    emulator.stop()


def test_max_block_fits_one_udp_datagram():
    t, pos, vel, acc = (np.zeros(MAX_BLOCK), *(np.zeros((MAX_BLOCK, 9)),) * 3)
    datagram = encode(CommandBlockMessage(command_records(t, pos, vel, acc, 0)), 0, 0, nonce=0)
    assert len(datagram) == HEADER.size + 4 + 228 * MAX_BLOCK < 65507
