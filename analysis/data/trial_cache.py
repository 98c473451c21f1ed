"""On-disk cache of :class:`analysis.data.trial_data.TrialData`, keyed by the recording's sha256.

Reading a 5-minute recording costs about a tenth of a CPU second, nearly all of it in the
MCAP reader (decompression and decoding, ``benchmarks/analyze_bench.py``); what the analysis
derives from it is a few kB. The derivation is a pure function of the file's content, so it
is stored once per content as ``<cache>/<sha256>.npz`` (arrays plus one JSON entry).

The key is content, never file metadata: an entry is used only for a file whose sha256,
computed anew from its bytes on every analysis (about 0.013 s per recording, in the reading
processes), equals the sha256 study.db stored when the trial was recorded. A file changed in
any way — a flipped byte with its size and modification time restored included — has another
sha256, is read again, and the analysis' sha256 check names it. Entries of another
:data:`~analysis.data.trial_data.DERIVATION_VERSION` are ignored.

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
    """Return the stored derivation of content ``sha256`` (read from ``path``), or None.

    The caller hashes the file itself: ``sha256`` must be the digest of its bytes now.
    """
    try:
        with np.load(_entry(cache, sha256), allow_pickle=False) as stored:
            info = json.loads(str(stored["info"]))
            if info.get("version") != DERIVATION_VERSION or info.get("sha256") != sha256:
                return None
            arrays = {name: stored[name] for name in TrialData.ARRAYS}
    except (OSError, KeyError, ValueError):
        return None
    return TrialData(path=str(path), sha256=sha256, samples=int(info["samples"]),
                     info=info["info"], **arrays)


def store_cached(cache: Path, data: TrialData) -> bool:
    """Write the entry of ``data`` atomically; return False if the cache is not writable."""
    info = {"version": DERIVATION_VERSION, "sha256": data.sha256, "samples": data.samples,
            "info": data.info}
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
