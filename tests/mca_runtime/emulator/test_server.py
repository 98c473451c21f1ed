import json
import math
import time

import numpy as np
import pytest

from mca_runtime.emulator.config import EmulatorConfig
from mca_runtime.emulator.server import Emulator
from mca_runtime.exceptions import BridgeError, BridgeTimeout, ManoeuvreError
from mca_runtime.link.bridge import Bridge
from mca_runtime.link.config import BridgeConfig
from mca_runtime.link.protocol import (
    CommandMessage,
    ControlAction,
    ControlMessage,
    DriveState,
    FaultCode,
    FaultMessage,
    MessageType,
    SimulatorState,
    encode,
)
from mca_runtime.motion import DOF_NAMES, SimCommand
from mca_runtime.simulator.actuators import actuator_sample
from mca_runtime.simulator.workspace import check_sample
from tests.mca_runtime.bridge_helpers import DIM, FakePeer, quiet_command, short_drive

MOTION = short_drive(400)
GENEROUS_S = 30.0
"""Timeouts and waits that only a broken link reaches: long enough that a loaded machine
(2 cores, other suites in parallel) never trips them, so no test depends on scheduling luck."""


@pytest.fixture
def lockstep():
    """A lockstep emulator in a background thread, and a bridge started against it."""
    config = EmulatorConfig(lockstep=True, lockstep_timeout_s=GENEROUS_S)
    emulator = Emulator(config, DIM, MOTION).start_background()
    bridge = Bridge(BridgeConfig(simulator_port=emulator.port, lockstep=True,
                                 lockstep_timeout_s=GENEROUS_S)).open()
    bridge.start()
    yield emulator, bridge
    bridge.close()
    emulator.stop()


def test_a_lockstep_drive_delivers_every_sample_once_in_order_and_every_command_arrives(
    lockstep,
):
    emulator, bridge = lockstep
    sent = []
    for k, received in enumerate(bridge.vehicle_samples()):
        assert received.seq == k
        sample = received.sample
        assert sample.t == MOTION.t[k] and sample.section == MOTION.section[k]
        for key in ("f", "omega", "p"):
            np.testing.assert_array_equal(getattr(sample, key), getattr(MOTION, key)[k])
        assert (sample.heading, sample.speed, sample.s) == (
            MOTION.heading[k], MOTION.speed[k], MOTION.s[k]
        )  # fmt: skip
        assert math.isnan(received.knob_raw)
        sent.append(quiet_command(sample.t, k))
        assert bridge.send_command(sent[-1]) == k
    assert len(sent) == MOTION.n and bridge.drive_finished
    stats = bridge.stop()
    assert (stats.vehicle.received, stats.vehicle.lost, stats.vehicle.duplicated) == (400, 0, 0)
    assert stats.commands_sent == stats.commands_acknowledged == 400
    assert stats.bad_datagrams == {} and stats.faults == 0 and stats.superseded == 0
    status = bridge.last_status
    assert status.commands_received == 400 and status.drive == DriveState.IDLE
    assert status.pose == tuple(sent[-1].pos.tolist())  # the emulator followed the commands
    summary = emulator.stop()
    assert (summary.runs, summary.samples_sent, summary.late_sends) == (1, 400, 0)
    assert (summary.commands_received, summary.commands_accepted) == (400, 400)
    (link,) = summary.command_links
    assert (link.received, link.lost, link.duplicated, summary.faults) == (400, 0, 0, {})
    assert "commands received: 400 (accepted 400, rejected 0, ignored 0); lost 0" in (
        summary.lines()[1]
    )


def _command_with(pos=None, vel=None, acc=None, t=0.0):
    zeros = np.zeros(9)
    return SimCommand(t, *(zeros if v is None else np.asarray(v, float) for v in (pos, vel, acc)))


