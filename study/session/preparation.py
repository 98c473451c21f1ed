"""Preparing a study before the first participant: every motion computed, every MCA built.

An open-loop condition plays a motion computed once per study, condition and manoeuvre
(:func:`study.session.motions.prepare_motion`); MCA_OFF solves an optimal control problem
for it, which takes minutes. A closed-loop MCA_HYB condition needs its reference database
(MCA_OFF on the average driver, cached per user). ``cuelab study prepare DIR`` does all of it
with progress bars that show a total and an ETA, so that nobody computes while a participant
waits; ``session run`` says what is not prepared and how long it will take before it computes
it. The time estimate uses the per-kind rates of ``protocols/mca/preparation-time.toml``
(measured on the 2-core lab machine, see that file).
"""

from __future__ import annotations

import sys
import tomllib
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import protocols
from mca_runtime.mca import make_mca
from mca_runtime.motion import VehicleMotion
from mca_runtime.simulator.definition import SimulatorDefinition
from study.exceptions import MotionPreparationError
from study.protocol.definition import Protocol, TrainingPhase
from study.session.motions import PreparedMotion, cache_path, mca_params, prepare_motion

__all__ = ["PreparationJob", "estimate_s", "preparation_jobs", "prepare_job", "prepare_study"]


@dataclass(frozen=True)
class PreparationJob:
    """One thing to compute before a session.

    Attributes
    ----------
    kind : str
        ``motion`` (an open-loop condition's motion on a manoeuvre) or ``mca`` (a closed-loop
        condition's MCA, built once so that its caches exist: MCA_HYB's reference database).
    condition : str
        Condition name.
    mca : str
        Its MCA kind.
    manoeuvre : str
    done : bool
        Already prepared (the motion is cached; for ``mca`` jobs: not known in advance, False).
    """

    kind: str
    condition: str
    mca: str
    manoeuvre: str
    done: bool

    def describe(self, code: str) -> str:
        """Describe the job by blinded code (the leader sees no condition names)."""
        what = "motion" if self.kind == "motion" else "MCA (reference database)"
        return f"{what} of code {code} on {self.manoeuvre}"


def preparation_jobs(directory: Path, protocol: Protocol) -> list[PreparationJob]:
    """Every job the protocol needs, in protocol order (external motions excluded)."""
    jobs: dict[tuple[str, str, str], PreparationJob] = {}
    for phase in protocol.phases:
        names = (phase.condition,) if isinstance(phase, TrainingPhase) else phase.conditions
        for name in names:
            condition = protocol.condition(name)
            if condition.mca == "external":
                continue
            if phase.loop == "open":
                done = cache_path(directory, condition, phase.manoeuvre).is_file()
                key = ("motion", name, phase.manoeuvre)
                jobs.setdefault(key, PreparationJob("motion", name, condition.mca,
                                                    phase.manoeuvre, done))
            elif condition.mca == "hyb":
                key = ("mca", name, phase.manoeuvre)
                jobs.setdefault(key, PreparationJob("mca", name, condition.mca,
                                                    phase.manoeuvre, False))
    return list(jobs.values())


def _rates() -> dict[str, float]:
    with open(protocols.data_path("mca", "preparation-time.toml"), "rb") as stream:
        return dict(tomllib.load(stream)["seconds_per_1000_samples"])


def estimate_s(job: PreparationJob, samples: int) -> float:
    """Return the expected wall time of a job on a manoeuvre of ``samples`` samples [s]."""
    rates = _rates()
    kind = "off" if job.kind == "mca" else job.mca  # a HYB reference is an MCA_OFF solve
    return rates.get(kind, max(rates.values())) * samples / 1000.0


