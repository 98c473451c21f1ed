"""An emulated motion simulator and driving simulation on 127.0.0.1 (``cuelab sim emulate``).

The emulator is the far end of :mod:`mca_runtime.link.bridge` when there is no hardware: it plays
a manoeuvre (or a driver variant ``NAME@K``) as the online driver, receives the 9-DoF
commands, checks each one against the simulator limits and tracks the pose the simulator
would take, so a whole session runs in tests and in the demo. It speaks the protocol of
:mod:`mca_runtime.link.protocol` (``docs/bridge-udp.md``).

Modes (chosen when the emulator is started; CONTROL START must ask for the same one):

* **real time** — vehicle states go out every ``SAMPLE_TIME / speed`` seconds of wall clock
  whatever cuelab does, like a driving simulation; samples due while the emulator was held
  up are sent at once and counted as ``late_sends`` (never skipped).
* **lockstep** — sample k is sent, then the emulator waits for the command answering it
  (``vehicle_seq = k``) before sending sample k+1. Nothing waits for the wall clock, so a
  drive runs as fast as cuelab computes: the faster-than-real-time mode of synthetic
  sessions. If no such command comes within ``lockstep_timeout_s`` a COMMAND_TIMEOUT fault
  is reported (once) and the emulator keeps waiting. A START with ``block`` K > 1 exchanges
  blocks: samples k … k+K−1 go out in one VEHICLE_BLOCK, and the next block only after the
  command answering its last sample (normally one COMMAND_BLOCK for all of them); a block
  of commands is checked at once (:meth:`MotionSystem.execute_block`).

Simulator behaviour (:class:`~mca_runtime.emulator.motion_system.MotionSystem`): every command is
checked against every DoF and actuator limit; one within the limits becomes the actual pose
(ideal tracking); one beyond a limit (or non-finite) is not executed — a LIMIT fault names
the DoF or actuator, level, value, limit and usage, and the motion system goes to the safe
state HOLD (pose held, velocity and acceleration zero) until CONTROL RESET or a new START.
:meth:`Emulator.emergency_stop` emulates the e-stop button (ESTOP: START refused until
RESET). Further:

* Every COMMAND is acknowledged by a STATUS (``accepted`` = executed; state, drive, actual
  pose, counters) echoing its ``sent_ns``; duplicates are counted and not acknowledged.
* **Only the client that started the drive is obeyed.** A START (from any local port while no
  drive runs) makes its port the drive's peer and its header nonce the drive's nonce; every
  datagram of the drive carries that nonce. COMMAND and CONTROL are obeyed only from the peer
  port with the drive's nonce; anything else is counted by reason (:attr:`EmulatorSummary.
  bad_datagrams`) and changes nothing — a START from another port while driving is refused
  with a BUSY fault, a STOP from another port is ignored.
* In real-time mode, no command for ``command_timeout_cycles`` cycles while driving gives
  one COMMAND_TIMEOUT fault per outage (the pose simply stays where it is).
* Undecodable datagrams are counted by reason; the peer (only the peer, at most once a second
  per reason, so a flood is never amplified) gets a BAD_DATAGRAM fault saying why.
* Faults are logged at INFO level and counted in the summary (``cuelab sim emulate`` prints
  it at the end); the lockstep COMMAND_TIMEOUT of a slow client, for instance, shows there
  once with its count instead of once per occurrence.

The driving simulation runs on regardless of the motion system's state, as a real one does.
Settings and the summary are in :mod:`mca_runtime.emulator.config`.
"""

from __future__ import annotations

import logging
import math
import threading
import time
from collections import Counter
from collections.abc import Callable

