"""``study.session.batch.run_synthetic_sessions``: several synthetic sessions in worker
processes."""

from __future__ import annotations

import numpy as np
import pytest

from ratings.recording.reader import read_recording
from study.exceptions import SessionError
from study.session.batch import run_synthetic_sessions
from study.session.runner import SessionOptions
from study.store.folder import Study
from study.synthetic.participant import PlantedParameters, SyntheticTrial
from tests.study.session_helpers import (
    TRAINING,
    create_study,
    enrol_synthetic,
    omi_of,
    short_manoeuvre,
)

FAST = SessionOptions(synthetic=True, fast=True, progress=False, load_manoeuvre=short_manoeuvre)
PEOPLE = ["S02", "S01", "S03"]


def _study(folder):
    study = create_study(folder, TRAINING)
    for participant in sorted(PEOPLE):
        enrol_synthetic(study, participant)
    directory = study.directory
    study.close()
    return directory


def _knob_by_trial(directory, participant):
    """Raw knob series of each completed trial, checked against the participant's planted model."""
    with Study.open(directory) as study:
        planted = PlantedParameters.from_json(study.participant(participant).planted)
        done = [t for t in study.trials(participant) if t.status == "completed"]
        out = {}
        for trial in done:
            recording = read_recording(study.directory / trial.file, full_validation=True)
            assert recording.clean, (trial.file, recording.problems)
            assert recording.metadata.participant == participant
            raw = recording.array("/rating/continuous", "raw")
            rater = SyntheticTrial(planted, study.seed, trial.index, trial.attempt, raw.size)
            np.testing.assert_array_equal(raw, rater.rate_in_advance(omi_of(recording)))
            out[trial.index] = raw
        return out


@pytest.mark.slow
def test_worker_processes_run_each_participant_once_and_return_results_in_order(tmp_path):
    parallel = _study(tmp_path / "parallel")
    results = run_synthetic_sessions(parallel, PEOPLE, FAST, processes=2)
    assert [r.participant for r in results] == PEOPLE  # the order asked, not of finishing
    assert all(r.stopped == r.status == "completed" for r in results)
    serial = _study(tmp_path / "serial")
    assert [r.participant for r in run_synthetic_sessions(serial, PEOPLE, FAST,
                                                          processes=1)] == PEOPLE
    with Study.open(parallel) as study:
        for result in results:
            done = [t for t in study.trials(result.participant) if t.status == "completed"]
            assert sorted(t.id for t in done) == sorted(a.id for a in result.attempts)
            assert study.participant(result.participant).status == "completed"
    for participant in PEOPLE:
        # every worker rated with its own participant's planted model; the processes do not
        # change a single knob value
        together, alone = _knob_by_trial(parallel, participant), _knob_by_trial(serial,
                                                                               participant)
        assert together.keys() == alone.keys() and len(together) >= 3
        for index in together:
            np.testing.assert_array_equal(together[index], alone[index])
    knobs = [_knob_by_trial(parallel, p)[1] for p in PEOPLE]
    assert not np.array_equal(knobs[0], knobs[1])  # the participants really differ


def test_real_options_and_no_processes_are_refused(tmp_path):
    with pytest.raises(SessionError, match="expected synthetic session options"):
        run_synthetic_sessions(tmp_path, PEOPLE, SessionOptions(load_manoeuvre=short_manoeuvre))
    with pytest.raises(SessionError, match="processes: expected at least 1, found 0"):
        run_synthetic_sessions(tmp_path, PEOPLE, FAST, processes=0)
