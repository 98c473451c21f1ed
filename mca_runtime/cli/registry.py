"""The registry that every package's commands are added to (``register(commands)``).

It lives in the lowest package so that each package's ``cli`` can name its type without
importing a package above it; :mod:`cuelab.cli` creates it and hands it to every package.
A package declares the command groups it owns in its ``cli/__init__.py`` (``GROUPS``, name →
one-line help) and adds its sub-commands to them, or to a group another package declared
(``mca run`` lives in ``ratings``, the ``mca`` group in ``mca_runtime``).
"""

from __future__ import annotations

import argparse
from collections.abc import Mapping

from mca_runtime.exceptions import McaRuntimeError

__all__ = ["CommandRegistry"]


class CommandRegistry:
    """Command groups and top-level commands of one ``cuelab`` parser.

    Parameters
    ----------
    subparsers : argparse._SubParsersAction
        The top-level sub-command action of the ``cuelab`` parser.
    groups : mapping of str to str
        Every command group the packages declare, with its one-line help.
    """

    def __init__(self, subparsers: argparse._SubParsersAction, groups: Mapping[str, str]) -> None:
        self._subparsers = subparsers
        self._help = dict(groups)
        self._groups: dict[str, argparse._SubParsersAction] = {}

    def group(self, name: str) -> argparse._SubParsersAction:
        """Return the sub-command action of group ``name`` (created on first use)."""
        if name not in self._help:
            raise McaRuntimeError(f"command group {name!r} is declared by no package's "
                                  f"cli GROUPS (declared: {', '.join(sorted(self._help))})")
        if name not in self._groups:
            help_ = self._help[name]
            parser = self._subparsers.add_parser(name, help=help_, description=help_)
            self._groups[name] = parser.add_subparsers(
                title=f"{name} commands", metavar="COMMAND", required=True
            )
        return self._groups[name]

    def command(self, name: str, **kwargs: object) -> argparse.ArgumentParser:
        """Add a top-level command without sub-commands (``demo``, ``replay``, ``analyze``)."""
        return self._subparsers.add_parser(name, **kwargs)