def test_a_command_beyond_an_actuator_limit_gives_a_fault_naming_it_and_a_hold(lockstep):
    emulator, bridge = lockstep
    # Every hexapod DoF at 95 % of its Table 2.2 limit: each DoF is allowed, the combination
    # is beyond a leg's stroke (the independent reference is check_sample itself).
    pos = np.zeros(9)
    pos[3:] = 0.95 * DIM.dof_limits.position[3:]
    reference = check_sample(DIM, pos, np.zeros(9), np.zeros(9), actuator_sample(
        DIM, pos, np.zeros(9), np.zeros(9)
    )).violation  # fmt: skip
    assert reference.subject.startswith("hexapod.legs[")
    first = bridge.receive_vehicle()
    bridge.send_command(quiet_command(first.sample.t, 0))
    second = bridge.receive_vehicle()
    bridge.send_command(_command_with(pos=pos, t=second.sample.t))
    third = bridge.receive_vehicle()  # the drive goes on; the simulator holds
    (fault,) = bridge.faults
    assert fault.code == FaultCode.LIMIT and fault.ref_type == MessageType.COMMAND
    assert (fault.subject, fault.level) == (reference.subject, "position")
    assert fault.value == reference.value and fault.limit == reference.limit
    assert fault.usage == reference.usage > 1
    assert fault.ref_seq == 1 and fault.t == second.sample.t
    assert f"command 1: sample 1: {reference.subject} length" in fault.text
    assert bridge.simulator_state == SimulatorState.HOLD
    held = quiet_command(0.0, 0).pos
    assert bridge.last_status.pose == tuple(held.tolist())
    # In HOLD a valid command is acknowledged but not executed ...
    bridge.send_command(quiet_command(third.sample.t, 7))
    bridge.receive_vehicle()
    assert bridge.last_status.pose == tuple(held.tolist())
    # ... until RESET.
    assert bridge.reset_fault().state == SimulatorState.FOLLOWING
    bridge.send_command(quiet_command(third.sample.t, 9))
    bridge.receive_vehicle()
    assert bridge.last_status.pose == tuple(quiet_command(0.0, 9).pos.tolist())
    all_events = bridge.drain_events()
    events = [e for e in all_events if e.kind == "simulator_fault"]
    assert events[0].detail["subject"] == reference.subject and events[0].detail["command_seq"] == 1
    assert [e.detail["state"] for e in all_events if e.kind == "simulator_state"] == [
        "hold", "following"
    ]  # fmt: skip
    # /trial/events records and the statistics must be strict JSON.
    records = [{"t": e.t, "kind": e.kind, "detail": e.detail} for e in all_events]
    json.dumps(records, allow_nan=False)
    json.dumps(bridge.statistics().as_dict(), allow_nan=False)
    bridge.stop()
    summary = emulator.stop()
    assert summary.faults == {"limit": 1} and summary.commands_ignored == 1
    assert summary.commands_rejected == 1
    assert reference.subject in summary.first_limit_fault


@pytest.mark.parametrize(
    ("level", "dof", "factor"),
    [("velocity", "hexapod_theta", 1.01), ("acceleration", "tripod_x", -1.2)],
)
def test_dof_velocity_and_acceleration_limits_are_enforced_by_name(lockstep, level, dof, factor):
    _, bridge = lockstep
    index = DOF_NAMES.index(dof)
    values = np.zeros(9)
    values[index] = factor * getattr(DIM.dof_limits, level)[index]
    bridge.receive_vehicle()
    bridge.send_command(_command_with(**{level[:3]: values}))
    bridge.receive_vehicle()
    (fault,) = bridge.faults
    assert (fault.subject, fault.level, fault.value) == (dof, level, values[index])
    assert fault.usage == pytest.approx(abs(factor))


def test_a_non_finite_command_is_a_limit_fault_not_a_crash(lockstep):
    emulator, bridge = lockstep
    bridge.receive_vehicle()
    bridge.send_command(_command_with(acc=[0, 0, 0, 0, 0, 0, math.inf, 0, 0]))
    bridge.receive_vehicle()
    (fault,) = bridge.faults
    assert (fault.subject, fault.level, fault.value) == ("hexapod_phi", "acceleration", math.inf)
    assert "not finite" in fault.text and emulator.state == SimulatorState.HOLD


