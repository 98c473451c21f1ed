"""One process per participant's session: an OS file lock that a crash releases.

``session run`` and ``session resume`` hold an exclusive ``flock`` on
``DIR/.locks/<participant>.lock`` for as long as they run. A second process for the same
participant is refused at once with the holder's process id and start time; the kernel drops
the lock when the holder ends in any way (exit, Ctrl-C, a crash, kill -9), so a dead session
never blocks its resume, and nothing in study.db has to be cleaned up. ``study status`` asks
the same lock whether a session is running: an active participant whose lock is free is shown
as ``interrupted``.
"""

from __future__ import annotations

import contextlib
import fcntl
import json
import os
import time
from pathlib import Path

from study.exceptions import SessionLockedError

__all__ = ["LOCKS", "SessionLock", "session_running"]

LOCKS = ".locks"
"""Folder of the lock files inside the study folder."""


def _path(directory: Path, participant: str) -> Path:
    return Path(directory) / LOCKS / f"{participant}.lock"


class SessionLock:
    """The exclusive lock of one participant's session (lifecycle: acquire, release).

    Parameters
    ----------
    directory : Path
        The study folder.
    participant : str

    Raises
    ------
    SessionLockedError
        Another process holds the lock; the message names its PID and when it started.
    """

    def __init__(self, directory: Path, participant: str) -> None:
        path = _path(directory, participant)
        path.parent.mkdir(exist_ok=True)
        self._fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o644)
        try:
            fcntl.flock(self._fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            holder = _holder(self._fd)
            os.close(self._fd)
            raise SessionLockedError(
                f"{path.parent.parent}: participant {participant}: a session is already "
                f"running for this participant ({holder}); one process per session — wait "
                "for it to end, or stop it, then use cuelab session resume") from None
        os.ftruncate(self._fd, 0)
        os.write(self._fd, json.dumps({"pid": os.getpid(), "started": time.strftime(
            "%Y-%m-%dT%H:%M:%S%z")}).encode())
        os.fsync(self._fd)

    def release(self) -> None:
        """Release the lock (idempotent)."""
        if self._fd >= 0:
            fcntl.flock(self._fd, fcntl.LOCK_UN)
            os.close(self._fd)
            self._fd = -1

    def __enter__(self) -> SessionLock:
        return self

    def __exit__(self, *exc: object) -> None:
        self.release()


def _holder(fd: int) -> str:
    with contextlib.suppress(OSError, ValueError):
        os.lseek(fd, 0, os.SEEK_SET)
        info = json.loads(os.read(fd, 4096) or b"{}")
        return f"process {info['pid']}, started {info['started']}"
    return "a process that has not yet said which"


def session_running(directory: Path, participant: str) -> bool:
    """Whether a live process holds the participant's session lock."""
    path = _path(directory, participant)
    if not path.exists():
        return False
    fd = os.open(path, os.O_RDONLY)
    try:
        fcntl.flock(fd, fcntl.LOCK_SH | fcntl.LOCK_NB)
    except BlockingIOError:
        return True
    else:
        fcntl.flock(fd, fcntl.LOCK_UN)
        return False
    finally:
        os.close(fd)
