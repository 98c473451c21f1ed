"""One drive of a session: started at the simulator, answered, recorded live, its quality told.

:func:`run_trial` starts the trial's drive at the simulator (``CONTROL START`` with the
trial's manoeuvre), marks the attempt running in study.db only once the simulator has
acknowledged it (a refused start starts no trial), and records every vehicle state with the
command that answered it:

* **real time** — the loop runs in a process of its own (:mod:`study.session.drive_process`):
  open loop, the command of the precomputed motion for each state
  (:class:`study.session.motions.PreparedMotion`, indexed by the state's sequence number =
  sample index); closed loop, a live MCA stepped once per state with the deadline counted from
  the state's arrival and the fallback when late (:func:`mca_runtime.realtime.runner.run_driven`).
  This process records what it hands over (:meth:`study.session._drive.Drive.live`: the cues
  and actuator states of a live command are computed here), talks to the leader and reads the
  knob; nothing it does can hold up the 100 Hz loop.
* **fast synthetic sessions** — the simulator runs in lockstep in this process: open loop in
  blocks of samples (:meth:`study.session._drive.Drive.sample_block`, the vehicle, command,
  cue and actuator messages the motion's pre-encoded ones wherever the values are bit for
  bit the same), closed loop through the runner's synchronous mode.

Every sample is written as it arrives with the crash-safe
:class:`ratings.recording.recorder.Recorder` (≤ 1 s chunks, fsync): ``/vehicle/motion`` as
received, ``/sim/command`` as sent, ``/sim/cues`` (full kinematics of the command, eq. 2.10,
2.17), ``/sim/actuators`` (inverse kinematics and the limit check), ``/rating/continuous``
(the knob at 100 Hz, CR trials), ``/mca/diagnostics`` (closed loop), and ``/trial/events``:
trial start/end, section enter/exit, SPR prompts, the MCA's supervision and deadline events,
the link's events, the knob's (gaps, re-synchronisations, ``knob_invalid``/``knob_valid``),
the drive's quality and the abort. When the car leaves a rated section of an SPR trial the
console asks for the section rating; after the drive, for the PR. Ratings go to the
recording and to study.db (corrections as new records that name the one they replace).

The drive ends early when the leader aborts it (reason asked), the simulator stops following
(HOLD after a limit fault, e-stop), or the link times out or fails: the partial recording is
finished and kept, and the outcome says how it ended; the session then asks the leader what
happens next. The quality of every drive (:class:`~study.session.quality.DriveQuality`) is
shown when it ends and stored in the recording and the journal.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from pathlib import Path

from mca_runtime.exceptions import BridgeError, BridgeTimeout
from mca_runtime.link.config import ReceivedVehicle
from mca_runtime.link.protocol import NO_SEQ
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
from study.session.drive_process import DriveEnd, DrivePlan, DriveProcess, plain_values
from study.session.motions import PreparedMotion
from study.session.quality import DriveQuality
from study.store.files import file_sha256
from study.store.layout import PROTOCOL_NAME
from study.store.records import TrialRecord
from study.store.states import AbortReason
from study.synthetic.participant import omi_channels

__all__ = ["TrialOutcome", "run_trial"]

_LOST = ("link_timeout", "link_error")  # drive ends that mean the link is gone


@dataclass(frozen=True)
class TrialOutcome:
    """How a drive ended.

    Attributes
    ----------
    started : bool
        The simulator acknowledged the start and the attempt ran (False: it refused or did
        not answer; no trial was started, ``detail`` says why).
    aborted : bool
    reason : str or None
        ``sickness``, ``technical`` or ``other`` when aborted.
    detail : str
        Why, in words.
    path : Path or None
        The recording (complete or partial); None if nothing started.
    sha256 : str
        Its sha256 after it was finished.
    simulator_lost : bool
        The link timed out or failed.
    quality : DriveQuality or None
        What the recording holds and lacks.
    trial : TrialRecord or None
        The attempt as it ran (``running`` in the store until the caller completes or
        aborts it).
    """

    started: bool
    aborted: bool = False
    reason: str | None = None
    detail: str = ""
    path: Path | None = None
    sha256: str = ""
    simulator_lost: bool = False
    quality: DriveQuality | None = None
    trial: TrialRecord | None = None


def run_trial(ctx: TrialContext) -> TrialOutcome:
    """Start the trial's drive at the simulator, drive it, and return how it ended.

    ``ctx.trial`` is the planned attempt; it is started in the store once the simulator has
    acknowledged the drive. The caller completes or aborts it with the returned file and
    sha256.

    Raises
    ------
    RecordingExistsError
        The attempt's recording exists already (it is never overwritten).
    """
    return _fast(ctx) if ctx.fast else _realtime(ctx)


# -- real time: the loop in its own process -----------------------------------------------------


def _realtime(ctx: TrialContext) -> TrialOutcome:
    plan = DrivePlan(bridge=ctx.link, scenario=ctx.trial.manoeuvre, prepared=ctx.prepared,
                     mca=ctx.mca, knob=ctx.drive_knob, runner=RunnerConfig(),
                     cpu_latency_us=ctx.cpu_latency_us)
    process = DriveProcess(plan)
    try:
        arrived: list[tuple] = []
        while not any(kind in ("started", "end") for kind, _ in arrived):
            arrived.extend(process.poll(1.0))
        first = next(i for i, (kind, _) in enumerate(arrived) if kind in ("started", "end"))
        if arrived[first][0] == "end":  # refused (or failed) before anything was driven
            return TrialOutcome(False, detail=arrived[first][1].detail)
        priority = next((value for kind, value in arrived if kind == "priority"), "unknown")
        ctx = replace(_started(ctx), drive_priority=priority)
        with _recorder(ctx) as recorder:
            drive = Drive(ctx, recorder)
            _rate_in_advance(ctx, drive)
            end = _monitor(process, drive, arrived[first + 1:])
            outcome = _finish(ctx, drive, end.reason, end.detail, end.statistics)
    finally:
        process.close()
    return _hashed(outcome)


def _monitor(process: DriveProcess, drive: Drive, backlog: list[tuple]) -> DriveEnd:
    """Record what the drive process hands over until it ends; pass the leader's abort on.

    ``backlog``: what arrived before the recording was open (the loop never waits for it).
    """
    aborting = False
    while True:
        for kind, payload in [*backlog, *process.poll(0.02)]:
            if kind == "samples":
                for sample in payload:
                    drive.live(sample)
            elif kind == "link_events":
                drive.link_events(payload)
            elif kind == "end":
                drive.flush_events()
                return payload
        backlog = []
        if drive.abort_requested and not aborting:
            process.abort()
            aborting = True
        drive.interact(drive.t)  # the status line and the keys also while no state arrives


def _rate_in_advance(ctx: TrialContext, drive: Drive) -> None:
    """Open loop, synthetic participant: form the whole drive's rating from its known OMI.

    The motion is precomputed, so the rating the synthetic knob turns is known before the
    drive (:meth:`~study.synthetic.participant.SyntheticTrial.rate_in_advance`); in closed
    loop the rater observes each state as it is driven instead.
    """
    if ctx.rater is not None and ctx.prepared is not None:
        raw = ctx.rater.rate_in_advance(omi_channels(ctx.vehicle.f, ctx.vehicle.omega,
                                                     ctx.prepared.cue_f, ctx.prepared.cue_omega))
        drive.event(0.0, "synthetic_knob_planned", samples=int(raw.size))


# -- fast synthetic sessions: lockstep in this process ------------------------------------------


def _fast(ctx: TrialContext) -> TrialOutcome:
    block = ctx.lockstep_block if ctx.prepared is not None else 1
    try:
        ctx.bridge.start(ctx.trial.manoeuvre, block=block)
    except (BridgeError, BridgeTimeout) as error:
        return TrialOutcome(False, detail=str(error))
    ctx = _started(ctx)
    with _recorder(ctx) as recorder, cpu_wakeup_latency(ctx.cpu_latency_us):
        drive = Drive(ctx, recorder)
        outcome = _fast_drive(ctx, drive)
    return _hashed(outcome)


def _fast_drive(ctx: TrialContext, drive: Drive) -> TrialOutcome:
    bridge = ctx.bridge
    _rate_in_advance(ctx, drive)
    end, detail, statistics = "finished", "", {}
    try:
        try:
            if ctx.prepared is not None and bridge.block > 1:
                _open_loop_blocks(drive, ctx.prepared)
            elif ctx.prepared is not None:
                _open_loop_samples(drive, ctx.prepared)
            else:
                _closed_loop(drive, ctx.mca)
        finally:
            drive.close_bar()
            statistics = plain_values(bridge.stop()) if bridge.running else {}
        if drive.abort_requested:
            end = "aborted"
        elif not bridge.drive_finished:
            end, detail = "link_error", ("the simulator stopped sending vehicle states after "
                                         f"{drive.samples} samples without finishing the drive")
    except DriveAbortError as stop:
        end, detail = "not_following", stop.detail
    except BridgeTimeout as error:
        end, detail = "link_timeout", f"simulator link timed out: {error}"
    except BridgeError as error:
        end, detail = "link_error", f"simulator link failed: {error}"
    return _finish(ctx, drive, end, detail, statistics)


def _open_loop_blocks(drive: Drive, prepared: PreparedMotion) -> None:
    """Play the motion in a fast session: blocks of samples in, command blocks out."""
    bridge, sim = drive.ctx.bridge, prepared.sim
    while not drive.abort_requested and (block := bridge.receive_block()) is not None:
        k = block.seq
        if k + block.n > sim.n:
            raise DriveAbortError(AbortReason.TECHNICAL,
                                  f"the simulator sent vehicle states {k}-{k + block.n - 1}; "
                                  f"the motion of {prepared.condition} has {sim.n} samples "
                                  "(another manoeuvre?)")
        n, actions = drive.keys(block.records["t"])
        bridge.send_commands(sim.t[k:k + n], sim.pos[k:k + n], sim.vel[k:k + n],
                             sim.acc[k:k + n], vehicle_seq=k)
        drive.sample_block(block, n, prepared, actions)


def _open_loop_samples(drive: Drive, prepared: PreparedMotion) -> None:
    """Play the motion one sample per datagram (a lockstep simulator without blocks)."""
    bridge, sim, events = drive.ctx.bridge, prepared.sim, prepared.events
    while not drive.abort_requested and (received := bridge.receive_vehicle()) is not None:
        k = received.seq
        if k >= sim.n:
            raise DriveAbortError(AbortReason.TECHNICAL,
                                  f"the simulator sent vehicle state {k}; the motion of "
                                  f"{prepared.condition} has {sim.n} samples (another "
                                  "manoeuvre?)")
        command = sim.command(k)
        bridge.send_command(command, vehicle_seq=k)
        while drive.upcoming < len(events) and events[drive.upcoming].t <= received.sample.t:
            drive.mca_events([events[drive.upcoming]])
            drive.upcoming += 1
        drive.sample(received, command, prepared.cue_f[k], prepared.cue_omega[k],
                     prepared.actuators.sample(k), bool(prepared.in_limits[k]), None)


class _VehicleFeed:
    """The runner's source in lockstep: every vehicle state, in order."""

    def __init__(self, drive: Drive) -> None:
        self.drive = drive
        self.received: ReceivedVehicle | None = None

    def __call__(self):
        if self.drive.abort_requested:
            return None
        self.received = self.drive.ctx.bridge.receive_vehicle()
        return None if self.received is None else self.received.sample


