"""Shared pieces of the bridge and emulator tests: a short drive, quiet commands, a fake peer."""

from __future__ import annotations

import threading
import time

import numpy as np

from mca_runtime.link.protocol import (
    ControlMessage,
    DriveState,
    MessageType,
    SimulatorState,
    StatusMessage,
    VehicleStateMessage,
    encode,
)
from mca_runtime.link.udp import LoopbackSocket
from mca_runtime.motion import SAMPLE_TIME, SimCommand, VehicleMotion
from mca_runtime.simulator.definition import load_simulator

DIM = load_simulator("dim")


def short_drive(n: int = 300, name: str = "wiggle") -> VehicleMotion:
    """A drive of ``n`` samples with distinct, non-round values in every field."""
    t = np.arange(n) * SAMPLE_TIME
    wave = np.sin(2 * np.pi * 0.37 * t)
    f = np.column_stack((1.3 * wave, -0.7 * np.cos(t), 9.81 + 0.01 * wave))
    omega = np.column_stack((0.02 * wave, -0.01 * wave, 0.3 * np.sin(t / 3)))
    speed = 12.0 + wave
    s = np.cumsum(speed) * SAMPLE_TIME
    p = np.column_stack((s, 0.5 * wave, np.zeros(n)))
    section = np.where(t < t[n // 2], 1, 2)
    return VehicleMotion(
        t, f, omega, p, 0.1 * wave, speed, s, section, name=name, section_names=("a", "b")
    )


def quiet_command(t: float, k: int) -> SimCommand:
    """A command well within every limit that differs from sample to sample."""
    phase = 0.05 * k
    pos = 0.05 * np.sin(phase + np.arange(9)) * DIM.dof_limits.position
    vel = 0.05 * np.cos(phase + np.arange(9)) * DIM.dof_limits.velocity
    acc = -0.05 * np.sin(phase + np.arange(9)) * DIM.dof_limits.acceleration
    return SimCommand(t, pos, vel, acc)


class FakePeer:
    """A hand-driven simulator: acknowledges START, then sends exactly what a test crafts."""

    def __init__(self) -> None:
        self.socket = LoopbackSocket()
        self.port = self.socket.port
        self.bridge_port = 0
        self.nonce = 0
        """The nonce of the bridge's newest datagram (its drive's; echoed in every send)."""
        self._status_seq = 0

    def send(self, data: bytes) -> None:
        self.socket.send(data, self.bridge_port)

    def send_vehicle(self, seq: int, motion: VehicleMotion, k: int | None = None) -> None:
        sample = motion.sample(seq if k is None else k)
        message = VehicleStateMessage(sample, knob_raw=0.25 * seq)
        self.send(encode(message, seq, time.monotonic_ns(), nonce=self.nonce))

    def send_status(self, drive: DriveState, ack=None, last_vehicle_seq: int = 0) -> None:
        header, _ = ack if ack is not None else (None, None)
        status = StatusMessage(
            ack_type=0 if header is None else header.type,
            accepted=True,
            ack_seq=0xFFFF_FFFF if header is None else header.seq,
            ack_sent_ns=0 if header is None else header.sent_ns,
            state=SimulatorState.FOLLOWING,
            drive=drive,
            lockstep=False,
            last_vehicle_seq=last_vehicle_seq,
            commands_received=0,
            faults=0,
            t=0.0,
            pose=(0.0,) * 9,
        )
        self.send(encode(status, self._status_seq, time.monotonic_ns(), nonce=self.nonce))
        self._status_seq += 1

    def receive(self, kind: MessageType, timeout: float = 2.0):
        """Wait for the next message of ``kind`` (others are skipped); return (header, msg)."""
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            self.socket.wait(0.05)
            while (datagram := self.socket.receive()) is not None:
                header, message = datagram.decode()
                self.bridge_port, self.nonce = datagram.source[1], header.nonce
                if header.type == kind:
                    return header, message
        raise AssertionError(f"no {kind.name} within {timeout} s")

    def answer_start_in_background(self) -> threading.Thread:
        """Acknowledge the next START (from a thread, while the bridge waits for it)."""

        def answer() -> None:
            header, message = self.receive(MessageType.CONTROL)
            assert isinstance(message, ControlMessage)
            self.send_status(DriveState.DRIVING, ack=(header, message))

        thread = threading.Thread(target=answer)
        thread.start()
        return thread

    def close(self) -> None:
        self.socket.close()
