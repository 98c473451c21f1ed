"""A runner process killed with SIGKILL at random instants, then resumed, runs every trial once."""

import hashlib
import os
import random
import signal
import sqlite3
import subprocess
import sys
import time
from collections import defaultdict
from pathlib import Path

import pytest

from study.store.folder import Study
from study.store.repair import repair_store
from tests import REPO
from tests.study.store.test_database import dump
from tests.study.study_helpers import BASE_PROTOCOL

# A minimal session runner: resume, then start / record / rate / complete until the plan is done.
RUNNER = r"""
import hashlib, os, sys, time
from study.store.folder import Study

folder, participant = sys.argv[1], sys.argv[2]
study = Study.open(folder)
study.resume_point(participant)
print("ready", flush=True)
while (trial := study.next_trial(participant)) is not None:
    trial = study.start_trial(participant, trial.index)
    path = study.recording_path(trial)
    path.parent.mkdir(parents=True, exist_ok=True)
    data = f"{trial.index}:{trial.attempt}".encode()
    with open(path, "xb") as stream:          # "x": an existing recording is never overwritten
        stream.write(data)
        stream.flush()
        os.fsync(stream.fileno())
    time.sleep(0.003)                          # "driving"
    if "PR" in trial.ratings:
        study.record_posthoc(participant, float(trial.index), entered_by="synthetic")
    study.complete_trial(participant, path, hashlib.sha256(data).hexdigest())
print("done", flush=True)
"""

PROTOCOL = (BASE_PROTOCOL
            .replace('conditions = ["FILT", "BM", "MPC"]\nrepetitions = 2',
                     'conditions = ["FILT", "BM", "MPC"]\nrepetitions = 8')
            .replace("[section_groups]", "[policy]\nmax_attempts = 20\n\n[section_groups]"))


def spawn(folder: Path) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-c", RUNNER, str(folder), "P01"], cwd=REPO,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


@pytest.mark.slow
def test_sigkill_at_random_instants_then_resume_runs_each_trial_exactly_once(make_study):
    study = make_study(PROTOCOL)
    study.enrol_participant("P01")
    folder = study.directory
    planned = [t.index for t in study.plan("P01").trials if not t.reserve]
    study.close()

    rng = random.Random(20240607)
    kills = 0
    for _ in range(10):
        proc = spawn(folder)
        assert proc.stdout.readline().strip() == "ready", proc.stderr.read()
        time.sleep(rng.uniform(0.0, 0.06))
        os.kill(proc.pid, signal.SIGKILL)
        returncode = proc.wait()
        proc.stdout.close()
        proc.stderr.close()
        kills += returncode == -signal.SIGKILL
    proc = spawn(folder)
    out, err = proc.communicate(timeout=60)
    assert proc.returncode == 0, err
    assert out.split() == ["ready", "done"]
    assert kills >= 8

    with Study.open(folder) as study:
        attempts = defaultdict(list)
        for trial in study.trials("P01"):
            attempts[trial.index].append(trial)
        completed = {i: [t for t in ts if t.status == "completed"] for i, ts in attempts.items()}
        # every planned slot completed exactly once, nothing else completed
        assert sorted(i for i, ts in completed.items() if ts) == planned
        assert all(len(ts) <= 1 for ts in completed.values())
        repeated = 0
        for index, trials in attempts.items():
            assert [t.attempt for t in trials] == list(range(1, len(trials) + 1))
            assert {t.status for t in trials[:-1]} <= {"repeated"}  # earlier attempts: interrupted
            repeated += len(trials) - 1
            done = completed[index]
            if done:
                path = folder / done[0].file
                assert path.read_bytes() == f"{index}:{done[0].attempt}".encode()
                assert hashlib.sha256(path.read_bytes()).hexdigest() == done[0].sha256
        assert repeated >= 1, "no kill landed in a running trial: the test exercised nothing"
        # one current PR per completed open-loop trial, none lost
        rated = {r.index for r in study.ratings("P01") if r.trial_id in
                 {ts[0].id for ts in completed.values() if ts}}
        assert rated == {i for i in planned if "PR" in attempts[i][0].ratings}
        # the journal shows each slot completed once, in plan order
        completions = [e["index"] for e in study.events("P01") if e["kind"] == "complete"]
        assert completions == planned
        assert study.participant("P01").status == "completed"
    check = sqlite3.connect(folder / "study.db")
    assert check.execute("PRAGMA integrity_check").fetchone()[0] == "ok"
    stored = dump(check)
    check.close()
    # the store journal, cut back where a kill fell between its line and the COMMIT, still
    # rebuilds the store exactly
    assert repair_store(folder, force=True).repaired
    rebuilt = sqlite3.connect(folder / "study.db")
    assert dump(rebuilt) == stored
    rebuilt.close()