def test_a_stopped_emulator_causes_a_bridge_timeout_within_the_configured_time():
    emulator = Emulator(EmulatorConfig(speed=2.0), DIM, MOTION).start_background()
    # Real time: the limit is timeout_cycles x 10 ms; the lockstep timeout must not apply.
    config = BridgeConfig(simulator_port=emulator.port, timeout_cycles=50, ack_timeout_s=0.1,
                          lockstep_timeout_s=10 * GENEROUS_S)
    with Bridge(config) as bridge:
        bridge.start()
        while bridge.latest_vehicle_sample() is None or bridge.latest_vehicle_sample().seq < 5:
            time.sleep(0.002)
        emulator.stop()
        give_up = time.monotonic() + GENEROUS_S
        with pytest.raises(BridgeTimeout, match=r"limit 500 ms"):
            while time.monotonic() < give_up:
                bridge.latest_vehicle_sample()
                time.sleep(0.002)
        raised_ns = time.monotonic_ns()
        # Measured from the arrival of the newest vehicle state (a kernel timestamp), not
        # from when emulator.stop() returned, which a loaded machine can delay.
        silence_s = (raised_ns - bridge.statistics().vehicle.last_receive_ns) * 1e-9
        assert 0.5 < silence_s < GENEROUS_S
        assert not bridge.drive_finished


def test_real_time_drive_is_complete_and_commands_are_checked():
    emulator = Emulator(EmulatorConfig(speed=8.0), DIM, short_drive(120)).start_background()
    timeout_cycles = round(GENEROUS_S / 0.01)
    with Bridge(BridgeConfig(simulator_port=emulator.port,
                             timeout_cycles=timeout_cycles)) as bridge:
        bridge.start()
        seqs = []
        for received in bridge.vehicle_samples():
            seqs.append(received.seq)
            bridge.send_command(quiet_command(received.sample.t, received.seq))
        stats = bridge.stop()
    summary = emulator.stop()
    assert seqs == list(range(120))
    assert summary.samples_sent == 120 and summary.commands_accepted == 120
    assert stats.commands_acknowledged == 120 and stats.round_trip_ms["max"] > 0


def test_lost_duplicated_and_late_commands_are_counted_by_the_emulator():
    emulator = Emulator(EmulatorConfig(), DIM, MOTION).start_background()
    peer = FakePeer()
    peer.bridge_port = emulator.port
    peer.send(encode(ControlMessage(ControlAction.START), 0, 0, nonce=0))
    peer.receive(MessageType.STATUS)
    for seq in (0, 1, 3, 3, 2, 6):
        command = CommandMessage(quiet_command(0.0, seq))
        peer.send(encode(command, seq, time.monotonic_ns(), nonce=0))
    acks = [peer.receive(MessageType.STATUS)[1].ack_seq for _ in range(5)]
    peer.send(encode(ControlMessage(ControlAction.STOP), 1, 0, nonce=0))
    peer.receive(MessageType.STATUS)
    summary = emulator.stop()
    peer.close()
    assert acks == [0, 1, 3, 2, 6]  # the duplicate is not acknowledged
    (c,) = summary.command_links
    assert (c.received, c.lost, c.duplicated, c.late, c.max_gap) == (5, 2, 1, 1, 2)
    assert summary.commands_ignored == 1  # the late one: older than one already followed


def test_start_is_refused_on_a_mode_mismatch_or_an_unknown_scenario():
    def load(name):
        if name != "wiggle@2":
            raise ManoeuvreError(f"manoeuvre {name!r}: not found")
        return short_drive(50, name)

    emulator = Emulator(EmulatorConfig(), DIM, load_scenario=load).start_background()
    with (
        Bridge(BridgeConfig(simulator_port=emulator.port, lockstep=True)) as bridge,
        pytest.raises(BridgeError, match="refused START: the emulator runs real time, "),
    ):
        bridge.start()
    timeout_cycles = round(GENEROUS_S / 0.01)
    with Bridge(BridgeConfig(simulator_port=emulator.port,
                             timeout_cycles=timeout_cycles)) as bridge:
        with pytest.raises(BridgeError, match="refused START: manoeuvre 'nope': not found"):
            bridge.start("nope")
        with pytest.raises(BridgeError, match="START named no scenario"):
            bridge.start()
        bridge.start("wiggle@2")
        assert sum(1 for _ in bridge.vehicle_samples()) == 50
        # No commands were sent during the drive: one timeout fault for the whole outage.
        assert [f.code for f in bridge.faults] == [FaultCode.COMMAND_TIMEOUT]
    summary = emulator.stop()
    assert summary.faults == {"mode_mismatch": 1, "scenario": 2, "command_timeout": 1}
    assert summary.runs == 1


