import json
import sqlite3

import pytest

from study.exceptions import MigrationError, StoreError
from study.protocol.definition import load_protocol
from study.protocol.plan import build_plan
from study.store.database import connect, open_store, transaction
from study.store.folder import Study
from study.store.migrations import MIGRATIONS, Migration, migrate, schema_version
from tests.study.study_helpers import BASE_PROTOCOL, manoeuvre_exists


def test_connection_is_durable(tmp_path):
    conn = connect(tmp_path / "s.db")
    assert conn.execute("PRAGMA journal_mode").fetchone()[0] == "wal"
    assert conn.execute("PRAGMA synchronous").fetchone()[0] == 2  # FULL
    assert conn.execute("PRAGMA foreign_keys").fetchone()[0] == 1


def test_transaction_commits_or_rolls_back(tmp_path):
    conn = connect(tmp_path / "s.db")
    conn.execute("CREATE TABLE t (x INTEGER)")
    with transaction(conn):
        conn.execute("INSERT INTO t VALUES (1)")
    for error in (ValueError, KeyboardInterrupt):
        with pytest.raises(error), transaction(conn):
            conn.execute("INSERT INTO t VALUES (2)")
            raise error
    with transaction(conn):  # nested: the inner failure is undone, the outer commits
        conn.execute("INSERT INTO t VALUES (3)")
        with pytest.raises(RuntimeError), transaction(conn):
            conn.execute("INSERT INTO t VALUES (4)")
            raise RuntimeError
    assert [r[0] for r in conn.execute("SELECT x FROM t ORDER BY x")] == [1, 3]
    assert not conn.in_transaction
    # what was committed is visible to a fresh connection
    assert connect(tmp_path / "s.db").execute("SELECT COUNT(*) FROM t").fetchone()[0] == 2


def test_begin_immediate_takes_the_write_lock_first(tmp_path):
    path = tmp_path / "s.db"
    first = connect(path)
    first.execute("CREATE TABLE t (x INTEGER)")
    second = connect(path, timeout_s=0.05)
    with transaction(first):
        first.execute("SELECT COUNT(*) FROM t").fetchone()  # a read only: the lock is held anyway
        with pytest.raises(StoreError, match="busy"), transaction(second):
            pass
    with transaction(second):
        second.execute("INSERT INTO t VALUES (1)")


def dump(conn):
    tables = [r[0] for r in conn.execute(
        "SELECT name FROM sqlite_master WHERE type = 'table' AND name NOT LIKE 'sqlite_%' "
        "AND name != 'schema_migrations' ORDER BY name")]
    return {t: [tuple(r) for r in conn.execute(f"SELECT * FROM {t} ORDER BY rowid")]
            for t in tables}


def make_v1_study(folder, protocol_text):
    """A study folder as a schema-version-1 cuelab would have written it (built by hand)."""
    folder.mkdir()
    (folder / "protocol.toml").write_text(protocol_text, encoding="utf-8")
    (folder / "recordings").mkdir()
    protocol = load_protocol(folder / "protocol.toml", manoeuvre_exists=manoeuvre_exists)
    conn = connect(folder / "study.db")
    assert migrate(conn, folder / "study.db", MIGRATIONS[:1]) == [1]
    plan = build_plan(protocol, study_seed=11, participant="P01", participant_index=0)
    conn.execute("INSERT INTO study VALUES (1, 'unit', 'old', ?, 11, '2020-01-01', '0.0.1')",
                 (protocol.sha256,))
    conn.execute("INSERT INTO participants (id, enrol_index, age, gender, sim_experience, "
                 "annual_mileage_km, licence, synthetic, status, enrolled) VALUES "
                 "('P01', 0, 41, 'female', '4-6', 12000, 1, 0, 'active', '2020-01-01')")
    conn.execute("INSERT INTO sessions VALUES (1, 'P01', 11, 1, ?, '2020-01-01', '2020-01-01', "
                 "NULL)", (plan.to_json(),))
    for t in plan.trials:
        status = "completed" if t.index == 1 else ("reserve" if t.reserve else "planned")
        conn.execute(
            "INSERT INTO trials (session, idx, attempt, phase, kind, condition, code, repetition,"
            " loop, manoeuvre, ratings, sections, break_after_s, status) VALUES "
            "(1, ?, 1, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?)",
            (t.index, t.phase, t.kind, t.condition, t.code, t.repetition, t.loop, t.manoeuvre,
             json.dumps(t.ratings), json.dumps(t.sections), t.break_after_s, status))
    conn.execute("INSERT INTO events (wall_time, participant, trial, kind, detail_json) VALUES "
                 "('2020-01-01', 'P01', 1, 'complete', '{}')")
    before = dump(conn)
    conn.close()
    return before


def test_old_schema_is_migrated_with_backup_and_data_intact(tmp_path):
    folder = tmp_path / "old"
    before = make_v1_study(folder, BASE_PROTOCOL)
    with Study.open(folder) as study:
        conn = study._conn
        assert schema_version(conn) == len(MIGRATIONS)
        migrated = dump(conn)
        assert migrated.pop("journal_position")[0][2] == 0  # version 3: the journal's position
        assert migrated == before
        # the migrated store works through the API
        assert study.participant("P01").experience == "4-6"
        assert study.next_trial("P01").index == 2
        # version 2's guarantees now hold
        with pytest.raises(sqlite3.IntegrityError, match="append-only"), transaction(conn):
            conn.execute("UPDATE events SET kind = 'x'")
        with pytest.raises(sqlite3.IntegrityError, match="never changed"), transaction(conn):
            conn.execute("UPDATE sessions SET plan_json = '{}'")
    (backup,) = folder.glob("study.db.v1.*.bak")
    old = sqlite3.connect(backup)
    assert schema_version(old) == 1 and dump(old) == before


def test_failed_migration_is_rolled_back_and_reported(tmp_path):
    path = tmp_path / "s.db"
    conn = connect(path)
    migrate(conn, path)
    broken = (*MIGRATIONS, Migration(len(MIGRATIONS) + 1, "broken", (
        "CREATE TABLE half (x INTEGER)",
        "INSERT INTO no_such_table VALUES (1)",
    )))
    failed = rf"migration {len(MIGRATIONS) + 1} \(broken\) failed and was rolled back"
    with pytest.raises(MigrationError, match=failed):
        migrate(conn, path, broken)
    assert schema_version(conn) == len(MIGRATIONS)
    assert conn.execute("SELECT name FROM sqlite_master WHERE name = 'half'").fetchone() is None
    assert not conn.in_transaction


def test_newer_schema_is_refused_untouched(tmp_path):
    path = tmp_path / "s.db"
    conn = connect(path)
    migrate(conn, path)
    conn.execute("INSERT INTO schema_migrations VALUES (99, 'future', 'later')")
    conn.close()
    with pytest.raises(MigrationError, match="schema version 99 is newer than this cuelab"):
        open_store(path)
    assert not list(tmp_path.glob("*.bak"))


def test_migrations_must_be_numbered_in_order(tmp_path):
    conn = connect(tmp_path / "s.db")
    with pytest.raises(MigrationError, match=r"expected versions 1..2 in order, found \[2, 1\]"):
        migrate(conn, tmp_path / "s.db", (MIGRATIONS[1], MIGRATIONS[0]))
