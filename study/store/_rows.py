"""The state tables of study.db: reads, state transitions and the journal row of each.

Every method runs inside the caller's :func:`study.store.database.transaction`; :class:`Rows` never
commits on its own, so a transition, its side effects and its journal rows are one commit.
Used only by :class:`study.store.folder.Study`.
"""

from __future__ import annotations

import json
import math
import sqlite3
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import Any

from study.exceptions import (
    IllegalTransitionError,
    RatingError,
    RecordingFileError,
    UnknownParticipantError,
)
from study.store.database import now
from study.store.records import RatingRecord, TrialRecord
from study.store.states import (
    UNFINISHED,
    ParticipantAction,
    ParticipantStatus,
    TrialAction,
    TrialStatus,
    next_participant_status,
    next_trial_status,
)

__all__ = ["TRIALS_OF", "Rows", "latest", "slot_counts"]

TRIALS_OF = """SELECT t.*, s.participant FROM trials t JOIN sessions s ON t.session = s.id
               WHERE s.participant = ? ORDER BY t.idx, t.attempt"""
"""Every attempt of one participant, in slot and attempt order."""


def latest(rows: Sequence[sqlite3.Row]) -> dict[int, sqlite3.Row]:
    """Return the latest attempt of every slot (``rows`` ordered by idx, attempt)."""
    return {row["idx"]: row for row in rows}


def slot_counts(slots: Iterable[sqlite3.Row]) -> tuple[int, int]:
    """Return (slots completed, slots to run) over the latest attempts of a session.

    Slots to run exclude unused reserve training drives (status reserve or skipped).
    """
    done = total = 0
    for row in slots:
        done += row["status"] == TrialStatus.COMPLETED
        total += row["status"] not in (TrialStatus.RESERVE, TrialStatus.SKIPPED)
    return done, total