def test_emergency_stop_holds_and_refuses_start_until_reset(lockstep):
    emulator, bridge = lockstep
    bridge.receive_vehicle()
    bridge.send_command(quiet_command(0.0, 3))
    bridge.receive_vehicle()
    emulator.emergency_stop()
    deadline = time.monotonic() + GENEROUS_S
    while bridge.simulator_state != SimulatorState.ESTOP and time.monotonic() < deadline:
        bridge.poll()
        time.sleep(0.005)
    assert [f.code for f in bridge.faults] == [FaultCode.ESTOP]
    with pytest.raises(BridgeError, match="emergency stop active: RESET first"):
        bridge.start()
    assert bridge.reset_fault().state == SimulatorState.FOLLOWING  # the drive went on
    bridge.start()
    assert bridge.receive_vehicle().seq == 0


def test_restart_begins_a_new_run_and_knob_values_are_forwarded():
    emulator = Emulator(
        EmulatorConfig(lockstep=True), DIM, short_drive(30), knob=lambda sample: 10 * sample.t
    ).start_background()
    with Bridge(BridgeConfig(simulator_port=emulator.port, lockstep=True)) as bridge:
        for _ in range(2):
            bridge.start()
            knobs = []
            for received in bridge.vehicle_samples():
                knobs.append(received.knob_raw)
                bridge.send_command(quiet_command(received.sample.t, received.seq))
            stats = bridge.stop()
            assert stats.vehicle.received == 30 and stats.vehicle.last_seq == 29
            assert stats.stale == 0 and stats.vehicle.lost == 0
            assert knobs == [10 * t for t in short_drive(30).t]
    summary = emulator.stop()
    assert (summary.runs, summary.commands_received) == (2, 60)
    assert [(c.received, c.lost, c.last_seq) for c in summary.command_links] == [(30, 0, 29)] * 2


def test_bad_datagrams_are_counted_and_only_the_peer_is_told_once_a_second():
    emulator = Emulator(EmulatorConfig(), DIM, MOTION).start_background()
    stranger, peer = FakePeer(), FakePeer()
    stranger.bridge_port = peer.bridge_port = emulator.port
    stranger.send(b"CUEL\x01\x01")
    peer.send(encode(ControlMessage(ControlAction.START), 0, 0, nonce=99))
    peer.receive(MessageType.STATUS)
    for _ in range(3):
        peer.send(b"CUEL\x01\x01")
    _, fault = peer.receive(MessageType.FAULT)
    time.sleep(0.1)
    later = []
    while (datagram := peer.socket.receive()) is not None:
        message = datagram.decode()[1]
        later.append(message.code if isinstance(message, FaultMessage) else None)
    summary = emulator.stop()
    assert stranger.socket.receive() is None  # a stranger gets no answer (no amplification)
    peer.close()
    stranger.close()
    assert fault.code == FaultCode.BAD_DATAGRAM and "shorter than the 28-byte header" in fault.text
    assert FaultCode.BAD_DATAGRAM not in later  # the same reason within a second: counted only
    assert summary.bad_datagrams == {"short": 4}


def test_only_the_client_that_started_the_drive_is_obeyed():
    emulator = Emulator(EmulatorConfig(), DIM, MOTION).start_background()
    client, stranger = FakePeer(), FakePeer()
    client.bridge_port = stranger.bridge_port = emulator.port
    client.send(encode(ControlMessage(ControlAction.START), 0, 1, nonce=7))
    client.receive(MessageType.STATUS)
    stranger.send(encode(ControlMessage(ControlAction.STOP), 0, 2, nonce=7))  # right nonce
    client.send(encode(ControlMessage(ControlAction.STOP), 1, 3, nonce=8))  # wrong nonce
    stranger.send(encode(ControlMessage(ControlAction.START), 1, 4, nonce=9))
    _, busy = stranger.receive(MessageType.FAULT)
    time.sleep(0.1)
    assert emulator.summary().runs == 1
    client.send(encode(ControlMessage(ControlAction.STOP), 2, 5, nonce=7))
    _, stopped = client.receive(MessageType.STATUS)
    while stopped.ack_type != MessageType.CONTROL:
        _, stopped = client.receive(MessageType.STATUS)
    summary = emulator.stop()
    client.close()
    stranger.close()
    assert busy.code == FaultCode.BUSY and "started from port" in busy.text
    assert stopped.drive == DriveState.IDLE and summary.samples_sent > 5  # it drove on
    assert summary.bad_datagrams == {"not_peer": 2, "wrong_nonce": 1}


