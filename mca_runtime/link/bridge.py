"""The cuelab end of the simulator link: vehicle states in, 9-DoF commands out, over UDP.

:class:`Bridge` speaks the protocol of :mod:`mca_runtime.link.protocol`
(``docs/bridge-udp.md``) on 127.0.0.1 with the motion simulator and the driving simulation
(or :mod:`mca_runtime.emulator.server`, which plays both). A run of the link is one drive::

    with Bridge(BridgeConfig(simulator_port=port, lockstep=True)) as bridge:
        bridge.start("thesis-urban@3")             # CONTROL START, waits for the ack
        while (received := bridge.receive_vehicle()) is not None:   # None: drive finished
            step = mca.step(received.sample)
            bridge.send_command(step.command)      # answers the sample just received
        statistics = bridge.stop()

A lockstep run may exchange **blocks** of up to K samples per datagram
(``bridge.start(scenario, block=K)``): :meth:`Bridge.receive_block` delivers the next
VEHICLE_BLOCK (:class:`ReceivedBlock`, arrays), :meth:`Bridge.send_commands` answers it with a
COMMAND_BLOCK; sequence numbers, loss, duplicates and faults still count per sample. Real-time
runs are always per sample.

The bridge has no thread: every call reads whatever datagrams are waiting and processes them
in arrival order, with the host receive times the socket recorded (:mod:`mca_runtime.link.udp`).

**Only the established peer is heard.** Every CONTROL START carries a fresh random 64-bit
nonce; a datagram is part of the drive only if it comes from the simulator's address and port
(``127.0.0.1:simulator_port``) and carries that nonce. Anything else — another local port, a
stale or guessed nonce, a malformed datagram, a message type cuelab sends but never receives —
is counted by reason and never changes the link's state (a spoofed STATUS cannot end a drive);
the counts since the last summary are reported as one ``datagrams_refused`` event per second
at most, so a flood of bad datagrams neither stops the drive nor floods the recording.

Nothing is dropped silently: lost, duplicated, late (out of order) and stale (of this drive's
nonce, outside the run) datagrams are counted (:meth:`Bridge.statistics`) and reported as
events (:meth:`Bridge.drain_events`, kind ``datagram_*``), as are simulator faults and state
changes. A vehicle state missing for longer than the timeout raises :class:`BridgeTimeout`
(after recording a ``bridge_timeout`` event); the session marks the trial a technical failure.

:class:`BridgeSource` and :class:`BridgeSink` adapt the bridge to the 100 Hz runner. Its
settings and the received records are in :mod:`mca_runtime.link.config`.
"""

from __future__ import annotations

import math
import secrets
import time
from array import array
from collections import Counter, deque
from collections.abc import Iterator

import numpy as np

from mca_runtime.exceptions import BridgeConfigError, BridgeError, BridgeTimeout, ProtocolError
from mca_runtime.link.config import BridgeConfig, ReceivedBlock, ReceivedVehicle
from mca_runtime.link.protocol import (
    LOOPBACK,
    MAX_BLOCK,
    NO_SEQ,
    CommandBlockMessage,
    CommandMessage,
    ControlAction,
    ControlMessage,
    DriveState,
    FaultMessage,
    Message,
    MessageType,
    SimulatorState,
    StatusMessage,
    VehicleBlockMessage,
    VehicleStateMessage,
    command_records,
    encode,
)
from mca_runtime.link.statistics import BridgeStatistics, SequenceTracker
from mca_runtime.link.udp import Datagram, LoopbackEndpoint
from mca_runtime.mca import McaEvent
from mca_runtime.motion import SimCommand, VehicleSample

__all__ = ["Bridge", "BridgeSink", "BridgeSource"]


