"""The positional arguments every ``study`` command shares: the study folder and a participant."""

from __future__ import annotations

import argparse
from pathlib import Path

__all__ = ["add_participant", "add_study_folder"]


def add_study_folder(parser: argparse.ArgumentParser, help: str = "study folder") -> None:
    """Add the positional ``DIR`` (:class:`~pathlib.Path`, ``args.dir``)."""
    parser.add_argument("dir", metavar="DIR", type=Path, help=help)


def add_participant(parser: argparse.ArgumentParser, help: str = "participant id") -> None:
    """Add the positional ``ID`` (``args.id``)."""
    parser.add_argument("id", metavar="ID", help=help)
