"""The store journal: every committed change of study.db, written again beside the recordings.

study.db holds the study's state. If it is deleted, replaced or damaged while sessions run, the
state would be lost with it. So every transaction that changes the store is also appended,
before its COMMIT, to ``recordings/store-journal.jsonl``: one JSON line with the statements and
their parameters exactly as they were executed, numbered by the ``journal_position`` row that
the same transaction advances. The journal starts from a base copy of the store
(``recordings/store-base.db``, the committed state copied with SQLite's backup API); the base
and the journal replayed in order rebuild the store exactly (:mod:`study.store.repair`).

Line 1 is the header ``{"journal", "base_sha256", "base_seq", "schema"}``; every further line
is ``{"journal", "seq", "at", "sql": [[statement, parameters], ...]}``. A line is written and
fsynced while its transaction holds the database's write lock, so the lines of several
processes are in commit order. A crash between the line and the COMMIT leaves one line that the
store does not have: opening the study truncates it (:func:`reconcile`). A journal that is
missing, belongs to another base or schema, or has lost lines is started again from a new base,
and the event ``store_journal_restarted`` says why.
"""

from __future__ import annotations

import hashlib
import json
import os
import secrets
import sqlite3
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from study.exceptions import StoreError
from study.store.database import JournaledConnection, now, transaction
from study.store.migrations import schema_version

__all__ = ["BASE_NAME", "JOURNAL_NAME", "JournalContent", "StoreJournal", "read_journal",
           "reconcile"]

JOURNAL_NAME = "store-journal.jsonl"
BASE_NAME = "store-base.db"


@dataclass(frozen=True)
class JournalContent:
    """A journal file as read back: its header and its complete, contiguous lines.

    Attributes
    ----------
    header : dict
        ``journal`` (id), ``base_sha256``, ``base_seq``, ``schema``.
    lines : list of dict
        The transactions in order (``seq`` = ``base_seq`` + 1, + 2, …).
    ends : list of int
        Byte offset just after each line of ``lines`` (after the header: ``header_end``).
    header_end : int
        Byte offset just after the header line.
    problem : str or None
        Why reading stopped before the end of the file (a torn last line, a line of another
        journal or out of sequence); None when every byte was read.
    """

    header: dict[str, Any]
    lines: list[dict[str, Any]]
    ends: list[int]
    header_end: int
    problem: str | None

    @property
    def last_seq(self) -> int:
        """Sequence number of the last transaction (the base's when there is none)."""
        return self.lines[-1]["seq"] if self.lines else int(self.header["base_seq"])

    def end_of(self, seq: int) -> int:
        """Byte offset just after transaction ``seq`` (the header for the base's)."""
        index = seq - int(self.header["base_seq"])
        return self.ends[index - 1] if index > 0 else self.header_end


def read_journal(path: Path) -> JournalContent:
    """Read a journal file, stopping at the first line that is torn or out of sequence.

    Raises
    ------
    StoreError
        If the file is missing or its header is not a journal header.
    """
    try:
        data = path.read_bytes()
    except OSError as error:
        raise StoreError(f"{path}: store journal: cannot be read ({error.strerror})") from None
    first, _, rest = data.partition(b"\n")
    try:
        header = json.loads(first)
        if not {"journal", "base_sha256", "base_seq", "schema"} <= set(header):
            raise ValueError("keys missing")
    except ValueError:
        raise StoreError(f"{path}: line 1: expected the store journal header, found "
                         f"{first[:80]!r}") from None
    lines: list[dict[str, Any]] = []
    ends: list[int] = []
    offset, problem = len(first) + 1, None
    expected = int(header["base_seq"]) + 1
    for number, raw in enumerate(rest.split(b"\n"), start=2):
        if not raw:
            if offset < len(data):
                problem = f"line {number}: empty"
            break
        if offset + len(raw) >= len(data):  # no newline after it: torn by a crash
            problem = f"line {number}: incomplete (the last write was cut short)"
            break
        try:
            line = json.loads(raw)
        except ValueError:
            problem = f"line {number}: not JSON"
            break
        if line.get("journal") != header["journal"] or line.get("seq") != expected:
            problem = (f"line {number}: expected transaction {expected} of journal "
                       f"{header['journal']}, found {line.get('seq')} of {line.get('journal')}")
            break
        lines.append(line)
        offset += len(raw) + 1
        ends.append(offset)
        expected += 1
    return JournalContent(header, lines, ends, len(first) + 1, problem)


