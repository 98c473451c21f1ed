"""Running a participant's session: the plan, trial by trial, with the leader in control.

:class:`Session` runs what is left of a participant's stored plan (thesis ch. 6.4.2, 7.3,
8.5.5) in one process that holds the participant's session lock (:mod:`.lock`: a second
``run`` or ``resume`` is refused with the holder's PID). Before each drive the leader says
when (:meth:`Console.ask_start`: Enter, or the protocol's countdown); the drive runs
(:func:`study.session.trial.run_trial`) and its quality is shown; the PR is asked after each
drive, the SPR at each rated section exit; breaks are held with a countdown the leader can
skip or extend, and an interrupted break resumes with the time that was left. The training
is judged by the leader with its evidence (the CR of the training drives, r between them
where it is defined) and driven again when it was inconsistent, up to the protocol's
maximum.

**Nothing is dropped in silence.** Every abort shows its reason and attempt k of the
protocol's maximum; then the leader chooses what follows — repeat now, repeat later in the
session, mark the trial missing (with a reason), or pause — also when the attempts are used
up and when the trial was interrupted by a crash. A drive whose data quality is past the
protocol's thresholds is proposed for repetition. Every choice is journalled in study.db.

Every state change is committed to study.db before the next step
(:class:`study.store.folder.Study`), so a session interrupted in any way — Ctrl-C, a crash,
kill -9, a power cut — continues with :meth:`Session.run` ``(resume=True)`` from the first
unfinished trial: a trial found running is repeated as a new attempt per the protocol's policy
(its partial recording stays under its attempt's name and is journalled with its sha256), an
owed break or training judgement is held first; no trial runs twice, none is left out.

Ends of a session (:class:`~study.store.states.SessionEnd`): every trial done or decided
(``completed``); the participant dropped out (abort for motion sickness); the leader paused
(``paused``); the simulator refused a drive (``simulator_lost``: resume when it is back).

Simulator: real-time drives run in a process of their own, which opens its own end of the
link to ``sim_port`` (a simulator or ``cuelab sim emulate``); a synthetic session without
``sim_port`` starts its own emulator. A fast synthetic session runs the emulator in lockstep
in this process and waits for no wall clock (breaks are journalled, not waited); a session
with a real participant always runs in real time. Open-loop motions are computed once per
study and condition (:mod:`study.session.preparation`, ``cuelab study prepare``).
"""

from __future__ import annotations

import shutil
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, TextIO

from mca_runtime.emulator.config import EmulatorConfig
from mca_runtime.emulator.server import Emulator
from mca_runtime.exceptions import McaRuntimeError
from mca_runtime.link.bridge import Bridge
from mca_runtime.link.config import BridgeConfig
from mca_runtime.link.protocol import DEFAULT_PORT
from mca_runtime.mca import StreamingMca, make_mca
from mca_runtime.motion import SAMPLE_TIME, VehicleMotion
from mca_runtime.process_tuning import request_refusal
from mca_runtime.simulator.definition import SimulatorDefinition, load_simulator
from ratings.inputs.knob.keyboard import KeyboardKnobSource
from ratings.inputs.knob.linux_input import LinuxInputKnobSource
from ratings.inputs.knob.shared import KnobReader
from ratings.inputs.knob.synthetic import SyntheticKnobSource
from ratings.inputs.knob.udp import UdpKnobSource
from ratings.recording.reader import read_recording
from ratings.recording.size import estimated_trial_bytes
from ratings.recording.topics import CONTINUOUS
from study.console.terminal import Console, ConsoleInput, TerminalInput
from study.exceptions import (
    SessionError,
    StoreError,
    StoreLostError,
    TrainingRepeatLimitError,
)
from study.protocol.mca_params import mca_params
from study.session.context import TrialContext
from study.session.emulator_process import EmulatorProcess
from study.session.lock import SessionLock
from study.session.motions import PreparedMotion
from study.session.preparation import estimate_s, preparation_jobs, prepare_job
from study.session.training import training_evidence
from study.session.trial import TrialOutcome, run_trial
from study.store.files import file_sha256
from study.store.folder import Study
from study.store.layout import PROTOCOL_NAME
from study.store.records import TrialRecord
from study.store.states import AbortReason, ParticipantStatus, SessionEnd, TrialStatus
from study.synthetic.leader import SyntheticInput
from study.synthetic.participant import PlantedParameters, SyntheticTrial

