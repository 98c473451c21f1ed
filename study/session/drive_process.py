"""A real-time drive in a process of its own: the 100 Hz loop shares no interpreter lock.

The session's process records the drive (JSON encoding, compression, fsync), writes study.db
(a commit with ``synchronous=FULL`` takes tens of milliseconds on this disk), talks to the
leader and serves the knob. Each of these can hold the interpreter lock, or the process, for
a long stretch — a full garbage collection of the session's objects alone took over 100 ms.
So the loop that answers the simulator runs in a forked child that does nothing else: it
opens its own end of the simulator link (:class:`~mca_runtime.link.bridge.Bridge`), starts the
drive, answers every vehicle state in order with a command — the precomputed motion's (open
loop) or a live MCA's through :func:`mca_runtime.realtime.runner.run_driven` (closed loop,
deadline from the state's arrival, the fallback when late) — reads the knob's newest value from
shared memory, and hands every answered state to the parent as a :class:`LiveSample`. Nothing
it does waits for the parent: a sender thread takes the samples from an unbounded queue to the
pipe, so a parent that stalls only delays the recording, never the loop. Garbage collection
is off in the child (what it inherited is frozen; the young generation is collected between
states).

The child ends the drive by itself when the drive finishes, the link times out or fails, the
motion system stops following (HOLD, ESTOP), the parent asks it to abort, or the parent dies
(checked every second): it sends CONTROL STOP, reports how the drive ended
(:class:`DriveEnd`) and exits. Linux only (``fork``).
"""

from __future__ import annotations

import contextlib
import gc
import multiprocessing
import os
import queue
import signal
import threading
import time
import traceback
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from mca_runtime.exceptions import BridgeError, BridgeTimeout
from mca_runtime.link.bridge import Bridge
from mca_runtime.link.config import BridgeConfig
from mca_runtime.link.protocol import SimulatorState
from mca_runtime.mca import McaEvent, StreamingMca
from mca_runtime.motion import SimCommand, VehicleSample
from mca_runtime.process_tuning import cpu_wakeup_latency, paused_gc
from mca_runtime.realtime.runner import RunnerConfig, TickRecord, run_driven
from study.exceptions import SessionError
from study.session.motions import PreparedMotion

__all__ = ["DriveEnd", "DrivePlan", "DriveProcess", "LiveSample", "plain_values"]

_BATCH = 10  # samples per message to the parent (at most; fewer when the loop is idle)
_PARENT_CHECK = 100  # states between two checks that the parent is alive
_STOPPED = (SimulatorState.HOLD, SimulatorState.ESTOP)


@dataclass(frozen=True)
class LiveSample:
    """One vehicle state of a real-time drive and what answered it.

    Attributes
    ----------
    seq : int
        Sample index of the drive (the vehicle state's sequence number).
    sample : VehicleSample
    sent_ns, received_ns, received_wall_ns : int
        The state's send time (simulator) and host receive times [ns].
    knob_raw : float
        The knob's raw value read at this state (shared memory, or the value the driving
        simulation forwarded with the state); NaN: none.
    command : SimCommand
        The command sent in answer.
    diagnostics : dict or None
        Closed loop: the MCA's per-step diagnostics (``step_ms``; ``missed`` when the fallback
        was sent); None in open loop.
    events : tuple of McaEvent
        Events of this step (the MCA's, deadline misses, the open-loop motion's at their time).
    """

    seq: int
    sample: VehicleSample
    sent_ns: int
    received_ns: int
    received_wall_ns: int
    knob_raw: float
    command: SimCommand
    diagnostics: dict[str, Any] | None
    events: tuple[McaEvent, ...] = ()


@dataclass(frozen=True)
class DriveEnd:
    """How a real-time drive ended.

    Attributes
    ----------
    reason : str
        ``finished`` (the driving simulation reported the end), ``aborted`` (the parent asked),
        ``link_timeout``, ``link_error``, ``not_following`` (HOLD or ESTOP), ``refused``
        (START refused or unanswered: nothing was driven), ``parent_gone``, ``error`` (a
        failure of the drive process; ``detail`` has the traceback).
    detail : str
        What happened, in words.
    statistics : dict
        The link's statistics of the drive (``Bridge.statistics()`` as plain values).
    samples : int
        States answered.
    """

    reason: str
    detail: str = ""
    statistics: dict[str, Any] = field(default_factory=dict)
    samples: int = 0


