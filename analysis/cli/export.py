"""``cuelab export DIR --to csv|parquet [--out D]``: a study's tidy data for other tools."""

from __future__ import annotations

import argparse
from pathlib import Path

from mca_runtime.cli.registry import CommandRegistry

__all__ = ["register", "run"]

DESCRIPTION = """\
Write the tidy data of a study folder for R, JASP or MATLAB: per 5 Hz sample the continuous
rating (CR) and the OMI of every analysed trial as the analysis uses them, the same at the
recorded 100 Hz rate (knob value, raw value, flag; OMI per channel), per trial and section
the 100 Hz OMI sums, per trial the PR and per section the SPR with their provenance,
participants, conditions (names and blinded codes), sections, trials, reliability and the
inclusion decision with its reason, data-quality notes, the frozen protocol, and
data_dictionary.csv (table, column, unit, meaning). One file per table; the folder is
replaced whole on the next export, any other folder is refused. Participants are selected as
by cuelab analyze."""


def register(commands: CommandRegistry) -> None:
    """Register ``cuelab export``."""
    parser = commands.command(
        "export", help="tidy tables of a study (CSV or Parquet) with a data dictionary",
        description=DESCRIPTION, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("directory", type=Path, metavar="DIR", help="the study folder")
    parser.add_argument("--to", choices=("csv", "parquet"), required=True,
                        help="file format of the tables")
    parser.add_argument("--out", type=Path, metavar="D",
                        help="export folder (default DIR/export); a previous export there is "
                             "replaced, any other folder content is refused")
    parser.add_argument("--participants", choices=("auto", "real", "synthetic", "all"),
                        default="auto",
                        help="which participants (as cuelab analyze; default auto)")
    parser.add_argument("--allow-incomplete", action="store_true",
                        help="leave participants whose sessions are in progress out")
    parser.add_argument("--override", action="append", default=[],
                        metavar="P:include|exclude:REASON",
                        help="manual inclusion decision, as cuelab analyze (repeatable)")
    parser.add_argument("--no-raw", action="store_true",
                        help="leave out the 100 Hz tables (cr_raw, omi_raw), which need every "
                             "recording read again and are the largest")
    parser.add_argument("--processes", type=int, default=2,
                        help="processes reading recordings (default 2)")
    parser.add_argument("--quiet", action="store_true", help="no progress bars")
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Load the study and write the export; print where it is."""
    from analysis._output_folder import check_output_folder
    from analysis.data.load import load_study
    from analysis.exceptions import StudyDataError
    from analysis.export import MARKER, export_study
    from analysis.reliability import parse_override

    if args.processes < 1:
        raise StudyDataError(f"--processes: expected >= 1, found {args.processes}")
    overrides = tuple(parse_override(text) for text in args.override)
    out = check_output_folder(args.out if args.out is not None
                              else args.directory / "export", MARKER, "export")
    data = load_study(args.directory, participants=args.participants,
                      allow_incomplete=args.allow_incomplete, processes=args.processes,
                      progress=not args.quiet)
    files = export_study(data, out, args.to, overrides=overrides, raw=not args.no_raw,
                         progress=not args.quiet)
    print(f"cuelab export: {len(files)} files ({args.to}) in {out}; columns described in "
          f"{out / 'data_dictionary.csv'}")
    return 0
