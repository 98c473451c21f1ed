"""Helpers of the study tests: a small protocol, stand-in recordings (imported by tests)."""

from __future__ import annotations

import hashlib
from pathlib import Path

from study.protocol.definition import manoeuvre_base
from study.store.folder import Study
from tests.study.protocol_text import study_head

MANOEUVRES = {"training-x", "course-a", "course-b"}
"""Manoeuvre names the tests' protocols may use (the shipped ones are not relied on)."""


def manoeuvre_exists(name: str) -> bool:
    return manoeuvre_base(name) in MANOEUVRES


BASE_PROTOCOL = study_head("unit", "unit test study", 11) + """\
[[conditions]]
name = "FILT"
code = "A"
mca = "filt"
params = { k_x = 0.2 }

[[conditions]]
name = "BM"
code = "Q"
mca = "external"
motion_file = "motion/bm.mcap"

[[conditions]]
name = "MPC"
code = "C"
mca = "mpc"

[[phases]]
kind = "training"
name = "training"
manoeuvre = "training-x"
condition = "FILT"
ratings = ["CR"]
repetitions = 2
max_extra = 1

[[phases]]
kind = "block"
name = "main"
conditions = ["FILT", "BM", "MPC"]
repetitions = 2
loop = "open"
manoeuvre = "course-a"
ratings = ["CR", "PR"]
randomization = "full"
[phases.breaks]
duration_s = 120
every = 1

[[phases]]
kind = "block"
name = "drive"
conditions = ["FILT", "MPC"]
repetitions = 2
loop = "closed"
manoeuvre = "course-b@3"
ratings = ["SPR", "PR"]
sections = [1, 2, 3]
randomization = "pairwise"

[exclusion]
measure = "alpha"
alpha_min = 0.7
alpha_borderline = [0.65, 0.7]
interitem_r_range = [0.15, 0.5]

[section_groups]
g1 = [1, 3]
"""
"""Training 2 (+1 reserve), 6 open-loop trials (one external), 4 closed-loop SPR trials."""


def write_recording(study: Study, trial, content: bytes | None = None) -> tuple[Path, str]:
    """Write a stand-in recording file for ``trial``; return (path, sha256)."""
    path = study.recording_path(trial)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_bytes(content if content is not None else f"trial {trial.id}".encode())
    return path, hashlib.sha256(path.read_bytes()).hexdigest()


def run_trial(study: Study, participant: str) -> object:
    """Start and complete the next trial of ``participant``; return the completed record."""
    trial = study.start_trial(participant)
    path, digest = write_recording(study, trial)
    return study.complete_trial(participant, path, digest)
