"""``cuelab mca sweep``: a tuning sweep of MCA parameters over drives, on Dask."""

from __future__ import annotations

import argparse
from pathlib import Path

from mca_runtime.cli.registry import CommandRegistry

__all__ = ["register"]

_DESCRIPTION = """\
Run a grid or random search over MCA parameters (SPEC.toml: the MCA kind, the drives -- a set
of protocols/mca/evaluation.toml such as "tuning", or a list --, the fixed parameters and the
swept ones; see protocols/mca/sweeps/ and docs/mca-sweep.md). Every point runs on every drive
and is scored on all six channels: physical and perceived OMI beside a simulator at rest,
false- and missing-cue time shares, the eq. 5.5 terms, limit usage, and the targets of
protocols/mca/evaluation.toml it misses.

The runs go to a Dask cluster: by default a LocalCluster on this machine (--workers worker
processes, one thread each); --scheduler ADDRESS uses an existing cluster unchanged (its
workers need the same cuelab installed). Each result is cached in OUT/cache under a hash of
(parameters, drive, simulator, code version) as soon as it arrives, so a stopped sweep
resumes where it stopped. Results: OUT/runs.csv|parquet (one row per run), OUT/points.csv|
parquet (one row per point, with the Pareto front) and OUT/pareto.png (OMI against false
cues, coloured by workspace use). Run it under `nice -n 19` on a shared machine."""


def register(commands: CommandRegistry) -> None:
    """Add ``mca sweep`` to the ``mca`` group."""
    parser = commands.group("mca").add_parser(
        "sweep",
        help="tuning sweep of MCA parameters over drives on Dask (resumable; table + plot)",
        description=_DESCRIPTION,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("spec", type=Path, metavar="SPEC.toml", help="the sweep specification")
    parser.add_argument("--out", required=True, type=Path, metavar="DIR",
                        help="output folder (created; an existing one is resumed)")
    parser.add_argument("--scheduler", metavar="ADDRESS",
                        help="address of an existing Dask scheduler, e.g. tcp://10.0.0.5:8786 "
                             "(default: a LocalCluster on this machine)")
    parser.add_argument("--workers", type=int, default=2, metavar="N",
                        help="LocalCluster worker processes (default: 2)")
    parser.set_defaults(func=_sweep)


def _sweep(args: argparse.Namespace) -> int:
    import sys

    from tqdm import tqdm

    from mca_runtime.exceptions import McaConfigError
    from mca_runtime.sweep.run import run_sweep
    from mca_runtime.sweep.spec import load_spec

    if args.workers < 1:
        raise McaConfigError(f"--workers: expected at least 1, got {args.workers}")
    spec = load_spec(args.spec)
    print(f"sweep {args.spec}: MCA {spec.mca}, {len(spec.points)} point(s) x "
          f"{len(spec.drives)} drive(s) ({', '.join(spec.drives)}); swept: "
          f"{', '.join(spec.swept)}", file=sys.stderr)

    def progress(total: int):
        return tqdm(total=total, desc="mca sweep", unit="run", file=sys.stderr, smoothing=0.1)

    result = run_sweep(spec, args.out, args.scheduler, args.workers, progress)
    print(f"{result.computed} run(s) computed, {result.cached} from the cache, "
          f"{result.failed} failed; tables and pareto.png in {args.out}")
    points = result.points
    if len(points):
        columns = [c for c in points.columns if c.startswith("param.")] + [
            "omi_score", "physical_score", "false_share_max", "workspace_use", "targets_met",
            "pareto"]
        print(points.sort_values("omi_score")[columns].head(10).to_string())
    return 1 if result.failed else 0
