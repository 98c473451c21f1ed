"""Several synthetic participants' sessions at once, in worker processes (demos, benchmarks).

Each participant runs in its own process with its own emulator and simulator link, writing
to the same study folder (study.db serialises the writers; every participant has its own
recordings folder). The open-loop motions are prepared once in the calling process first,
so no worker computes one. Console output of the workers is discarded; their results are
returned. ``benchmarks/session_bench.py`` measures whether two processes on two cores beat
one.
"""

from __future__ import annotations

import io
import multiprocessing
from collections.abc import Sequence
from dataclasses import replace
from pathlib import Path

from mca_runtime.simulator.definition import load_simulator
from study.exceptions import SessionError
from study.session.preparation import prepare_study
from study.session.runner import Session, SessionOptions, SessionResult
from study.store.folder import Study

__all__ = ["run_synthetic_sessions"]


def _one(job: tuple[Path, str, SessionOptions, bool]) -> SessionResult:
    directory, participant, options, resume = job
    with Study.open(directory) as study, Session(study, participant, options,
                                                 output=io.StringIO()) as session:
        return session.run(resume=resume)


def run_synthetic_sessions(
    directory: str | Path,
    participants: Sequence[str],
    options: SessionOptions,
    *,
    processes: int = 2,
    resume: bool = False,
) -> list[SessionResult]:
    """Run (or ``resume``) the sessions of synthetic ``participants``, ``processes`` at a time.

    Returns the results in the order of ``participants``.

    Raises
    ------
    SessionError
        ``options`` are not synthetic, or ``processes`` < 1; a worker's error is re-raised.
    """
    if not options.synthetic:
        raise SessionError("run_synthetic_sessions: expected synthetic session options, found "
                           "a real participant's (they are run one by one at the simulator)")
    if processes < 1:
        raise SessionError(f"processes: expected at least 1, found {processes}")
    directory = Path(directory).absolute()
    if options.load_manoeuvre is None:
        from mca_runtime.manoeuvres.catalogue import load_manoeuvre
    else:
        load_manoeuvre = options.load_manoeuvre
    with Study.open(directory) as study:
        prepare_study(directory, study.protocol, load_simulator(options.simulator),
                      load_manoeuvre, progress=options.progress, say=lambda line: None)
    # pool workers may not fork an emulator process of their own: they use a thread
    quiet = replace(options, progress=False, emulator_process=False)
    jobs = [(directory, p, quiet, resume) for p in participants]
    if processes == 1:
        return [_one(job) for job in jobs]
    with multiprocessing.get_context("fork").Pool(processes) as pool:
        return pool.map(_one, jobs, chunksize=1)
