"""One drive of a session: motion to the simulator over the bridge, everything recorded live.

:func:`run_trial` takes the drive the session started on the simulator (``CONTROL START``
with the trial's manoeuvre, :class:`mca_runtime.link.bridge.Bridge`) and answers every vehicle
state it sends back with a command:

* **open loop** — the command of the precomputed motion for that sample
  (:class:`study.session.motions.PreparedMotion`, indexed by the vehicle state's sequence number
  = sample index). No MCA steps during the drive, so there is no ``/mca/diagnostics``: the
  diagnostics of the computation are in the motion file the recording names
  (metadata ``motion_file``, ``motion_sha256``); the MCA's events are copied at their times.
  In a fast session the simulator sends blocks of samples (lockstep blocks): each block is
  answered with one command block and recorded with arrays
  (:meth:`study.session._drive.Drive.sample_block`: the same messages, events and console
  interaction as sample by sample, in segments cut at section changes, typed keys and second
  boundaries); the vehicle, command, cue and actuator messages are the motion's pre-encoded
  ones wherever the values are bit for bit the same
  (:attr:`study.session.motions.PreparedMotion.telemetry`);
* **closed loop** — a live MCA stepped by the 100 Hz runner
  (:func:`mca_runtime.realtime.runner.run`; real time with the deadline fallback, or synchronous in
  a fast synthetic session, where the simulator runs in lockstep).

Every sample is written as it arrives with the crash-safe
:class:`ratings.recording.recorder.Recorder` (≤ 1 s chunks, fsync): ``/vehicle/motion`` as
received, ``/sim/command`` as sent, ``/sim/cues`` (full kinematics of the command, eq. 2.10, 2.17),
``/sim/actuators`` (inverse kinematics and the limit check), ``/rating/continuous`` (the knob at
100 Hz, CR trials), ``/mca/diagnostics`` (closed loop),
and ``/trial/events``: trial start/end, section enter/exit (from the vehicle state's section
id), SPR prompts, the MCA's supervision and deadline events, the bridge's link and simulator
events, knob datagram gaps and the abort. When the car leaves a rated section of an SPR trial
the console asks for the section rating; after the drive, for the PR. Ratings go to the
recording and to study.db (corrections as new records that name the one they replace).

The drive ends early when the leader presses the abort key (reason asked), when the
simulator stops following (HOLD after a limit fault, e-stop), or when the link times out
(``BridgeTimeout``): the partial recording is finished and kept.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from mca_runtime.exceptions import BridgeError, BridgeTimeout
from mca_runtime.link.config import ReceivedVehicle
from mca_runtime.mca import StreamingMca
from mca_runtime.process_tuning import cpu_wakeup_latency
from mca_runtime.realtime.runner import RunnerConfig, TickRecord
from mca_runtime.realtime.runner import run as run_loop
from mca_runtime.simulator.actuators import actuator_sample
from mca_runtime.simulator.kinematics import cues_sample
from mca_runtime.simulator.workspace import check_sample
from ratings.recording.messages import event_message
from ratings.recording.metadata import MCA_CONFIG, Attachment, TrialMetadata, mca_config_extra
from ratings.recording.recorder import Recorder
from ratings.recording.topics import EVENTS
from study.session._drive import Drive, DriveAbortError
from study.session.context import TrialContext
from study.session.motions import PreparedMotion
from study.store.files import file_sha256
from study.store.layout import PROTOCOL_NAME
from study.store.states import AbortReason
from study.synthetic.participant import omi_channels

__all__ = ["TrialOutcome", "run_trial"]


@dataclass(frozen=True)
class TrialOutcome:
    """How a drive ended.

    Attributes
    ----------
    aborted : bool
    reason : str or None
        ``sickness``, ``technical`` or ``other`` when aborted.
    detail : str
        Why, in words.
    path : Path
        The recording (complete or partial).
    sha256 : str
        Its sha256 after it was finished.
    simulator_lost : bool
        The link timed out: the session cannot go on now.
    """

    aborted: bool
    reason: str | None
    detail: str
    path: Path
    sha256: str
    simulator_lost: bool = False


# -- the two loops -------------------------------------------------------------------------------


def _open_loop(drive: Drive, prepared: PreparedMotion) -> None:
    bridge = drive.ctx.bridge
    sim, states = prepared.sim, prepared.actuators
    events = prepared.events
    while not drive.abort_requested and (received := bridge.receive_vehicle()) is not None:
        k = received.seq
        _check_index(prepared, k, 1)
        command = sim.command(k)
        bridge.send_command(command, vehicle_seq=k)
        while drive.upcoming < len(events) and events[drive.upcoming].t <= received.sample.t:
            drive.mca_events([events[drive.upcoming]])
            drive.upcoming += 1
        drive.sample(received, command, prepared.cue_f[k], prepared.cue_omega[k],
                     states.sample(k), bool(prepared.in_limits[k]), None)


def _open_loop_blocks(drive: Drive, prepared: PreparedMotion) -> None:
    """Play the motion in a fast session: blocks of samples in, command blocks out."""
    bridge, sim = drive.ctx.bridge, prepared.sim
    while not drive.abort_requested and (block := bridge.receive_block()) is not None:
        k = block.seq
        _check_index(prepared, k, block.n)
        n, actions = drive.keys(block.records["t"])
        bridge.send_commands(sim.t[k:k + n], sim.pos[k:k + n], sim.vel[k:k + n],
                             sim.acc[k:k + n], vehicle_seq=k)
        drive.sample_block(block, n, prepared, actions)


def _check_index(prepared: PreparedMotion, k: int, n: int) -> None:
    if k + n > prepared.sim.n:
        last = "" if n == 1 else f"-{k + n - 1}"
        raise DriveAbortError(AbortReason.TECHNICAL,
                              f"the simulator sent vehicle state {k}{last}; the "
                              f"motion of {prepared.condition} has {prepared.sim.n} samples "
                              "(another manoeuvre?)")


class _VehicleFeed:
    """The runner's source: every vehicle state in lockstep, the newest one in real time."""

    def __init__(self, drive: Drive, lockstep: bool) -> None:
        self.drive, self.lockstep = drive, lockstep
        self.bridge = drive.ctx.bridge
        self.received: ReceivedVehicle | None = None
        self.fresh = False

    def __call__(self):
        if self.drive.abort_requested:
            return None
        bridge = self.bridge
        if self.lockstep or self.received is None:
            received = bridge.receive_vehicle()
        else:
            received = bridge.latest_vehicle_sample()
            if bridge.drive_finished and received is self.received:
                received = None
        if received is None:
            return None
        self.fresh = self.received is None or received.seq != self.received.seq
        self.received = received
        return received.sample


