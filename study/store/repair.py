"""Rebuild study.db from the store journal beside the recordings (``cuelab study repair``).

The journal (:mod:`study.store.journal`) holds a base copy of the store and every transaction
committed since, with its statements and parameters as executed. :func:`repair_store` copies the
base, replays the transactions in order, checks the result (SQLite's integrity check, the frozen
protocol's sha256, every stored recording's sha256) and only then puts it in place: the old
study.db and its -wal/-shm files, if any, are moved aside (``study.db.damaged-<time>``), never
deleted. A store that is intact and at the journal's last transaction is left alone.
"""

from __future__ import annotations

import os
import shutil
import sqlite3
from dataclasses import dataclass
from datetime import UTC, datetime
from pathlib import Path

from study.exceptions import StoreError
from study.protocol.definition import load_protocol
from study.store.files import file_sha256
from study.store.journal import BASE_NAME, JOURNAL_NAME, read_journal

__all__ = ["RepairReport", "repair_store", "store_problem"]


@dataclass(frozen=True)
class RepairReport:
    """What :func:`repair_store` did.

    Attributes
    ----------
    repaired : bool
        False: the store was intact; nothing was changed.
    reason : str
        Why the store needed the repair (or that it did not).
    transactions : int
        Transactions replayed onto the base copy.
    set_aside : tuple of Path
        The files of the old store, moved aside.
    journal_note : str or None
        The end of the journal that could not be used (a line torn by a crash), if any.
    problems : tuple of str
        Recordings the rebuilt store names that are missing or differ, and recordings in the
        folder it does not name (e.g. the partial recording of a drive the store never saw end).
    """

    repaired: bool
    reason: str
    transactions: int
    set_aside: tuple[Path, ...]
    journal_note: str | None
    problems: tuple[str, ...]


def store_problem(db_path: Path) -> str | None:
    """Say why study.db cannot be used as it is (None: it opens and passes the integrity check).

    Only reads the file (a read-only connection; nothing is created if it is missing).
    """
    if not db_path.is_file():
        return f"{db_path.name} is missing"
    try:
        conn = sqlite3.connect(f"file:{db_path}?mode=ro", uri=True)
        try:
            result = conn.execute("PRAGMA quick_check").fetchall()
        finally:
            conn.close()
    except sqlite3.Error as error:
        return f"{db_path.name} cannot be read ({error})"
    if result != [("ok",)]:
        return f"{db_path.name} is damaged ({'; '.join(str(r[0]) for r in result[:3])})"
    return None


def _position(db_path: Path) -> tuple[str, int] | None:
    try:
        conn = sqlite3.connect(f"file:{db_path}?mode=ro", uri=True)
        try:
            return tuple(conn.execute(  # type: ignore[return-value]
                "SELECT journal_id, seq FROM journal_position").fetchone())
        finally:
            conn.close()
    except (sqlite3.Error, TypeError):
        return None


def repair_store(directory: Path, *, force: bool = False) -> RepairReport:
    """Rebuild ``directory``/study.db from its journal; see the module docstring.

    Parameters
    ----------
    directory : Path
        The study folder. No session may be running in it (the caller checks the locks).
    force : bool
        Rebuild even when the store is intact (it is then replaced by the rebuilt copy).

    Raises
    ------
    StoreError
        If the journal or its base is missing or does not belong together, a transaction
        cannot be replayed, or the rebuilt store fails a check; nothing is changed then.
    """
    db_path = directory / "study.db"
    recordings = directory / "recordings"
    journal = read_journal(recordings / JOURNAL_NAME)
    base = recordings / BASE_NAME
    if not base.is_file() or file_sha256(base) != journal.header["base_sha256"]:
        raise StoreError(f"{base}: the journal's base copy is missing or was changed (sha256 "
                         f"expected {journal.header['base_sha256']}); the store cannot be "
                         "rebuilt from this journal")
    problem = store_problem(db_path)
    at_end = _position(db_path) == (journal.header["journal"], journal.last_seq)
    if problem is None and at_end and not force:
        return RepairReport(False, f"{db_path.name} is intact and at the journal's last "
                            f"transaction ({journal.last_seq}); nothing to repair", 0, (),
                            journal.problem, ())
    reason = problem or (f"{db_path.name} is not at the journal's last transaction"
                         if not at_end else "rebuild requested (--force)")
    rebuilt = directory / "study.db.rebuilding"
    rebuilt.unlink(missing_ok=True)
    shutil.copyfile(base, rebuilt)
    try:
        _replay(rebuilt, journal.lines, journal.header["journal"])
        problems = _check(directory, rebuilt)
    except BaseException:
        rebuilt.unlink(missing_ok=True)
        raise
    set_aside = _set_aside(db_path)
    os.replace(rebuilt, db_path)
    fd = os.open(directory, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)
    return RepairReport(True, reason, len(journal.lines), set_aside, journal.problem,
                        tuple(problems))


