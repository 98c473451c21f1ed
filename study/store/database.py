"""study.db: the SQLite connection settings and the transaction every state change runs in.

Durability: WAL journal, ``synchronous=FULL`` (each commit is on disk before ``COMMIT``
returns, so a kill -9 or power cut right after a transition cannot lose it), foreign keys on.
The connection is in autocommit mode; :func:`transaction` issues ``BEGIN IMMEDIATE`` (the
write lock is taken before anything is read, so the checks inside a transition see the state
they change) and rolls back on any exception — also on KeyboardInterrupt. A connection with a
store journal (:mod:`study.store.journal`) keeps every statement that changes the store and
writes them to the journal just before the COMMIT. SQLite's errors become one-line
:class:`~study.exceptions.StoreError` messages that say what happened (the disk is full, the
file is read-only, the database is damaged) and what to do (:func:`store_error`).
"""

from __future__ import annotations

import os
import re
import shutil
import sqlite3
from collections.abc import Iterable, Iterator
from contextlib import contextmanager, suppress
from datetime import UTC, datetime
from pathlib import Path
from typing import Any, Protocol

from study.exceptions import StoreError
from study.store.migrations import migrate

__all__ = ["BUSY_TIMEOUT_S", "JournaledConnection", "connect", "now", "open_store",
           "store_error", "transaction"]

BUSY_TIMEOUT_S = 10.0
"""How long a writer waits for another process's transaction before giving up [s]."""


def now() -> str:
    """Wall-clock time for the store: ISO 8601, UTC, microseconds."""
    return datetime.now(UTC).isoformat(timespec="microseconds")


_CHANGES = re.compile(r"\s*(INSERT|UPDATE|DELETE|REPLACE|SAVEPOINT|RELEASE|ROLLBACK\s+TO)\b",
                      re.IGNORECASE)
"""Statements a store journal keeps (savepoints too: replayed, they roll back the same)."""


class Journal(Protocol):
    """What a connection needs of its store journal (:class:`study.store.journal.StoreJournal`)."""

    def append(self, conn: JournaledConnection, statements: list[list[Any]]) -> int: ...

    def cancel(self, offset: int) -> None: ...


class JournaledConnection(sqlite3.Connection):
    """A study.db connection that also keeps every change for the store journal.

    With ``journal`` None (the default) it is a plain connection. With a journal, every
    statement that changes the store is kept with its parameters while its transaction runs and
    handed to the journal when :func:`transaction` commits; a change outside a transaction is
    refused, because it would commit without its journal line.
    """

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self.path = Path(args[0]) if args else Path(kwargs["database"])
        self.journal: Journal | None = None
        self._pending: list[list[Any]] = []

    def execute(self, sql: str, parameters: Any = (), /) -> sqlite3.Cursor:
        """Execute one statement, keeping it for the journal if it changes the store."""
        kept = self.journal is not None and _CHANGES.match(sql) is not None
        if kept and not self.in_transaction:
            raise StoreError(f"{self.path}: a change outside a transaction would not be "
                             f"journalled: {sql.split()[0]}")
        cursor = super().execute(sql, parameters)
        if kept:
            self._pending.append([sql, _plain(parameters)])
        return cursor

    def executemany(self, sql: str, parameters: Iterable[Any], /) -> sqlite3.Cursor:
        """Execute one statement per parameter set, keeping each for the journal."""
        rows = list(parameters)
        if self.journal is None or _CHANGES.match(sql) is None:
            return super().executemany(sql, rows)
        if not self.in_transaction:
            raise StoreError(f"{self.path}: a change outside a transaction would not be "
                             f"journalled: {sql.split()[0]}")
        cursor = super().executemany(sql, rows)
        self._pending.extend([sql, _plain(row)] for row in rows)
        return cursor

    def unjournaled(self, sql: str, parameters: Any = (), /) -> sqlite3.Cursor:
        """Execute a statement of the journal's own bookkeeping (never journalled)."""
        return super().execute(sql, parameters)

    def commit_transaction(self) -> None:
        """COMMIT; with a journal, write the transaction's line first (cut off if COMMIT fails)."""
        pending, self._pending = self._pending, []
        if self.journal is None or not pending:
            super().execute("COMMIT")
            return
        offset = self.journal.append(self, pending)
        try:
            super().execute("COMMIT")
        except BaseException:
            self.journal.cancel(offset)
            raise

    def rollback_transaction(self) -> None:
        """ROLLBACK if a transaction is open (a failed COMMIT may have ended it already)."""
        self._pending = []
        if self.in_transaction:
            with suppress(sqlite3.Error):  # a damaged store: the error that led here is raised
                super().execute("ROLLBACK")


def _plain(parameters: Any) -> Any:
    """Parameters as JSON values (a list, or a dict for named ones)."""
    return dict(parameters) if isinstance(parameters, dict) else list(parameters)