class Bridge(LoopbackEndpoint):
    """The cuelab end of the simulator link (lifecycle: open → start → … → stop → close).

    Parameters
    ----------
    config : BridgeConfig

    Notes
    -----
    One run lasts from :meth:`start` (its acknowledgement) to :meth:`stop`; statistics,
    sequence numbers of VEHICLE_STATE and COMMAND, and the events restart with each run.
    """

    def __init__(self, config: BridgeConfig) -> None:
        super().__init__("bridge", config.local_port, config.receive_buffer_bytes)
        self.config = config
        self._control_seq = 0
        self._start_seq = NO_SEQ
        self._control_acks: dict[int, StatusMessage] = {}
        self._block = 1
        self._control_faults: dict[int, FaultMessage] = {}
        self._last_status: StatusMessage | None = None
        self._events: list[McaEvent] = []
        self._running = False
        self._nonce = secrets.randbits(64)
        self._peer = (LOOPBACK, config.simulator_port)
        self._refused_since: Counter[str] = Counter()  # refused since the last summary event
        self._refusal_summary_ns = 0
        self._reset_run()

    # -- lifecycle ------------------------------------------------------------------------

    def close(self) -> None:
        """Stop a run still going (best effort) and close the socket (idempotent)."""
        if self._socket is not None and self._running:
            self.stop()
        super().close()

    @property
    def local_port(self) -> int:
        """The local UDP port vehicle states must be sent to."""
        return self._open_socket().port

    @property
    def running(self) -> bool:
        """Whether a run has been started (acknowledged) and not stopped."""
        return self._running

    @property
    def block(self) -> int:
        """Samples per vehicle datagram of the current (or last) run (1: single samples)."""
        return self._block

    @property
    def drive_finished(self) -> bool:
        """Whether the driving simulation reported the end of the drive."""
        return self._finished

    @property
    def last_status(self) -> StatusMessage | None:
        """The newest STATUS received (simulator state, actual pose, counters)."""
        return self._last_status

    @property
    def simulator_state(self) -> SimulatorState | None:
        """State of the motion system from the newest STATUS (``None`` before any)."""
        return None if self._last_status is None else self._last_status.state

    @property
    def faults(self) -> tuple[FaultMessage, ...]:
        """FAULT messages of this run, in arrival order."""
        return tuple(self._faults)

    def start(self, scenario: str = "", block: int = 1) -> StatusMessage:
        """Start a run: send CONTROL START (mode from the config) and wait for its ack.

        Parameters
        ----------
        scenario : str
            Manoeuvre for the driving simulation (``NAME`` or ``NAME@K``); ``""``: its default.
        block : int
            Lockstep only: samples per vehicle datagram; 1 (default) exchanges single
            samples (:meth:`receive_vehicle`, :meth:`send_command`), 2-256 blocks
            (:meth:`receive_block`, :meth:`send_commands`).

        Raises
        ------
        BridgeConfigError
            ``block`` outside 1-256, or above 1 in real-time mode.
        BridgeError
            The simulator refused (mode mismatch, unknown scenario; its reason is quoted).
        BridgeTimeout
            No acknowledgement within ``ack_timeout_s``.
        """
        if not (isinstance(block, int) and 1 <= block <= MAX_BLOCK):
            raise BridgeConfigError(f"block: expected 1-{MAX_BLOCK} samples, got {block!r}")
        if block > 1 and not self.config.lockstep:
            raise BridgeConfigError(f"block: blocks of samples (block {block}) are exchanged in "
                                    "lockstep only; a real-time run sends single samples")
        self._running = False
        self._summarize_refusals(force=True)  # those of the time between drives
        self._nonce = secrets.randbits(64)  # this drive's: only datagrams carrying it count
        self._start_seq = self._control_seq
        ack = self._control(ControlMessage(ControlAction.START, self.config.lockstep, scenario,
                                           block))
        self._block = block
        if not self._running:
            fault = self._control_faults.get(ack.ack_seq)
            reason = fault.text if fault is not None else "no reason given"
            port = self.config.simulator_port
            raise BridgeError(f"simulator on {LOOPBACK}:{port} refused START: {reason}")
        return ack

    def stop(self) -> BridgeStatistics:
        """End the run: send CONTROL STOP, wait (briefly) for the ack, return the statistics.

        An unacknowledged STOP (simulator gone) is recorded as a ``stop_unacknowledged``
        event, not raised: stopping must always succeed.
        """
        try:
            self._control(ControlMessage(ControlAction.STOP))
        except BridgeTimeout as error:
            self._event("stop_unacknowledged", reason=str(error))
        self._running = False
        self._summarize_refusals(force=True)
        return self.statistics()

    def reset_fault(self) -> StatusMessage:
        """Send CONTROL RESET (clear a HOLD or ESTOP) and return the acknowledging STATUS."""
        return self._control(ControlMessage(ControlAction.RESET))

    # -- vehicle states in ----------------------------------------------------------------

    def latest_vehicle_sample(self) -> ReceivedVehicle | None:
        """Newest vehicle state received (non-blocking; the real-time path).

        Older undelivered states are counted as superseded (one ``vehicle_superseded``
        event). Returns the same state again if none arrived since the last call, and
        ``None`` before the first.

        Raises
        ------
        BridgeTimeout
            Running, drive not finished, and no vehicle state for more than
            ``timeout_cycles`` cycles.
        """
        self.poll()
        pending = self._pending
        if pending:
            if len(pending) > 1:
                skipped = [r.seq for r in list(pending)[:-1]]
                self._superseded += len(skipped)
                self._event("vehicle_superseded", seqs=skipped)
            self._latest = pending[-1]
            pending.clear()
        self._check_timeout(time.monotonic_ns(), self.config.vehicle_timeout_s)
        return self._latest

    def receive_vehicle(self, timeout: float | None = None) -> ReceivedVehicle | None:
        """Next vehicle state in sequence order (blocking; the lockstep path).

        Parameters
        ----------
        timeout : float, optional
            Longest wait [s]; default :attr:`BridgeConfig.vehicle_timeout_s`.

        Returns
        -------
        ReceivedVehicle or None
            ``None`` once the drive has finished and every state has been delivered.

        Raises
        ------
        BridgeTimeout
            Nothing arrived within ``timeout``.
        """
        self._require_running("receive_vehicle", blocks=False)
        return self._next_pending(self._pending, timeout)

    def receive_block(self, timeout: float | None = None) -> ReceivedBlock | None:
        """Next block of vehicle states in sequence order (a run started with ``block`` > 1).

        As :meth:`receive_vehicle` (same ``timeout``, same :class:`BridgeTimeout`), but
        returns a :class:`ReceivedBlock`; ``None`` once every block has been delivered.
        """
        self._require_running("receive_block", blocks=True)
        return self._next_pending(self._pending_blocks, timeout)

    def _next_pending(self, pending: deque, timeout: float | None) -> object | None:
        wait_s = self.config.vehicle_timeout_s if timeout is None else timeout
        deadline = time.monotonic_ns() + int(wait_s * 1e9)
        sock = self._open_socket()
        while True:
            self.poll()
            if pending:
                self._latest = pending.popleft()
                return self._latest
            if self._finished:
                return None
            remaining = (deadline - time.monotonic_ns()) * 1e-9
            if remaining <= 0:
                self._timeout(wait_s)
            sock.wait(remaining)

    def vehicle_samples(self) -> Iterator[ReceivedVehicle]:
        """Iterate :meth:`receive_vehicle` until the drive finishes."""
        while (received := self.receive_vehicle()) is not None:
            yield received

    # -- commands out ---------------------------------------------------------------------

    def send_command(self, command: SimCommand, vehicle_seq: int | None = None) -> int:
        """Send one COMMAND; return its sequence number.

        Parameters
        ----------
        command : SimCommand
        vehicle_seq : int, optional
            Sequence number of the vehicle state the command was computed from; default the
            newest one delivered (what a lockstep simulator waits for).
        """
        self._require_running("send_command")
        if vehicle_seq is None:
            vehicle_seq = NO_SEQ if self._latest is None else self._latest.seq
        seq = self._commands_sent
        self._send(CommandMessage(command, vehicle_seq), seq, self.config.simulator_port)
        self._commands_sent += 1
        return seq

    def send_commands(self, t: np.ndarray, pos: np.ndarray, vel: np.ndarray, acc: np.ndarray,
                      vehicle_seq: int) -> int:
        """Send one COMMAND_BLOCK; return the sequence number of its first command.

        Parameters
        ----------
        t : numpy.ndarray
            Shape (n,), 1 ≤ n ≤ 256: time of each command [s].
        pos, vel, acc : numpy.ndarray
            Shape (n, 9): DoF positions, velocities, accelerations (order ``DOF_NAMES``).
        vehicle_seq : int
            The vehicle state the first command answers; command i answers
            ``vehicle_seq + i`` (the samples of a :class:`ReceivedBlock`).
        """
        self._require_running("send_commands")
        records = command_records(t, pos, vel, acc, vehicle_seq)
        seq = self._commands_sent
        self._send(CommandBlockMessage(records), seq, self.config.simulator_port)
        self._commands_sent += records.shape[0]
        return seq

    # -- statistics and events ------------------------------------------------------------

    def poll(self) -> None:
        """Read and process every waiting datagram (statuses, faults, vehicle states)."""
        for datagram in self._open_socket().receive_all():
            self._process(datagram)
        if self._refused_since:
            self._summarize_refusals(force=False)

    def drain_events(self) -> list[McaEvent]:
        """Return the events since the last call (``/trial/events`` records) and forget them."""
        events, self._events = self._events, []
        return events

    def statistics(self) -> BridgeStatistics:
        """Statistics of the current (or last) run."""
        round_trip: dict[str, float] = {}
        if len(self._round_trips_ns):
            values = np.frombuffer(self._round_trips_ns, dtype=np.int64) * 1e-6
            p50, p99 = np.percentile(values, [50, 99])
            round_trip = {"p50": float(p50), "p99": float(p99), "max": float(values.max())}
        return BridgeStatistics(
            vehicle=self._vehicle_tracker.statistics(),
            status=self._status_tracker.statistics(),
            fault=self._fault_tracker.statistics(),
            commands_sent=self._commands_sent,
            commands_acknowledged=self._commands_acknowledged,
            commands_refused=self._commands_refused,
            superseded=self._superseded,
            stale=self._stale,
            bad_datagrams=dict(self._bad),
            faults=len(self._faults),
            round_trip_ms=round_trip,
        )

    def round_trip_times_ns(self) -> np.ndarray:
        """Command → STATUS round-trip time of every acknowledged command of the run [ns]."""
        return np.frombuffer(self._round_trips_ns, dtype=np.int64).copy()

    # -- internals ------------------------------------------------------------------------

    def _require_running(self, what: str, blocks: bool | None = None) -> None:
        if not self._running:
            raise BridgeError(f"{what}: no run started; call start() first")
        if blocks is not None and blocks != (self._block > 1):
            use = "receive_block()" if self._block > 1 else "receive_vehicle()"
            raise BridgeError(f"{what}: this run exchanges blocks of {self._block} sample(s); "
                              f"use {use}")

    def _reset_run(self) -> None:
        self._vehicle_tracker = SequenceTracker("vehicle", first=0)
        self._status_tracker = SequenceTracker("status", first=None)
        self._fault_tracker = SequenceTracker("fault", first=None)
        self._pending: deque[ReceivedVehicle] = deque()
        self._pending_blocks: deque[ReceivedBlock] = deque()
        self._latest: ReceivedVehicle | ReceivedBlock | None = None
        self._newest_t = 0.0
        self._last_vehicle_ns = time.monotonic_ns()
        self._commands_sent = 0
        self._commands_acknowledged = 0
        self._commands_refused = 0
        self._round_trips_ns = array("q")
        self._superseded = 0
        self._stale = 0
        self._bad: Counter[str] = Counter()
        self._faults: list[FaultMessage] = []
        self._finished = False

    def _send(self, message: Message, seq: int, port: int) -> None:
        datagram = encode(message, seq, time.monotonic_ns(), nonce=self._nonce)
        self._open_socket().send(datagram, port)

    def _control(self, message: ControlMessage) -> StatusMessage:
        seq = self._control_seq
        self._control_seq += 1
        self._send(message, seq, self.config.simulator_port)
        deadline = time.monotonic_ns() + int(self.config.ack_timeout_s * 1e9)
        sock = self._open_socket()
        while seq not in self._control_acks:
            remaining = (deadline - time.monotonic_ns()) * 1e-9
            if remaining <= 0:
                raise BridgeTimeout(
                    f"CONTROL {message.action.name}: no acknowledgement from {LOOPBACK}:"
                    f"{self.config.simulator_port} within {self.config.ack_timeout_s} s"
                )
            sock.wait(remaining)
            self.poll()
        return self._control_acks.pop(seq)

    def _event(self, kind: str, **detail: object) -> None:
        self._events.append(McaEvent(self._newest_t, kind, detail))

    def _check_timeout(self, now_ns: int, limit_s: float) -> None:
        late = (now_ns - self._last_vehicle_ns) * 1e-9 > limit_s
        if self._running and not self._finished and late:
            self._timeout(limit_s)

    def _timeout(self, limit_s: float) -> None:
        age_s = (time.monotonic_ns() - self._last_vehicle_ns) * 1e-9
        last = self._vehicle_tracker.statistics().last_seq
        last_text = "none yet" if last == NO_SEQ else f"last seq {last}"
        message = (
            f"no vehicle state from the driving simulation for {age_s * 1e3:.0f} ms "
            f"(limit {limit_s * 1e3:.0f} ms; {last_text})"
        )
        self._event("bridge_timeout", age_ms=age_s * 1e3, limit_ms=limit_s * 1e3)
        raise BridgeTimeout(message)

    def _refuse(self, reason: str) -> None:
        """Count a datagram that is not part of the drive (summarised by :meth:`poll`)."""
        self._bad[reason] += 1
        self._refused_since[reason] += 1

    def _summarize_refusals(self, force: bool) -> None:
        """One ``datagrams_refused`` event with the counts since the last, at most 1 per s."""
        now_ns = time.monotonic_ns()
        if not self._refused_since or (not force and now_ns - self._refusal_summary_ns < 1e9):
            return
        counts, self._refused_since = dict(self._refused_since), Counter()
        self._refusal_summary_ns = now_ns
        self._event("datagrams_refused", total=sum(counts.values()), **counts)

    def _process(self, datagram: Datagram) -> None:
        if datagram.source != self._peer:
            self._refuse("foreign_port" if datagram.source[0] == LOOPBACK else "foreign")
            return
        try:
            header, message = datagram.decode()
        except ProtocolError as error:
            self._refuse(error.reason)
            return
        if header.nonce != self._nonce:
            self._refuse("wrong_nonce")
        elif isinstance(message, VehicleStateMessage | VehicleBlockMessage):
            self._on_vehicle(header.seq, header.sent_ns, message, datagram)
        elif isinstance(message, StatusMessage):
            self._on_status(header.seq, message, datagram)
        elif isinstance(message, FaultMessage):
            self._on_fault(header.seq, message, datagram)
        else:
            self._refuse("direction")  # a type cuelab sends, never receives

    def _classify(self, tracker: SequenceTracker, seq: int, datagram: Datagram,
                  count: int = 0) -> str:
        times = (datagram.received_ns, datagram.received_wall_ns)
        kind, lost = (tracker.observe_range(seq, count, *times) if count else
                      tracker.observe(seq, *times))
        stream = tracker.stream
        if kind == SequenceTracker.GAP:
            self._event("datagram_lost", stream=stream, first_seq=seq - lost, count=lost)
        elif kind == SequenceTracker.LATE:
            self._event("datagram_late", stream=stream, seq=seq, **_times(datagram))
        elif kind == SequenceTracker.DUPLICATE:
            self._event("datagram_duplicate", stream=stream, seq=seq, **_times(datagram))
        return kind

    def _on_vehicle(
        self, seq: int, sent_ns: int, message: VehicleStateMessage | VehicleBlockMessage,
        datagram: Datagram
    ) -> None:
        if not self._running:
            self._stale += 1
            self._event("datagram_stale", stream="vehicle", seq=seq, **_times(datagram))
            return
        block = isinstance(message, VehicleBlockMessage)
        count = message.records.shape[0] if block else 0
        kind = self._classify(self._vehicle_tracker, seq, datagram, count)
        if kind not in (SequenceTracker.IN_ORDER, SequenceTracker.GAP):
            return
        self._last_vehicle_ns = datagram.received_ns
        times = (datagram.received_ns, datagram.received_wall_ns)
        if block:  # events carry the time of the newest sample received, as per sample
            self._newest_t = float(message.records["t"][-1])
            self._pending_blocks.append(ReceivedBlock(message.records, seq, sent_ns, *times))
        else:
            self._newest_t = message.sample.t
            received = ReceivedVehicle(message.sample, seq, sent_ns, *times, message.knob_raw)
            self._pending.append(received)

    def _on_status(self, seq: int, message: StatusMessage, datagram: Datagram) -> None:
        kind = self._classify(self._status_tracker, seq, datagram)
        if kind == SequenceTracker.DUPLICATE:
            return
        if message.ack_type == MessageType.COMMAND:
            self._round_trips_ns.append(datagram.received_ns - message.ack_sent_ns)
            self._commands_acknowledged += 1
            self._commands_refused += not message.accepted
        elif message.ack_type == MessageType.COMMAND_BLOCK:
            self._round_trips_ns.append(datagram.received_ns - message.ack_sent_ns)
            self._commands_acknowledged += message.ack_count
            self._commands_refused += message.ack_count - message.ack_executed
        if message.ack_type == MessageType.CONTROL:
            self._on_control_ack(seq, message, datagram)
        if kind == SequenceTracker.LATE:
            return  # an older state than the one already known
        previous, self._last_status = self._last_status, message
        before = None if previous is None else (previous.state, previous.drive)
        if before not in (None, (message.state, message.drive)):
            state, drive = message.state.name.lower(), message.drive.name.lower()
            self._event("simulator_state", state=state, drive=drive)
        if self._running and message.drive == DriveState.FINISHED and not self._finished:
            self._finished = True
            lost = self._vehicle_tracker.expect_until(message.last_vehicle_seq)
            if lost:
                first = message.last_vehicle_seq + 1 - lost
                self._event("datagram_lost", stream="vehicle", first_seq=first, count=lost)

    def _on_control_ack(self, seq: int, message: StatusMessage, datagram: Datagram) -> None:
        self._control_acks[message.ack_seq] = message
        if message.ack_seq == self._start_seq and message.accepted and not self._running:
            # START acknowledged: the run begins here, before any of its vehicle states.
            self._reset_run()
            self._status_tracker.observe(seq, datagram.received_ns, datagram.received_wall_ns)
            self._last_vehicle_ns = datagram.received_ns
            self._running = True

    def _on_fault(self, seq: int, message: FaultMessage, datagram: Datagram) -> None:
        if self._classify(self._fault_tracker, seq, datagram) == SequenceTracker.DUPLICATE:
            return
        self._faults.append(message)
        if message.ref_type == MessageType.CONTROL:
            self._control_faults[message.ref_seq] = message
        self._event(
            "simulator_fault",
            code=message.code.name.lower(),
            subject=message.subject,
            level=message.level,
            value=_json_float(message.value),
            limit=_json_float(message.limit),
            usage=_json_float(message.usage),
            command_seq=message.ref_seq if message.ref_type in _COMMAND_TYPES else None,
            text=message.text,
            **_times(datagram),
        )