class Rows:
    """Trial, participant, rating and event rows of one open study.db.

    Parameters
    ----------
    conn : sqlite3.Connection
        The study's connection (autocommit; callers wrap calls in a transaction).
    db_path : Path
        For messages.
    max_attempts : int
        The protocol's attempts per slot (``policy.max_attempts``).
    """

    def __init__(self, conn: sqlite3.Connection, db_path: Path, max_attempts: int) -> None:
        self.conn = conn
        self.db_path = db_path
        self.max_attempts = max_attempts

    def participant_row(self, participant: str) -> sqlite3.Row:
        """Return the participant's row or raise UnknownParticipantError listing the ids."""
        row = self.conn.execute("SELECT * FROM participants WHERE id = ?",
                                (participant,)).fetchone()
        if row is None:
            other_case = self.conn.execute("SELECT id FROM participants WHERE lower(id) = "
                                           "lower(?)", (participant,)).fetchone()
            if other_case is not None:
                raise UnknownParticipantError(
                    f"{self.db_path}: participant {participant!r}: not enrolled; "
                    f"{other_case[0]!r} is (ids are written exactly as enrolled)")
            known = [r[0] for r in self.conn.execute(
                "SELECT id FROM participants ORDER BY enrol_index LIMIT 20")]
            raise UnknownParticipantError(
                f"{self.db_path}: participant {participant!r}: expected an enrolled id "
                f"({', '.join(known) or 'none enrolled'}), found none")
        return row

    def latest_rows(self, participant: str) -> dict[int, sqlite3.Row]:
        """Return the latest attempt of each slot, by slot index."""
        return latest(self.conn.execute(TRIALS_OF, (participant,)).fetchall())

    def next_row(self, participant: str) -> sqlite3.Row | None:
        """Return the first slot's latest attempt that is planned or running.

        An attempt the leader deferred (repeat *later*) comes after every other one.
        """
        deferred = self.deferred_ids(participant)
        todo = [r for r in self.latest_rows(participant).values() if r["status"] in UNFINISHED]
        return next((r for r in todo if r["id"] not in deferred), todo[0] if todo else None)

    def deferred_ids(self, participant: str) -> set[int]:
        """Ids of the attempts the leader deferred to the end of the session."""
        return {row[0] for row in self.conn.execute(
            "SELECT trial FROM events WHERE participant = ? AND kind = 'trial_deferred'",
            (participant,))}

    def missing_ids(self, participant: str) -> set[int]:
        """Ids of the aborted attempts whose slot the leader marked missing."""
        return {row[0] for row in self.conn.execute(
            "SELECT trial FROM events WHERE participant = ? AND kind = 'trial_missing'",
            (participant,))}

    def undecided_rows(self, participant: str) -> list[sqlite3.Row]:
        """Slots whose latest attempt was aborted (not for sickness) with no decision yet.

        The leader decides: another attempt (now or later) or the trial is missing.
        """
        missing = self.missing_ids(participant)
        return [r for r in self.latest_rows(participant).values()
                if r["status"] == TrialStatus.ABORTED and r["abort_reason"] != "sickness"
                and r["id"] not in missing]

    def trial(self, trial_id: int) -> TrialRecord:
        """Return the record of one attempt."""
        row = self.conn.execute(
            "SELECT t.*, s.participant FROM trials t JOIN sessions s ON t.session = s.id "
            "WHERE t.id = ?", (trial_id,)).fetchone()
        return TrialRecord.from_row(row)

    def running_row(self, participant: str, action: str) -> sqlite3.Row:
        """Return the running attempt or raise IllegalTransitionError for ``action``."""
        self.participant_row(participant)
        running = [r for r in self.latest_rows(participant).values()
                   if r["status"] == TrialStatus.RUNNING]
        if not running:
            nxt = self.next_row(participant)
            found = "no trial left" if nxt is None else f"trial {nxt['idx']} is {nxt['status']}"
            raise IllegalTransitionError(f"participant {participant}: cannot {action} a trial: "
                                         f"expected a running trial, found none ({found})")
        return running[0]

    def last_completed(self, participant: str) -> sqlite3.Row | None:
        """Return the most recently completed attempt (None before the first)."""
        done = [r for r in self.latest_rows(participant).values()
                if r["status"] == TrialStatus.COMPLETED]
        return max(done, key=lambda r: (r["ended"], r["id"])) if done else None

    def pending_break(self, participant: str) -> float:
        """Return the break owed after the last completed trial [s] (0: none or held)."""
        last = self.last_completed(participant)
        if last is None or last["break_after_s"] <= 0:
            return 0.0
        held = self.conn.execute("SELECT 1 FROM events WHERE kind = 'break' AND trial = ?",
                                 (last["id"],)).fetchone()
        if held:
            return 0.0
        progress = self.conn.execute(
            "SELECT detail_json FROM events WHERE kind = 'break_progress' AND trial = ? "
            "ORDER BY id DESC LIMIT 1", (last["id"],)).fetchone()
        if progress is None:
            return float(last["break_after_s"])
        return max(0.0, float(json.loads(progress[0])["left_s"]))  # interrupted: what was left

    def event(self, participant: str | None, kind: str, trial: int | None = None,
              **detail: Any) -> None:
        """Append a journal row (``detail`` as JSON)."""
        self.conn.execute(
            "INSERT INTO events (wall_time, participant, trial, kind, detail_json) "
            "VALUES (?, ?, ?, ?, ?)",
            (now(), participant, trial, kind, json.dumps(detail, sort_keys=True, default=str)),
        )

    def transition(self, participant: str, row: sqlite3.Row, action: TrialAction,
                   **fields: Any) -> str:
        """Apply ``action`` to the attempt ``row`` (setting ``fields``) and journal it."""
        what = f"participant {participant}, trial {row['idx']} (attempt {row['attempt']})"
        new = next_trial_status(row["status"], action, what)
        columns = ", ".join(f"{name} = ?" for name in fields)
        updated = self.conn.execute(
            f"UPDATE trials SET status = ?{', ' + columns if columns else ''} "
            "WHERE id = ? AND status = ?",
            (new, *fields.values(), row["id"], row["status"]),
        ).rowcount
        if updated != 1:  # cannot happen inside BEGIN IMMEDIATE; guards against misuse
            raise IllegalTransitionError(f"{what}: status changed concurrently")
        self.event(participant, action, trial=row["id"], index=row["idx"],
                   attempt=row["attempt"], status_from=row["status"], status_to=new,
                   **{k: v for k, v in fields.items() if k in ("abort_reason", "detail", "file")
                      and v})
        return new

    def participant_transition(self, participant: str, action: ParticipantAction,
                               **fields: Any) -> None:
        """Apply ``action`` to the participant's status and journal it."""
        status = self.participant_row(participant)["status"]
        new = next_participant_status(status, action, f"participant {participant}")
        columns = "".join(f", {name} = ?" for name in fields)
        self.conn.execute(f"UPDATE participants SET status = ?{columns} WHERE id = ?",
                          (new, *fields.values(), participant))
        self.event(participant, f"participant_{action}", status_from=status, status_to=new,
                   **fields)

    def repeat(self, participant: str, row: sqlite3.Row,
               override: bool = False) -> tuple[TrialRecord | None, bool]:
        """Append a planned attempt of ``row``'s slot unless max_attempts is reached.

        ``override``: the leader chose one more attempt although the limit is reached.
        """
        if row["attempt"] >= self.max_attempts and not override:
            self.event(participant, "repeat_refused", trial=row["id"],
                       max_attempts=self.max_attempts)
            return None, True
        new_id = self.conn.execute(
            "INSERT INTO trials (session, idx, attempt, phase, kind, condition, code, "
            "repetition, loop, manoeuvre, ratings, sections, break_after_s, status) "
            "SELECT session, idx, attempt + 1, phase, kind, condition, code, repetition, loop, "
            "manoeuvre, ratings, sections, break_after_s, 'planned' FROM trials WHERE id = ? "
            "RETURNING id", (row["id"],)).fetchone()[0]
        self.event(participant, "repeat", trial=new_id, index=row["idx"],
                   attempt=row["attempt"] + 1, replaces_trial=row["id"])
        return self.trial(new_id), False

    def drop(self, participant: str, reason: str, detail: str) -> None:
        """Cancel what is left of the session and mark the participant dropped out."""
        for row in self.latest_rows(participant).values():
            if row["status"] == TrialStatus.PLANNED:
                self.transition(participant, row, TrialAction.CANCEL, detail=f"drop-out: {reason}")
            elif row["status"] == TrialStatus.RESERVE:
                self.transition(participant, row, TrialAction.SKIP, detail=f"drop-out: {reason}")
        self.participant_transition(participant, ParticipantAction.DROP, dropout_reason=reason)
        self.conn.execute("UPDATE sessions SET ended = ? WHERE participant = ?",
                          (now(), participant))
        if detail:
            self.event(participant, "dropout_detail", detail=detail)

    def finish_if_done(self, participant: str) -> None:
        """Mark an active participant completed once no slot is left to run or to decide."""
        slots = self.latest_rows(participant).values()
        if any(r["status"] in UNFINISHED for r in slots) or self.undecided_rows(participant):
            return
        if self.participant_row(participant)["status"] != ParticipantStatus.ACTIVE:
            return
        for row in slots:
            if row["status"] == TrialStatus.RESERVE:
                self.transition(participant, row, TrialAction.SKIP)
        self.participant_transition(participant, ParticipantAction.FINISH)
        self.conn.execute("UPDATE sessions SET ended = ? WHERE participant = ?",
                          (now(), participant))

    def check_file_unused(self, stored: str) -> None:
        """Refuse a recording path that another attempt already references."""
        row = self.conn.execute("SELECT id, idx FROM trials WHERE file = ?",
                                (stored,)).fetchone()
        if row is not None:
            raise RecordingFileError(f"{stored}: recording: expected a file no other trial uses, "
                                     f"found it stored for trial {row['idx']} (id {row['id']})")

    def rating_target(self, participant: str, kind: str, index: int | None) -> sqlite3.Row:
        """Return the attempt a rating belongs to (running, else last completed, or slot)."""
        slots = self.latest_rows(participant)
        if index is None:
            running = [r for r in slots.values() if r["status"] == TrialStatus.RUNNING]
            row = running[0] if running else self.last_completed(participant)
            if row is None:
                raise RatingError(f"participant {participant}: {kind}: expected a running or "
                                  "completed trial to rate, found none")
            return row
        rows = self.conn.execute(TRIALS_OF, (participant,)).fetchall()
        candidates = [r for r in rows if r["idx"] == index
                      and r["status"] in (TrialStatus.RUNNING, TrialStatus.COMPLETED)]
        if not candidates:
            status = slots[index]["status"] if index in slots else "not in the plan"
            raise RatingError(f"participant {participant}, trial {index}: {kind}: expected a "
                              f"running or completed trial, found {status}")
        return candidates[-1]

    def add_rating(self, participant: str, kind: str, section: int | None, value: float,
                   entered_by: str, index: int | None, replaces: int | None) -> RatingRecord:
        """Validate and insert a PR/SPR of a running or completed trial (see Study)."""
        if not (isinstance(value, int | float) and not isinstance(value, bool)
                and math.isfinite(value)):
            raise RatingError(f"{kind} value: expected a finite number, found {value!r}")
        if value < 0 or (kind == "SPR" and value > 10):
            scale = "≥ 0 (may exceed 10)" if kind == "PR" else "from 0 to 10"
            raise RatingError(f"{kind} value: expected {scale}, found {value}")
        if not isinstance(entered_by, str) or not entered_by.strip():
            raise RatingError(f"{kind} entered_by: expected who entered it (e.g. 'participant',"
                              f" 'leader:NAME'), found {entered_by!r}")
        self.participant_row(participant)
        row = self.rating_target(participant, kind, index)
        conn = self.conn
        what = f"participant {participant}, trial {row['idx']}"
        if kind not in json.loads(row["ratings"]):
            raise RatingError(f"{what}: {kind}: expected one of the trial's rating methods "
                              f"{json.loads(row['ratings'])}, found {kind}")
        if kind == "SPR" and section not in json.loads(row["sections"]):
            raise RatingError(f"{what}: SPR section: expected one of "
                              f"{json.loads(row['sections'])}, found {section!r}")
        current = conn.execute(
            "SELECT id FROM ratings r WHERE trial = ? AND kind = ? AND section IS ? AND NOT "
            "EXISTS (SELECT 1 FROM ratings x WHERE x.replaces = r.id)",
            (row["id"], kind, section)).fetchone()
        label = kind if section is None else f"SPR of section {section}"
        if current is not None and replaces != current["id"]:
            raise RatingError(f"{what}: {label}: expected replaces={current['id']} to correct "
                              f"the current rating, found replaces={replaces!r}")
        if current is None and replaces is not None:
            raise RatingError(f"{what}: {label}: expected replaces=None (nothing rated yet),"
                              f" found replaces={replaces!r}")
        rating_id = conn.execute(
            "INSERT INTO ratings (trial, kind, section, value, entered_by, wall_time, "
            "replaces) VALUES (?, ?, ?, ?, ?, ?, ?) RETURNING id",
            (row["id"], kind, section, float(value), entered_by, now(), replaces),
        ).fetchone()[0]
        self.event(participant, f"rating_{kind}", trial=row["id"], rating=rating_id,
                   section=section, value=float(value), entered_by=entered_by,
                   replaces=replaces)
        stored = conn.execute(
            "SELECT r.*, t.idx, s.participant FROM ratings r JOIN trials t ON r.trial = t.id"
            " JOIN sessions s ON t.session = s.id WHERE r.id = ?", (rating_id,)).fetchone()
        return RatingRecord.from_row(stored)
