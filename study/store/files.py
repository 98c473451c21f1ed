"""File helpers of the study folder: durable writes and verified recording references."""

from __future__ import annotations

import hashlib
import os
from pathlib import Path

from study.exceptions import RecordingFileError

__all__ = ["checked_recording", "file_sha256", "write_durably"]

_HEX = frozenset("0123456789abcdef")


def file_sha256(path: Path) -> str:
    """Return the sha256 hex digest of a file, read in 1 MiB chunks."""
    digest = hashlib.sha256()
    with open(path, "rb") as stream:
        while chunk := stream.read(1 << 20):
            digest.update(chunk)
    return digest.hexdigest()


def write_durably(path: Path, data: bytes) -> None:
    """Write ``data`` to a new file and fsync it before returning."""
    with open(path, "xb") as stream:
        stream.write(data)
        stream.flush()
        os.fsync(stream.fileno())


def checked_recording(directory: Path, file: str | Path, sha256: str) -> str:
    """Verify that a recording exists and hashes to ``sha256``; return the path to store.

    Parameters
    ----------
    directory : Path
        The study folder; relative ``file`` paths are relative to it, and a file inside it is
        stored relative to it (absolute otherwise).
    file : str or Path
        The recording.
    sha256 : str
        Its sha256 hex digest as computed by the writer.

    Raises
    ------
    RecordingFileError
        If the digest is malformed, the file is missing or its content hashes differently.
    """
    path = Path(file)
    if not path.is_absolute():
        path = directory / path
    if not (isinstance(sha256, str) and len(sha256) == 64 and set(sha256.lower()) <= _HEX):
        raise RecordingFileError(f"{path}: sha256: expected 64 hex digits, found {sha256!r}")
    if not path.is_file():
        raise RecordingFileError(f"{path}: recording: expected a file, found none")
    actual = file_sha256(path)
    if actual != sha256.lower():
        raise RecordingFileError(f"{path}: sha256: expected {sha256.lower()} (given), found "
                                 f"{actual} (file)")
    try:
        return path.resolve().relative_to(directory.resolve()).as_posix()
    except ValueError:
        return str(path.resolve())
