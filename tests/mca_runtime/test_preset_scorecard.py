"""Scorecard of the shipped MCA_FILT protocol conditions on one evaluation drive (issue 17).

The targets of protocols/mca/evaluation.toml are not met yet (the false cues of the washout
on f_y and the roll cues of tilt coordination, measured in the issue-17 report), so the
test is an expected failure: strict, so that it fails as soon as a preset meets them and the
marker must go.
"""

import tomllib

import numpy as np
import pytest

import protocols
from mca_runtime.cue_scores import score_run
from mca_runtime.cue_targets import load_evaluation, target_failures
from mca_runtime.manoeuvres.catalogue import load_manoeuvre
from mca_runtime.mca import make_mca, run_streaming
from mca_runtime.simulator.definition import load_simulator

DRIVE = "dresden-2014"


def _filter_conditions():
    text = protocols.data_path("studies", "thesis-ch8.toml").read_text(encoding="utf-8")
    return [c for c in tomllib.loads(text)["conditions"] if c["mca"] == "filt"]


@pytest.mark.slow
@pytest.mark.xfail(strict=True, reason="issue 17: the FILT conditions miss the false-cue and "
                                       "perceived-roll targets on the evaluation drives")
@pytest.mark.parametrize("condition", _filter_conditions(), ids=lambda c: c["name"])
def test_shipped_filter_conditions_meet_the_targets_on_an_evaluation_drive(condition):
    assert DRIVE in load_evaluation().drives("evaluation")
    definition = load_simulator("dim")
    vehicle = load_manoeuvre(DRIVE)
    params = {k: str(v) for k, v in condition["params"].items()}
    motion = run_streaming(make_mca("filt", definition, params, vehicle), vehicle).motion
    scores = score_run(definition, vehicle, motion)
    assert np.all(np.isfinite(scores.cues.physical))
    assert target_failures(scores) == []
