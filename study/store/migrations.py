"""Versioned schema of study.db: numbered migrations, each applied with its record atomically.

:func:`migrate` brings a database to the newest version. Before it changes an existing
database it writes a backup with SQLite's online backup API (``study.db.v<N>.<time>.bak``);
every migration then runs in one ``BEGIN IMMEDIATE`` transaction together with its row in
``schema_migrations`` — it is applied completely or not at all. A database whose version is
newer than this code knows is refused, never touched.

Version 1 is the data model; version 2 hardens it: the event journal and the ratings become
append-only (corrections are new rows with ``replaces``), stored plans and the protocol hash
immutable, and trial rows undeletable — enforced by triggers, so no code path can break it.
Version 3 records how far the store journal (:mod:`study.store.journal`) has got.
"""

from __future__ import annotations

import sqlite3
from collections.abc import Sequence
from dataclasses import dataclass
from datetime import UTC, datetime
from pathlib import Path

from study.exceptions import MigrationError

__all__ = ["MIGRATIONS", "Migration", "migrate", "schema_version"]


@dataclass(frozen=True)
class Migration:
    """One schema step."""

    version: int
    name: str
    statements: tuple[str, ...]
    """SQL statements run in order inside the migration's transaction."""


_TRIAL_STATUS = ("'reserve', 'planned', 'running', 'completed', 'aborted', 'repeated', "
                 "'skipped', 'cancelled'")

MIGRATIONS: tuple[Migration, ...] = (
    Migration(1, "data model", (
        """CREATE TABLE study (
            singleton INTEGER PRIMARY KEY CHECK (singleton = 1),
            id TEXT NOT NULL,
            title TEXT NOT NULL,
            protocol_sha256 TEXT NOT NULL,
            seed INTEGER NOT NULL,
            created TEXT NOT NULL,
            software_version TEXT NOT NULL
        )""",
        """CREATE TABLE participants (
            id TEXT PRIMARY KEY,
            enrol_index INTEGER NOT NULL UNIQUE,
            age INTEGER,
            gender TEXT,
            sim_experience TEXT CHECK (sim_experience IN ('0', '1-3', '4-6', '>6')),
            annual_mileage_km INTEGER,
            licence INTEGER CHECK (licence IN (0, 1)),
            synthetic INTEGER NOT NULL DEFAULT 0 CHECK (synthetic IN (0, 1)),
            planted_json TEXT,
            status TEXT NOT NULL
                CHECK (status IN ('enrolled', 'active', 'completed', 'dropped_out')),
            dropout_reason TEXT,
            enrolled TEXT NOT NULL
        )""",
        """CREATE TABLE sessions (
            id INTEGER PRIMARY KEY,
            participant TEXT NOT NULL UNIQUE REFERENCES participants(id),
            seed INTEGER NOT NULL,
            algorithm_version INTEGER NOT NULL,
            plan_json TEXT NOT NULL,
            created TEXT NOT NULL,
            started TEXT,
            ended TEXT
        )""",
        f"""CREATE TABLE trials (
            id INTEGER PRIMARY KEY,
            session INTEGER NOT NULL REFERENCES sessions(id),
            idx INTEGER NOT NULL CHECK (idx >= 1),
            attempt INTEGER NOT NULL CHECK (attempt >= 1),
            phase TEXT NOT NULL,
            kind TEXT NOT NULL CHECK (kind IN ('training', 'trial')),
            condition TEXT NOT NULL,
            code TEXT NOT NULL,
            repetition INTEGER NOT NULL,
            loop TEXT NOT NULL CHECK (loop IN ('open', 'closed')),
            manoeuvre TEXT NOT NULL,
            ratings TEXT NOT NULL,
            sections TEXT NOT NULL,
            break_after_s REAL NOT NULL,
            status TEXT NOT NULL CHECK (status IN ({_TRIAL_STATUS})),
            abort_reason TEXT CHECK (abort_reason IN ('sickness', 'technical', 'other')),
            detail TEXT NOT NULL DEFAULT '',
            file TEXT UNIQUE,
            sha256 TEXT,
            started TEXT,
            ended TEXT,
            UNIQUE (session, idx, attempt)
        )""",
        """CREATE TABLE ratings (
            id INTEGER PRIMARY KEY,
            trial INTEGER NOT NULL REFERENCES trials(id),
            kind TEXT NOT NULL CHECK (kind IN ('PR', 'SPR')),
            section INTEGER,
            value REAL NOT NULL,
            entered_by TEXT NOT NULL,
            wall_time TEXT NOT NULL,
            replaces INTEGER REFERENCES ratings(id),
            CHECK ((kind = 'PR') = (section IS NULL))
        )""",
        """CREATE TABLE events (
            id INTEGER PRIMARY KEY,
            wall_time TEXT NOT NULL,
            participant TEXT REFERENCES participants(id),
            trial INTEGER REFERENCES trials(id),
            kind TEXT NOT NULL,
            detail_json TEXT NOT NULL
        )""",
    )),
    Migration(2, "append-only journal and ratings, immutable plans, indexes", (
        "CREATE INDEX trials_by_session ON trials (session, idx, attempt)",
        "CREATE INDEX events_by_participant ON events (participant, id)",
        "CREATE INDEX ratings_by_trial ON ratings (trial, kind, section)",
        """CREATE TRIGGER events_no_update BEFORE UPDATE ON events
           BEGIN SELECT RAISE(ABORT, 'the event journal is append-only'); END""",
        """CREATE TRIGGER events_no_delete BEFORE DELETE ON events
           BEGIN SELECT RAISE(ABORT, 'the event journal is append-only'); END""",
        """CREATE TRIGGER ratings_no_update BEFORE UPDATE ON ratings
           BEGIN SELECT RAISE(ABORT, 'ratings are append-only; add a row that replaces it');
           END""",
        """CREATE TRIGGER ratings_no_delete BEFORE DELETE ON ratings
           BEGIN SELECT RAISE(ABORT, 'ratings are append-only; add a row that replaces it');
           END""",
        """CREATE TRIGGER plans_immutable
           BEFORE UPDATE OF participant, seed, algorithm_version, plan_json ON sessions
           BEGIN SELECT RAISE(ABORT, 'a stored plan is never changed'); END""",
        """CREATE TRIGGER study_immutable BEFORE UPDATE ON study
           BEGIN SELECT RAISE(ABORT, 'the study record is never changed'); END""",
        """CREATE TRIGGER trials_no_delete BEFORE DELETE ON trials
           BEGIN SELECT RAISE(ABORT, 'trial rows are never deleted'); END""",
    )),
    Migration(3, "position in the store journal beside the recordings", (
        """CREATE TABLE journal_position (
            singleton INTEGER PRIMARY KEY CHECK (singleton = 1),
            journal_id TEXT NOT NULL,
            seq INTEGER NOT NULL CHECK (seq >= 0)
        )""",
        "INSERT INTO journal_position (singleton, journal_id, seq) VALUES (1, '', 0)",
    )),
)
"""Every schema version in order; append new ones, never edit applied ones."""

