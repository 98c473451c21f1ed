"""A session process killed with SIGKILL at random instants, then resumed, runs each trial once."""

from __future__ import annotations

import os
import random
import signal
import subprocess
import sys
import time
import warnings
from collections import defaultdict
from pathlib import Path

import pytest

from ratings.recording.reader import RecoveredRecordingWarning, read_recording
from study.store.files import file_sha256
from study.store.folder import Study
from tests import REPO
from tests.study.session_helpers import KILL, create_study, enrol_synthetic, short_manoeuvre

RUNNER = r"""
import sys
from study.session.runner import SessionOptions, run_session
from tests.study.session_helpers import short_manoeuvre

folder, participant, mode = sys.argv[1:4]
print("ready", flush=True)
options = SessionOptions(synthetic=True, fast=True, progress=False,
                         load_manoeuvre=short_manoeuvre)
result = run_session(folder, participant, options, resume=mode == "resume")
print("done", result.stopped, flush=True)
"""


def _spawn(folder: Path, mode: str) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-c", RUNNER, str(folder), "P01", mode], cwd=REPO,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


@pytest.mark.slow
def test_sigkill_at_random_instants_then_resume_completes_each_trial_exactly_once(tmp_path):
    study = create_study(tmp_path, KILL)
    enrol_synthetic(study, "P01")
    folder = study.directory
    slots = [t.index for t in study.plan("P01").trials if not t.reserve]
    study.close()

    def status() -> str:
        with Study.open(folder) as study:
            return study.participant("P01").status

    def recordings() -> set[Path]:
        return set((folder / "recordings").glob("*/*.mcap"))

    rng = random.Random(7)
    kills, mode = 0, "run"
    while status() != "completed":
        before = recordings()
        proc = _spawn(folder, mode)
        assert proc.stdout.readline().strip() == "ready", proc.stderr.read()
        # A random instant once the drives have begun (a fast drive of the 7-s course takes
        # some 20 ms, the session around it not much more).
        deadline = time.monotonic() + 30
        while recordings() == before and proc.poll() is None and time.monotonic() < deadline:
            time.sleep(0.002)
        time.sleep(rng.uniform(0.0, 0.06))
        if proc.poll() is None and kills < 3:
            os.kill(proc.pid, signal.SIGKILL)
        returncode = proc.wait()
        out, err = proc.stdout.read(), proc.stderr.read()
        proc.stdout.close()
        proc.stderr.close()
        mode = "resume"
        if returncode == -signal.SIGKILL:
            kills += 1
        else:   # it ran to the end before the kill came
            assert returncode == 0 and out.split()[-2:] == ["done", "completed"], err
    assert kills == 3
    assert status() == "completed"

    with Study.open(folder) as study:
        attempts = defaultdict(list)
        for trial in study.trials("P01"):
            attempts[trial.index].append(trial)
        assert sorted(attempts) == slots
        interrupted = 0
        for index, tries in attempts.items():
            statuses = [t.status for t in tries]
            assert statuses.count("completed") == 1 and statuses[-1] == "completed", statuses
            assert set(statuses[:-1]) <= {"repeated"}
            done = tries[-1]
            assert done.sha256 == file_sha256(folder / done.file)
            assert read_recording(folder / done.file).clean
            for killed in tries[:-1]:
                interrupted += 1
                path = study.recording_path(killed)
                if not path.exists():
                    continue   # killed before its recording was created
                with warnings.catch_warnings():
                    warnings.simplefilter("ignore", RecoveredRecordingWarning)
                    partial = read_recording(path)   # recoverable up to its last chunk
                assert partial.metadata.trial_index == index
                # whole seconds of every 100 Hz topic, exactly the drive's first samples; the
                # chunks of both chunk groups of a second go into the file in one write, which
                # only a kill inside that system call can cut after the trial group's chunk
                vehicle = short_manoeuvre(killed.manoeuvre)
                t = partial.array("/vehicle/motion", "t")
                assert t.tobytes() == vehicle.t[: t.size].tobytes()
                assert len(partial["/sim/cues"]) == t.size
                simulator = partial.array("/sim/command", "t")
                assert simulator.tobytes() == vehicle.t[: simulator.size].tobytes()
                assert len(partial["/sim/actuators"]) == simulator.size
                assert simulator.size == t.size or (
                    simulator.size % 100 == 0 and 0 < t.size - simulator.size <= 100)
                assert t.size % 100 == 0 or t.size == vehicle.n
                journal = [e for e in study.events("P01") if e["kind"] == "partial_recording"
                           and e["trial"] == killed.id]
                assert [e["sha256"] for e in journal] == [file_sha256(path)]
        assert interrupted >= 1
        files = [t.file for t in study.trials("P01") if t.file]
        assert len(files) == len(set(files))
        assert study.participant("P01").status == "completed"
