"""Output folders the analysis owns (report, export): written whole or not at all.

A folder is assembled under a temporary name beside its target and then swapped in, so a
failed run leaves the previous output intact. An existing folder is replaced only if it holds
the owner's marker file (``.cuelab-report``, ``.cuelab-export``); anything else is refused,
so an output never overwrites other files.
"""

from __future__ import annotations

import os
import shutil
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

from analysis.exceptions import StudyDataError

__all__ = ["check_output_folder", "replaced_folder"]


def check_output_folder(out: str | Path, marker: str, what: str) -> Path:
    """Return ``out`` if ``what`` may be written there (new, empty, or with ``marker``).

    Raises
    ------
    StudyDataError
        If ``out`` is a file or a folder with other content.
    """
    out = Path(out)
    if out.exists() and (not out.is_dir() or (any(out.iterdir())
                                              and not (out / marker).is_file())):
        raise StudyDataError(f"{out}: {what} folder: expected a new folder or a previous cuelab "
                             f"{what} (with {marker}), found other content; choose another "
                             "--out")
    return out


@contextmanager
def replaced_folder(out: str | Path, marker: str, what: str) -> Iterator[Path]:
    """Yield a staging folder; on success it replaces ``out`` (marked), on error it is gone."""
    out = check_output_folder(out, marker, what)
    out.parent.mkdir(parents=True, exist_ok=True)
    staging = out.with_name(f".{out.name}.partial-{os.getpid()}")
    shutil.rmtree(staging, ignore_errors=True)
    staging.mkdir(parents=True)
    try:
        yield staging
        (staging / marker).write_text(f"written by cuelab ({what}); replaced on the next run\n",
                                      encoding="utf-8")
        if out.exists():
            old = out.with_name(f".{out.name}.old-{os.getpid()}")
            out.rename(old)
            staging.rename(out)
            shutil.rmtree(old)
        else:
            staging.rename(out)
    except BaseException:
        shutil.rmtree(staging, ignore_errors=True)
        raise
