"""Running a participant's session: the plan, trial by trial, against the simulator.

:class:`Session` runs what is left of a participant's stored plan (thesis ch. 6.4.2, 7.3,
8.5.5): the training — driven again when the leader marks it inconsistent, up to the
protocol's maximum — then each randomized trial (:func:`study.session.trial.run_trial`), with the
PR asked after each drive, SPR at each rated section exit in closed loop, and the breaks
held with a countdown. Every state change is committed to study.db before the next step
(:class:`study.store.folder.Study`), so a session interrupted in any way — Ctrl-C, a crash, kill
-9, a power cut — continues with :meth:`Session.run` ``(resume=True)`` from the first
unfinished trial: a trial found running is repeated as a new attempt per the protocol's
policy (its partial recording stays under its attempt's name and is journalled with its
sha256), an owed break or training judgement is held first; no trial runs twice, none is
left out.

Ends of a session: every trial done (``completed``); the participant dropped out (abort for
motion sickness); the leader aborted a trial and chose to pause (``paused``); the simulator
link failed (``simulator_lost``: resume when it is back).

Simulator: ``sim_port`` names a running simulator or ``cuelab sim emulate``; without it a
synthetic session starts its own emulator. A fast synthetic session runs the emulator in
lockstep and waits for no wall clock (breaks are journalled, not waited); a session with a
real participant always runs in real time. Open-loop motions are computed once per study
and condition (:func:`study.session.motions.prepare_motion`) before the first drive.
"""

from __future__ import annotations

import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, TextIO

from mca_runtime.emulator.config import EmulatorConfig
from mca_runtime.emulator.server import Emulator
from mca_runtime.exceptions import BridgeError, BridgeTimeout, McaRuntimeError
from mca_runtime.link.bridge import Bridge
from mca_runtime.link.config import BridgeConfig
from mca_runtime.link.protocol import DEFAULT_PORT
from mca_runtime.mca import StreamingMca, make_mca
from mca_runtime.motion import VehicleMotion
from mca_runtime.process_tuning import request_refusal
from mca_runtime.simulator.definition import SimulatorDefinition, load_simulator
from ratings.inputs.knob.synthetic import SyntheticKnobSource
from ratings.inputs.knob.udp import UdpKnobSource
from ratings.recording.reader import read_recording
from ratings.recording.topics import CONTINUOUS
from study.console.terminal import Console, ConsoleInput, TerminalInput
from study.exceptions import SessionError, TrainingRepeatLimitError
from study.protocol.definition import TrainingPhase
from study.session.context import TrialContext
from study.session.emulator_process import EmulatorProcess
from study.session.motions import PreparedMotion, mca_params, prepare_motion
from study.session.trial import TrialOutcome, run_trial
from study.store.files import file_sha256
from study.store.folder import Study
from study.store.layout import PROTOCOL_NAME
from study.store.records import TrialRecord
from study.store.states import ParticipantStatus, SessionEnd, TrialStatus
from study.synthetic.leader import SyntheticInput
from study.synthetic.participant import (
    BLOCK,
    PlantedParameters,
    SyntheticTrial,
    block_means,
    correlation,
)

__all__ = [
    "LOCKSTEP_BLOCK",
    "Session",
    "SessionOptions",
    "SessionResult",
    "prepare_study_motions",
    "run_session",
]