def _closed_loop(drive: Drive, mca: StreamingMca) -> None:
    ctx = drive.ctx
    feed = _VehicleFeed(drive, lockstep=ctx.fast)
    definition = ctx.definition

    def sink(tick: TickRecord) -> None:
        step = tick.step
        command = step.command
        ctx.bridge.send_command(command)
        received = feed.received
        if not feed.fresh:
            drive.event(received.sample.t, "vehicle_state_repeated", seq=received.seq,
                        tick=tick.tick)
            return
        pos, vel, acc = command.pos, command.vel, command.acc
        f, omega = cues_sample(definition, pos, vel, acc)
        states = actuator_sample(definition, pos, vel, acc)
        check = check_sample(definition, pos, vel, acc, states)
        drive.mca_events(list(step.events))
        diagnostics = dict(step.diagnostics)
        if diagnostics.get("step_ms") is None:  # the deadline was missed: fallback sent
            diagnostics["step_ms"] = 1e3 * (tick.sent - tick.started)
            diagnostics["missed"] = True
        drive.sample(received, command, f, omega, states, check.in_limits, diagnostics)

    run_loop(mca, feed, sink, RunnerConfig(realtime=not ctx.fast))


# -- the drive ------------------------------------------------------------------------------------


def _metadata(ctx: TrialContext) -> TrialMetadata:
    trial = ctx.trial
    extra = {"phase": trial.phase, "kind": trial.kind, "attempt": str(trial.attempt),
             "loop": trial.loop, "manoeuvre": trial.manoeuvre,
             "mca": ctx.study.protocol.condition(trial.condition).mca,
             "link": "udp lockstep" if ctx.fast else "udp real time"}
    if ctx.cpu_latency_us is not None:
        extra["cpu_latency_us"] = str(ctx.cpu_latency_us)
    if ctx.prepared is not None:
        extra |= {"motion_file": str(ctx.prepared.source.relative_to(ctx.study.directory)
                                     if ctx.prepared.source.is_relative_to(ctx.study.directory)
                                     else ctx.prepared.source),
                  "motion_sha256": ctx.prepared.sha256}
    extra |= mca_config_extra(ctx.mca) if ctx.mca is not None else \
        {MCA_CONFIG: ctx.prepared.mca_config} if ctx.prepared and ctx.prepared.mca_config else {}
    return TrialMetadata(
        study=ctx.study.protocol.study_id, participant=trial.participant, session=1,
        trial_index=trial.index, condition=trial.condition, blinded_code=trial.code,
        repetition=trial.repetition, protocol_sha256=ctx.study.protocol.sha256,
        simulator_sha256=ctx.definition.sha256, synthetic=ctx.synthetic, extra=extra)