@dataclass(frozen=True)
class DrivePlan:
    """Everything the drive process needs (inherited through ``fork``, never pickled).

    Exactly one of ``prepared`` (open loop) and ``mca`` (closed loop) is given.
    """

    bridge: BridgeConfig
    scenario: str
    prepared: PreparedMotion | None = None
    mca: StreamingMca | None = None
    knob: Callable[[float], float | None] | None = None
    """``knob(t) -> raw``: the shared knob value (None: the value forwarded with the state)."""
    runner: RunnerConfig = field(default_factory=RunnerConfig)
    cpu_latency_us: int | None = None
    nice: int | None = -10
    """The drive process's nice value (a higher priority than the session's; kept if not
    permitted); None: unchanged."""


def _raise_priority(nice: int | None) -> str:
    """Run this process at ``nice`` (a lower value is a higher priority); say what it got.

    The loop needs little CPU but needs it on time; a lab PC also renders the visuals. A
    lower nice value than the session's needs the privilege (root or CAP_SYS_NICE); without it
    the process keeps its priority, and the recording says so.
    """
    if nice is None:
        return "unchanged (not asked)"
    try:
        os.setpriority(os.PRIO_PROCESS, 0, nice)
    except PermissionError:
        return f"unchanged, nice {os.getpriority(os.PRIO_PROCESS, 0)} (no permission for {nice})"
    return f"nice {nice}"


class _Outbox:
    """The child's way to the parent: an unbounded queue and a sender thread (never blocks)."""

    def __init__(self, conn) -> None:
        self.conn = conn
        self.queue: queue.SimpleQueue = queue.SimpleQueue()
        self._thread = threading.Thread(target=self._send, name="drive-outbox", daemon=True)
        self._thread.start()

    def put(self, item: tuple) -> None:
        self.queue.put(item)

    def _send(self) -> None:
        get, get_nowait, send = self.queue.get, self.queue.get_nowait, self.conn.send
        with contextlib.suppress(BrokenPipeError, OSError):  # the parent is gone
            while True:
                items = [get()]
                with contextlib.suppress(queue.Empty):
                    while len(items) < _BATCH:
                        items.append(get_nowait())
                samples = []
                for item in items:
                    if item is not None and item[0] == "sample":
                        samples.append(item[1])
                        continue
                    if samples:
                        send(("samples", samples))
                        samples = []
                    if item is None:
                        return
                    send(item)
                if samples:
                    send(("samples", samples))

    def close(self) -> None:
        """Send what is queued, then stop."""
        self.queue.put(None)
        self._thread.join(10.0)