LOCKSTEP_BLOCK = 100
"""Samples per datagram of a fast open-loop drive: one second, the chunk of the recording
(``benchmarks/session_bench.py`` compares block sizes)."""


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
    knob_port: int | None = None
    """UDP port of the CR knob (docs/knob-udp.md); None: the knob value forwarded by the
    driving simulation with each vehicle state."""
    leader: str = ""
    """Name of the experiment leader typing the ratings (provenance ``leader:NAME``)."""
    progress: bool = True
    """Show a progress bar per drive (fast sessions) on stderr."""
    live_interval_s: float = 1.0
    """Real-time sessions: wall time between two live status lines [s]."""
    lockstep_timeout_s: float = 2.0
    """Lockstep: longest wait for the simulator's next vehicle state [s]."""
    cpu_latency_us: int | None = None
    """Real-time sessions: hold a CPU wake-up latency request of this many µs during every
    drive (:mod:`mca_runtime.process_tuning`; 0: idle CPUs poll instead of halting, so that the
    100 Hz loop wakes on time); None: no request. Needs write access to
    ``/dev/cpu_dma_latency`` (root)."""
    emulator_process: bool = False
    """Serve the session's own emulator from a child process (the other CPU core) instead of
    a thread of this one."""
    load_manoeuvre: Callable[[str], VehicleMotion] | None = None
    """Loads a manoeuvre by name (default :func:`mca_runtime.manoeuvres.catalogue.load_manoeuvre`);
    the emulator started by the session uses the same."""

    def __post_init__(self) -> None:
        problems = []
        if self.fast and not self.synthetic:
            problems.append("fast: only synthetic sessions run faster than real time "
                            "(a real participant drives in real time)")
        for name in ("sim_port", "knob_port"):
            port = getattr(self, name)
            if port is not None and not (isinstance(port, int) and 0 < port < 65536):
                problems.append(f"{name}: expected a UDP port 1-65535, found {port!r}")
        if self.cpu_latency_us is not None:
            problems.extend(_latency_problems(self.cpu_latency_us, self.fast))
        if self.synthetic and self.knob_port is not None:
            problems.append("knob_port: a synthetic participant turns a synthetic knob, "
                            f"found knob_port {self.knob_port}")
        if problems:
            raise SessionError("session options: " + "; ".join(problems))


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
    stopped : str
        Why the run ended: ``completed``, ``dropped_out``, ``paused``, ``simulator_lost``.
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


def prepare_study_motions(
    directory: str | Path,
    *,
    simulator: str = "dim",
    load_manoeuvre: Callable[[str], VehicleMotion] | None = None,
    progress: bool = True,
) -> list[PreparedMotion]:
    """Compute (or load) every open-loop motion a study's protocol plays, once per study.

    Call it before running several participants in parallel so none of them computes.
    """
    load = _loader(SessionOptions(load_manoeuvre=load_manoeuvre))
    definition = load_simulator(simulator)
    with Study.open(directory) as study:
        pairs = {(p.condition if isinstance(p, TrainingPhase) else c, p.manoeuvre)
                 for p in study.protocol.phases if p.loop == "open"
                 for c in (p.conditions if not isinstance(p, TrainingPhase) else (None,))}
        motions = []
        for condition, manoeuvre in sorted(pairs):
            vehicle = load(manoeuvre)
            motions.append(prepare_motion(
                study.directory, study.protocol.study_id, study.protocol.condition(condition),
                manoeuvre, vehicle, definition,
                progress=_progress(progress, condition, vehicle.n)))
        return motions