__all__ = ["KNOB_INPUTS", "Session", "SessionOptions", "SessionResult", "run_session"]

KNOB_INPUTS = ("keyboard", "udp:PORT", "evdev:/dev/input/eventN[:AXIS]")
"""``--knob`` values; without it the value the driving simulation forwards is used."""


@dataclass(frozen=True)
class SessionOptions:
    """How a session runs (validated as a whole when the session opens)."""

    synthetic: bool = False
    """Run a synthetic participant (required for them, refused for real participants)."""
    fast: bool = False
    """Synthetic only: lockstep simulator, no wall-clock waits (breaks journalled)."""
    simulator: str = "dim"
    """Simulator definition (shipped name or file)."""
    sim_port: int | None = None
    """UDP port of a running simulator / emulator on 127.0.0.1; None: a synthetic session
    starts its own emulator, a real one uses the standard port 47300."""
    knob: str | None = None
    """The CR knob: ``keyboard``, ``udp:PORT`` (docs/knob-udp.md) or
    ``evdev:/dev/input/eventN[:AXIS]``; None: the value the driving simulation forwards with
    each vehicle state."""
    leader: str = ""
    """Name of the experiment leader typing the ratings (provenance ``leader:NAME``)."""
    progress: bool = True
    """Show progress bars (motion computation; the drives of fast sessions) on stderr."""
    live_interval_s: float = 1.0
    """Real-time sessions: wall time between two live status lines [s]."""
    vehicle_timeout_ms: float | None = None
    """Real time: no vehicle state this long is a technical failure [ms]; None: the
    protocol's ``[link] vehicle_timeout_ms`` (default 200)."""
    cpu_latency_us: int | None = None
    """Real-time sessions: hold a CPU wake-up latency request of this many µs during every
    drive (:mod:`mca_runtime.process_tuning`; 0: idle CPUs poll instead of halting, so that the
    100 Hz loop wakes on time); None: no request. Needs write access to
    ``/dev/cpu_dma_latency`` (root)."""
    emulator_process: bool | None = None
    """Serve the session's own emulator from a child process (the other CPU core) instead of
    a thread of this one; None: in real time yes, in fast sessions no."""
    lockstep_block: int = 100
    """Fast open-loop drives: samples per datagram (100: one second, the chunk of the
    recording, ``benchmarks/session_bench.py`` compares block sizes; 1: one sample at a
    time, for a lockstep simulator without block messages)."""
    load_manoeuvre: Callable[[str], VehicleMotion] | None = None
    """Loads a manoeuvre by name (default :func:`mca_runtime.manoeuvres.catalogue.load_manoeuvre`);
    the emulator started by the session uses the same."""

    def __post_init__(self) -> None:
        problems = []
        if self.fast and not self.synthetic:
            problems.append("fast: only synthetic sessions run faster than real time "
                            "(a real participant drives in real time)")
        if self.sim_port is not None and not (isinstance(self.sim_port, int)
                                              and 0 < self.sim_port < 65536):
            problems.append(f"sim_port: expected a UDP port 1-65535, found {self.sim_port!r}")
        if self.knob is not None:
            problems.extend(_knob_problems(self.knob, self.synthetic, self.fast))
        if not (isinstance(self.lockstep_block, int) and 1 <= self.lockstep_block <= 256):
            problems.append(f"lockstep_block: expected 1-256 samples, found "
                            f"{self.lockstep_block!r}")
        if self.vehicle_timeout_ms is not None and not 20 <= self.vehicle_timeout_ms <= 10_000:
            problems.append("vehicle_timeout_ms: expected 20-10000 ms, found "
                            f"{self.vehicle_timeout_ms!r}")
        if self.cpu_latency_us is not None:
            problems.extend(_latency_problems(self.cpu_latency_us, self.fast))
        if problems:
            raise SessionError("session options: " + "; ".join(problems))


def _knob_problems(knob: str, synthetic: bool, fast: bool) -> list[str]:
    if synthetic and fast:
        return [f"knob: a fast synthetic session turns a synthetic knob, found {knob!r}"]
    kind, _, rest = knob.partition(":")
    if kind == "keyboard" and not rest:
        return []
    if kind == "udp":
        if rest.isdigit() and 0 < int(rest) < 65536:
            return []
        return [f"knob: expected udp:PORT with a port 1-65535, found {knob!r}"]
    if kind == "evdev" and rest.startswith("/"):
        return []
    return [f"knob: expected one of {', '.join(KNOB_INPUTS)}, found {knob!r}"]


