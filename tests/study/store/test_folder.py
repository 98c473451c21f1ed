import sqlite3

import pytest

from study.exceptions import (
    DuplicateParticipantError,
    IllegalTransitionError,
    ParticipantDataError,
    RatingError,
    RecordingFileError,
    StudyFolderError,
    TrainingRepeatLimitError,
    UnknownParticipantError,
)
from study.protocol.plan import build_plan
from study.store.database import transaction
from study.store.folder import Study
from tests.study.study_helpers import BASE_PROTOCOL, run_trial, write_recording

# BASE_PROTOCOL: slots 1-2 training, 3 reserve training, 4-9 main (open, CR+PR, breaks),
# 10-13 drive (closed, SPR sections 1-3 + PR)


def statuses(study, participant="P01"):
    return [(t.index, t.attempt, t.status) for t in study.trials(participant)]


def test_enrolment_stores_the_plan_and_demographics(make_study):
    study = make_study()
    person = study.enrol_participant("P01", age=33, gender="female", experience=">6",
                                     mileage_km=15286, licence=True)
    assert (person.age, person.gender, person.experience, person.mileage_km, person.licence) == (
        33, "female", ">6", 15286, True)
    assert person.status == "enrolled" and not person.synthetic and person.index == 0
    assert study.plan("P01") == build_plan(study.protocol, study_seed=11, participant="P01",
                                           participant_index=0)
    assert study.verify_plan("P01") is None
    assert [t.status for t in study.trials("P01")] == ["planned"] * 2 + ["reserve"] + \
        ["planned"] * 10
    with pytest.raises(DuplicateParticipantError, match="'P01': expected a new id"):
        study.enrol_participant("P01")
    with pytest.raises(DuplicateParticipantError, match="'p01': expected a new id, found it "
                                                        "already enrolled as 'P01'"):
        study.enrol_participant("p01")
    with pytest.raises(UnknownParticipantError, match="'p01': not enrolled; 'P01' is"):
        study.participant("p01")
    with pytest.raises(sqlite3.IntegrityError, match="never changed"), \
            transaction(study._conn):
        study._conn.execute("UPDATE sessions SET plan_json = '[]'")


def test_synthetic_participants_keep_planted_parameters(make_study):
    study = make_study()
    planted = {"weights": [0.5, 0.0, 1.2], "lag_samples": 30}
    person = study.enrol_participant("S01", synthetic=True, planted=planted)
    assert person.synthetic and person.planted == planted and person.index == 0
    with pytest.raises(ParticipantDataError, match="expected none for a real participant"):
        study.enrol_participant("P02", planted={"gain": 1.0})


@pytest.mark.parametrize(("kwargs", "message"), [
    ({"participant": "Max Mustermann"}, "participant id: expected 1-32 letters"),
    ({"age": 7}, "participant age: expected an integer from 16 to 110"),
    ({"gender": "f"}, "participant gender: expected one of female, male"),
    ({"experience": "2"}, r"simulator experience: expected one of 0, 1-3, 4-6, >6"),
    ({"mileage_km": -1}, "annual mileage: expected an integer from 0"),
    ({"licence": "yes"}, "licence: expected true or false"),
])
def test_bad_demographics_are_refused(make_study, kwargs, message):
    study = make_study()
    participant = kwargs.pop("participant", "P01")
    with pytest.raises(ParticipantDataError, match=message):
        study.enrol_participant(participant, **kwargs)
    assert study.participants() == []


def test_demographics_at_the_edges_of_their_ranges(make_study):
    study = make_study()
    young = study.enrol_participant("P01", age=16, mileage_km=0)
    old = study.enrol_participant("P02", age=110, mileage_km=500_000)
    assert (young.age, young.mileage_km, old.age, old.mileage_km) == (16, 0, 110, 500_000)
    assert study.enrol_participant("x" * 32).id == "x" * 32
    for kwargs, message in (({"age": 15}, "participant age"), ({"age": 111}, "participant age"),
                            ({"mileage_km": 500_001}, "annual mileage"),
                            ({"participant": "y" * 33}, "participant id")):
        kwargs = dict(kwargs)
        with pytest.raises(ParticipantDataError, match=message):
            study.enrol_participant(kwargs.pop("participant", "P09"), **kwargs)
    assert [p.id for p in study.participants()] == ["P01", "P02", "x" * 32]