def run_trial(ctx: TrialContext) -> TrialOutcome:
    """Drive one trial (module docstring) and return how it ended.

    The trial must be ``running`` in the store; the caller completes or aborts it there with
    the returned file and sha256.

    Raises
    ------
    RecordingExistsError
        The attempt's recording exists already (it is never overwritten).
    """
    trial = ctx.trial
    path = ctx.study.recording_path(trial).absolute()
    path.parent.mkdir(parents=True, exist_ok=True)
    recorder = Recorder(path, _metadata(ctx),
                        attachments=[Attachment.from_file(ctx.study.directory / PROTOCOL_NAME)],
                        knob_calibration=ctx.study.protocol.knob,
                        writer_thread=not ctx.fast)
    ctx.console.trial_header(ctx.position, ctx.total, trial.code, kind=trial.kind,
                             attempt=trial.attempt, loop=trial.loop, ratings=trial.ratings,
                             duration_s=ctx.vehicle.duration)
    with recorder, cpu_wakeup_latency(ctx.cpu_latency_us):
        drive = Drive(ctx, recorder)
        outcome = _drive(ctx, drive)
    return TrialOutcome(outcome.aborted, outcome.reason, outcome.detail, path,
                        file_sha256(path), outcome.simulator_lost)


def _drive(ctx: TrialContext, drive: Drive) -> TrialOutcome:
    bridge = ctx.bridge
    path = drive.rec.path
    if ctx.rater is not None and ctx.prepared is not None:
        raw = ctx.rater.rate_in_advance(omi_channels(ctx.vehicle.f, ctx.vehicle.omega,
                                                     ctx.prepared.cue_f, ctx.prepared.cue_omega))
        drive.event(0.0, "synthetic_knob_planned", samples=int(raw.size))
    try:
        try:
            if ctx.prepared is not None and bridge.block > 1:
                _open_loop_blocks(drive, ctx.prepared)
            elif ctx.prepared is not None:
                _open_loop(drive, ctx.prepared)
            else:
                _closed_loop(drive, ctx.mca)
        finally:
            drive.close_bar()
            statistics = bridge.stop() if bridge.running else None
        if statistics is not None:
            drive.event(drive.t, "bridge_statistics", **_plain(statistics))
        if drive.abort_requested:
            drive.flush_events()
            reason = ctx.console.ask_abort_reason(ctx.trial.code)
            raise DriveAbortError(reason, f"aborted by the leader ({reason})")
        if not bridge.drive_finished:
            raise DriveAbortError(AbortReason.TECHNICAL,
                                  "the simulator stopped sending vehicle states after "
                                  f"{drive.samples} samples without finishing the drive")
    except DriveAbortError as stop:
        return _aborted(drive, stop.reason, stop.detail, path, stop.lost)
    except BridgeTimeout as error:
        return _aborted(drive, AbortReason.TECHNICAL, f"simulator link timed out: {error}", path,
                        True)
    except BridgeError as error:
        return _aborted(drive, AbortReason.TECHNICAL, f"simulator link failed: {error}", path, True)
    for section in ctx.console.open_sections():  # announced while driving, not yet answered
        ctx.console.ask_section(ctx.trial.code, section, drive.section_name(section),
                                lambda value, s=section: drive.record_section(s, value))
    if drive.section:  # the drive ended inside a section: it is left now
        drive.exit_section(drive.section, drive.t, drive.station, final=True)
    if "PR" in ctx.trial.ratings:
        ctx.console.ask_posthoc(ctx.trial.code, drive.record_posthoc)
    drive.event(drive.t, "trial_end")
    drive.flush_events()
    return TrialOutcome(False, None, "", path, "")


def _aborted(drive: Drive, reason: str, detail: str, path: Path, lost: bool) -> TrialOutcome:
    drive.event(drive.t, "abort", reason=reason, note=detail)
    try:
        drive.flush_events()
    except BridgeError:
        drive.rec.write(EVENTS, event_message(drive.t, "abort", {"reason": reason,
                                                                  "note": detail}))
    drive.ctx.console.say(f"[{drive.code}] aborted: {detail}")
    return TrialOutcome(True, reason, detail, path, "", lost)


def _plain(value: Any) -> Any:
    """Return a dataclass tree as JSON-ready dicts and lists."""
    if hasattr(value, "__dataclass_fields__"):
        return {name: _plain(getattr(value, name)) for name in value.__dataclass_fields__}
    if isinstance(value, dict):
        return {str(k): _plain(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_plain(v) for v in value]
    if isinstance(value, np.generic):
        return value.item()
    return value