def _sha256(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def _fsync_directory(path: Path) -> None:
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


class StoreJournal:
    """The journal files of one study folder, appended to by its connection.

    Parameters
    ----------
    db_path : Path
        study.db (its committed state is what a new base copies).
    folder : Path
        Where the journal and its base live (the study's recordings folder).
    """

    def __init__(self, db_path: Path, folder: Path) -> None:
        self.db_path = db_path
        self.path = folder / JOURNAL_NAME
        self.base_path = folder / BASE_NAME
        self._checked: tuple[int, int, str] | None = None
        """(device, inode, journal id) of the file last found to be this store's journal."""

    def append(self, conn: JournaledConnection, statements: list[list[Any]]) -> int:
        """Write the transaction as the next numbered line; return the file length before it.

        Called by the connection inside the transaction, before its COMMIT. A journal that is
        not this store's (missing, replaced) is started again from a new base first.
        """
        journal_id, seq = conn.unjournaled("SELECT journal_id, seq FROM journal_position"
                                           ).fetchone()
        reason = self._not_current(journal_id)
        if reason is not None:
            journal_id = self.restart(conn, seq, reason)
        seq += 1
        conn.unjournaled("UPDATE journal_position SET seq = ?", (seq,))
        line = json.dumps({"journal": journal_id, "seq": seq, "at": now(), "sql": statements},
                          separators=(",", ":")).encode() + b"\n"
        fd = os.open(self.path, os.O_WRONLY | os.O_APPEND)
        try:
            offset = os.fstat(fd).st_size
            os.write(fd, line)
            os.fsync(fd)
        finally:
            os.close(fd)
        return offset

    def cancel(self, offset: int) -> None:
        """Cut the file back to ``offset``: the transaction written there did not commit."""
        os.truncate(self.path, offset)

    def _not_current(self, journal_id: str) -> str | None:
        """Why the journal file is not the one the store continues (None: it is)."""
        try:
            info = os.stat(self.path)
        except FileNotFoundError:
            return "there was none" if not journal_id else "the journal file was missing"
        if self._checked == (info.st_dev, info.st_ino, journal_id):
            return None
        try:
            content = read_journal(self.path)
        except StoreError as error:
            return str(error)
        if content.header["journal"] != journal_id:
            return "the journal file belonged to another store state"
        self._checked = (info.st_dev, info.st_ino, journal_id)
        return None

    def restart(self, conn: JournaledConnection, seq: int, reason: str) -> str:
        """Start a new journal from the committed state (inside the caller's transaction).

        The caller holds the write lock, so the committed state cannot change while it is
        copied; its own uncommitted changes are not in the copy and become the journal's first
        line. Returns the new journal id. An event ``store_journal_restarted`` is added to the
        transaction unless there was no journal yet.
        """
        journal_id = secrets.token_hex(8)
        base_tmp = self.base_path.with_name(f".{BASE_NAME}.{os.getpid()}.tmp")
        journal_tmp = self.path.with_name(f".{JOURNAL_NAME}.{os.getpid()}.tmp")
        try:
            source = sqlite3.connect(f"file:{self.db_path}?mode=ro", uri=True)
            target = sqlite3.connect(base_tmp)
            try:
                source.backup(target)
            finally:
                target.close()
                source.close()
            header = {"journal": journal_id, "base_sha256": _sha256(base_tmp),
                      "base_seq": seq, "schema": schema_version(conn), "started": now()}
            with open(journal_tmp, "wb") as stream:
                stream.write(json.dumps(header).encode() + b"\n")
                stream.flush()
                os.fsync(stream.fileno())
            os.replace(base_tmp, self.base_path)
            os.replace(journal_tmp, self.path)
            _fsync_directory(self.path.parent)
        except (OSError, sqlite3.Error) as error:
            base_tmp.unlink(missing_ok=True)
            journal_tmp.unlink(missing_ok=True)
            raise StoreError(f"{self.path}: cannot start the store journal ({error})") from None
        conn.unjournaled("UPDATE journal_position SET journal_id = ?", (journal_id,))
        if reason != "there was none":
            conn.execute("INSERT INTO events (wall_time, kind, detail_json) VALUES (?, ?, ?)",
                         (now(), "store_journal_restarted",
                          json.dumps({"reason": reason, "journal": journal_id})))
        return journal_id


def reconcile(conn: JournaledConnection) -> None:
    """Bring the journal in line with the store when a study is opened.

    A torn last line, or lines the store does not have (their transaction never committed), are
    cut off. A journal that is missing, of another store state or schema, whose base is gone or
    changed, or that lacks lines the store has, is started again from a new base.
    """
    journal = conn.journal
    if journal is None:
        return
    with transaction(conn):
        journal_id, seq = conn.unjournaled("SELECT journal_id, seq FROM journal_position"
                                           ).fetchone()
        reason = journal._not_current(journal_id)
        if reason is None:
            reason = _content_problem(journal, seq, schema_version(conn))
        if reason is not None:
            journal.restart(conn, seq, reason)


def _content_problem(journal: StoreJournal, seq: int, schema: int) -> str | None:
    """Check the journal's lines and base against the store; cut off uncommitted lines."""
    content = read_journal(journal.path)
    if content.header["schema"] != schema:
        return f"the store's schema changed ({content.header['schema']} → {schema})"
    if not journal.base_path.is_file() or _sha256(journal.base_path) != \
            content.header["base_sha256"]:
        return f"its base copy {journal.base_path.name} is missing or was changed"
    if seq < int(content.header["base_seq"]):
        return f"the store (transaction {seq}) is older than the journal's base"
    if content.last_seq < seq:
        return (f"it ends at transaction {content.last_seq}, the store is at {seq}"
                f"{f' ({content.problem})' if content.problem else ''}")
    keep = content.end_of(seq)  # later lines were written, never committed (a crash)
    if keep < journal.path.stat().st_size:
        journal.cancel(keep)
    return None