def _closed_loop(drive: Drive, mca: StreamingMca) -> None:
    ctx = drive.ctx
    feed = _VehicleFeed(drive)
    definition = ctx.definition

    def sink(tick: TickRecord) -> None:
        command = tick.step.command
        ctx.bridge.send_command(command)
        pos, vel, acc = command.pos, command.vel, command.acc
        f, omega = cues_sample(definition, pos, vel, acc)
        states = actuator_sample(definition, pos, vel, acc)
        check = check_sample(definition, pos, vel, acc, states)
        drive.mca_events(list(tick.step.events))
        drive.sample(feed.received, command, f, omega, states, check.in_limits,
                     dict(tick.step.diagnostics))

    run_loop(mca, feed, sink, RunnerConfig(realtime=False))


# -- both ---------------------------------------------------------------------------------------


def _started(ctx: TrialContext) -> TrialContext:
    """Mark the attempt running (the simulator acknowledged its drive) and announce it."""
    trial = ctx.study.start_trial(ctx.trial.participant, ctx.trial.index)
    ctx.console.trial_header(ctx.position, ctx.total, trial.code, kind=trial.kind,
                             attempt=trial.attempt, loop=trial.loop, ratings=trial.ratings,
                             duration_s=ctx.vehicle.duration)
    return replace(ctx, trial=trial)