class _Loop:
    """The drive in the child: start, answer every state, stop (state shared by the steps)."""

    def __init__(self, plan: DrivePlan, control, outbox: _Outbox, parent: int) -> None:
        self.plan, self.control, self.outbox, self.parent = plan, control, outbox, parent
        self.bridge: Bridge | None = None
        self.samples = 0
        self.upcoming = 0  # open loop: the motion's next event to copy
        self.stop_reason: DriveEnd | None = None

    # -- checks between states -------------------------------------------------------------

    def _should_stop(self) -> bool:
        if self.control.poll():
            message = self.control.recv()
            if message == "abort":
                self.stop_reason = DriveEnd("aborted", "aborted by the leader")
                return True
        if self.samples % _PARENT_CHECK == 0 and os.getppid() != self.parent:
            self.stop_reason = DriveEnd("parent_gone", "the session process ended")
            return True
        state = self.bridge.simulator_state
        if state in _STOPPED:
            faults = self.bridge.faults
            why = faults[-1].text if faults else "no fault reported"
            self.stop_reason = DriveEnd("not_following",
                                        f"simulator stopped following ({state.name}): {why}")
            return True
        return False

    def _knob(self, received) -> float:
        if self.plan.knob is None:
            return received.knob_raw
        raw = self.plan.knob(received.sample.t)
        return float("nan") if raw is None else raw

    def _emit(self, received, command: SimCommand, diagnostics, events) -> None:
        self.outbox.put(("sample", LiveSample(
            received.seq, received.sample, received.sent_ns, received.received_ns,
            received.received_wall_ns, self._knob(received), command, diagnostics,
            tuple(events))))
        self.samples += 1
        if self.samples % 10 == 0:
            link_events = self.bridge.drain_events()
            if link_events:
                self.outbox.put(("link_events", link_events))

    # -- the two loops ---------------------------------------------------------------------

    def open_loop(self) -> None:
        prepared, bridge = self.plan.prepared, self.bridge
        sim, events = prepared.sim, prepared.events
        while not self._should_stop() and (received := bridge.receive_vehicle()) is not None:
            k = received.seq
            if k >= sim.n:
                self.stop_reason = DriveEnd(
                    "link_error", f"the simulator sent vehicle state {k}; the motion of "
                    f"{prepared.condition} has {sim.n} samples (another manoeuvre?)")
                return
            command = sim.command(k)
            bridge.send_command(command, vehicle_seq=k)
            due = []
            while self.upcoming < len(events) and events[self.upcoming].t <= received.sample.t:
                due.append(events[self.upcoming])
                self.upcoming += 1
            self._emit(received, command, None, due)
            gc.collect(0)  # the young generation, between states (the runner does the same)

    def closed_loop(self) -> None:
        bridge = self.bridge
        state: dict[str, Any] = {}

        def arrivals():
            if self._should_stop():
                return None
            received = bridge.receive_vehicle()
            if received is None:
                return None
            state["received"] = received
            return received.sample, received.received_ns * 1e-9

        def sink(tick: TickRecord) -> None:
            received = state["received"]
            step = tick.step
            bridge.send_command(step.command, vehicle_seq=received.seq)
            diagnostics = dict(step.diagnostics)
            if tick.missed:
                diagnostics["step_ms"] = 1e3 * (tick.sent - tick.started)
                diagnostics["missed"] = True
            self._emit(received, step.command, diagnostics, step.events)

        run_driven(self.plan.mca, arrivals, sink, self.plan.runner)

    def run(self) -> DriveEnd:
        plan = self.plan
        with Bridge(plan.bridge) as bridge:
            self.bridge = bridge
            try:
                bridge.start(plan.scenario)
            except (BridgeError, BridgeTimeout) as error:
                return DriveEnd("refused", str(error))
            self.outbox.put(("started", bridge.local_port))
            try:
                with cpu_wakeup_latency(plan.cpu_latency_us):
                    if plan.prepared is not None:
                        with paused_gc():
                            self.open_loop()
                    else:
                        self.closed_loop()
            except BridgeTimeout as error:
                self.stop_reason = DriveEnd("link_timeout", f"simulator link timed out: {error}")
            except BridgeError as error:
                self.stop_reason = DriveEnd("link_error", f"simulator link failed: {error}")
            end = self.stop_reason
            if end is None and bridge.drive_finished:
                end = DriveEnd("finished")
            elif end is None:
                end = DriveEnd("link_error", f"the simulator stopped sending vehicle states after "
                               f"{self.samples} samples without finishing the drive")
            statistics = bridge.stop()
            link_events = bridge.drain_events()
            if link_events:
                self.outbox.put(("link_events", link_events))
        return DriveEnd(end.reason, end.detail, plain_values(statistics), self.samples)


