"""Synthetic sessions over loopback UDP against the emulator: flow, recordings, ratings."""

from __future__ import annotations

from collections import Counter

import numpy as np
import pytest

import mca_runtime.process_tuning
from ratings.recording.reader import read_recording
from study.console.terminal import Console
from study.exceptions import SessionError
from study.session.runner import Session, SessionOptions, run_session
from study.store.folder import Study
from study.synthetic.leader import SyntheticInput
from study.synthetic.participant import PlantedParameters, SyntheticTrial
from tests.study.session_helpers import (
    SMALL,
    TRAINING,
    create_study,
    enrol_synthetic,
    omi_of,
    quiet,
    short_manoeuvre,
)

FAST = SessionOptions(synthetic=True, fast=True, progress=False, load_manoeuvre=short_manoeuvre)


@pytest.fixture(scope="module")
def small_session(tmp_path_factory):
    """The SMALL protocol run once by a synthetic participant: (study, result, output)."""
    study = create_study(tmp_path_factory.mktemp("small"), SMALL)
    enrol_synthetic(study, "P01")
    output = quiet()
    with Session(study, "P01", FAST, output=output) as session:
        result = session.run()
    yield study, result, output.getvalue()
    study.close()


def _events(recording, kind: str) -> list:
    frame = recording["/trial/events"]
    return [(t, d) for t, k, d in zip(frame["t [s]"], frame["kind"], frame["detail"],
                                      strict=True) if k == kind]


@pytest.mark.slow
def test_a_fast_synthetic_session_runs_the_plan_once_and_every_recording_is_valid(
        small_session):
    study, result, output = small_session
    assert result.stopped == "completed" and result.status == "completed"
    trials = study.trials("P01")
    done = [t for t in trials if t.status == "completed"]
    assert sorted(t.index for t in done) == [1, 2, 4, 5, 6, 7]   # reserve 3 skipped
    assert [t.status for t in trials if t.index == 3] == ["skipped"]
    assert Counter(t.index for t in trials if t.started) == Counter(t.index for t in done)
    for trial in done:
        recording = read_recording(study.directory / trial.file, full_validation=True)
        assert recording.clean, recording.problems
        meta = recording.metadata
        assert meta.synthetic and meta.participant == "P01" and meta.blinded_code == trial.code
        assert (meta.condition, meta.trial_index, meta.repetition) == (
            trial.condition, trial.index, trial.repetition)
        assert meta.protocol_sha256 == study.protocol.sha256
        n = short_manoeuvre(trial.manoeuvre).n
        assert len(recording["/vehicle/motion"]) == n == len(recording["/sim/cues"])
        assert len(recording["/sim/command"]) == n == len(recording["/sim/actuators"])
        assert len(recording["/rating/continuous"]) == (n if "CR" in trial.ratings else 0)
        assert len(recording["/mca/diagnostics"]) == (n if trial.loop == "closed" else 0)
        kinds = [k for _, k in sorted(zip(recording["/trial/events"]["t [s]"],
                                          recording["/trial/events"]["kind"], strict=True))]
        assert kinds.count("trial_start") == kinds.count("trial_end") == 1
        if "PR" in trial.ratings:
            stored = [r for r in study.ratings("P01") if r.trial_id == trial.id
                      and r.kind == "PR"]
            assert [r.value for r in stored] == [recording.effective_posthoc_rating()]
    assert "FILT_A" not in output and "FILT_B" not in output   # the console is blinded
    assert "code A" in output and "code B" in output


def test_the_knob_follows_the_planted_model_recomputed_from_the_recorded_omi(small_session):
    study, _, _ = small_session
    planted = PlantedParameters.from_json(study.participant("P01").planted)
    rated = [t for t in study.trials("P01") if t.status == "completed" and "CR" in t.ratings]
    assert len(rated) == 4
    for trial in rated:
        recording = read_recording(study.directory / trial.file)
        n = len(recording["/vehicle/motion"])
        rater = SyntheticTrial(planted, study.seed, trial.index, trial.attempt, n)
        expected = rater.rate_in_advance(omi_of(recording))
        raw = recording.array("/rating/continuous", "raw")
        assert np.array_equal(raw, expected)
        value = recording.array("/rating/continuous", "value")
        assert np.allclose(value, 10 * raw / 1023)
        assert recording.channel_metadata["/rating/continuous"]["raw_max"] == "1023.0"