def _recorder(ctx: TrialContext) -> Recorder:
    path = ctx.study.recording_path(ctx.trial).absolute()
    path.parent.mkdir(parents=True, exist_ok=True)
    return Recorder(path, _metadata(ctx),
                    attachments=[Attachment.from_file(ctx.study.directory / PROTOCOL_NAME)],
                    knob_calibration=ctx.study.protocol.knob,
                    writer_thread=not ctx.fast)


def _metadata(ctx: TrialContext) -> TrialMetadata:
    trial = ctx.trial
    extra = {"phase": trial.phase, "kind": trial.kind, "attempt": str(trial.attempt),
             "loop": trial.loop, "manoeuvre": trial.manoeuvre,
             "mca": ctx.study.protocol.condition(trial.condition).mca,
             "link": "udp lockstep" if ctx.fast else "udp real time (drive process)"}
    if ctx.cpu_latency_us is not None:
        extra["cpu_latency_us"] = str(ctx.cpu_latency_us)
    if ctx.drive_priority:
        extra["drive_process_priority"] = ctx.drive_priority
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


def _finish(ctx: TrialContext, drive: Drive, end: str, detail: str,
            statistics: dict) -> TrialOutcome:
    """Close a drive however it ended: ratings after a full drive, the abort otherwise."""
    drive.close_bar()
    path = drive.rec.path
    if statistics:
        drive.event(drive.t, "bridge_statistics", **statistics)
    # States lost at the end of a finished drive are missing; after an abort, the states the
    # simulator still sent are not part of the drive.
    sent = statistics.get("vehicle", {}).get("last_seq", NO_SEQ) if statistics else NO_SEQ
    quality = drive.quality(None if sent == NO_SEQ or end != "finished" else sent)
    try:
        if end == "aborted":
            drive.flush_events()
            reason = ctx.console.ask_abort_reason(ctx.trial.code)
            raise DriveAbortError(reason, f"aborted by the leader ({reason})")
        if end != "finished":
            raise DriveAbortError(AbortReason.TECHNICAL, detail, lost=end in _LOST)
    except DriveAbortError as stop:
        return _aborted(drive, stop.reason, stop.detail, path, stop.lost, quality)
    for section in ctx.console.open_sections():  # announced while driving, not yet answered
        ctx.console.ask_section(ctx.trial.code, section, drive.section_name(section),
                                lambda value, s=section: drive.record_section(s, value))
    if drive.section:  # the drive ended inside a section: it is left now
        drive.exit_section(drive.section, drive.t, drive.station, final=True)
    _tell_quality(ctx, drive, quality)
    if "PR" in ctx.trial.ratings:
        ctx.console.ask_posthoc(ctx.trial.code, drive.record_posthoc)
    drive.event(drive.t, "trial_end")
    drive.flush_events()
    return TrialOutcome(True, path=path, quality=quality, trial=ctx.trial)


def _tell_quality(ctx: TrialContext, drive: Drive, quality: DriveQuality) -> None:
    drive.event(drive.t, "drive_quality", **quality.to_json())
    ctx.console.say(f"[{ctx.trial.code}] drive quality: {quality.line()}")


def _aborted(drive: Drive, reason: str, detail: str, path: Path, lost: bool,
             quality: DriveQuality) -> TrialOutcome:
    drive.event(drive.t, "abort", reason=reason, note=detail)
    drive.event(drive.t, "drive_quality", **quality.to_json())
    try:
        drive.flush_events()
    except BridgeError:
        drive.rec.write(EVENTS, event_message(drive.t, "abort", {"reason": reason,
                                                                  "note": detail}))
    drive.ctx.console.say(f"[{drive.code}] aborted: {detail}")
    return TrialOutcome(True, True, reason, detail, path, "", lost, quality, drive.ctx.trial)


def _hashed(outcome: TrialOutcome) -> TrialOutcome:
    return replace(outcome, sha256=file_sha256(outcome.path))
