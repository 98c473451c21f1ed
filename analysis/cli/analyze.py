"""``cuelab analyze DIR [--out REPORTDIR]``: the statistics report of a study folder."""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from mca_runtime.cli.registry import CommandRegistry

__all__ = ["register", "run"]

DESCRIPTION = """\
Analyse a study folder and write the report: index.html (demographics, data quality,
reliability and inclusion per participant, validity, tests between the conditions overall,
per section and across repetitions with the assumption checks that selected each test, SPR,
OMI tables, the rating model with cross-checks and leave-one-participant-out validation,
figures as in the thesis) and one CSV per table. Conditions are shown by name with their
blinded codes. Participants whose sessions are still running make the study incomplete
(--allow-incomplete leaves them out); drop-outs and missing trials are analysed as stated in
the report. A study with both real and synthetic participants needs --participants."""


def register(commands: CommandRegistry) -> None:
    """Register ``cuelab analyze``."""
    parser = commands.command(
        "analyze", help="statistics report of a study folder (index.html + CSV tables)",
        description=DESCRIPTION, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("directory", type=Path, metavar="DIR", help="the study folder")
    parser.add_argument("--out", type=Path, metavar="REPORTDIR",
                        help="report folder (default DIR/report); a previous report there is "
                             "replaced, any other folder content is refused")
    parser.add_argument("--participants", choices=("auto", "real", "synthetic", "all"),
                        default="auto",
                        help="which participants to analyse; auto refuses a study that mixes "
                             "real and synthetic ones (default auto)")
    parser.add_argument("--allow-incomplete", action="store_true",
                        help="leave participants whose sessions are in progress out instead "
                             "of refusing the study")
    parser.add_argument("--override", action="append", default=[],
                        metavar="P:include|exclude:REASON",
                        help="manual inclusion decision after visual inspection (repeatable); "
                             "recorded in the report with its reason")
    parser.add_argument("--reference", metavar="CONDITION",
                        help="reference condition of τ_OMI (default: the condition with the "
                             "smallest OMI in each block)")
    parser.add_argument("--offset", choices=("free", "zero", "nonnegative"), default="free",
                        help="rating-model offset C (ch. 6.6.4 used zero; default free)")
    parser.add_argument("--n-max", type=int, default=10,
                        help="largest moving-average length N of the rating model [0.2 s "
                             "samples] (default 10, ch. 6.6.4)")
    parser.add_argument("--alpha", type=float, default=0.05,
                        help="level of the tests and assumption checks (default 0.05)")
    parser.add_argument("--processes", type=int, default=2,
                        help="processes reading recordings (default 2)")
    parser.add_argument("--no-cache", action="store_true",
                        help="read every recording again instead of reusing DIR/.cache/analysis")
    parser.add_argument("--quiet", action="store_true", help="no progress bars")
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Load, analyse and report; print where the report is."""
    from analysis.data.load import load_study
    from analysis.exceptions import StudyDataError
    from analysis.reliability import parse_override
    from analysis.report.html import check_report_folder, write_report
    from analysis.study_analysis import AnalysisOptions, analyze_study

    if not 0 < args.alpha < 1:
        raise StudyDataError(f"--alpha: expected a level between 0 and 1, found {args.alpha}")
    if args.n_max < 1:
        raise StudyDataError(f"--n-max: expected an integer >= 1, found {args.n_max}")
    if args.processes < 1:
        raise StudyDataError(f"--processes: expected >= 1, found {args.processes}")
    overrides = tuple(parse_override(text) for text in args.override)
    out = check_report_folder(args.out if args.out is not None
                              else args.directory / "report")
    start = time.perf_counter()
    progress = not args.quiet
    data = load_study(args.directory, participants=args.participants,
                      allow_incomplete=args.allow_incomplete, processes=args.processes,
                      cache=not args.no_cache, progress=progress)
    loaded = time.perf_counter()
    if args.reference is not None and args.reference not in set(data.conditions["condition"]):
        raise StudyDataError(f"--reference: expected a condition of the study "
                             f"({', '.join(data.conditions['condition'])}), found "
                             f"{args.reference!r}")
    options = AnalysisOptions(alpha=args.alpha, n_max=args.n_max, offset=args.offset,
                              reference=args.reference, overrides=overrides)
    analysis = analyze_study(data, options, progress=progress)
    analysed = time.perf_counter()
    index = write_report(analysis, out, progress=progress)
    done = time.perf_counter()
    people = data.participants
    print(f"cuelab analyze: {int(people['analysed'].sum())} participants analysed "
          f"({int(people.loc[people['analysed'], 'synthetic'].sum())} synthetic), "
          f"{len(analysis.included)} included, {int(data.trials['analysed'].sum())} trials; "
          f"{len(data.quality)} data-quality notes")
    print(f"report: {index}")
    print(f"time: load {loaded - start:.1f} s, analysis {analysed - loaded:.1f} s, report "
          f"{done - analysed:.1f} s", file=sys.stderr)
    return 0