def _progress(enabled: bool, desc: str, total: int) -> Callable | None:
    if not enabled:
        return None
    from tqdm import tqdm

    return lambda indices: tqdm(indices, total=total, desc=f"computing {desc}", unit="step",
                                file=sys.stderr, leave=False, mininterval=0.5)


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
        self.entered_by = ("synthetic" if self.options.synthetic else
                           f"leader:{self.options.leader}" if self.options.leader else "leader")
        self.synthetic_input = None
        if self.planted is not None:
            given = None if console is None else console.input
            self.synthetic_input = (given if isinstance(given, SyntheticInput)
                                    else SyntheticInput(self.planted))
        if console is None:
            source: ConsoleInput = self.synthetic_input or TerminalInput()
            interval = 0.0 if self.options.fast else self.options.live_interval_s
            console = Console(source, output, live_interval_s=interval)
        self.console = console
        self.definition: SimulatorDefinition = load_simulator(self.options.simulator)
        self._load = _loader(self.options)
        self._manoeuvres: dict[str, VehicleMotion] = {}
        self._motions: dict[tuple[str, str], PreparedMotion] = {}
        self._emulator: Emulator | EmulatorProcess | None = None
        self._bridge: Bridge | None = None
        self._knob: UdpKnobSource | None = None

    # -- lifecycle ---------------------------------------------------------------------------

    def close(self) -> None:
        """Close the link, stop the emulator the session started, close the knob."""
        if self._bridge is not None:
            self._bridge.close()
            self._bridge = None
        if self._emulator is not None:
            self._emulator.stop()
            self._emulator = None
        if self._knob is not None:
            self._knob.close()
            self._knob = None

    def __enter__(self) -> Session:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def _connect(self) -> Bridge:
        if self._bridge is not None:
            return self._bridge
        o = self.options
        port = o.sim_port
        if port is None and o.synthetic:
            config = EmulatorConfig(lockstep=o.fast, lockstep_timeout_s=max(
                o.lockstep_timeout_s, 2.0))
            if o.emulator_process:
                self._emulator = EmulatorProcess(config, self.definition, self._manoeuvre)
            else:
                self._emulator = Emulator(config, self.definition,
                                          load_scenario=self._manoeuvre).start_background()
            port = self._emulator.port
        self._bridge = Bridge(BridgeConfig(simulator_port=port or DEFAULT_PORT,
                                           lockstep=o.fast,
                                           lockstep_timeout_s=o.lockstep_timeout_s)).open()
        if o.knob_port is not None:
            self._knob = UdpKnobSource(o.knob_port)
        return self._bridge

    def _manoeuvre(self, name: str) -> VehicleMotion:
        if name not in self._manoeuvres:
            self._manoeuvres[name] = self._load(name)
        return self._manoeuvres[name]

    def _motion(self, condition: str, manoeuvre: str) -> PreparedMotion:
        key = (condition, manoeuvre)
        if key not in self._motions:
            self._motions[key] = prepare_motion(
                self.study.directory, self.study.protocol.study_id,
                self.study.protocol.condition(condition), manoeuvre,
                self._manoeuvre(manoeuvre), self.definition,
                progress=_progress(self.options.progress, condition,
                                   self._manoeuvre(manoeuvre).n))
        return self._motions[key]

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
        for trial in study.trials(pid):  # fail before the participant sits in
            if trial.loop == "open" and trial.status in (TrialStatus.PLANNED, TrialStatus.RESERVE):
                self._motion(trial.condition, trial.manoeuvre)
        self._connect()
        attempts: list[TrialRecord] = []
        stopped = self._plan(point.pending_break_s, attempts)
        status = study.participant(pid).status
        self.console.say(f"participant {pid}: {stopped} ({status}); "
                         f"{len(attempts)} drive(s) in {time.monotonic() - start:.0f} s")
        return SessionResult(pid, status, stopped, tuple(attempts), time.monotonic() - start)

    def _plan(self, owed_break: float, attempts: list[TrialRecord]) -> str:
        pid, study = self.participant, self.study
        if owed_break > 0:
            self._hold_break(owed_break)
        self._judge_training_if_owed()
        while (trial := study.next_trial(pid)) is not None:
            mca = self._live_mca(trial)   # a bad MCA configuration fails before the start
            if not self._start_drive(trial):
                return "simulator_lost"
            trial = study.start_trial(pid, trial.index)
            outcome = self._drive(trial, mca)
            if outcome.aborted:
                aborted = study.abort_trial(pid, outcome.reason, detail=outcome.detail,
                                            file=outcome.path, sha256=outcome.sha256)
                attempts.append(aborted.aborted)
                if aborted.participant_status == ParticipantStatus.DROPPED_OUT:
                    return SessionEnd.DROPPED_OUT
                if outcome.simulator_lost:
                    self.console.say("the simulator link failed: resume the session when the "
                                     "simulator is back (cuelab session resume)")
                    return "simulator_lost"
                if not self.console.ask_continue(f"trial {trial.code} aborted ({outcome.reason})"):
                    return "paused"
                continue
            attempts.append(study.complete_trial(pid, outcome.path, outcome.sha256))
            if trial.kind == "training":
                self._judge_training_if_owed()
            if trial.break_after_s > 0 and study.next_trial(pid) is not None:
                self._hold_break(trial.break_after_s)
        return SessionEnd.COMPLETED

    def _start_drive(self, trial: TrialRecord) -> bool:
        """Start the simulator's drive of ``trial``; False (nothing started) if it refuses.

        A fast open-loop drive exchanges blocks of :data:`LOCKSTEP_BLOCK` samples.
        """
        block = LOCKSTEP_BLOCK if self.options.fast and trial.loop == "open" else 1
        try:
            self._connect().start(trial.manoeuvre, block=block)
        except (BridgeError, BridgeTimeout) as error:
            self.console.say(f"the simulator did not start trial {trial.code}: {error}; no "
                             "trial was started — fix the simulator, then cuelab session resume")
            self.study.log_event(self.participant, "simulator_refused", index=trial.index,
                                 error=str(error))
            return False
        return True

    def _live_mca(self, trial: TrialRecord) -> StreamingMca | None:
        """Return a fresh MCA for a closed-loop trial (None in open loop)."""
        if trial.loop != "closed":
            return None
        condition = self.study.protocol.condition(trial.condition)
        try:
            return make_mca(condition.mca, self.definition, mca_params(condition.params))
        except McaRuntimeError as error:
            raise SessionError(f"{self.study.directory / PROTOCOL_NAME}: condition "
                               f"{condition.name}: {error}") from error

    def _drive(self, trial: TrialRecord, mca: StreamingMca | None) -> TrialOutcome:
        study, o = self.study, self.options
        vehicle = self._manoeuvre(trial.manoeuvre)
        latest = {t.index: t.status for t in study.trials(self.participant)}
        unused = (TrialStatus.RESERVE, TrialStatus.SKIPPED)
        active = sorted(i for i, status in latest.items() if status not in unused)
        position, total = active.index(trial.index) + 1, len(active)
        rater, knob = None, self._knob
        if self.synthetic_input is not None:
            rater = SyntheticTrial(self.planted, study.seed, trial.index, trial.attempt, vehicle.n)
            self.synthetic_input.begin(rater, self._dropout_time(trial, vehicle))
            knob = SyntheticKnobSource(rater.knob, rater.knob_block)
        ctx = TrialContext(
            study=study, trial=trial, position=position, total=total, vehicle=vehicle,
            definition=self.definition, bridge=self._connect(), console=self.console,
            entered_by=self.entered_by, synthetic=self.person.synthetic, fast=o.fast,
            knob_source=knob, rater=rater,
            prepared=None if mca is not None else self._motion(trial.condition,
                                                                trial.manoeuvre),
            mca=mca, progress=_bar if o.progress and o.fast else None,
            cpu_latency_us=o.cpu_latency_us)
        return run_trial(ctx)

    def _dropout_time(self, trial: TrialRecord, vehicle: VehicleMotion) -> float | None:
        """Time [s] a planted drop-out gets sick: in the first drive after the training."""
        if self.planted.dropout_at is None or trial.kind != "trial":
            return None
        done = [t for t in self.study.trials(self.participant)
                if t.kind == "trial" and t.status == TrialStatus.COMPLETED]
        return None if done else self.planted.dropout_at * vehicle.duration

    # -- between drives ------------------------------------------------------------------------

    def _hold_break(self, seconds: float) -> None:
        waited = self.console.break_countdown(seconds, wait=not self.options.fast)
        self.study.record_break(self.participant, waited)
        if self.options.fast:
            self.study.log_event(self.participant, "break_not_waited", planned_s=seconds,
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
        r = self._training_r(drives[-2:]) if len(drives) >= 2 else None
        consistent = self.console.ask_training_consistent(phase.name, r)
        study.log_event(pid, "training_judged", trial=last.id, consistent=consistent, r=r)
        if consistent:
            return
        try:
            added = study.mark_training_inconsistent(pid, "leader: training ratings "
                                                     f"inconsistent (r = {r})")
            self.console.say(f"training {phase.name!r} will be driven again (trial "
                             f"{added.index})")
        except TrainingRepeatLimitError as error:
            self.console.say(f"  {error}; the experiment goes on")

    def _training_r(self, drives: Sequence[TrialRecord]) -> float | None:
        traces = []
        for trial in drives:
            recording = read_recording(self.study.directory / trial.file,
                                       topics=[CONTINUOUS.name], warn=False)
            values = recording.array(CONTINUOUS.name, "value").astype(float)
            if values.size == 0:
                return None
            traces.append(block_means(values, BLOCK))
        return correlation(*traces)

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