def test_a_full_session_runs_every_slot_exactly_once(make_study):
    study = make_study()
    study.enrol_participant("P01")
    order = []
    while (trial := study.next_trial("P01")) is not None:
        started = study.start_trial("P01", trial.index)
        assert started.status == "running"
        if "PR" in started.ratings:
            study.record_posthoc("P01", 3.5, entered_by="participant")
        for section in started.sections:
            study.record_section_rating("P01", section, 2.0, entered_by="leader:ab")
        order.append(run_complete(study, started).index)
    assert order == [1, 2, *range(4, 14)]  # the reserve training drive was not needed
    assert study.participant("P01").status == "completed"
    assert (3, 1, "skipped") in statuses(study)
    progress = study.progress()[0]
    assert (progress.done, progress.total, progress.aborted, progress.repeated) == (12, 12, 0, 0)
    assert len(study.ratings("P01")) == 6 + 4 * 4
    with pytest.raises(IllegalTransitionError, match="no trial left"):
        study.start_trial("P01")


def run_complete(study, trial):
    path, digest = write_recording(study, trial)
    return study.complete_trial(trial.participant, path, digest)


def test_every_transition_is_journaled_with_the_state_change(make_study):
    study = make_study()
    study.enrol_participant("P01")
    run_trial(study, "P01")
    trial = study.start_trial("P01")
    study.abort_trial("P01", "technical", detail="bridge timeout")
    events = [(e["kind"], e.get("status_from"), e.get("status_to"), e.get("index"))
              for e in study.events("P01")]
    assert events == [
        ("enrolled", None, None, 0),
        ("start", "planned", "running", 1),
        ("participant_start", "enrolled", "active", None),
        ("complete", "running", "completed", 1),
        ("start", "planned", "running", 2),
        ("abort", "running", "aborted", 2),
        ("repeat", None, None, 2),
    ]
    assert study.events("P01")[-2]["abort_reason"] == "technical"
    assert trial.index == 2


def test_illegal_calls_raise_clear_errors(make_study):
    study = make_study()
    study.enrol_participant("P01")
    with pytest.raises(UnknownParticipantError, match="'P99': expected an enrolled id"):
        study.start_trial("P99")
    with pytest.raises(IllegalTransitionError, match="cannot complete a trial: expected a running"):
        study.complete_trial("P01", "x.mcap", "0" * 64)
    with pytest.raises(IllegalTransitionError, match="cannot start trial 2; the next trial is 1"):
        study.start_trial("P01", 2)
    trial = study.start_trial("P01")
    with pytest.raises(IllegalTransitionError, match="trial 1 is already running"):
        study.start_trial("P01")
    with pytest.raises(IllegalTransitionError, match="abort reason: expected one of sickness"):
        study.abort_trial("P01", "bored")
    path, digest = write_recording(study, trial)
    with pytest.raises(RecordingFileError, match="sha256: expected 64 hex digits"):
        study.complete_trial("P01", path, "abc")
    with pytest.raises(RecordingFileError, match=f"sha256: expected {'0' * 64} \\(given\\)"):
        study.complete_trial("P01", path, "0" * 64)
    with pytest.raises(RecordingFileError, match="recording: expected a file, found none"):
        study.complete_trial("P01", path.with_name("missing.mcap"), digest)
    done = study.complete_trial("P01", path, digest)
    assert done.file == f"recordings/P01/{path.name}" and done.sha256 == digest
    second = study.start_trial("P01")
    with pytest.raises(RecordingFileError, match="found it stored for trial 1"):
        study.complete_trial("P01", path, digest)
    assert study.next_trial("P01").id == second.id  # nothing changed by the failed calls