def prepare_job(directory: Path, protocol: Protocol, job: PreparationJob,
                vehicle: VehicleMotion, definition: SimulatorDefinition, *,
                progress: bool = True) -> PreparedMotion | None:
    """Run one job (the motion is returned for ``motion`` jobs).

    Raises
    ------
    MotionPreparationError
        The MCA cannot be built or its motion leaves the workspace.
    """
    condition = protocol.condition(job.condition)
    if job.kind == "motion":
        return prepare_motion(directory, protocol.study_id, condition, job.manoeuvre, vehicle,
                              definition, progress=_bar(progress, condition.code, vehicle.n))
    from mca_runtime.exceptions import McaRuntimeError

    try:
        make_mca(condition.mca, definition, mca_params(condition.params))
    except McaRuntimeError as error:
        raise MotionPreparationError(f"condition code {condition.code} (mca {condition.mca}): "
                                     f"{error}") from error
    return None


def prepare_study(directory: Path, protocol: Protocol, definition: SimulatorDefinition,
                  load: Callable[[str], VehicleMotion], *, progress: bool = True,
                  processes: int = 1,
                  say: Callable[[str], None] = print) -> list[PreparationJob]:
    """Do every job that is not done yet, saying what and how long; return the jobs done.

    ``processes`` > 1 runs that many jobs at a time in forked processes (each MCA is
    single-threaded; two cores run two at once).
    """
    todo = [job for job in preparation_jobs(directory, protocol) if not job.done]
    if not todo:
        say("everything is prepared")
        return []
    vehicles = {job.manoeuvre: load(job.manoeuvre) for job in todo}
    times = [estimate_s(job, vehicles[job.manoeuvre].n) for job in todo]
    parallel = max(1, min(processes, len(todo)))
    say(f"preparing {len(todo)} item(s), {parallel} at a time, about "
        f"{_minutes(sum(times) / parallel)} on this machine:")
    for job, seconds in zip(todo, times, strict=True):
        say(f"  {job.describe(protocol.condition(job.condition).code)}: about "
            f"{_minutes(seconds)}")
    if parallel == 1:
        for job in todo:
            prepare_job(directory, protocol, job, vehicles[job.manoeuvre], definition,
                        progress=progress)
            say(f"  done: {job.describe(protocol.condition(job.condition).code)}")
        return todo
    for job in _forked(todo, parallel, lambda job: prepare_job(
            directory, protocol, job, vehicles[job.manoeuvre], definition, progress=progress)):
        say(f"  done: {job.describe(protocol.condition(job.condition).code)}")
    return todo


def _forked(jobs: list[PreparationJob], parallel: int,
            work: Callable[[PreparationJob], object]):
    """Run ``work(job)`` in forked processes, ``parallel`` at a time; yield each job done.

    Forked (nothing is pickled: the protocol and the motions are inherited); a job that
    fails raises :class:`MotionPreparationError` with the child's message.
    """
    import multiprocessing

    context = multiprocessing.get_context("fork")
    waiting, running = list(jobs), []

    def child(job: PreparationJob, conn) -> None:
        try:
            work(job)
            conn.send(None)
        except BaseException as error:
            conn.send(str(error) or repr(error))

    while waiting or running:
        while waiting and len(running) < parallel:
            job = waiting.pop(0)
            parent_end, child_end = context.Pipe(duplex=False)
            process = context.Process(target=child, args=(job, child_end), daemon=True)
            process.start()
            child_end.close()
            running.append((job, process, parent_end))
        multiprocessing.connection.wait([conn for _, _, conn in running])
        for entry in [e for e in running if e[2].poll()]:
            job, process, conn = entry
            error = conn.recv()
            process.join()
            running.remove(entry)
            if error is not None:
                for _, other, _ in running:
                    other.terminate()
                raise MotionPreparationError(f"preparing {job.kind} of {job.condition} on "
                                             f"{job.manoeuvre}: {error}")
            yield job


def _bar(enabled: bool, code: str, total: int) -> Callable | None:
    if not enabled:
        return None
    from tqdm import tqdm

    return lambda indices: tqdm(indices, total=total, desc=f"computing {code}", unit="step",
                                file=sys.stderr, leave=False, mininterval=0.5)


def _minutes(seconds: float) -> str:
    return f"{seconds:.0f} s" if seconds < 90 else f"{seconds / 60:.0f} min"
