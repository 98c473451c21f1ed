"""protocols: data shipped with cuelab — studies, manoeuvres, simulators and MCA parameter presets.

Files are found through :mod:`importlib.resources`, never relative to the working directory.
"""

from __future__ import annotations

from importlib import resources
from pathlib import Path

__all__ = ["data_path", "list_names"]

KINDS = ("simulators", "manoeuvres", "studies", "mca", "synthetic", "knob", "analysis")


def data_path(kind: str, name: str) -> Path:
    """Return the path of the shipped file ``name`` (with extension) in folder ``kind``.

    Raises
    ------
    FileNotFoundError
        If ``kind`` is unknown or no such file is shipped (the message lists what is).
    """
    if kind not in KINDS:
        raise FileNotFoundError(f"unknown protocol data kind {kind!r}; expected one of {KINDS}")
    path = Path(str(resources.files(__name__).joinpath(kind, name)))
    if not path.is_file():
        shipped = ", ".join(list_names(kind)) or "none"
        raise FileNotFoundError(f"no shipped {kind} file {name!r} (shipped: {shipped})")
    return path


def list_names(kind: str, suffix: str = "") -> list[str]:
    """List the shipped file names in folder ``kind`` (optionally filtered by ``suffix``)."""
    folder = Path(str(resources.files(__name__).joinpath(kind)))
    if not folder.is_dir():
        return []
    return sorted(p.name for p in folder.iterdir() if p.is_file() and p.name.endswith(suffix))