from mca_runtime.emulator.config import EmulatorConfig, EmulatorSummary
from mca_runtime.emulator.motion_system import MotionSystem
from mca_runtime.exceptions import BridgeConfigError, BridgeError, McaRuntimeError, ProtocolError
from mca_runtime.link.protocol import (
    LOOPBACK,
    NO_SEQ,
    CommandBlockMessage,
    CommandMessage,
    ControlAction,
    ControlMessage,
    DriveState,
    FaultCode,
    FaultMessage,
    Header,
    Message,
    SimulatorState,
    StatusMessage,
    VehicleBlockMessage,
    VehicleStateMessage,
    encode,
    vehicle_records,
)
from mca_runtime.link.statistics import LinkStatistics, SequenceTracker
from mca_runtime.link.udp import Datagram, LoopbackEndpoint
from mca_runtime.motion import VehicleMotion, VehicleSample
from mca_runtime.simulator.definition import SimulatorDefinition

__all__ = ["Emulator"]

_log = logging.getLogger(__name__)
_POLL_S = 0.02  # longest wait between checks of the stop and e-stop requests [s]


class Emulator(LoopbackEndpoint):
    """Emulated simulator + driving simulation on 127.0.0.1 (lifecycle: open, serve, close).

    Parameters
    ----------
    config : EmulatorConfig
    simulator : SimulatorDefinition
        Whose limits are enforced.
    manoeuvre : VehicleMotion, optional
        The drive played when START names no scenario.
    load_scenario : callable, optional
        ``load_scenario(name) -> VehicleMotion`` for a scenario named by START; default
        :func:`mca_runtime.manoeuvres.catalogue.load_manoeuvre` (``NAME`` or ``NAME@K``).
    knob : callable, optional
        ``knob(sample) -> float``: the raw knob value the driving simulation forwards with
        each vehicle state (NaN = none, the default).

    Examples
    --------
    In-process, on a free port, for tests and demos::

        emulator = Emulator(EmulatorConfig(lockstep=True), sim, motion).start_background()
        ...  # a Bridge talks to 127.0.0.1:emulator.port
        summary = emulator.stop()
    """

    def __init__(
        self,
        config: EmulatorConfig,
        simulator: SimulatorDefinition,
        manoeuvre: VehicleMotion | None = None,
        load_scenario: Callable[[str], VehicleMotion] | None = None,
        knob: Callable[[VehicleSample], float] | None = None,
    ) -> None:
        super().__init__("emulator", config.port, config.receive_buffer_bytes)
        self.config = config
        self.simulator = simulator
        self._default_manoeuvre = manoeuvre
        self._load_scenario = load_scenario
        self._knob = knob
        self._thread: threading.Thread | None = None
        self._stop_requested = threading.Event()
        self._estop_requested = threading.Event()
        self._error: BaseException | None = None
        # Sequence numbers count per stream, i.e. per message type and peer port.
        self._seq: Counter[tuple[type, int]] = Counter()
        self._controls_seen: dict[int, dict[int, int]] = {}  # port → seq → sent_ns
        self._command_tracker: SequenceTracker | None = None  # of the current run
        self._command_links: list[LinkStatistics] = []  # of the runs before
        self._counts: Counter[str] = Counter()
        self._faults: Counter[str] = Counter()
        self._bad: Counter[str] = Counter()
        self._first_limit_fault = ""
        self._system = MotionSystem(simulator)
        self._drive = DriveState.IDLE
        self._motion: VehicleMotion | None = None
        self._peer_port = 0
        self._next_k = 0
        self._block = 1  # samples per vehicle datagram of the current drive
        self._next_send_ns = 0
        self._wait_since_ns = 0
        self._timeout_reported = False
        self._nonce = 0  # the running drive's (from its START)
        self._bad_fault_ns: dict[str, int] = {}  # reason → when the peer was last told

    # -- lifecycle ------------------------------------------------------------------------

    @property
    def port(self) -> int:
        """The UDP port the emulator listens on."""
        return self._open_socket().port

    @property
    def pose(self) -> tuple[float, ...]:
        """Actual simulator pose, order ``DOF_NAMES`` [m, rad]."""
        return self._system.pose

    @property
    def state(self) -> SimulatorState:
        """Motion-system state."""
        return self._system.state

    def serve(self) -> EmulatorSummary:
        """Run until :meth:`request_stop` (or Ctrl-C in the calling thread); return the summary."""
        sock = self._open_socket()
        while not self._stop_requested.is_set():
            if self._estop_requested.is_set():
                self._estop_requested.clear()
                self._enter_estop()
            wait_s = _POLL_S
            realtime = not self.config.lockstep
            if self._drive == DriveState.DRIVING and realtime:
                wait_s = min(wait_s, (self._next_send_ns - time.monotonic_ns()) * 1e-9)
            if wait_s <= 0 or sock.wait(wait_s):
                for datagram in sock.receive_all():
                    self._handle(datagram)
            if self._drive == DriveState.DRIVING:
                if realtime:
                    self._realtime_tick(time.monotonic_ns())
                self._check_command_timeout(time.monotonic_ns())
        return self.summary()

    def start_background(self) -> Emulator:
        """Open and serve in a background thread (tests, demos); stop with :meth:`stop`."""
        self.open()
        self._stop_requested.clear()
        self._thread = threading.Thread(target=self._serve_in_thread, name="cuelab-emulator")
        self._thread.daemon = True
        self._thread.start()
        return self

    def request_stop(self) -> None:
        """Ask :meth:`serve` to return (thread-safe; takes effect within 20 ms)."""
        self._stop_requested.set()

    def stop(self) -> EmulatorSummary:
        """Stop the background thread, close the socket, log and return the summary.

        Raises
        ------
        BridgeError
            The background thread failed (its error is chained).
        """
        self.request_stop()
        if self._thread is not None:
            self._thread.join()
            self._thread = None
        self.close()
        summary = self.summary()
        for line in summary.lines():
            _log.info("emulator: %s", line)
        if self._error is not None:
            raise BridgeError(f"the emulator thread failed: {self._error!r}") from self._error
        return summary

    def emergency_stop(self) -> None:
        """Press the emulated e-stop (thread-safe): ESTOP fault, pose held until RESET."""
        self._estop_requested.set()

    def summary(self) -> EmulatorSummary:
        """Return the counts so far (consistent once :meth:`serve` has returned)."""
        links = self._command_links
        if self._command_tracker is not None:
            links = [*links, self._command_tracker.statistics()]
        c = self._counts
        return EmulatorSummary(
            runs=c["runs"],
            samples_sent=c["samples_sent"],
            late_sends=c["late_sends"],
            commands_received=c["commands_received"],
            commands_accepted=c["commands_accepted"],
            commands_rejected=c["commands_rejected"],
            commands_ignored=c["commands_ignored"],
            faults=dict(self._faults),
            command_links=tuple(links),
            bad_datagrams=dict(self._bad),
            first_limit_fault=self._first_limit_fault,
        )

    # -- internals: lifecycle -------------------------------------------------------------

    def _serve_in_thread(self) -> None:
        try:
            self.serve()
        except BaseException as error:  # reported by stop(); the thread must not die silently
            self._error = error
            _log.exception("emulator thread failed")

    # -- internals: sending ---------------------------------------------------------------

    def _send(self, message: Message, port: int) -> None:
        stream = (type(message), port)
        seq = self._seq[stream]
        self._seq[stream] += 1
        self._open_socket().send(encode(message, seq, time.monotonic_ns(), nonce=self._nonce),
                                 port)

    def _status(self, port: int, ack: Header | None = None, accepted: bool = True,
                count: int = 0, executed: int = 0) -> None:
        sent = self._counts["samples_sent_run"]
        self._send(
            StatusMessage(
                ack_type=0 if ack is None else ack.type,
                accepted=accepted,
                ack_seq=NO_SEQ if ack is None else ack.seq,
                ack_sent_ns=0 if ack is None else ack.sent_ns,
                state=self._system.state,
                drive=self._drive,
                lockstep=self.config.lockstep,
                last_vehicle_seq=sent - 1 if sent else NO_SEQ,
                commands_received=self._counts["commands_received"],
                faults=sum(self._faults.values()),
                t=self._system.t,
                pose=self._system.pose,
                ack_count=count,
                ack_executed=executed,
            ),
            port,
        )

    def _fault(self, port: int, code: FaultCode, ref: Header | None = None, **fields) -> None:
        self._faults[code.name.lower()] += 1
        message = FaultMessage(
            code=code,
            ref_type=0 if ref is None else ref.type,
            ref_seq=NO_SEQ if ref is None else ref.seq,
            t=fields.pop("t", self._system.t),
            **fields,
        )
        _log.info("emulator fault %s: %s", code.name.lower(), message.text)
        if port:
            self._send(message, port)

    def _send_sample(self, k: int) -> None:
        """Send sample k (a VEHICLE_STATE), or samples k … k+block−1 (a VEHICLE_BLOCK)."""
        if self._block > 1:
            stop = min(k + self._block, self._motion.n)
            knob = (math.nan if self._knob is None else
                    [float(self._knob(self._motion.sample(i))) for i in range(k, stop)])
            message = VehicleBlockMessage(vehicle_records(self._motion, k, stop, knob))
        else:
            sample, stop = self._motion.sample(k), k + 1
            knob = math.nan if self._knob is None else float(self._knob(sample))
            message = VehicleStateMessage(sample, knob)
        datagram = encode(message, k, time.monotonic_ns(), nonce=self._nonce)
        self._open_socket().send(datagram, self._peer_port)
        self._counts["samples_sent"] += stop - k
        self._counts["samples_sent_run"] += stop - k
        self._next_k = stop
        if self.config.lockstep:  # the wait for the answer to the last sample starts now
            self._command_seen()

    def _finish_drive(self) -> None:
        self._drive = DriveState.FINISHED
        _log.info("emulator: drive finished after %d samples", self._next_k)
        self._status(self._peer_port)

    # -- internals: the drive -------------------------------------------------------------

    def _realtime_tick(self, now_ns: int) -> None:
        if now_ns < self._next_send_ns:
            return
        period_ns = int(self.config.period_s * 1e9)
        if now_ns - self._next_send_ns > period_ns:
            self._counts["late_sends"] += 1
        self._send_sample(self._next_k)
        self._next_send_ns += period_ns
        if self._next_k == self._motion.n:
            self._finish_drive()

    def _check_command_timeout(self, now_ns: int) -> None:
        if self.config.lockstep:
            limit_s = self.config.lockstep_timeout_s
        else:
            limit_s = self.config.command_timeout_cycles * self.config.period_s
        if not self._timeout_reported and (now_ns - self._wait_since_ns) * 1e-9 > limit_s:
            self._timeout_reported = True
            awaited = self._next_k - 1
            self._fault(
                self._peer_port,
                FaultCode.COMMAND_TIMEOUT,
                text=f"no command for {limit_s:.3g} s (awaiting the answer to sample {awaited})",
            )

    def _begin_drive(self, motion: VehicleMotion, port: int, block: int) -> None:
        self._end_run()
        self._motion = motion
        self._block = block
        self._peer_port = port
        self._drive = DriveState.DRIVING
        self._system.start(float(motion.t[0]))
        self._counts["runs"] += 1
        self._counts["samples_sent_run"] = 0
        self._next_send_ns = time.monotonic_ns()
        self._command_seen()
        _log.info(
            "emulator: drive %r started (%d samples, %s)",
            motion.name,
            motion.n,
            "lockstep" if self.config.lockstep else f"real time ×{self.config.speed:g}",
        )

    def _end_run(self) -> None:
        if self._command_tracker is not None:
            self._command_links.append(self._command_tracker.statistics())
        self._command_tracker = SequenceTracker("command")

    def _enter_estop(self) -> None:
        self._system.emergency_stop()
        self._fault(self._peer_port, FaultCode.ESTOP, text="emergency stop pressed")
        if self._peer_port:
            self._status(self._peer_port)

    # -- internals: receiving -------------------------------------------------------------

    def _handle(self, datagram: Datagram) -> None:
        port = datagram.source[1]
        try:
            header, message = datagram.decode()
        except ProtocolError as error:
            self._bad[error.reason] += 1
            if datagram.source == (LOOPBACK, self._peer_port):
                self._tell_peer(error.reason, str(error))
            return
        driving = self._drive == DriveState.DRIVING
        starting = isinstance(message, ControlMessage) and message.action == ControlAction.START
        from_peer = port == self._peer_port and header.nonce == self._nonce
        if starting and (not driving or port == self._peer_port):  # a START brings a new nonce
            self._on_control(header, message, datagram)
        elif not from_peer:
            self._refuse_stranger(header, message, port)
        elif isinstance(message, CommandMessage):
            self._on_command(header, message, datagram)
        elif isinstance(message, CommandBlockMessage):
            self._on_command_block(header, message, datagram)
        elif isinstance(message, ControlMessage):
            self._on_control(header, message, datagram)
        else:
            self._bad["direction"] += 1
            self._tell_peer("direction", f"{header.type.name} is sent by the simulator, "
                            "never received")

    def _refuse_stranger(self, header: Header, message: Message, port: int) -> None:
        """Count a datagram from a port or with a nonce that is not the drive's; obey nothing.

        A START while another client drives is answered (BUSY, at most once a second), so a
        second session learns why; everything else is only counted.
        """
        reason = "not_peer" if port != self._peer_port else "wrong_nonce"
        self._bad[reason] += 1
        if isinstance(message, ControlMessage) and message.action == ControlAction.START:
            now_ns = time.monotonic_ns()
            if now_ns - self._bad_fault_ns.get(f"busy:{port}", 0) >= 1e9:
                self._bad_fault_ns[f"busy:{port}"] = now_ns
                text = f"busy: a drive started from port {self._peer_port} is running"
                self._fault(port, FaultCode.BUSY, header, text=text)
                self._status(port, header, accepted=False)

    def _tell_peer(self, reason: str, text: str) -> None:
        """Send the drive's peer a BAD_DATAGRAM fault, at most once a second per reason."""
        now_ns = time.monotonic_ns()
        if self._peer_port and now_ns - self._bad_fault_ns.get(reason, 0) >= 1e9:
            self._bad_fault_ns[reason] = now_ns
            self._fault(self._peer_port, FaultCode.BAD_DATAGRAM, text=text)

    def _on_control(self, header: Header, message: ControlMessage, datagram: Datagram) -> None:
        port = datagram.source[1]
        # A duplicate repeats seq *and* sent_ns; the same seq with another sent_ns is a new
        # sender on a reused port (e.g. a resumed session), whose controls count afresh.
        seen = self._controls_seen.setdefault(port, {})
        if seen.get(header.seq) == header.sent_ns:
            self._bad["duplicate_control"] += 1
            return
        if header.seq in seen:
            seen.clear()
        seen[header.seq] = header.sent_ns
        if message.action == ControlAction.START:
            self._on_start(header, message, port)
            return
        if message.action == ControlAction.STOP:
            if self._drive != DriveState.IDLE:
                _log.info("emulator: drive stopped after %d samples", self._next_k)
            self._drive = DriveState.IDLE
            self._system.stop()
        elif message.action == ControlAction.RESET:
            self._system.reset(driving=self._drive != DriveState.IDLE)
            _log.info("emulator: reset, state %s", self._system.state.name.lower())
        self._status(port, header)

    def _on_start(self, header: Header, message: ControlMessage, port: int) -> None:
        # The client that sends START (while no other drives) is the peer from now on, also
        # when the START is refused: its nonce answers it, and it may RESET a latched e-stop.
        self._peer_port, self._nonce = port, header.nonce
        refusal = None
        if message.lockstep != self.config.lockstep:
            modes = {True: "lockstep", False: "real time"}
            refusal = (
                FaultCode.MODE_MISMATCH,
                f"the emulator runs {modes[self.config.lockstep]}, START asked for "
                f"{modes[message.lockstep]}",
            )
        elif message.block > 1 and not self.config.lockstep:
            refusal = (FaultCode.MODE_MISMATCH, f"START asked for blocks of {message.block} "
                       "samples; blocks are exchanged in lockstep only")
        elif self._system.state == SimulatorState.ESTOP:
            refusal = (FaultCode.ESTOP, "emergency stop active: RESET first")
        else:
            try:
                motion = self._scenario(message.scenario)
            except McaRuntimeError as error:
                refusal = (FaultCode.SCENARIO, str(error))
        if refusal is not None:
            self._fault(port, refusal[0], header, text=refusal[1])
            self._status(port, header, accepted=False)
            return
        self._begin_drive(motion, port, message.block)
        self._status(port, header)
        self._send_sample(0)
        self._next_send_ns += int(self.config.period_s * 1e9)

    def _scenario(self, name: str) -> VehicleMotion:
        if not name:
            if self._default_manoeuvre is None:
                raise BridgeConfigError("START named no scenario and the emulator has no default")
            return self._default_manoeuvre
        if self._load_scenario is not None:
            return self._load_scenario(name)
        from mca_runtime.manoeuvres.catalogue import load_manoeuvre

        return load_manoeuvre(name)

    def _on_command(self, header: Header, message: CommandMessage, datagram: Datagram) -> None:
        kind, _ = self._command_tracker.observe(  # a run exists: commands come from its peer
            header.seq, datagram.received_ns, datagram.received_wall_ns
        )
        if kind == SequenceTracker.DUPLICATE:
            return
        self._counts["commands_received"] += 1
        port = datagram.source[1]
        executed, violation = False, None
        if kind in (SequenceTracker.IN_ORDER, SequenceTracker.GAP):  # not older than the last
            answers = header.seq if message.vehicle_seq == NO_SEQ else message.vehicle_seq
            executed, violation = self._system.execute(message.command, answers)
        if executed:
            self._counts["commands_accepted"] += 1
        else:
            self._counts["commands_ignored" if violation is None else "commands_rejected"] += 1
        if violation is not None:
            self._limit_fault(port, header.seq, header.type, message.command.t, violation)
        self._status(port, header, accepted=executed, count=1, executed=int(executed))
        self._answered(message.vehicle_seq)

    def _on_command_block(self, header: Header, message: CommandBlockMessage,
                          datagram: Datagram) -> None:
        records = message.records
        n = records.shape[0]
        kind, _ = self._command_tracker.observe_range(
            header.seq, n, datagram.received_ns, datagram.received_wall_ns
        )
        if kind == SequenceTracker.DUPLICATE:
            return
        self._counts["commands_received"] += n
        executed, violation = 0, None
        if kind in (SequenceTracker.IN_ORDER, SequenceTracker.GAP):
            first = int(records["vehicle_seq"][0])
            executed, violation = self._system.execute_block(
                records["t"], records["pos"], records["vel"], records["acc"], first
            )
        self._counts["commands_accepted"] += executed
        self._counts["commands_rejected"] += violation is not None
        self._counts["commands_ignored"] += n - executed - (violation is not None)
        if violation is not None:
            self._limit_fault(datagram.source[1], header.seq + executed, header.type,
                              float(records["t"][executed]), violation)
        self._status(datagram.source[1], header, accepted=executed == n, count=n,
                     executed=executed)
        self._answered(int(records["vehicle_seq"][-1]))

    def _answered(self, vehicle_seq: int) -> None:
        """Note a command answering ``vehicle_seq``; in lockstep, send the next sample(s)."""
        lockstep_answer = vehicle_seq == self._next_k - 1
        if self.config.lockstep and self._drive == DriveState.DRIVING and lockstep_answer:
            if self._next_k == self._motion.n:
                self._finish_drive()
            else:
                self._send_sample(self._next_k)
        elif not self.config.lockstep:
            self._command_seen()

    def _command_seen(self) -> None:
        self._wait_since_ns = time.monotonic_ns()
        self._timeout_reported = False

    def _limit_fault(self, port: int, seq: int, ref_type: int, t: float, violation) -> None:
        """LIMIT fault for command ``seq`` (of a COMMAND or COMMAND_BLOCK) at time ``t``."""
        text = f"command {seq}: {violation}"
        self._first_limit_fault = self._first_limit_fault or text
        self._fault(
            port,
            FaultCode.LIMIT,
            Header(ref_type, seq, 0),
            t=t,
            subject=violation.subject,
            level=violation.level,
            value=violation.value,
            limit=violation.limit,
            usage=violation.usage,
            text=text,
        )