def store_error(path: Path, error: sqlite3.Error) -> StoreError:
    """Turn an SQLite error about study.db into a message that says what to do.

    The cases a lab meets: the disk is full, the database is read-only, it is damaged (or is
    not a database), it cannot be opened; anything else names SQLite's own message.
    """
    name = getattr(error, "sqlite_errorname", "") or ""
    free = shutil.disk_usage(path.parent).free if path.parent.is_dir() else None
    if name == "SQLITE_FULL" or (name.startswith("SQLITE_IOERR") and free is not None
                                 and free < 1 << 20):
        return StoreError(f"{path}: the disk is full ({free / 1e6:.1f} MB free): the study "
                          "database cannot be written; free some space and run the command "
                          "again (nothing of this step was stored)")
    read_only = _read_only(path)
    if name.startswith("SQLITE_READONLY") or (name.startswith("SQLITE_CANTOPEN") and read_only):
        return StoreError(f"{path}: the study database is read-only "
                          f"({read_only or error}): cuelab must write it — check the "
                          "permissions of the file and its folder and that the file system is "
                          "mounted read-write")
    if name in ("SQLITE_CORRUPT", "SQLITE_NOTADB") or name.startswith("SQLITE_CORRUPT"):
        return StoreError(f"{path}: the study database is damaged ({error}); the store "
                          "journal beside the recordings can rebuild it: cuelab study repair "
                          f"{path.parent}")
    if name.startswith("SQLITE_CANTOPEN"):
        return StoreError(f"{path}: cannot open the study database ({error}); check that the "
                          "folder exists and is writable")
    return StoreError(f"{path}: study database error: {error}")


def _read_only(path: Path) -> str | None:
    """Why ``path`` cannot be written, if that can be told: a read-only mount, permissions."""
    folder = path.parent
    try:
        if os.statvfs(folder).f_flag & os.ST_RDONLY:
            return "its file system is mounted read-only"
    except OSError:
        return None
    for target in (path, folder):
        if target.exists() and not os.access(target, os.W_OK):
            return f"{target} is not writable"
    return None


def connect(path: Path, *, timeout_s: float = BUSY_TIMEOUT_S) -> JournaledConnection:
    """Open ``path`` with the durability settings above (creating the file if needed).

    ``timeout_s`` is how long a write waits for another process's transaction [s]. The
    connection has no journal until one is attached (``conn.journal = ...``).

    Raises
    ------
    StoreError
        If the file cannot be opened or WAL mode cannot be enabled.
    """
    try:
        conn = sqlite3.connect(path, isolation_level=None, timeout=timeout_s,
                               factory=JournaledConnection)
        conn.row_factory = sqlite3.Row
        mode = conn.execute("PRAGMA journal_mode = WAL").fetchone()[0]
        conn.execute("PRAGMA synchronous = FULL")
        conn.execute("PRAGMA foreign_keys = ON")
    except sqlite3.Error as error:
        raise store_error(Path(path), error) from error
    if mode != "wal":
        conn.close()
        raise StoreError(f"{path}: journal_mode: expected 'wal', found {mode!r} (network or "
                         "read-only file system?)")
    return conn


def open_store(path: Path) -> JournaledConnection:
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

    Nested use becomes a SAVEPOINT: an exception inside rolls back to it and propagates. On a
    :class:`JournaledConnection` with a journal, the transaction's journal line is written just
    before COMMIT.

    Raises
    ------
    StoreError
        If another process holds the write lock longer than the connection's timeout, or
        SQLite fails (full disk, read-only or damaged database: :func:`store_error`).
        Integrity errors (a trigger's refusal, a constraint) propagate unchanged.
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
        if getattr(error, "sqlite_errorname", "") != "SQLITE_BUSY":
            raise _store_error(conn, error) from error
        raise StoreError(f"study database is busy ({error}): another cuelab process is "
                         "writing to it; try again when it has finished") from error
    try:
        yield conn
        if isinstance(conn, JournaledConnection):
            conn.commit_transaction()
        else:
            conn.execute("COMMIT")
    except (sqlite3.IntegrityError, sqlite3.ProgrammingError, sqlite3.InterfaceError):
        _rollback(conn)
        raise
    except sqlite3.Error as error:
        _rollback(conn)
        raise _store_error(conn, error) from error
    except BaseException:
        _rollback(conn)
        raise


def _rollback(conn: sqlite3.Connection) -> None:
    if isinstance(conn, JournaledConnection):
        conn.rollback_transaction()
    elif conn.in_transaction:
        conn.execute("ROLLBACK")


def _store_error(conn: sqlite3.Connection, error: sqlite3.Error) -> StoreError:
    path = conn.path if isinstance(conn, JournaledConnection) else Path("study.db")
    return store_error(path, error)