def _latency_problems(limit_us: int, fast: bool) -> list[str]:
    if fast:
        return [f"cpu_latency_us: a fast session never waits for the clock, found {limit_us}"]
    if not (isinstance(limit_us, int) and limit_us >= 0):
        return [f"cpu_latency_us: expected an integer >= 0 µs, found {limit_us!r}"]
    refusal = request_refusal()
    return [] if refusal is None else [f"cpu_latency_us: {refusal}"]


@dataclass(frozen=True)
class SessionResult:
    """What one run of a session did.

    Attributes
    ----------
    participant : str
    status : str
        The participant's status afterwards (``completed``, ``dropped_out``, ``active``).
    stopped : SessionEnd
        Why the run ended.
    attempts : tuple of TrialRecord
        The attempts run now, as they ended.
    wall_s : float
        Wall time of the run [s].
    """

    participant: str
    status: str
    stopped: str
    attempts: tuple[TrialRecord, ...] = field(default_factory=tuple)
    wall_s: float = 0.0


def _loader(options: SessionOptions) -> Callable[[str], VehicleMotion]:
    if options.load_manoeuvre is not None:
        return options.load_manoeuvre
    from mca_runtime.manoeuvres.catalogue import load_manoeuvre

    return load_manoeuvre


class Session:
    """One participant's session on an open study (lifecycle: open, run, close).

    Parameters
    ----------
    study : Study
    participant : str
    options : SessionOptions
    console : Console, optional
        Default: the terminal (stdin/stdout) for a real participant, the synthetic
        participant's answers for a synthetic one.

    Raises
    ------
    SessionError
        A synthetic participant without ``synthetic``, or the reverse.
    SessionLockedError
        Another process runs this participant's session.
    """

    def __init__(self, study: Study, participant: str, options: SessionOptions | None = None,
                 console: Console | None = None, output: TextIO | None = None) -> None:
        self.study = study
        self.options = options or SessionOptions()
        self.person = study.participant(participant)
        self.participant = participant
        if self.person.synthetic != self.options.synthetic:
            kind = "synthetic" if self.person.synthetic else "real"
            fix = "run it with --synthetic" if self.person.synthetic else "drop --synthetic"
            raise SessionError(f"{study.db_path}: participant {participant} is {kind}: {fix}"
                               " (synthetic and real data are never mixed)")
        self.planted = (PlantedParameters.from_json(self.person.planted)
                        if self.person.planted is not None else None)
        if self.options.synthetic and self.planted is None:
            raise SessionError(f"{study.db_path}: participant {participant}: synthetic, but no "
                               "planted parameters stored (enrol with participant add "
                               "--synthetic)")
        self._lock = SessionLock(study.directory, participant)
        self.entered_by = ("synthetic" if self.options.synthetic else
                           f"leader:{self.options.leader}" if self.options.leader else "leader")
        self.definition: SimulatorDefinition = load_simulator(self.options.simulator)
        self._load = _loader(self.options)
        self._manoeuvres: dict[str, VehicleMotion] = {}
        self._motions: dict[tuple[str, str], PreparedMotion] = {}
        self._emulator: Emulator | EmulatorProcess | None = None
        self._bridge: Bridge | None = None
        self._knob: KnobReader | None = None
        self._keyboard: KeyboardKnobSource | None = None
        try:
            self._open_knob()
            self.synthetic_input = None
            if self.planted is not None:
                given = None if console is None else console.input
                self.synthetic_input = (given if isinstance(given, SyntheticInput)
                                        else SyntheticInput(self.planted))
            if console is None:
                source: ConsoleInput = self.synthetic_input or TerminalInput(knob=self._keyboard)
                interval = 0.0 if self.options.fast else self.options.live_interval_s
                console = Console(source, output, live_interval_s=interval)
            self.console = console
        except BaseException:
            self.close()
            raise

    # -- lifecycle ---------------------------------------------------------------------------

    def close(self) -> None:
        """Close the link, stop the emulator the session started, close the knob, unlock."""
        if self._bridge is not None:
            self._bridge.close()
            self._bridge = None
        if self._emulator is not None:
            summary = self._emulator.stop()
            self._emulator = None
            if summary is not None and summary.faults:
                faults = ", ".join(f"{name} ×{n}" for name, n in sorted(summary.faults.items()))
                self.console.say(f"the session's emulator reported faults in {summary.runs} "
                                 f"drive(s): {faults}; a fault that ended a drive is in that "
                                 "trial's abort and recording, the others changed nothing")
        if self._knob is not None:
            self._knob.close()
            self._knob = None
        self._lock.release()

    def __enter__(self) -> Session:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def _open_knob(self) -> None:
        """Open the ``--knob`` input: a reader thread for a device, shared with the drives."""
        spec = self.options.knob
        if spec is None:
            return
        kind, _, rest = spec.partition(":")
        if kind == "keyboard":
            self._keyboard = KeyboardKnobSource(self.study.protocol.knob)
            return
        if kind == "udp":
            source: Any = UdpKnobSource(int(rest))
        else:
            path, _, axis = rest.partition(":")
            source = LinuxInputKnobSource(path, axis or None)
            problem = source.check(self.study.protocol.knob)
            if problem is not None:
                source.close()
                raise SessionError(f"{self.study.directory / PROTOCOL_NAME}: [knob]: {problem}")
        self._knob = KnobReader(source).start()

    @property
    def _vehicle_timeout_s(self) -> float:
        given = self.options.vehicle_timeout_ms
        return self.study.protocol.link.vehicle_timeout_s if given is None else given / 1e3

    def _simulator_port(self) -> int:
        """Return the simulator's port (a synthetic session without one starts an emulator)."""
        o = self.options
        if o.sim_port is not None or not o.synthetic:
            return o.sim_port or DEFAULT_PORT
        if self._emulator is None:
            link = self.study.protocol.link
            config = EmulatorConfig(lockstep=o.fast, lockstep_timeout_s=max(
                link.lockstep_timeout_s, 2.0))
            in_process = o.emulator_process is False or (o.emulator_process is None and o.fast)
            if in_process:
                self._emulator = Emulator(config, self.definition,
                                          load_scenario=self._manoeuvre).start_background()
            else:
                self._emulator = EmulatorProcess(config, self.definition, self._manoeuvre)
        return self._emulator.port

    def _link(self) -> BridgeConfig:
        link = self.study.protocol.link
        return BridgeConfig(simulator_port=self._simulator_port(), lockstep=self.options.fast,
                            timeout_cycles=max(1, round(self._vehicle_timeout_s / SAMPLE_TIME)),
                            lockstep_timeout_s=link.lockstep_timeout_s,
                            ack_timeout_s=link.ack_timeout_s)

    def _fast_bridge(self) -> Bridge:
        if self._bridge is None:
            self._bridge = Bridge(self._link()).open()
        return self._bridge

    def _manoeuvre(self, name: str) -> VehicleMotion:
        if name not in self._manoeuvres:
            self._manoeuvres[name] = self._load(name)
        return self._manoeuvres[name]

    # -- the run -----------------------------------------------------------------------------

    def run(self, *, resume: bool = False) -> SessionResult:
        """Run the rest of the plan (``resume``: after an interruption; see module docstring).

        Raises
        ------
        SessionError
            ``resume=False`` but the session has begun, or the participant is done.
        """
        start = time.monotonic()
        pid, study = self.participant, self.study
        started = [t for t in study.trials(pid) if t.started is not None]
        if started and not resume:
            raise SessionError(f"participant {pid}: the session has begun ({len(started)} "
                               "attempt(s) started); continue it with cuelab session resume")
        if self.person.status in (ParticipantStatus.COMPLETED, ParticipantStatus.DROPPED_OUT):
            raise SessionError(f"participant {pid}: nothing to run, status {self.person.status}")
        point = study.resume_point(pid)
        for trial in point.recovered:
            self._journal_partial(trial)
        self._prepare()  # fails before the participant sits in
        attempts: list[TrialRecord] = []
        stopped = self._plan(point.pending_break_s, attempts)
        if stopped == SessionEnd.STORE_LOST:  # the store is not read again
            status, still_open = self.person.status, ""
        else:
            status, still_open = study.participant(pid).status, self._open_trials()
        self.console.say(f"participant {pid}: {stopped} ({status}); "
                         f"{len(attempts)} drive(s) in {time.monotonic() - start:.0f} s"
                         f"{still_open}")
        return SessionResult(pid, status, stopped, tuple(attempts), time.monotonic() - start)

    def _prepare(self) -> None:
        """Compute what the remaining plan needs, saying what is missing and how long it takes."""
        protocol = self.study.protocol
        todo_pairs = {(t.condition, t.manoeuvre) for t in self.study.trials(self.participant)
                      if t.status in (TrialStatus.PLANNED, TrialStatus.RESERVE)}
        jobs = [j for j in preparation_jobs(self.study.directory, protocol)
                if (j.condition, j.manoeuvre) in todo_pairs and not j.done and j.kind == "motion"]
        if jobs:
            total = sum(estimate_s(j, self._manoeuvre(j.manoeuvre).n) for j in jobs)
            items = ", ".join(j.describe(protocol.condition(j.condition).code) for j in jobs)
            self.console.say(f"not prepared: {items}; computing now, about {total / 60:.0f} min "
                             f"(run `cuelab study prepare {self.study.directory}` before the "
                             "participant arrives next time)")
        for trial in self.study.trials(self.participant):
            if trial.loop == "open" and trial.status in (TrialStatus.PLANNED, TrialStatus.RESERVE):
                self._motion(trial.condition, trial.manoeuvre)

    def _motion(self, condition: str, manoeuvre: str) -> PreparedMotion:
        key = (condition, manoeuvre)
        if key not in self._motions:
            jobs = [j for j in preparation_jobs(self.study.directory, self.study.protocol)
                    if (j.condition, j.manoeuvre, j.kind) == (condition, manoeuvre, "motion")]
            from study.session.motions import prepare_motion

            vehicle = self._manoeuvre(manoeuvre)
            self._motions[key] = (
                prepare_job(self.study.directory, self.study.protocol, jobs[0], vehicle,
                            self.definition, progress=self.options.progress)
                if jobs else prepare_motion(  # an external condition's motion file
                    self.study.directory, self.study.protocol.study_id,
                    self.study.protocol.condition(condition), manoeuvre, vehicle,
                    self.definition))
        return self._motions[key]

    def _plan(self, owed_break: float, attempts: list[TrialRecord]) -> str:
        pid, study = self.participant, self.study
        if owed_break > 0:
            self._hold_break(owed_break)
        self._judge_training_if_owed()
        while True:
            for trial in study.undecided_trials(pid):  # after a crash, or a paused decision
                if not self._decide(trial, trial.abort_reason or AbortReason.TECHNICAL):
                    return SessionEnd.PAUSED
            trial = study.next_trial(pid)
            if trial is None:
                return SessionEnd.COMPLETED
            mca = self._live_mca(trial)   # a bad MCA configuration fails before the start
            unsafe = self._unsafe_to_drive(trial)
            if unsafe is not None:
                return unsafe
            if not self._ready(trial):
                return SessionEnd.PAUSED
            outcome = self._drive(trial, mca)
            if not outcome.started:
                self.console.say(f"the simulator did not start trial {trial.code}: "
                                 f"{outcome.detail}; no trial was started — fix the simulator, "
                                 "then cuelab session resume")
                study.log_event(pid, "simulator_refused", index=trial.index,
                                error=outcome.detail)
                return SessionEnd.SIMULATOR_LOST
            quality = outcome.quality.to_json() if outcome.quality is not None else {}
            if outcome.recording_failed:
                free = shutil.disk_usage(outcome.path.parent).free
                self.console.say(f"SESSION STOPPED in trial {trial.code}: {outcome.detail} "
                                 f"({free / 1e6:.0f} MB free). The drive was stopped and what "
                                 "was recorded is kept; free some space, then cuelab session "
                                 "resume (it asks how to continue with this trial)")
                try:
                    attempts.append(study.abort_trial(
                        pid, outcome.reason, detail=outcome.detail, repeat=False,
                        file=outcome.path, sha256=outcome.sha256).aborted)
                except StoreError as error:
                    self.console.say(f"  the store could not record the abort either: {error}; "
                                     "on resume the trial counts as interrupted")
                return SessionEnd.DISK_FULL
            if outcome.aborted:
                aborted = study.abort_trial(pid, outcome.reason, detail=outcome.detail,
                                            repeat=False, file=outcome.path,
                                            sha256=outcome.sha256)
                attempts.append(aborted.aborted)
                study.log_event(pid, "drive_quality", trial=aborted.aborted.id, **quality)
                if aborted.participant_status == ParticipantStatus.DROPPED_OUT:
                    return SessionEnd.DROPPED_OUT
                continue  # the decision is asked at the top of the loop
            completed = study.complete_trial(pid, outcome.path, outcome.sha256)
            attempts.append(completed)
            study.log_event(pid, "drive_quality", trial=completed.id, **quality)
            if self._repeat_for_quality(completed, outcome):
                continue
            if completed.kind == "training":
                self._judge_training_if_owed()
            if completed.break_after_s > 0 and study.next_trial(pid) is not None:
                self._hold_break(completed.break_after_s)

    def _unsafe_to_drive(self, trial: TrialRecord) -> SessionEnd | None:
        """Check the store and the free disk space before a drive; say why not to start it.

        The store must still be the study.db this session opened (:meth:`Study.check_store`),
        and the recordings' disk must have twice the drive's largest recording free
        (:func:`ratings.recording.size.estimated_trial_bytes`), so that a full disk stops the
        session before a drive instead of failing the drive and using up its attempt.
        """
        try:
            self.study.check_store()
        except StoreLostError as error:
            self.console.say(f"SESSION STOPPED: {error}")
            return SessionEnd.STORE_LOST
        needed = 2 * estimated_trial_bytes(self._manoeuvre(trial.manoeuvre).n,
                                           continuous="CR" in trial.ratings,
                                           diagnostics=trial.loop == "closed")
        folder = self.study.directory / "recordings"
        free = shutil.disk_usage(folder).free
        if free >= needed:
            return None
        self.console.say(f"SESSION PAUSED before trial {trial.code}: the disk of {folder} has "
                         f"{free / 1e6:.0f} MB free, and {needed / 1e6:.0f} MB (twice this "
                         "drive's largest recording) are kept free; no attempt was used — free "
                         "some space, then cuelab session resume")
        self.study.log_event(self.participant, "disk_space_low", index=trial.index,
                             free_bytes=free, needed_bytes=needed)
        return SessionEnd.DISK_FULL

    def _ready(self, trial: TrialRecord) -> bool:
        """Wait for the leader's start of the drive (Enter, or the protocol's countdown)."""
        position, total = self._position(trial)
        if self._knob is not None:  # knob input between drives: journalled, not in a trial
            events = self._knob.take_events()
            if events:
                self.study.log_event(self.participant, "knob_between_drives",
                                     events=[{"kind": k, **d} for _, k, d in events])
        if "CR" in trial.ratings:
            self.console.say(f"  knob: {self._knob_status()}")
        ready = self.console.ask_start(
            position, total, trial.code, kind=trial.kind, attempt=trial.attempt,
            max_attempts=self.study.protocol.policy.max_attempts, loop=trial.loop,
            ratings=trial.ratings, duration_s=self._manoeuvre(trial.manoeuvre).duration,
            countdown_s=None if self.options.fast else
            self.study.protocol.session.start_countdown_s)
        if not ready:
            self.study.log_event(self.participant, "paused_by_leader", index=trial.index)
        return ready

    def _knob_status(self) -> str:
        """Describe the knob before a CR drive: is it connected, what does it read."""
        calibration = self.study.protocol.knob
        if self.synthetic_input is not None:
            return "the synthetic participant's"
        if self._keyboard is not None:
            return f"keyboard, {self._keyboard.rating:.1f} (↑/↓ turn it)"
        if self._knob is None:
            return ("the value the driving simulation forwards with each vehicle state (shown "
                    "once the drive runs; '--' on the status line: none)")
        raw, age = self._knob.read(), self._knob.shared.age_s
        source = self._knob.source
        peer = getattr(source, "peer", None)
        if peer is None and hasattr(source, "peer"):
            return f"udp port {source.address[1]}: NO DEVICE has connected yet"
        if raw is None or age > 1.0:
            return f"{type(source).__name__}: no value for {age:.0f} s — is the knob on?"
        value = calibration.rating(raw)
        shown = "out of the calibrated range" if value is None else f"{value:.1f}"
        return f"connected, reads {shown}"

    def _decide(self, trial: TrialRecord, reason: str) -> bool:
        """Ask what follows an aborted attempt and apply it; False: the leader paused."""
        policy = self.study.protocol.policy
        left = trial.attempt < policy.max_attempts
        repeat = left and not (reason == AbortReason.TECHNICAL and policy.technical == "skip")
        default = "now" if repeat else "missing"
        self.console.say(f"[{trial.code}] trial {trial.index} attempt {trial.attempt} was "
                         f"aborted ({reason}): {trial.detail or 'no detail'}")
        choice = self.console.ask_after_abort(trial.code, attempt=trial.attempt,
                                              max_attempts=policy.max_attempts, default=default)
        pid, by = self.participant, self.entered_by
        self.study.log_event(pid, "abort_decision", trial=trial.id, index=trial.index,
                             choice=choice.choice, reason=choice.reason, by=by)
        if choice.choice == "pause":
            return False
        if choice.choice == "missing":
            self.study.mark_missing(pid, trial.index, choice.reason, by=by)
            self.console.say(f"[{trial.code}] trial {trial.index} marked missing: "
                             f"{choice.reason}")
        else:
            new = self.study.repeat_trial(pid, trial.index, later=choice.choice == "later",
                                          by=by, why=f"after abort ({reason})")
            when = "now" if choice.choice == "now" else "after the other trials"
            self.console.say(f"[{trial.code}] trial {trial.index} is repeated {when} (attempt "
                             f"{new.attempt})")
        return True

    def _repeat_for_quality(self, completed: TrialRecord, outcome: TrialOutcome) -> bool:
        """Propose to repeat a drive past the quality thresholds; True if it is repeated."""
        problems = outcome.quality.problems(self.study.protocol.quality)
        if not problems:
            return False
        if not self.console.ask_repeat_for_quality(completed.code, problems):
            self.study.log_event(self.participant, "quality_accepted", trial=completed.id,
                                 problems=problems, by=self.entered_by)
            return False
        new = self.study.repeat_trial(self.participant, completed.index, by=self.entered_by,
                                      why="data quality: " + "; ".join(problems))
        self.console.say(f"[{completed.code}] trial {completed.index} is repeated (attempt "
                         f"{new.attempt}); the recording of attempt {completed.attempt} is kept")
        return True

    def _live_mca(self, trial: TrialRecord) -> StreamingMca | None:
        """Return a fresh MCA for a closed-loop trial (None in open loop)."""
        if trial.loop != "closed":
            return None
        condition = self.study.protocol.condition(trial.condition)
        try:
            return make_mca(condition.mca, self.definition, mca_params(condition.params))
        except McaRuntimeError as error:
            raise SessionError(f"{self.study.directory / PROTOCOL_NAME}: condition code "
                               f"{condition.code}: {error}") from error

    def _position(self, trial: TrialRecord) -> tuple[int, int]:
        latest = {t.index: t.status for t in self.study.trials(self.participant)}
        unused = (TrialStatus.RESERVE, TrialStatus.SKIPPED)
        active = sorted(i for i, status in latest.items() if status not in unused)
        return active.index(trial.index) + 1, len(active)

    def _drive(self, trial: TrialRecord, mca: StreamingMca | None) -> TrialOutcome:
        study, o = self.study, self.options
        vehicle = self._manoeuvre(trial.manoeuvre)
        position, total = self._position(trial)
        rater = knob_source = None
        if self.synthetic_input is not None:
            rater = SyntheticTrial(self.planted, study.seed, trial.index, trial.attempt, vehicle.n)
            self.synthetic_input.begin(rater, self._dropout_time(trial, vehicle))
            knob_source = SyntheticKnobSource(rater.knob, rater.knob_block)
        drive_knob = None
        if self._knob is not None:
            drive_knob = self._knob.read
        elif self._keyboard is not None:
            drive_knob = self._keyboard.read
        ctx = TrialContext(
            study=study, trial=trial, position=position, total=total, vehicle=vehicle,
            definition=self.definition, bridge=self._fast_bridge() if o.fast else None,
            console=self.console, entered_by=self.entered_by, synthetic=self.person.synthetic,
            fast=o.fast, link=None if o.fast else self._link(), knob_source=knob_source,
            drive_knob=drive_knob, knob_events=self._knob, rater=rater,
            prepared=None if mca is not None else self._motion(trial.condition, trial.manoeuvre),
            mca=mca, progress=_bar if o.progress and o.fast else None,
            lockstep_block=o.lockstep_block, cpu_latency_us=o.cpu_latency_us)
        return run_trial(ctx)

    def _dropout_time(self, trial: TrialRecord, vehicle: VehicleMotion) -> float | None:
        """Time [s] a planted drop-out gets sick: in the first drive after the training."""
        if self.planted.dropout_at is None or trial.kind != "trial":
            return None
        done = [t for t in self.study.trials(self.participant)
                if t.kind == "trial" and t.status == TrialStatus.COMPLETED]
        return None if done else self.planted.dropout_at * vehicle.duration

    def _open_trials(self) -> str:
        """Name the trials not done, for the last line of a run (never a silent gap)."""
        open_ = [f"{t.code} (trial {t.index}, attempt {t.attempt} aborted)"
                 for t in self.study.undecided_trials(self.participant)]
        return f"; undecided: {', '.join(open_)}" if open_ else ""

    # -- between drives ------------------------------------------------------------------------

    def _hold_break(self, seconds: float) -> None:
        pid = self.participant
        result = self.console.break_countdown(
            seconds, wait=not self.options.fast,
            progress=lambda taken, left: self.study.record_break_progress(pid, taken, left))
        self.study.record_break(pid, result.taken_s, skipped=result.skipped,
                                extended_s=result.extended_s)
        if self.options.fast:
            self.study.log_event(pid, "break_not_waited", planned_s=seconds,
                                 why="fast synthetic session")

    def _judge_training_if_owed(self) -> None:
        """Ask whether the finished training was consistent (once per training drive)."""
        pid, study = self.participant, self.study
        completed = [t for t in study.trials(pid) if t.status == TrialStatus.COMPLETED]
        if not completed:
            return
        last = max(completed, key=lambda t: (t.ended, t.id))
        if last.kind != "training":
            return
        nxt = study.next_trial(pid)
        if nxt is not None and nxt.phase == last.phase:
            return  # regular training drives are still to run
        phase = next(p for p in study.protocol.phases if p.name == last.phase)
        if phase.max_extra == 0 or any(e["kind"] == "training_judged" and e["trial"] == last.id
                                       for e in study.events(pid)):
            return
        drives = [t for t in completed if t.phase == last.phase]
        evidence = training_evidence([(t.code, t.attempt, self._cr(t)) for t in drives])
        consistent = self.console.ask_training_consistent(phase.name, evidence.lines,
                                                          evidence.r)
        study.log_event(pid, "training_judged", trial=last.id, consistent=consistent,
                        r=evidence.r, evidence=evidence.lines)
        if consistent:
            return
        try:
            added = study.mark_training_inconsistent(
                pid, f"leader: training ratings inconsistent ({evidence.summary})")
            self.console.say(f"training {phase.name!r} will be driven again (trial "
                             f"{added.index})")
        except TrainingRepeatLimitError as error:
            self.console.say(f"  {error}; the experiment goes on")

    def _cr(self, trial: TrialRecord):
        recording = read_recording(self.study.directory / trial.file, topics=[CONTINUOUS.name],
                                   warn=False)
        return recording.array(CONTINUOUS.name, "value").astype(float)

    def _journal_partial(self, trial: TrialRecord) -> None:
        path = self.study.recording_path(trial)
        if path.is_file():
            self.study.log_event(self.participant, "partial_recording", trial=trial.id,
                                 index=trial.index, attempt=trial.attempt,
                                 file=str(path.relative_to(self.study.directory)),
                                 sha256=file_sha256(path))
            self.console.say(f"trial {trial.code} (attempt {trial.attempt}) was interrupted; "
                             f"its partial recording is kept: {path.name}")


def _bar(total: int, desc: str) -> Any:
    from tqdm import tqdm

    return tqdm(total=total, desc=f"trial {desc}", unit="sample", file=sys.stderr,
                leave=False, mininterval=0.5)


def run_session(
    directory: str | Path,
    participant: str,
    options: SessionOptions | None = None,
    *,
    resume: bool = False,
    console: Console | None = None,
) -> SessionResult:
    """Open the study folder and run (or ``resume``) one participant's session."""
    with Study.open(directory) as study, Session(study, participant, options, console) as s:
        return s.run(resume=resume)