_RECORD_TABLE = """CREATE TABLE IF NOT EXISTS schema_migrations (
    version INTEGER PRIMARY KEY, name TEXT NOT NULL, applied TEXT NOT NULL)"""


def schema_version(conn: sqlite3.Connection) -> int:
    """Return the highest migration recorded in ``schema_migrations`` (0: new database)."""
    exists = conn.execute(
        "SELECT 1 FROM sqlite_master WHERE type = 'table' AND name = 'schema_migrations'"
    ).fetchone()
    if not exists:
        return 0
    return conn.execute("SELECT COALESCE(MAX(version), 0) FROM schema_migrations").fetchone()[0]


def _backup(conn: sqlite3.Connection, db_path: Path, version: int) -> Path:
    stamp = datetime.now(UTC).strftime("%Y%m%dT%H%M%S%fZ")
    target = db_path.with_name(f"{db_path.name}.v{version}.{stamp}.bak")
    destination = sqlite3.connect(target)
    try:
        conn.backup(destination)
    finally:
        destination.close()
    return target


def migrate(
    conn: sqlite3.Connection,
    db_path: Path,
    migrations: Sequence[Migration] = MIGRATIONS,
) -> list[int]:
    """Apply every pending migration; return the versions applied.

    Parameters
    ----------
    conn : sqlite3.Connection
        An autocommit connection (``isolation_level=None``) to ``db_path``.
    db_path : Path
        The database file (the backup is written next to it).
    migrations : sequence of Migration
        The schema history, versions 1, 2, … in order.

    Raises
    ------
    MigrationError
        If the database is newer than ``migrations`` or a migration fails (that migration is
        rolled back; earlier ones stay applied, the backup holds the state before any).
    """
    versions = [m.version for m in migrations]
    if versions != list(range(1, len(migrations) + 1)):
        raise MigrationError(f"migrations: expected versions 1..{len(migrations)} in order, "
                             f"found {versions}")
    latest = len(migrations)
    current = schema_version(conn)
    if current > latest:
        raise MigrationError(
            f"{db_path}: schema version {current} is newer than this cuelab supports "
            f"({latest}); use a newer cuelab"
        )
    if current == latest:
        return []
    if current > 0:
        _backup(conn, db_path, current)
    applied = []
    for migration in migrations[current:]:
        conn.execute("BEGIN IMMEDIATE")
        try:
            conn.execute(_RECORD_TABLE)
            if schema_version(conn) >= migration.version:  # another process was faster
                conn.execute("ROLLBACK")
                continue
            for statement in migration.statements:
                conn.execute(statement)
            conn.execute(
                "INSERT INTO schema_migrations (version, name, applied) VALUES (?, ?, ?)",
                (migration.version, migration.name, datetime.now(UTC).isoformat()),
            )
        except sqlite3.Error as error:
            conn.execute("ROLLBACK")
            raise MigrationError(
                f"{db_path}: migration {migration.version} ({migration.name}) failed and was "
                f"rolled back: {error}"
            ) from error
        except BaseException:
            conn.execute("ROLLBACK")
            raise
        conn.execute("COMMIT")
        applied.append(migration.version)
    return applied