def test_technical_abort_repeats_the_slot_as_a_new_attempt(make_study):
    study = make_study()
    study.enrol_participant("P01")
    trial = study.start_trial("P01")
    partial, digest = write_recording(study, trial, b"cut short")
    outcome = study.abort_trial("P01", "technical", detail="bridge timeout", file=partial,
                                sha256=digest)
    assert outcome.aborted.status == "aborted" and outcome.aborted.file.endswith(partial.name)
    assert (outcome.repeat.index, outcome.repeat.attempt, outcome.repeat.status) == (1, 2,
                                                                                    "planned")
    nxt = study.next_trial("P01")
    assert nxt.id == outcome.repeat.id
    assert study.recording_path(nxt).name == "01_A_r1_a2.mcap"  # by blinded code
    # max_attempts (3): the third technical abort is not repeated any more
    study.start_trial("P01")
    study.abort_trial("P01", "technical")
    study.start_trial("P01")
    last = study.abort_trial("P01", "technical")
    assert last.repeat is None and last.repeat_refused
    assert study.next_trial("P01").index == 2
    assert [s for i, a, s in statuses(study) if i == 1] == ["aborted"] * 3
    assert study.progress()[0].aborted == 3


def test_other_abort_is_not_repeated_unless_asked(make_study):
    study = make_study()
    study.enrol_participant("P01")
    study.start_trial("P01")
    assert study.abort_trial("P01", "other", detail="phone call").repeat is None
    assert study.next_trial("P01").index == 2
    study.start_trial("P01")
    assert study.abort_trial("P01", "other", repeat=True).repeat.index == 2


def test_sickness_abort_drops_the_participant(make_study):
    study = make_study()
    study.enrol_participant("P01")
    run_trial(study, "P01")
    study.start_trial("P01")
    outcome = study.abort_trial("P01", "sickness", detail="nausea after training")
    assert outcome.participant_status == "dropped_out" and outcome.repeat is None
    person = study.participant("P01")
    assert (person.status, person.dropout_reason) == ("dropped_out", "sickness")
    assert study.next_trial("P01") is None
    assert {s for i, a, s in statuses(study) if i > 2} == {"cancelled", "skipped"}
    progress = study.progress()[0]
    assert (progress.done, progress.total, progress.cancelled, progress.status) == (
        1, 12, 10, "dropped_out")
    with pytest.raises(IllegalTransitionError, match="no trial left"):
        study.start_trial("P01")
    with pytest.raises(IllegalTransitionError, match="ends the session"):
        study.abort_trial("P01", "sickness", repeat=True)


def test_drop_out_between_trials(make_study):
    study = make_study()
    study.enrol_participant("P01")
    run_trial(study, "P01")
    study.start_trial("P01")
    person = study.drop_out("P01", "technical", "simulator fault, cannot continue")
    assert person.status == "dropped_out"
    assert statuses(study)[1] == (2, 1, "aborted")


def test_training_repeat_when_marked_inconsistent(make_study):
    study = make_study()
    study.enrol_participant("P01")
    run_trial(study, "P01")
    with pytest.raises(IllegalTransitionError, match="regular drives of training 'training'"):
        study.mark_training_inconsistent("P01")
    run_trial(study, "P01")
    extra = study.mark_training_inconsistent("P01", "ratings flat in the second drive")
    assert (extra.index, extra.repetition, extra.status) == (3, 3, "planned")
    assert study.next_trial("P01").index == 3
    run_trial(study, "P01")
    with pytest.raises(TrainingRepeatLimitError,
                       match="repeated 1 extra time\\(s\\); the protocol allows max_extra = 1"):
        study.mark_training_inconsistent("P01")
    run_trial(study, "P01")  # the first trial of the experiment proper
    with pytest.raises(IllegalTransitionError, match="expected the last drive to be a completed "
                       "training drive, found trial 4"):
        study.mark_training_inconsistent("P01")
    progress = study.progress()[0]
    assert (progress.extra_training, progress.total, progress.done) == (1, 13, 4)


