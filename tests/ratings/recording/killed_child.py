"""Kill a recording child process with SIGKILL mid-trial and read back what it left on disk."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import warnings
from pathlib import Path

from ratings.recording.reader import Recording, RecoveredRecordingWarning, read_recording
from tests import REPO


def kill_while_recording(child: str, path: Path, *args: str,
                         at_s: float = 4.0) -> tuple[Recording, float]:
    """Run ``child`` (Python source; argv: ``path``, ``args``) and SIGKILL it mid-trial.

    The child prints the trial time [s] it has written up to, one line per write; it is
    killed once that reaches ``at_s``. Returns the recording recovered from ``path``
    (asserting that the reader warned it was recovered) and the last time reported [s].
    """
    process = subprocess.Popen([sys.executable, "-c", child, str(path), *args],
                               stdout=subprocess.PIPE, text=True, cwd=REPO,
                               env={**os.environ, "PYTHONPATH": str(REPO)})
    try:
        for line in process.stdout:
            reported = float(line)
            if reported >= at_s:
                break
        os.kill(process.pid, signal.SIGKILL)
    finally:
        process.wait(timeout=30)
    assert process.returncode == -signal.SIGKILL
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        recording = read_recording(path)
    assert any(issubclass(w.category, RecoveredRecordingWarning) for w in caught)
    return recording, reported