def _replay(path: Path, lines: list[dict], journal_id: str) -> None:
    """Apply the journal's transactions to the base copy at ``path``, one transaction each."""
    conn = sqlite3.connect(path, isolation_level=None)
    try:
        conn.execute("PRAGMA foreign_keys = ON")
        for line in lines:
            conn.execute("BEGIN IMMEDIATE")
            try:
                for statement, parameters in line["sql"]:
                    conn.execute(statement, parameters)
            except sqlite3.Error as error:
                conn.execute("ROLLBACK")
                raise StoreError(f"store journal, transaction {line['seq']}: cannot be replayed "
                                 f"({error}); the store was not changed") from None
            conn.execute("UPDATE journal_position SET journal_id = ?, seq = ?",
                         (journal_id, line["seq"]))
            conn.execute("COMMIT")
        conn.execute("PRAGMA wal_checkpoint(TRUNCATE)")
    finally:
        conn.close()


def _check(directory: Path, path: Path) -> list[str]:
    """Check the rebuilt store; return the recording problems (raise for a broken store)."""
    conn = sqlite3.connect(f"file:{path}?mode=ro", uri=True)
    try:
        if conn.execute("PRAGMA integrity_check").fetchall() != [("ok",)]:
            raise StoreError(f"{path}: the rebuilt store fails SQLite's integrity check; the "
                             "store was not changed")
        recorded = conn.execute("SELECT protocol_sha256 FROM study").fetchone()
        files = conn.execute("SELECT file, sha256 FROM trials WHERE file IS NOT NULL"
                             ).fetchall()
    finally:
        conn.close()
    protocol = load_protocol(directory / "protocol.toml", manoeuvre_exists=None)
    if recorded is None or recorded[0] != protocol.sha256:
        raise StoreError(f"{directory / 'protocol.toml'}: sha256 {protocol.sha256} is not the "
                         "one the journal's store recorded; the store was not changed")
    problems = []
    named = set()
    for file, sha256 in files:
        named.add(file)
        target = directory / file
        if not target.is_file():
            problems.append(f"{file}: named by the store, missing")
        elif file_sha256(target) != sha256:
            problems.append(f"{file}: sha256 differs from the store's {sha256}")
    for target in sorted((directory / "recordings").glob("*/*.mcap")):
        relative = target.relative_to(directory).as_posix()
        if relative not in named:
            problems.append(f"{relative}: in the folder, not named by the store")
    return problems


def _set_aside(db_path: Path) -> tuple[Path, ...]:
    """Move study.db and its -wal/-shm files aside under a time-stamped name."""
    stamp = datetime.now(UTC).strftime("%Y%m%dT%H%M%SZ")
    moved = []
    for suffix in ("", "-wal", "-shm"):
        source = db_path.with_name(db_path.name + suffix)
        if source.exists():
            target = db_path.with_name(f"{db_path.name}.damaged-{stamp}{suffix}")
            os.replace(source, target)
            moved.append(target)
    return tuple(moved)
