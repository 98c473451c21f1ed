"""Scorecard of MCA presets on a set of drives (issue 17): the numbers of the report.

For each MCA (``--mca KIND[:NAME=VALUE,...]``, repeatable) and each drive of the set
(``--set evaluation`` by default, protocols/mca/evaluation.toml), run the MCA through the
drive and print its cue scores (mca_runtime.cue_scores) beside a simulator at rest, the
targets it misses (mca_runtime.cue_targets) and the ranking check of the kinds.

    nice -n 19 .venv/bin/python benchmarks/mca_scorecard.py --mca mpc --mca filt --set evaluation
"""

from __future__ import annotations

import argparse
import json
import sys

from tqdm import tqdm

from mca_runtime.cue_scores import score_run
from mca_runtime.cue_targets import load_evaluation, order_failures, target_failures
from mca_runtime.manoeuvres.catalogue import load_manoeuvre
from mca_runtime.mca import make_mca, run_streaming
from mca_runtime.motion import CUE_CHANNELS
from mca_runtime.simulator.definition import load_simulator


def _mca(text: str) -> tuple[str, str, dict[str, str]]:
    kind, _, rest = text.partition(":")
    params = dict(item.split("=", 1) for item in rest.split(",") if item)
    return text, kind, params


def _table(label: str, scores) -> list[str]:
    cues = scores.cues
    rows = [f"| {label} | " + " | ".join(CUE_CHANNELS) + " |",
            "|---|" + "---|" * len(CUE_CHANNELS)]
    for name, mine, rest in (("physical OMI (rest)", cues.physical, cues.physical_rest),
                             ("perceived OMI (rest)", cues.perceived, cues.perceived_rest)):
        rows.append(f"| {name} | " + " | ".join(f"{m:.4f} ({r:.4f})" for m, r
                                                 in zip(mine, rest, strict=True)) + " |")
    for name, share in (("false cues %", cues.false_share), ("missing cues %", cues.missing_share),
                        ("missing at rest %", cues.missing_share_rest)):
        rows.append(f"| {name} | " + " | ".join(f"{100 * s:.2f}" for s in share) + " |")
    return rows


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--mca", action="append", required=True, metavar="KIND[:K=V,...]")
    parser.add_argument("--set", default="evaluation")
    parser.add_argument("--manoeuvre", action="append", help="drives instead of --set")
    parser.add_argument("--sim", default="dim")
    parser.add_argument("--json", metavar="FILE", help="also write all scores as JSON")
    args = parser.parse_args()
    definition = load_simulator(args.sim)
    evaluation = load_evaluation()
    drives = args.manoeuvre or list(evaluation.drives(args.set))
    everything: dict[str, dict[str, object]] = {}
    for drive in drives:
        vehicle = load_manoeuvre(drive)
        physical = {}
        print(f"\n### {drive} ({vehicle.duration:.0f} s)\n")
        for label, kind, params in map(_mca, args.mca):
            mca = make_mca(kind, definition, params, vehicle)
            run = run_streaming(mca, vehicle, lambda it, n=vehicle.n, d=f"{label} {drive}":
                                tqdm(it, total=n, desc=d, file=sys.stderr, leave=False))
            scores = score_run(definition, vehicle, run.motion)
            physical[kind] = dict(zip(CUE_CHANNELS, scores.cues.physical.tolist(), strict=True))
            failures = target_failures(scores, evaluation)
            neglected = ", ".join(f"{v:.3f}" for v in scores.neglected_max)
            print("\n".join(_table(label, scores)))
            print(f"\neq. 5.5 terms: max x, y, z {neglected} m/s², above 0.17 m/s² "
                  f"{100 * scores.neglected_share:.2f} % of the time; limits "
                  f"{'kept' if scores.in_limits else 'EXCEEDED'}; "
                  f"targets: {'all met' if not failures else 'MISSED: ' + '; '.join(failures)}\n")
            everything.setdefault(drive, {})[label] = {**scores.as_dict(), "failures": failures}
        ordering = order_failures(physical, evaluation)
        print(f"ranking {' < '.join(k for k in evaluation.order_kinds if k in physical)}: "
              + ("kept" if not ordering else "BROKEN: " + "; ".join(ordering)))
    if args.json:
        with open(args.json, "w", encoding="utf-8") as stream:
            json.dump(everything, stream, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
