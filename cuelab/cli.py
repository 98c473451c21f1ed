"""The ``cuelab`` console script: composes the sub-commands each package registers.

Each package owns the commands of its room (``mca_runtime.cli``, ``ratings.cli``,
``study.cli``, ``analysis.cli``); this module only builds the parser, dispatches, and turns
every user error into one clear line on stderr with a non-zero exit status.
"""

from __future__ import annotations

import argparse
import errno
import pkgutil
import sys
from collections.abc import Sequence
from importlib import import_module
from importlib.metadata import version
from types import ModuleType

from analysis.exceptions import AnalysisError
from mca_runtime.cli.registry import CommandRegistry
from mca_runtime.exceptions import McaRuntimeError
from ratings.exceptions import RatingsError
from study.exceptions import StudyError

USER_ERRORS: tuple[type[Exception], ...] = (
    McaRuntimeError,
    RatingsError,
    StudyError,
    AnalysisError,
)
"""Errors caused by bad input or a failed precondition: reported in one line, exit status 2."""

EXIT_USER_ERROR = 2
EXIT_INTERRUPTED = 130

ENVIRONMENT_ERRORS = {
    errno.ENOSPC: "the disk is full: free some space, then run the command again",
    errno.EDQUOT: "the disk quota is used up: free some space, then run the command again",
    errno.EROFS: "the file system is mounted read-only",
    errno.EACCES: "check the permissions of the file and its folder",
    errno.EPERM: "check the permissions of the file and its folder",
}
"""File-system failures that are the machine's state, not a bug: reported in one line."""


def build_parser() -> argparse.ArgumentParser:
    """Build the full ``cuelab`` argument parser with every package's sub-commands."""
    import analysis.cli
    import cuelab.demo
    import mca_runtime.cli
    import ratings.cli
    import study.cli

    parser = argparse.ArgumentParser(
        prog="cuelab",
        description=(
            "Run motion-cueing studies end to end: compute simulator motion with an MCA, run "
            "randomized rated sessions against the simulator, record every trial as MCAP, "
            "replay it, and produce the statistics report."
        ),
    )
    parser.add_argument("--version", action="version", version=f"cuelab {version('cuelab')}")
    packages = (mca_runtime.cli, ratings.cli, study.cli, analysis.cli)
    commands = CommandRegistry(
        parser.add_subparsers(title="commands", metavar="COMMAND", required=True),
        {name: help_ for package in packages for name, help_ in package.GROUPS.items()},
    )
    cuelab.demo.register(commands)
    for package in packages:
        _register_package(package, commands)
    return parser


def _register_package(package: ModuleType, commands: CommandRegistry) -> None:
    """Register every public module of a ``cli`` package that has ``register`` (by name)."""
    names = sorted(m.name for m in pkgutil.iter_modules(package.__path__) if m.name[0] != "_")
    for name in names:
        module = import_module(f"{package.__name__}.{name}")
        if hasattr(module, "register"):
            module.register(commands)


def main(argv: Sequence[str] | None = None) -> int:
    """Run the command line; return the process exit status."""
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except USER_ERRORS as error:
        print(f"cuelab: error: {error}", file=sys.stderr)
        return EXIT_USER_ERROR
    except OSError as error:
        if error.errno not in ENVIRONMENT_ERRORS:
            raise
        where = f"{error.filename}: " if error.filename else ""
        print(f"cuelab: error: {where}{error.strerror} ({ENVIRONMENT_ERRORS[error.errno]})",
              file=sys.stderr)
        return EXIT_USER_ERROR
    except KeyboardInterrupt:
        print("cuelab: interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED
