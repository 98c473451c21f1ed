"""Helpers of the session tests: short test courses, small protocols, a synthetic study."""

from __future__ import annotations

import io
from functools import cache
from pathlib import Path

import numpy as np

from mca_runtime.manoeuvres.catalogue import load_manoeuvre
from mca_runtime.motion import VehicleMotion
from ratings.recording.reader import Recording
from study.store.folder import Study
from study.synthetic.participant import draw_demographics, draw_planted
from tests.study.protocol_text import PEARSON_EXCLUSION, study_head

COURSES = Path(__file__).parent / "courses"
SHORT = {
    "training": "short3.toml",
    "double-lane-change": "short3.toml",
    "roundabout": "short3.toml",
    "thesis-urban-7": "short7.toml",
    "thesis-urban": "short7.toml",
    "dresden-2014": "tiny.toml",
}
"""Shipped manoeuvre names (accepted by study init) played as short test courses."""


@cache
def short_manoeuvre(name: str) -> VehicleMotion:
    """Load the short test course standing in for ``name`` (``NAME@K``: its driver variant)."""
    base, _, variant = name.partition("@")
    path = str(COURSES / SHORT[base])
    return load_manoeuvre(f"{path}@{variant}" if variant else path)


FILT = "k_x = 0.2, k_y = 0.3, k_z = 0.3, k_phi = 0.3, k_theta = 0.3, k_psi = 0.3"
FILT_STRONG = "k_x = 0.3, k_y = 0.5, k_z = 0.5, k_phi = 0.5, k_theta = 0.5, k_psi = 0.5"

_CONDITIONS = f"""\
[[conditions]]
name = "FILT_A"
code = "A"
mca = "filt"
params = {{ {FILT} }}

[[conditions]]
name = "FILT_B"
code = "B"
mca = "filt"
params = {{ {FILT_STRONG} }}

"""

_TRAINING_PHASE = """\
[[phases]]
kind = "training"
name = "training"
manoeuvre = "training"
condition = "FILT_A"
loop = "open"
ratings = ["CR"]
repetitions = 2
max_extra = 1

"""
"""Two open-loop CR training drives on FILT_A, one more if the leader judges them inconsistent."""

SMALL = study_head("small", "session test study", 5) + _CONDITIONS + _TRAINING_PHASE + """\
[[phases]]
kind = "block"
name = "open"
conditions = ["FILT_A", "FILT_B"]
repetitions = 1
loop = "open"
manoeuvre = "double-lane-change"
ratings = ["CR", "PR"]
randomization = "pairwise"
[phases.breaks]
duration_s = 90
every = 1

[[phases]]
kind = "block"
name = "closed"
conditions = ["FILT_A", "FILT_B"]
repetitions = 1
loop = "closed"
manoeuvre = "thesis-urban-7"
ratings = ["SPR", "PR"]
sections = [1, 2, 3, 4, 5, 6, 7]
randomization = "pairwise"

[policy]
max_attempts = 3

""" + PEARSON_EXCLUSION
"""Training 2 (+1), open loop CR+PR 2 trials with breaks, closed loop SPR+PR 2 trials."""


def create_study(folder: Path, text: str = SMALL) -> Study:
    """Create a study folder from protocol ``text`` (manoeuvres checked against the shipped)."""
    folder.mkdir(parents=True, exist_ok=True)
    protocol = folder / "protocol-source.toml"
    protocol.write_text(text, encoding="utf-8")
    return Study.create(protocol, folder / "study")


def enrol_synthetic(study: Study, participant: str) -> None:
    """Enrol a synthetic participant with planted parameters, as participant add does."""
    planted = draw_planted(study.seed, participant, study.protocol.knob)
    study.enrol_participant(participant, **draw_demographics(study.seed, participant),
                            synthetic=True, planted=planted.to_json())


def quiet() -> io.StringIO:
    """A console output the tests read back."""
    return io.StringIO()


def omi_of(recording: Recording) -> np.ndarray:
    """OMI y_V - y_S (N, 6) of a recording, from /vehicle/motion and /sim/cues."""
    vehicle, cues = "/vehicle/motion", "/sim/cues"
    return np.hstack([recording.array(vehicle, "f") - recording.array(cues, "f"),
                      recording.array(vehicle, "omega") - recording.array(cues, "omega")])


TRAINING = study_head("small", "session test study", 5) + _CONDITIONS + _TRAINING_PHASE + """\
[[phases]]
kind = "block"
name = "main"
conditions = ["FILT_B"]
repetitions = 1
loop = "open"
manoeuvre = "double-lane-change"
ratings = ["CR", "PR"]
randomization = "full"

""" + PEARSON_EXCLUSION
"""Training 2 (+1) and one open-loop trial: the shortest plan with a training judgement."""


REALTIME = study_head("realtime", "session test study", 5) + _CONDITIONS + """\
[[phases]]
kind = "block"
name = "drive"
conditions = ["FILT_A"]
repetitions = 1
loop = "closed"
manoeuvre = "dresden-2014"
ratings = ["SPR", "PR"]
sections = [1, 2]
randomization = "full"

[[phases]]
kind = "block"
name = "watch"
conditions = ["FILT_B"]
repetitions = 1
loop = "open"
manoeuvre = "dresden-2014"
ratings = ["CR", "PR"]
randomization = "full"

""" + PEARSON_EXCLUSION
"""A closed-loop SPR drive and an open-loop CR drive of 4 s each (real-time tests)."""


KILL = TRAINING.replace("repetitions = 2\nmax_extra = 1", "repetitions = 1\nmax_extra = 0").replace(
    'conditions = ["FILT_B"]\nrepetitions = 1', 'conditions = ["FILT_A", "FILT_B"]\nrepetitions = 2'
).replace("[exclusion]", "[policy]\nmax_attempts = 20\n\n[exclusion]")
"""One training drive and 2 x 2 open-loop trials; up to 20 attempts per slot (kill tests)."""


BREAKS = TRAINING.replace(
    'conditions = ["FILT_B"]\nrepetitions = 1', 'conditions = ["FILT_A", "FILT_B"]\nrepetitions = 1'
).replace('randomization = "full"\n',
          'randomization = "full"\n[phases.breaks]\nduration_s = 90\nevery = 1\n')
"""Training 2 (+1), then two open-loop trials with a 90 s break between them."""
