"""Reading the analysed recordings of a study in ``processes`` processes, through the cache.

Each worker hashes a recording and, if its sha256 is the one study.db recorded and the cache
holds that content's derivation, returns it; otherwise it reads the file with
:func:`analysis.data.trial_data.read_trial` (the reader of ``ratings.recording.reader`` on
the analysis topics only). It sends back only the derived
:class:`~analysis.data.trial_data.TrialData` (a few kB), so the derivation and the hashing run
in parallel too — the reason this does not call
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


def _attempt(job: ReadJob, cache: Path | None) -> tuple[TrialData | str, bool]:
    """Return the job's data (or error text) and whether it came from the cache."""
    from ratings.exceptions import RatingsError

    hits = []

    def cached(sha256: str) -> TrialData | None:
        # the content study.db recorded, and only that, may come from the cache
        found = load_cached(cache, job.path, sha256) if sha256 == job.sha256 else None
        hits.append(found is not None)
        return found

    try:
        return read_trial(job.path, cached if cache is not None else None), any(hits)
    except (RatingsError, OSError, ValueError, KeyError) as error:
        return f"{type(error).__name__}: {error}", False


def read_all(jobs: Sequence[ReadJob], processes: int, cache: Path | None,
              progress: bool) -> dict[tuple[str, int], TrialData | str]:
    """Return the derived data of every job, from the cache where the content allows.

    Every file is hashed (see :mod:`analysis.data.trial_cache`); a recording that cannot be
    read gives the error text instead of its data, so that all problems of a study are
    reported together.
    """
    from tqdm import tqdm

    results: dict[tuple[str, int], TrialData | str] = {}
    from_cache: set[tuple[str, int]] = set()

    def keep(job: ReadJob, outcome: tuple[TrialData | str, bool]) -> None:
        results[job.key] = outcome[0]
        if outcome[1]:
            from_cache.add(job.key)

    bar = tqdm(total=len(jobs), desc="reading recordings", unit="trial",
               disable=not progress, leave=False)
    try:
        if processes <= 1 or len(jobs) <= 1:
            for job in jobs:
                keep(job, _attempt(job, cache))
                bar.update()
        else:
            import multiprocessing
            from concurrent.futures import ProcessPoolExecutor, as_completed

            methods = multiprocessing.get_all_start_methods()
            context = multiprocessing.get_context("fork" if "fork" in methods else "spawn")
            # forked workers must not copy the parent's objects in a GC pass
            with frozen_gc(), ProcessPoolExecutor(processes, mp_context=context) as pool:
                futures = {pool.submit(_attempt, job, cache): job for job in jobs}
                for future in as_completed(futures):
                    keep(futures[future], future.result())
                    bar.update()
    finally:
        bar.close()
    if cache is not None:
        for job in jobs:
            data = results[job.key]
            if (isinstance(data, TrialData) and data.sha256 == job.sha256
                    and job.key not in from_cache):
                store_cached(cache, data)
    return results
