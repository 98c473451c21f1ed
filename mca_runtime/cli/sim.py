"""``cuelab sim check``: validate a simulator definition and report its workspace."""

from __future__ import annotations

import argparse

from mca_runtime.cli.registry import CommandRegistry

__all__ = ["register"]

_CHECK_DESCRIPTION = """\
Validate a simulator definition (a shipped name such as 'dim', or the path of a TOML file)
and print a report: the DoF limits (thesis Table 2.2), each actuator's neutral length
against its stroke, how much of the actuator limits every single-DoF excursion to its
Table 2.2 limit uses (position, and velocity/acceleration from the neutral pose), the
worst combined excursion (a corner of the DoF box) per mechanism and level with the
actuator limit it exceeds, and the range of the Jacobian condition number over random
poses (no internal singularity, eq. 2.40). A file that is not a valid definition gives
one line per problem on stderr and exit status 2."""


def register(commands: CommandRegistry) -> None:
    """Add ``sim check`` to the ``sim`` group."""
    parser = commands.group("sim").add_parser(
        "check",
        help="validate a simulator definition and report its workspace",
        description=_CHECK_DESCRIPTION,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument(
        "file",
        nargs="?",
        default="dim",
        metavar="FILE",
        help="shipped simulator name or path of a .toml definition (default: dim)",
    )
    parser.set_defaults(func=_check)


def _check(args: argparse.Namespace) -> int:
    from mca_runtime.simulator.definition import load_simulator
    from mca_runtime.simulator.report import simulator_report

    for line in simulator_report(load_simulator(args.file)):
        print(line)
    return 0
