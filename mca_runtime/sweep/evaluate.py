"""One sweep run: an MCA with one set of parameters on one drive, scored as one table row.

:func:`evaluate` is what a Dask worker executes (it imports everything it needs, so any
worker with cuelab installed can run it); :func:`run_key` names its cached result by a hash
of the parameters, the drive, the simulator file and the code version
(:func:`code_version`: a hash of the ``mca_runtime`` sources and the ``protocols`` data
they read), so a changed MCA, drive or preset file never reuses an old result.
"""

from __future__ import annotations

import hashlib
import json
import time
from functools import lru_cache
from importlib.metadata import PackageNotFoundError, version
from pathlib import Path

import numpy as np

import mca_runtime
import protocols
from mca_runtime.cue_scores import score_run
from mca_runtime.cue_targets import target_failures
from mca_runtime.manoeuvres.catalogue import load_manoeuvre
from mca_runtime.mca import make_mca, run_streaming
from mca_runtime.motion import CUE_CHANNELS
from mca_runtime.simulator.definition import load_simulator

__all__ = ["code_version", "evaluate", "run_key"]

_DATA_KINDS = ("mca", "manoeuvres", "simulators")


@lru_cache(maxsize=1)
def code_version() -> str:
    """Hash (hex, 16 digits) of the cuelab version, the ``mca_runtime`` sources and the data."""
    digest = hashlib.sha256()
    try:
        digest.update(version("cuelab").encode())
    except PackageNotFoundError:
        digest.update(b"unknown")
    roots = [(Path(mca_runtime.__file__).parent, "*.py")] + [
        (Path(str(protocols.data_path("mca", "evaluation.toml"))).parents[1] / kind, "*")
        for kind in _DATA_KINDS
    ]
    for root, pattern in roots:
        for path in sorted(root.rglob(pattern)):
            if path.is_file() and "__pycache__" not in path.parts:
                digest.update(str(path.relative_to(root.parent)).encode())
                digest.update(path.read_bytes())
    return digest.hexdigest()[:16]


def run_key(kind: str, params: dict[str, str], drive: str, simulator_sha256: str,
            code: str) -> str:
    """Cache key of one run: sha256 (hex) of everything its result depends on."""
    text = json.dumps({"mca": kind, "params": params, "drive": drive,
                       "simulator": simulator_sha256, "code": code}, sort_keys=True)
    return hashlib.sha256(text.encode()).hexdigest()


def evaluate(kind: str, params: dict[str, str], drive: str, simulator: str) -> dict[str, object]:
    """Run MCA ``kind`` with ``params`` on ``drive`` and return its scores as one flat row.

    Columns: ``drive``, ``elapsed_s``, ``step_ms_p99``, ``<score>.<channel>`` for every
    score of :class:`~mca_runtime.cue_scores.CueScores`, ``eq5_5_max.<axis>``,
    ``eq5_5_share``, ``in_limits``, ``workspace_use`` (largest peak usage of any limit),
    ``failures`` (the targets missed, ``; ``-joined) and ``targets_met``.
    """
    start = time.perf_counter()
    definition = load_simulator(simulator)
    vehicle = load_manoeuvre(drive)
    mca = make_mca(kind, definition, params, vehicle)
    step_ms: list[float] = []

    def timed(indices):
        for k in indices:
            tick = time.perf_counter()
            yield k
            step_ms.append(1e3 * (time.perf_counter() - tick))

    run = run_streaming(mca, vehicle, timed)
    scores = score_run(definition, vehicle, run.motion)
    failures = target_failures(scores)
    row: dict[str, object] = {"drive": drive}
    for name, channels in scores.cues.as_dict().items():
        row.update({f"{name}.{channel}": channels[channel] for channel in CUE_CHANNELS})
    row.update({f"eq5_5_max.{axis}": float(v) for axis, v in zip("xyz", scores.neglected_max,
                                                                 strict=True)})
    row["eq5_5_share"] = scores.neglected_share
    row["in_limits"] = scores.in_limits
    row["workspace_use"] = max(max(levels.values()) for levels in scores.peak_usage.values())
    row["failures"] = "; ".join(failures)
    row["targets_met"] = not failures
    row["step_ms_p99"] = float(np.percentile(step_ms, 99))
    row["elapsed_s"] = time.perf_counter() - start
    return row
