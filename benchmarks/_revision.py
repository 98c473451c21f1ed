"""A git revision of this repository exported into a folder, to benchmark it side by side."""

from __future__ import annotations

import subprocess
import tarfile
from io import BytesIO
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def export_revision(revision: str, folder: Path) -> Path:
    """Extract the tree of ``revision`` (``git archive``) into ``folder``; return ``folder``."""
    archive = subprocess.run(["git", "-C", str(ROOT), "archive", revision],
                             capture_output=True, check=True).stdout
    with tarfile.open(fileobj=BytesIO(archive)) as tar:
        tar.extractall(folder, filter="data")
    return folder