def test_spr_prompts_happen_exactly_at_section_exits(small_session):
    study, _, _ = small_session
    closed = [t for t in study.trials("P01") if t.loop == "closed"]
    assert len(closed) == 2
    for trial in closed:
        recording = read_recording(study.directory / trial.file)
        exits = {d["section"]: t for t, d in _events(recording, "section_exit")}
        prompts = {d["section"]: t for t, d in _events(recording, "spr_prompt")}
        spr = recording["/rating/section"]
        assert sorted(exits) == list(trial.sections) == sorted(prompts)
        assert dict(zip(spr["section"], spr["t [s]"], strict=True)) == exits == prompts
        stored = {r.section: r.value for r in study.ratings("P01")
                  if r.trial_id == trial.id and r.kind == "SPR"}
        assert stored == dict(zip(spr["section"], spr["value"], strict=True))
        vehicle = recording["/vehicle/motion"]
        sections = vehicle["section"].to_numpy()
        t = vehicle["t [s]"].to_numpy()
        for section, when in exits.items():
            k = int(np.searchsorted(t, when))
            assert sections[k - 1] == section   # the sample before the prompt is inside
            assert sections[k] != section or k == len(t) - 1   # and the prompt is outside


def test_breaks_are_recorded_and_not_waited_in_fast_mode(small_session):
    study, result, _ = small_session
    breaks = [e for e in study.events("P01") if e["kind"] == "break"]
    planned = [t for t in study.trials("P01") if t.break_after_s > 0
               and t.status == "completed"]
    assert len(breaks) == len(planned) == 2
    assert all(e["planned_s"] == 90 and e["taken_s"] == 0 for e in breaks)
    assert sum(e["kind"] == "break_not_waited" for e in study.events("P01")) == 2
    assert result.wall_s < 90   # two 90 s breaks were not waited for


def test_an_inconsistent_training_adds_a_drive_up_to_the_maximum(tmp_path):
    study = create_study(tmp_path, TRAINING)
    enrol_synthetic(study, "P01")
    planted = PlantedParameters.from_json(study.participant("P01").planted)

    class Doubting(SyntheticInput):
        def answer(self, prompt):
            return "n" if prompt.kind == "training" else super().answer(prompt)

    console = Console(Doubting(planted), quiet(), live_interval_s=0)
    with Session(study, "P01", FAST, console) as session:
        result = session.run()
    assert result.stopped == "completed"
    training = [t for t in study.trials("P01") if t.kind == "training"]
    assert [(t.index, t.status) for t in training] == [(1, "completed"), (2, "completed"),
                                                       (3, "completed")]
    judged = [e for e in study.events("P01") if e["kind"] == "training_judged"]
    assert [e["consistent"] for e in judged] == [False, False]
    assert all(-1 <= e["r"] <= 1 for e in judged)
    assert "max_extra = 1" in console.output.getvalue()
    study.close()


def test_run_refuses_a_begun_session_and_the_wrong_participant_kind(tmp_path, monkeypatch):
    study = create_study(tmp_path, TRAINING)
    enrol_synthetic(study, "P01")
    with pytest.raises(SessionError, match="participant P01 is synthetic: run it with"):
        Session(study, "P01", SessionOptions(load_manoeuvre=short_manoeuvre))
    study.start_trial("P01")
    with (pytest.raises(SessionError, match=r"the session has begun .* session resume"),
          Session(study, "P01", FAST, output=quiet()) as session):
        session.run()
    study.drop_out("P01", "other")
    with (pytest.raises(SessionError, match="nothing to run, status dropped_out"),
          Session(study, "P01", FAST, output=quiet()) as session):
        session.run(resume=True)
    study.enrol_participant("R01")
    with pytest.raises(SessionError, match="participant R01 is real: drop --synthetic"):
        Session(study, "R01", FAST)
    with pytest.raises(SessionError, match="fast: only synthetic sessions"):
        SessionOptions(fast=True)
    with pytest.raises(SessionError, match="cpu_latency_us: a fast session never waits"):
        SessionOptions(synthetic=True, fast=True, cpu_latency_us=0)
    with pytest.raises(SessionError, match="cpu_latency_us: expected an integer >= 0"):
        SessionOptions(cpu_latency_us=-1)
    monkeypatch.setattr(mca_runtime.process_tuning, "QOS_DEVICE", str(tmp_path / "absent"))
    with pytest.raises(SessionError, match=r"cpu_latency_us: .*absent does not exist"):
        SessionOptions(cpu_latency_us=0)
    study.close()


def test_run_session_opens_the_folder_by_path_and_resume_starts_a_fresh_one(tmp_path):
    study = create_study(tmp_path, TRAINING)
    enrol_synthetic(study, "P01")
    folder = study.directory
    study.close()
    result = run_session(folder, "P01", FAST, resume=True)
    assert result.stopped == "completed" and len(result.attempts) == 3
    with Study.open(folder) as study:
        assert study.participant("P01").status == "completed"