def _child(plan: DrivePlan, conn, control, parent: int) -> None:
    """Run the drive process: freeze what it inherited, drive, report how it ended."""
    gc.freeze()  # nothing inherited is ever scanned: a collection here stays short
    # First the priority, then the threads: on Linux the nice value is per thread (a new
    # thread inherits its creator's), and a sender thread of lower priority that the scheduler
    # preempts while it holds the interpreter lock would stall the loop behind it.
    priority = _raise_priority(plan.nice)
    outbox = _Outbox(conn)
    outbox.put(("priority", priority))
    try:
        end = _Loop(plan, control, outbox, parent).run()
    except BaseException:
        end = DriveEnd("error", f"the drive process failed:\n{traceback.format_exc()}")
    outbox.put(("end", end))
    outbox.close()
    os._exit(0)  # no atexit handlers, no flushing (nor locking) of inherited buffers


class DriveProcess:
    """The parent's handle of one real-time drive (lifecycle: start, poll until end, close).

    The child is made with ``os.fork`` directly, not with :mod:`multiprocessing`'s process
    start-up: that closes ``sys.stdin`` in the child, which deadlocks when the console's input
    thread held stdin's lock at the fork (it always does, waiting for the leader's next line).

    Parameters
    ----------
    plan : DrivePlan
    """

    def __init__(self, plan: DrivePlan) -> None:
        if not hasattr(os, "fork"):
            raise SessionError("real-time drives run in a forked process (Linux); this system "
                               "cannot fork")
        context = multiprocessing.get_context("fork")
        self._conn, child_conn = context.Pipe(duplex=False)
        control_child, self._control = context.Pipe(duplex=False)
        parent = os.getpid()
        self._pid = os.fork()
        if self._pid == 0:  # the child: never returns
            try:
                self._conn.close()
                self._control.close()
                _child(plan, child_conn, control_child, parent)
            finally:
                os._exit(0)
        child_conn.close()
        control_child.close()
        self._status: int | None = None
        self.end: DriveEnd | None = None
        """How the drive ended, once the child said so (or died)."""

    def poll(self, timeout: float) -> list[tuple]:
        """Return the messages that arrived within ``timeout`` [s] (samples in batches).

        Messages: ``("priority", what the child got)``, ``("started", local_port)``,
        ``("samples", [LiveSample, ...])``,
        ``("link_events", [McaEvent, ...])``, ``("end", DriveEnd)``. A child that died
        without saying how ends the drive as ``error``.
        """
        messages: list[tuple] = []
        deadline = time.monotonic() + timeout
        while self.end is None:
            wait = max(0.0, deadline - time.monotonic()) if not messages else 0.0
            try:
                if not self._conn.poll(wait):
                    break
                message = self._conn.recv()
            except (EOFError, OSError):
                status = self._wait(1.0)
                self.end = DriveEnd("error", "the drive process ended without a word (exit "
                                    f"status {status})")
                messages.append(("end", self.end))
                break
            messages.append(message)
            if message[0] == "end":
                self.end = message[1]
        return messages

    def abort(self) -> None:
        """Ask the child to end the drive (it stops the simulator and reports the end)."""
        with contextlib.suppress(BrokenPipeError, OSError):
            self._control.send("abort")

    def _wait(self, timeout: float) -> int | None:
        """Reap the child within ``timeout`` [s]; return its wait status (None: still alive)."""
        deadline = time.monotonic() + timeout
        while self._status is None:
            pid, status = os.waitpid(self._pid, os.WNOHANG)
            if pid:
                self._status = status
                break
            if time.monotonic() >= deadline:
                break
            time.sleep(0.01)
        return self._status

    def close(self) -> None:
        """Wait for the child (killed if it does not end within 10 s)."""
        if self.end is None:
            self.abort()
        if self._wait(10.0) is None:
            os.kill(self._pid, signal.SIGKILL)
            self._wait(5.0)
        self._conn.close()
        self._control.close()


def plain_values(value: Any) -> Any:
    """Return a dataclass tree as JSON-ready dicts and lists (numpy scalars as numbers)."""
    if hasattr(value, "__dataclass_fields__"):
        return {name: plain_values(getattr(value, name)) for name in value.__dataclass_fields__}
    if isinstance(value, dict):
        return {str(k): plain_values(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [plain_values(v) for v in value]
    if hasattr(value, "item"):  # numpy scalars
        return value.item()
    return value