def test_unused_reserve_is_skipped_when_the_experiment_starts(make_study):
    study = make_study()
    study.enrol_participant("P01")
    run_trial(study, "P01")
    run_trial(study, "P01")
    assert study.start_trial("P01").index == 4
    assert (3, 1, "skipped") in statuses(study)
    before = statuses(study)
    with pytest.raises(IllegalTransitionError,
                       match=r"expected the last drive to be a completed training drive, "
                             r"found trial 4 \(trial, running\)"):
        study.mark_training_inconsistent("P01")
    assert statuses(study) == before  # the skipped reserve is not brought back


def test_resume_repeats_an_interrupted_trial(make_study, tmp_path):
    study = make_study()
    study.enrol_participant("P01")
    run_trial(study, "P01")
    running = study.start_trial("P01")
    study.close()  # the runner dies here
    with Study.open(tmp_path / "study") as again:
        point = again.resume_point("P01")
        assert [t.id for t in point.recovered] == [running.id]
        assert point.recovered[0].status == "repeated"
        assert (point.next.index, point.next.attempt, point.next.status) == (2, 2, "planned")
        assert (point.done, point.total) == (1, 12)
        assert again.resume_point("P01").recovered == ()  # idempotent
        assert again.progress()[0].repeated == 1


@pytest.mark.parametrize(("policy", "attempts", "detail"), [
    ('interrupted = "skip"', 1, "interrupted (policy: skip)"),
    ("max_attempts = 2", 2, "interrupted (attempt limit 2 reached)"),
])
def test_resume_aborts_instead_of_repeating_under_skip_policy_or_at_the_attempt_limit(
        make_study, policy, attempts, detail):
    text = BASE_PROTOCOL.replace("[section_groups]", f"[policy]\n{policy}\n\n[section_groups]")
    study = make_study(text)
    study.enrol_participant("P01")
    for attempt in range(1, attempts + 1):  # every attempt but the last is repeated
        assert study.start_trial("P01").attempt == attempt
        point = study.resume_point("P01")
    (recovered,) = point.recovered
    assert (recovered.status, recovered.abort_reason, recovered.detail) == (
        "aborted", "technical", detail)
    assert point.next.index == 2


def test_breaks_are_owed_until_held(make_study):
    study = make_study()
    study.enrol_participant("P01")
    for _ in range(3):
        run_trial(study, "P01")  # training 1, 2, then main trial 4 (break after it)
    assert study.resume_point("P01").pending_break_s == 120
    study.record_break("P01", 118.5)
    assert study.resume_point("P01").pending_break_s == 0
    assert study.events("P01")[-1]["taken_s"] == 118.5


def test_ratings_are_checked_and_corrections_keep_the_original(make_study):
    study = make_study()
    study.enrol_participant("P01")
    study.start_trial("P01")
    with pytest.raises(RatingError, match=r"PR: expected one of the trial's rating methods"):
        study.record_posthoc("P01", 4, entered_by="participant")
    run_complete(study, study.trials("P01")[0])
    run_trial(study, "P01")
    study.start_trial("P01")  # main trial: CR + PR
    first = study.record_posthoc("P01", 12.0, entered_by="participant")  # > 10 is allowed
    with pytest.raises(RatingError, match=f"expected replaces={first.id} to correct"):
        study.record_posthoc("P01", 5, entered_by="participant")
    fixed = study.record_posthoc("P01", 1.2, entered_by="leader:ab", replaces=first.id)
    assert [r.value for r in study.ratings("P01")] == [1.2]
    assert [r.value for r in study.ratings("P01", current_only=False)] == [12.0, 1.2]
    assert fixed.replaces == first.id and fixed.entered_by == "leader:ab"
    with pytest.raises(RatingError, match="PR value: expected ≥ 0"):
        study.record_posthoc("P01", -1, entered_by="participant", replaces=fixed.id)
    with pytest.raises(RatingError, match="expected a finite number"):
        study.record_posthoc("P01", float("nan"), entered_by="participant")
    with pytest.raises(RatingError, match="entered_by: expected who entered it"):
        study.record_posthoc("P01", 3, entered_by=" ")
    with pytest.raises(sqlite3.IntegrityError, match="append-only"), transaction(study._conn):
        study._conn.execute("UPDATE ratings SET value = 0")