def test_a_driver_variant_named_by_start_is_played_exactly():
    from mca_runtime.manoeuvres.catalogue import load_manoeuvre

    expected = load_manoeuvre("double-lane-change@2")
    emulator = Emulator(EmulatorConfig(lockstep=True), DIM).start_background()
    with Bridge(BridgeConfig(simulator_port=emulator.port, lockstep=True)) as bridge:
        bridge.start("double-lane-change@2")
        rows = []
        for received in bridge.vehicle_samples():
            s = received.sample
            rows.append([s.t, *s.f, *s.omega, *s.p, s.heading, s.speed, s.s, s.section])
            bridge.send_command(quiet_command(s.t, received.seq))
    emulator.stop()
    reference = np.column_stack((
        expected.t, expected.f, expected.omega, expected.p, expected.heading, expected.speed,
        expected.s, expected.section,
    ))  # fmt: skip
    np.testing.assert_array_equal(np.array(rows), reference)


def test_cli_emulates_until_interrupted_and_prints_the_summary(tmp_path):
    import re
    import signal
    import subprocess
    import sys

    from mca_runtime.manoeuvres.drive_csv import export_csv

    drive = export_csv(short_drive(200), tmp_path / "wiggle.csv")
    # Ctrl-C's KeyboardInterrupt handler is set again in the child: a test run started as a
    # background job (``make test &``) ignores SIGINT, and a child would inherit that
    main = ("import signal, sys, cuelab.cli; signal.signal(signal.SIGINT, "
            "signal.default_int_handler); sys.exit(cuelab.cli.main())")
    process = subprocess.Popen(
        [sys.executable, "-c", main,
         "sim", "emulate", "--port", "0", "--lockstep", "--manoeuvre", str(drive),
         "--lockstep-timeout", str(GENEROUS_S)],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )  # fmt: skip
    try:
        banner = process.stdout.readline()
        port = int(re.search(r"emulating on 127\.0\.0\.1:(\d+) \(lockstep\)", banner).group(1))
        assert "200 samples" in banner and "Ctrl-C stops" in banner
        with Bridge(BridgeConfig(simulator_port=port, lockstep=True)) as bridge:
            bridge.start()
            for received in bridge.vehicle_samples():
                bridge.send_command(quiet_command(received.sample.t, received.seq))
            bridge.send_command(_command_with(pos=[0, 0, 0, 0, 0, 1.0, 0, 0, 0]))  # z = 1 m
            # Interrupt only once the emulator has answered that command (its STATUS and
            # LIMIT fault are here): before, Ctrl-C could stop it with the datagram unread.
            deadline = time.monotonic() + GENEROUS_S
            while not bridge.faults and time.monotonic() < deadline:
                bridge.poll()
                time.sleep(0.005)
            assert [f.code for f in bridge.faults] == [FaultCode.LIMIT]
        process.send_signal(signal.SIGINT)
        out, err = process.communicate(timeout=GENEROUS_S)
    finally:
        process.kill()
    assert process.returncode == 0
    assert "emulator stopped" in out
    assert "commands received: 201 (accepted 200, rejected 1, ignored 0); lost 0" in out
    assert "faults: limit 1; bad datagrams: none" in out
    assert "first limit fault: command 200: sample 199: hexapod_z position 1 m above" in out
    assert "drive finished after 200 samples" in err


def test_cli_refuses_speed_with_lockstep_in_one_line(capsys):
    from cuelab.cli import main

    assert main(["sim", "emulate", "--lockstep", "--speed", "3"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "speed: applies to real-time mode only" in err


def test_cli_refuses_a_lockstep_timeout_that_is_not_positive_in_one_line(capsys):
    from cuelab.cli import main

    assert main(["sim", "emulate", "--lockstep", "--lockstep-timeout", "0"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "lockstep_timeout_s: expected a positive number, got 0" in err


def test_an_unopened_emulator_says_so_and_closing_is_idempotent():
    emulator = Emulator(EmulatorConfig(), DIM, MOTION)
    with pytest.raises(BridgeError, match="the emulator is not open: use it as a context"):
        _ = emulator.port
    with emulator:
        assert emulator.port > 0
    emulator.close()
    with pytest.raises(BridgeError, match="the emulator is not open"):
        _ = emulator.port
