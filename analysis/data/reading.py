"""Reading the analysed recordings of a study: cache first, then ``processes`` processes.

Each worker reads a recording with :func:`analysis.data.trial_data.read_trial` (the reader of
``ratings.recording.reader`` on the analysis topics only, plus the file's sha256) and sends back
only the derived :class:`~analysis.data.trial_data.TrialData` (a few kB), so the derivation and the
hashing run in parallel too — the reason this does not call
``ratings.recording.reader.read_trials``, which returns whole recordings to the caller. Workers are
forked (as ``read_trials`` does, with the parent's objects frozen for the GC); results go into the
cache (:mod:`analysis.data.trial_cache`) when their sha256 is the one study.db recorded.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

from analysis.data.trial_cache import load_cached, store_cached
from analysis.data.trial_data import TrialData, read_trial
from mca_runtime.process_tuning import frozen_gc

__all__ = ["ReadJob", "read_all"]


@dataclass(frozen=True)
class ReadJob:
    """One recording to read: (participant, trial index), its path and study.db's sha256."""

    key: tuple[str, int]
    path: Path
    sha256: str


def _attempt(path: Path) -> TrialData | str:
    from ratings.exceptions import RatingsError

    try:
        return read_trial(path)
    except (RatingsError, OSError, ValueError, KeyError) as error:
        return f"{type(error).__name__}: {error}"


def read_all(jobs: Sequence[ReadJob], processes: int, cache: Path | None,
              progress: bool) -> dict[tuple[str, int], TrialData | str]:
    """Return the derived data of every job: cached, else read in ``processes`` processes.

    A recording that cannot be read gives the error text instead of its data, so that all
    problems of a study are reported together.
    """
    from tqdm import tqdm

    results: dict[tuple[str, int], TrialData | str] = {}
    todo = []
    for job in jobs:
        cached = load_cached(cache, job.path, job.sha256) if cache is not None else None
        if cached is None:
            todo.append(job)
        else:
            results[job.key] = cached
    bar = tqdm(total=len(jobs), initial=len(results), desc="reading recordings", unit="trial",
               disable=not progress, leave=False)
    try:
        if processes <= 1 or len(todo) <= 1:
            for job in todo:
                results[job.key] = _attempt(job.path)
                bar.update()
        else:
            import multiprocessing
            from concurrent.futures import ProcessPoolExecutor, as_completed

            methods = multiprocessing.get_all_start_methods()
            context = multiprocessing.get_context("fork" if "fork" in methods else "spawn")
            # forked workers must not copy the parent's objects in a GC pass
            with frozen_gc(), ProcessPoolExecutor(processes, mp_context=context) as pool:
                futures = {pool.submit(_attempt, job.path): job for job in todo}
                for future in as_completed(futures):
                    results[futures[future].key] = future.result()
                    bar.update()
    finally:
        bar.close()
    if cache is not None:
        for job in todo:
            data = results[job.key]
            if isinstance(data, TrialData) and data.sha256 == job.sha256:
                store_cached(cache, data)
    return results