def test_section_ratings_only_for_the_trial_sections(make_study):
    study = make_study()
    study.enrol_participant("P01")
    for _ in range(8):
        run_trial(study, "P01")
    trial = study.start_trial("P01")
    assert trial.loop == "closed" and trial.sections == (1, 2, 3)
    study.record_section_rating("P01", 2, 7.0, entered_by="leader:ab")
    with pytest.raises(RatingError, match=r"SPR section: expected one of \[1, 2, 3\], found 4"):
        study.record_section_rating("P01", 4, 7.0, entered_by="leader:ab")
    with pytest.raises(RatingError, match="SPR value: expected from 0 to 10, found 11"):
        study.record_section_rating("P01", 1, 11, entered_by="leader:ab")
    with pytest.raises(RatingError, match="SPR of section 2: expected replaces="):
        study.record_section_rating("P01", 2, 6.0, entered_by="leader:ab")
    run_complete(study, trial)
    # after completion the last trial can still be rated (PR asked at the end)
    assert study.record_posthoc("P01", 5.0, entered_by="participant").index == trial.index
    with pytest.raises(RatingError, match="trial 12: PR: expected a running or completed trial, "
                       "found planned"):
        study.record_posthoc("P01", 5.0, entered_by="participant", index=12)


def test_external_condition_needs_its_motion_file(make_study):
    study = make_study(with_motion=False)
    assert [name for name, _ in study.missing_motion_files()] == ["BM"]
    study.enrol_participant("P01")
    while study.next_trial("P01").condition != "BM":
        run_trial(study, "P01")
    with pytest.raises(RecordingFileError, match="motion file of external condition BM"):
        study.start_trial("P01")
    path = study.missing_motion_files()[0][1]
    path.parent.mkdir(parents=True)
    path.write_bytes(b"motion")
    assert study.start_trial("P01").condition == "BM"


def test_study_folder_is_never_overwritten_and_protocol_frozen(make_study, tmp_path):
    study = make_study()
    with pytest.raises(StudyFolderError, match="expected a new or empty folder"):
        Study.create(study.protocol.source, tmp_path / "study", manoeuvre_exists=None)
    study.close()
    protocol = tmp_path / "study" / "protocol.toml"
    protocol.write_text(protocol.read_text() + "\n# edited\n")
    with pytest.raises(StudyFolderError, match=r"sha256: expected .* the frozen protocol must not"):
        Study.open(tmp_path / "study")
    with pytest.raises(StudyFolderError, match=r"expected protocol\.toml"):
        Study.open(tmp_path / "nowhere")
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".study.init")]


def test_leader_events_are_journaled_but_cannot_impersonate_the_store(make_study):
    study = make_study()
    study.enrol_participant("P01")
    study.log_event("P01", "leader_note", text="participant asked for water")
    assert study.events("P01")[-1]["text"] == "participant asked for water"
    for kind in ("complete", "break", "rating_PR", "participant_drop", ""):
        with pytest.raises(IllegalTransitionError, match="event kind: expected a non-empty name"):
            study.log_event("P01", kind)


def test_condition_params_are_read_only(make_study):
    study = make_study()
    params = study.protocol.condition("FILT").params
    with pytest.raises(TypeError):
        params["k_x"] = 1.0
    assert dict(study.protocol.condition("FILT").params) == {"k_x": 0.2}
