"""study.db: the SQLite connection settings and the transaction every state change runs in.

Durability: WAL journal, ``synchronous=FULL`` (each commit is on disk before ``COMMIT``
returns, so a kill -9 or power cut right after a transition cannot lose it), foreign keys on.
The connection is in autocommit mode; :func:`transaction` issues ``BEGIN IMMEDIATE`` (the
write lock is taken before anything is read, so the checks inside a transition see the state
they change) and rolls back on any exception — also on KeyboardInterrupt.
"""

from __future__ import annotations

import sqlite3
from collections.abc import Iterator
from contextlib import contextmanager
from datetime import UTC, datetime
from pathlib import Path

from study.exceptions import StoreError
from study.store.migrations import migrate

__all__ = ["BUSY_TIMEOUT_S", "connect", "now", "open_store", "transaction"]

BUSY_TIMEOUT_S = 10.0
"""How long a writer waits for another process's transaction before giving up [s]."""


def now() -> str:
    """Wall-clock time for the store: ISO 8601, UTC, microseconds."""
    return datetime.now(UTC).isoformat(timespec="microseconds")


def connect(path: Path, *, timeout_s: float = BUSY_TIMEOUT_S) -> sqlite3.Connection:
    """Open ``path`` with the durability settings above (creating the file if needed).

    ``timeout_s`` is how long a write waits for another process's transaction [s].

    Raises
    ------
    StoreError
        If the file cannot be opened or WAL mode cannot be enabled.
    """
    try:
        conn = sqlite3.connect(path, isolation_level=None, timeout=timeout_s)
        conn.row_factory = sqlite3.Row
        mode = conn.execute("PRAGMA journal_mode = WAL").fetchone()[0]
        conn.execute("PRAGMA synchronous = FULL")
        conn.execute("PRAGMA foreign_keys = ON")
    except sqlite3.Error as error:
        raise StoreError(
            f"{path}: cannot open the study database ({error}); check that the folder exists "
            "and is writable"
        ) from error
    if mode != "wal":
        conn.close()
        raise StoreError(f"{path}: journal_mode: expected 'wal', found {mode!r} (network or "
                         "read-only file system?)")
    return conn


def open_store(path: Path) -> sqlite3.Connection:
    """Connect and bring the schema to the newest version (:func:`.migrations.migrate`)."""
    conn = connect(path)
    try:
        migrate(conn, path)
    except BaseException:
        conn.close()
        raise
    return conn


@contextmanager
def transaction(conn: sqlite3.Connection) -> Iterator[sqlite3.Connection]:
    """Run the block as one ``BEGIN IMMEDIATE`` transaction; roll back if it raises.

    Nested use becomes a SAVEPOINT: an exception inside rolls back to it and propagates.

    Raises
    ------
    StoreError
        If another process holds the write lock longer than the connection's timeout.
    """
    if conn.in_transaction:
        conn.execute("SAVEPOINT nested")
        try:
            yield conn
        except BaseException:
            conn.execute("ROLLBACK TO nested")
            conn.execute("RELEASE nested")
            raise
        conn.execute("RELEASE nested")
        return
    try:
        conn.execute("BEGIN IMMEDIATE")
    except sqlite3.OperationalError as error:
        raise StoreError(f"study database is busy ({error}): another cuelab process is "
                         "writing to it; try again when it has finished") from error
    try:
        yield conn
    except BaseException:
        conn.execute("ROLLBACK")
        raise
    conn.execute("COMMIT")
