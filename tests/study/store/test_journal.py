"""The store journal beside the recordings, the store check before a drive, and `study repair`."""

from __future__ import annotations

import json
import os
import shutil
import sqlite3

import pytest

from study.exceptions import StoreError, StoreLostError
from study.store.folder import Study
from study.store.journal import read_journal
from study.store.repair import repair_store
from tests.study.store.test_database import dump


def _run_some_trials(study: Study) -> None:
    """Enrol two participants and move through the transitions a session makes."""
    study.enrol_participant("P01", age=41, gender="female")
    study.enrol_participant("P02", synthetic=True)
    for _ in range(2):
        trial = study.start_trial("P01")
        path = study.recording_path(trial)
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_bytes(f"drive {trial.index}".encode())
        if "PR" in trial.ratings:
            rating = study.record_posthoc("P01", 4.25, entered_by="participant")
            study.record_posthoc("P01", 0.1 + 0.2, entered_by="leader", replaces=rating.id)
        study.complete_trial("P01", path, _sha256(path))
    study.start_trial("P01")
    study.abort_trial("P01", "technical", detail="link lost", repeat=True)
    study.log_event("P01", "note", text="ünïcode and a float", value=1 / 3)


def _sha256(path):
    import hashlib

    return hashlib.sha256(path.read_bytes()).hexdigest()


def _store(folder):
    conn = sqlite3.connect(folder / "study.db")
    try:
        return dump(conn)
    finally:
        conn.close()


def test_base_and_journal_replayed_give_the_store_exactly(make_study):
    study = make_study()
    _run_some_trials(study)
    folder = study.directory
    study.close()
    before = _store(folder)
    report = repair_store(folder, force=True)
    assert report.repaired and report.transactions == len(
        read_journal(folder / "recordings" / "store-journal.jsonl").lines) >= 10
    assert _store(folder) == before  # every row, every float bit, every id
    assert {p.name for p in report.set_aside} >= {p for p in os.listdir(folder)
                                                 if p.startswith("study.db.damaged-")}


def test_an_intact_store_is_left_alone(make_study):
    study = make_study()
    _run_some_trials(study)
    folder = study.directory
    study.close()
    mtime = (folder / "study.db").stat().st_mtime_ns
    report = repair_store(folder)
    assert not report.repaired and "nothing to repair" in report.reason
    assert (folder / "study.db").stat().st_mtime_ns == mtime


def test_a_line_written_but_never_committed_is_cut_off_when_the_study_is_opened(make_study):
    study = make_study()
    study.enrol_participant("P01")
    folder = study.directory
    study.close()
    journal = folder / "recordings" / "store-journal.jsonl"
    committed = journal.read_bytes()
    last = json.loads(committed.splitlines()[-1])
    ghost = {**last, "seq": last["seq"] + 1, "sql": [[
        "INSERT INTO events (wall_time, kind, detail_json) VALUES (?, ?, ?)",
        ["2026-01-01T00:00:00+00:00", "ghost", "{}"]]]}
    journal.write_bytes(committed + json.dumps(ghost).encode() + b"\n" + b'{"journal": "to')
    with Study.open(folder) as reopened:
        assert "ghost" not in {e["kind"] for e in reopened.events()}
    assert journal.read_bytes() == committed
    before = _store(folder)
    assert repair_store(folder, force=True).repaired
    assert _store(folder) == before


def test_a_lost_journal_is_started_again_from_a_new_base_and_says_why(make_study):
    study = make_study()
    study.enrol_participant("P01")
    folder = study.directory
    study.close()
    (folder / "recordings" / "store-journal.jsonl").unlink()
    with Study.open(folder) as reopened:
        restarts = [e for e in reopened.events() if e["kind"] == "store_journal_restarted"]
        reopened.enrol_participant("P02")
    assert [e["reason"] for e in restarts] == ["the journal file was missing"]
    before = _store(folder)
    (folder / "study.db").unlink()
    report = repair_store(folder)
    assert report.repaired and report.reason == "study.db is missing"
    assert _store(folder) == before


def test_a_changed_base_is_refused_and_nothing_is_touched(make_study):
    study = make_study()
    study.enrol_participant("P01")
    folder = study.directory
    study.close()
    with open(folder / "recordings" / "store-base.db", "ab") as stream:
        stream.write(b"\0")
    (folder / "study.db").unlink()
    with pytest.raises(StoreError, match=r"store-base.db: the journal's base copy is missing "
                                         r"or was changed"):
        repair_store(folder)
    assert not (folder / "study.db").exists()
    assert not list(folder.glob("study.db.*"))


def test_a_deleted_store_is_found_before_the_next_drive(make_study):
    study = make_study()
    study.enrol_participant("P01")
    study.check_store()
    (study.directory / "study.db").unlink()
    with pytest.raises(StoreLostError, match=r"study.db: the study database has disappeared "
                                             r"\(deleted or moved\).*cuelab study repair"):
        study.check_store()


def test_a_replaced_store_is_found_before_the_next_drive(make_study, tmp_path):
    study = make_study()
    study.enrol_participant("P01")
    copy = tmp_path / "copy.db"
    shutil.copyfile(study.db_path, copy)
    os.replace(copy, study.db_path)
    with pytest.raises(StoreLostError, match="was replaced by another file"):
        study.check_store()


def test_overwritten_pages_are_found_before_the_next_drive(make_study):
    study = make_study()
    study.enrol_participant("P01")
    study._conn.execute("PRAGMA wal_checkpoint(TRUNCATE)")
    size = study.db_path.stat().st_size
    with open(study.db_path, "r+b") as stream:  # the same file: inode and header unchanged
        stream.seek(size // 2)
        stream.write(os.urandom(8192))
    with pytest.raises(StoreLostError, match=r"is damaged \("):
        study.check_store()


def test_a_store_that_is_not_a_database_is_called_damaged_with_the_repair_command(make_study):
    study = make_study()
    study.enrol_participant("P01")
    folder = study.directory
    study.close()
    for name in ("study.db-wal", "study.db-shm"):
        (folder / name).unlink(missing_ok=True)
    (folder / "study.db").write_bytes(os.urandom(8192))
    with pytest.raises(StoreError, match=r"study.db: the study database is damaged \(file is "
                                         r"not a database\).*cuelab study repair"):
        Study.open(folder)
    assert repair_store(folder).repaired
    with Study.open(folder) as repaired:
        assert repaired.participant("P01").status == "enrolled"
