"""Run a sweep on Dask, resumable, into one table and a Pareto plot (``cuelab mca sweep``).

Every (point, drive) pair is one run (:func:`~mca_runtime.sweep.evaluate.evaluate`),
submitted to a Dask cluster: a ``LocalCluster`` of ``workers`` single-threaded worker
processes on this machine by default, or the existing cluster whose scheduler address is
given (its workers need cuelab installed; nothing else is sent to them). The client writes
each result as soon as it arrives into ``OUT/cache/<key>.json`` (:func:`run_key`), so a
stopped sweep goes on where it stopped and a finished run is never computed twice.

Outputs in ``OUT``: ``runs.csv`` / ``runs.parquet`` (one row per run: the point's
parameters as ``param.<name>``, the drive, every score), ``points.csv`` /
``points.parquet`` (one row per point, aggregated over its drives, with ``pareto``) and
``pareto.png`` (:mod:`mca_runtime.sweep.pareto`). A run that fails is recorded with its
error (``error`` column) and not cached, so it is tried again next time.
"""

from __future__ import annotations

import json
import os
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from mca_runtime.motion import CUE_CHANNELS
from mca_runtime.simulator.definition import load_simulator
from mca_runtime.sweep.evaluate import code_version, evaluate, run_key
from mca_runtime.sweep.pareto import pareto_front, plot_pareto
from mca_runtime.sweep.spec import SweepSpec

__all__ = ["SweepResult", "aggregate_points", "run_sweep"]


@dataclass(frozen=True, eq=False)
class SweepResult:
    """What a sweep produced.

    Attributes
    ----------
    runs, points : pandas.DataFrame
        The two tables (also written to ``OUT``).
    computed, cached, failed : int
        Runs computed now, taken from the cache, failed.
    """

    runs: pd.DataFrame
    points: pd.DataFrame
    computed: int
    cached: int
    failed: int


def _write_json(path: Path, data: dict) -> None:
    temporary = path.with_name(f".{path.name}.tmp-{os.getpid()}")
    temporary.write_text(json.dumps(data, sort_keys=True), encoding="utf-8")
    os.replace(temporary, path)


def aggregate_points(runs: pd.DataFrame, spec: SweepSpec) -> pd.DataFrame:
    """One row per point over its drives: the objectives of :mod:`mca_runtime.sweep.pareto`.

    ``omi_score`` is the mean over drives and channels of ``perceived / perceived_rest``,
    ``physical_score`` the same for the physical OMI, ``false_share_max`` the largest false-cue
    share, ``workspace_use`` the largest peak usage, ``targets_met`` whether every run met
    every target, ``failures`` how many targets were missed in all.
    """
    ok = runs[runs["error"].isna()] if "error" in runs else runs
    rows = []
    for point, group in ok.groupby("point", sort=True):
        perceived = np.array([[group[f"perceived.{c}"], group[f"perceived_rest.{c}"]]
                              for c in CUE_CHANNELS], dtype=float)
        physical = np.array([[group[f"physical.{c}"], group[f"physical_rest.{c}"]]
                             for c in CUE_CHANNELS], dtype=float)
        false = group[[f"false_share.{c}" for c in CUE_CHANNELS]].to_numpy(dtype=float)
        rows.append({
            "point": point,
            **{f"param.{name}": spec.points[point].get(name) for name in spec.points[point]},
            "drives": len(group),
            "omi_score": float(np.mean(perceived[:, 0] / perceived[:, 1])),
            "physical_score": float(np.mean(physical[:, 0] / physical[:, 1])),
            "false_share_max": float(false.max()),
            "workspace_use": float(group["workspace_use"].max()),
            "eq5_5_share_max": float(group["eq5_5_share"].max()),
            "targets_met": bool(group["targets_met"].all()) and len(group) == len(spec.drives),
            "failures": int(sum(len(f.split("; ")) for f in group["failures"] if f)),
        })
    points = pd.DataFrame(rows).set_index("point")
    if len(points):
        points["pareto"] = pareto_front(points)
    return points


def run_sweep(
    spec: SweepSpec,
    out: Path,
    scheduler: str | None = None,
    workers: int = 2,
    progress: Callable[[int], object] | None = None,
    timeout_s: float | None = None,
) -> SweepResult:
    """Run (or resume) a sweep and write its tables and plot into ``out`` (module docstring).

    Parameters
    ----------
    spec : SweepSpec
    out : Path
        Output folder (created).
    scheduler : str, optional
        Address of an existing Dask scheduler (``tcp://host:8786``); default: a LocalCluster.
    workers : int
        Worker processes of the LocalCluster (one thread each).
    progress : callable, optional
        ``progress(total)`` returns a bar with ``update(n)`` and ``close()`` (e.g. tqdm).
    timeout_s : float, optional
        Give up (``TimeoutError``) when the runs have not all finished after this long [s];
        the results that arrived are cached.
    """
    from dask.distributed import Client, LocalCluster, as_completed

    cache = out / "cache"
    cache.mkdir(parents=True, exist_ok=True)
    definition = load_simulator(spec.simulator)
    code = code_version()
    todo, rows = [], []
    for point, params in enumerate(spec.points):
        for drive in spec.drives:
            key = run_key(spec.mca, params, drive, definition.sha256, code)
            path = cache / f"{key}.json"
            if path.is_file():
                stored = json.loads(path.read_text())
                for described in ("mca", "params"):  # what the file holds, for a reader
                    stored.pop(described, None)
                rows.append({"point": point, "key": key, **stored})
            else:
                todo.append((point, drive, key, params))
    cached, failed = len(rows), 0
    if todo:
        cluster = None if scheduler else LocalCluster(
            n_workers=workers, threads_per_worker=1, processes=True, host="127.0.0.1",
            dashboard_address="127.0.0.1:0")
        bar = progress(len(todo)) if progress else None
        try:
            with Client(scheduler or cluster) as client:
                futures = {client.submit(evaluate, spec.mca, params, drive, spec.simulator,
                                         key=f"cuelab-sweep-{key}", pure=False):
                           (point, drive, key) for point, drive, key, params in todo}
                for future in as_completed(futures, timeout=timeout_s):
                    point, drive, key = futures[future]
                    try:
                        row = future.result()
                    except Exception as error:
                        failed += 1
                        rows.append({"point": point, "key": key, "drive": drive,
                                     "error": f"{type(error).__name__}: {error}"})
                    else:
                        _write_json(cache / f"{key}.json",
                                    {**row, "mca": spec.mca, "params": spec.points[point]})
                        rows.append({"point": point, "key": key, **row})
                    if bar is not None:
                        bar.update(1)
        finally:
            if bar is not None:
                bar.close()
            if cluster is not None:
                cluster.close()
    runs = pd.DataFrame(rows)
    if "error" not in runs:
        runs["error"] = None
    for name in sorted({n for p in spec.points for n in p}):
        runs.insert(1, f"param.{name}", [spec.points[p].get(name) for p in runs["point"]])
    runs = runs.sort_values(["point", "drive"]).reset_index(drop=True)
    points = aggregate_points(runs, spec)
    out.mkdir(parents=True, exist_ok=True)
    for name, table in (("runs", runs), ("points", points)):
        table.to_csv(out / f"{name}.csv", index=name == "points")
        table.to_parquet(out / f"{name}.parquet", index=name == "points")
    if len(points):
        plot_pareto(points, out / "pareto.png", f"{spec.path.name}: {spec.mca} on "
                    f"{len(spec.drives)} drive(s), {len(points)} point(s)")
    return SweepResult(runs, points, len(todo) - failed, cached, failed)
