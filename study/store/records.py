"""Read-only views of study.db rows that :class:`study.store.folder.Study` hands out."""

from __future__ import annotations

import json
import sqlite3
from dataclasses import dataclass
from typing import Any

from study.protocol.plan import TrialSettings

__all__ = [
    "AbortOutcome",
    "ParticipantProgress",
    "ParticipantRecord",
    "RatingRecord",
    "ResumePoint",
    "TrialRecord",
]


@dataclass(frozen=True)
class ParticipantRecord:
    """An enrolled participant (pseudonymous id and what ch. 6.4 reports about them)."""

    id: str
    index: int
    """0-based enrolment order (selects the Williams row)."""
    age: int | None
    """[years]"""
    gender: str | None
    experience: str | None
    """Driving-simulator experience: '0', '1-3', '4-6' or '>6' times."""
    mileage_km: int | None
    """Annual mileage [km/year]."""
    licence: bool | None
    """Holds a driving licence."""
    synthetic: bool
    planted: dict[str, Any] | None
    """Planted model parameters of a synthetic participant (JSON), for checking an analysis."""
    status: str
    """enrolled, active, completed or dropped_out."""
    dropout_reason: str | None
    enrolled: str

    @classmethod
    def from_row(cls, row: sqlite3.Row) -> ParticipantRecord:
        """Build from a ``participants`` row."""
        return cls(
            id=row["id"], index=row["enrol_index"], age=row["age"], gender=row["gender"],
            experience=row["sim_experience"], mileage_km=row["annual_mileage_km"],
            licence=None if row["licence"] is None else bool(row["licence"]),
            synthetic=bool(row["synthetic"]),
            planted=None if row["planted_json"] is None else json.loads(row["planted_json"]),
            status=row["status"], dropout_reason=row["dropout_reason"], enrolled=row["enrolled"],
        )


@dataclass(frozen=True)
class TrialRecord(TrialSettings):
    """One attempt of one trial slot (its settings are the plan's, :class:`TrialSettings`)."""

    id: int
    participant: str
    index: int
    """Slot position in the session, from 1."""
    attempt: int
    """1 for the first attempt; a repeat of the slot increments it."""
    status: str
    abort_reason: str | None
    detail: str
    file: str | None
    """Recording path relative to the study folder (absolute if outside it)."""
    sha256: str | None
    started: str | None
    ended: str | None

    @classmethod
    def from_row(cls, row: sqlite3.Row) -> TrialRecord:
        """Build from a ``trials`` row joined with its session's participant."""
        return cls(
            id=row["id"], participant=row["participant"], index=row["idx"],
            attempt=row["attempt"], phase=row["phase"], kind=row["kind"],
            condition=row["condition"], code=row["code"], repetition=row["repetition"],
            loop=row["loop"], manoeuvre=row["manoeuvre"],
            ratings=tuple(json.loads(row["ratings"])), sections=tuple(json.loads(row["sections"])),
            break_after_s=row["break_after_s"], status=row["status"],
            abort_reason=row["abort_reason"], detail=row["detail"], file=row["file"],
            sha256=row["sha256"], started=row["started"], ended=row["ended"],
        )


@dataclass(frozen=True)
class RatingRecord:
    """A post-hoc (PR) or section-wise post-hoc (SPR) rating with its provenance."""

    id: int
    trial_id: int
    participant: str
    index: int
    kind: str
    """PR or SPR."""
    section: int | None
    value: float
    entered_by: str
    """Who entered it (``participant``, ``leader:NAME``, ``synthetic``)."""
    wall_time: str
    replaces: int | None
    """Id of the rating this one corrects."""

    @classmethod
    def from_row(cls, row: sqlite3.Row) -> RatingRecord:
        """Build from a ``ratings`` row joined with trial index and participant."""
        return cls(
            id=row["id"], trial_id=row["trial"], participant=row["participant"],
            index=row["idx"], kind=row["kind"], section=row["section"], value=row["value"],
            entered_by=row["entered_by"], wall_time=row["wall_time"], replaces=row["replaces"],
        )


@dataclass(frozen=True)
class ResumePoint:
    """Where a participant's session continues."""

    participant: str
    status: str
    next: TrialRecord | None
    """The attempt to run next (status planned), or None when nothing is left."""
    done: int
    """Slots completed."""
    total: int
    """Slots to run in this session (activated training repeats included; reserves and
    skipped extras not)."""
    recovered: tuple[TrialRecord, ...]
    """Attempts that were found running (interrupted) and were just closed by the policy."""
    pending_break_s: float
    """Break still owed after the last completed trial [s] (0 if none)."""


@dataclass(frozen=True)
class AbortOutcome:
    """Result of :meth:`study.store.folder.Study.abort_trial`."""

    aborted: TrialRecord
    repeat: TrialRecord | None
    """The new planned attempt of the same slot, if the trial is repeated."""
    participant_status: str
    repeat_refused: bool = False
    """True if a repeat was wanted but the slot reached the protocol's max_attempts."""


@dataclass(frozen=True)
class ParticipantProgress:
    """One line of ``cuelab study status``."""

    participant: str
    synthetic: bool
    status: str
    done: int
    total: int
    aborted: int
    """Attempts aborted (any reason)."""
    repeated: int
    """Attempts interrupted and repeated."""
    extra_training: int
    """Training drives added because the leader marked the training inconsistent."""
    cancelled: int
    """Slots not run because the participant dropped out."""
