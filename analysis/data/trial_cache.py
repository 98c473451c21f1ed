"""On-disk cache of :class:`analysis.data.trial_data.TrialData`, keyed by the recording's sha256.

Reading a 5-minute recording costs about half a CPU second, nearly all of it in the MCAP
reader (decompression and JSON decoding, ``benchmarks/analyze_bench.py``); what the analysis
derives from it is a few kB. Recordings are never overwritten (``ratings.recording.recorder``) and
study.db stores each one's sha256, so the derived data is stored once per file as
``<cache>/<sha256>.npz`` (arrays plus one JSON entry) and reused while the file still has the
size and modification time it had when it was read — the check ``git`` and ``make`` use. A
changed or replaced file is read and hashed again, so the sha256 check of the analysis still
sees it. Entries of another :data:`~analysis.data.trial_data.DERIVATION_VERSION` are ignored.

Nothing in the cache is original data: deleting the folder only costs the next analysis the
reading time. A cache that cannot be written (read-only study folder) is skipped.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np

from analysis.data.trial_data import DERIVATION_VERSION, TrialData

__all__ = ["CACHE_DIR", "load_cached", "store_cached"]

CACHE_DIR = Path(".cache") / "analysis"
"""Where the cache lives, relative to the study folder."""


def _entry(cache: Path, sha256: str) -> Path:
    return cache / f"{sha256}.npz"


def load_cached(cache: Path, path: Path, sha256: str) -> TrialData | None:
    """Return the cached data of ``path`` if its entry exists and the file is unchanged."""
    entry = _entry(cache, sha256)
    try:
        status = path.stat()
        with np.load(entry, allow_pickle=False) as stored:
            info = json.loads(str(stored["info"]))
            if (info.get("version") != DERIVATION_VERSION or info.get("sha256") != sha256
                    or info.get("size") != status.st_size
                    or info.get("mtime_ns") != status.st_mtime_ns):
                return None
            arrays = {name: stored[name] for name in TrialData.ARRAYS}
    except (OSError, KeyError, ValueError):
        return None
    return TrialData(path=str(path), sha256=sha256, size=status.st_size,
                     mtime_ns=status.st_mtime_ns, samples=int(info["samples"]),
                     info=info["info"], **arrays)


def store_cached(cache: Path, data: TrialData) -> bool:
    """Write the entry of ``data`` atomically; return False if the cache is not writable."""
    info = {"version": DERIVATION_VERSION, "sha256": data.sha256, "size": data.size,
            "mtime_ns": data.mtime_ns, "samples": data.samples, "info": data.info}
    entry = _entry(cache, data.sha256)
    partial = entry.with_name(f".{entry.name}.{os.getpid()}.partial")
    try:
        cache.mkdir(parents=True, exist_ok=True)
        with open(partial, "wb") as stream:
            np.savez(stream, info=np.array(json.dumps(info)),
                     **{name: getattr(data, name) for name in TrialData.ARRAYS})
        os.replace(partial, entry)
    except OSError:
        partial.unlink(missing_ok=True)
        return False
    return True