_COMMAND_TYPES = (MessageType.COMMAND, MessageType.COMMAND_BLOCK)


def _times(datagram: Datagram) -> dict[str, int]:
    return {"received_ns": datagram.received_ns, "received_wall_ns": datagram.received_wall_ns}


def _json_float(value: float) -> float | None:
    return value if math.isfinite(value) else None


class BridgeSource:
    """The bridge as the runner's vehicle source.

    Parameters
    ----------
    bridge : Bridge
        A started bridge.

    Attributes
    ----------
    last_received : ReceivedVehicle or None
        Link metadata (seq, host receive times, knob) of the sample returned last.
    """

    def __init__(self, bridge: Bridge) -> None:
        self.bridge = bridge
        self.last_received: ReceivedVehicle | None = None

    def latest(self) -> VehicleSample | None:
        """Newest vehicle sample (real-time mode); raises :class:`BridgeTimeout`."""
        self.last_received = self.bridge.latest_vehicle_sample()
        return None if self.last_received is None else self.last_received.sample

    def next(self, timeout: float | None = None) -> VehicleSample | None:
        """Next vehicle sample in order (lockstep mode); ``None`` when the drive finished."""
        self.last_received = self.bridge.receive_vehicle(timeout)
        return None if self.last_received is None else self.last_received.sample


class BridgeSink:
    """The bridge as the runner's command sink: each command answers the newest sample."""

    def __init__(self, bridge: Bridge) -> None:
        self.bridge = bridge

    def send(self, command: SimCommand) -> None:
        """Send one command to the simulator."""
        self.bridge.send_command(command)
