"""An open study folder and the operations the session runner and the CLI perform on it.

Its files are those of :mod:`study.store.layout` (DESIGN.md "Study folder"). Every state
change is one transaction (:func:`study.store.database.transaction`) that updates the state and
appends its journal row together, committed with ``synchronous=FULL`` before the method
returns; the transitions themselves are the data of :mod:`study.store.states`.

Typical runner loop::

    study = Study.open(folder)
    point = study.resume_point("P01")          # closes a trial interrupted by a crash
    while (trial := study.next_trial("P01")) is not None:
        study.start_trial("P01", trial.index)
        ...                                       # run, record, ask for PR / SPR
        study.record_posthoc("P01", 4.5, entered_by="participant")
        study.complete_trial("P01", path, sha256)
"""

from __future__ import annotations

import json
import math
import os
import sqlite3
from collections.abc import Callable
from pathlib import Path
from typing import Any

from study.exceptions import (
    DuplicateParticipantError,
    IllegalTransitionError,
    PlanError,
    RecordingFileError,
    StoreLostError,
    TrainingRepeatLimitError,
)
from study.protocol.definition import Condition, Protocol, shipped_manoeuvre_exists
from study.protocol.plan import Plan, build_plan
from study.protocol.randomize import ALGORITHM_VERSION
from study.store._rows import TRIALS_OF, Rows, latest, slot_counts
from study.store.database import now, transaction
from study.store.files import checked_recording
from study.store.layout import DB_NAME, RECORDINGS, create_folder, open_folder
from study.store.participants import Demographics, check_participant_id, check_planted
from study.store.records import (
    AbortOutcome,
    ParticipantProgress,
    ParticipantRecord,
    RatingRecord,
    ResumePoint,
    TrialRecord,
)
from study.store.states import (
    TRIAL_TRANSITIONS,
    AbortReason,
    ParticipantAction,
    ParticipantStatus,
    TrialAction,
    TrialStatus,
)

__all__ = ["RESERVED_EVENTS", "Study"]
RESERVED_EVENTS = frozenset({action for _, action in TRIAL_TRANSITIONS} | {
    "study_created", "enrolled", "repeat", "repeat_refused", "break", "training_inconsistent",
    "dropout_detail", "trial_deferred", "trial_missing", "break_progress",
    "attempt_limit_override"})
"""Journal kinds written by the store (besides ``participant_*`` and ``rating_*``)."""


class Study:
    """An open study folder. Create with :meth:`create` (``study init``) or :meth:`open`."""

    def __init__(self, directory: Path, conn: sqlite3.Connection, protocol: Protocol,
                 seed: int) -> None:
        self.directory = directory
        self.protocol = protocol
        self.seed = seed
        """The study seed all plans derive from."""
        self._conn = conn
        self._rows = Rows(conn, directory / DB_NAME, protocol.policy.max_attempts)
        # Kept open, never closed before the connection: closing any descriptor of the file
        # would drop the POSIX locks SQLite holds on it in this process.
        self._db_fd = os.open(directory / DB_NAME, os.O_RDONLY)
        self._identity = _file_identity(self._db_fd)
        """(device, inode, header bytes) of the study.db this Study opened."""

    # -- lifecycle -------------------------------------------------------------------------

    @classmethod
    def create(
        cls,
        protocol: str | Path,
        directory: str | Path,
        *,
        seed: int | None = None,
        manoeuvre_exists: Callable[[str], bool] | None = shipped_manoeuvre_exists,
    ) -> Study:
        """Create a study folder from a protocol (shipped name or path) and open it.

        The folder is assembled under a temporary name and renamed into place, so a failed
        init leaves nothing behind. ``seed`` overrides the protocol's seed policy.

        Raises
        ------
        ProtocolError
            If the protocol is invalid.
        StudyFolderError
            If ``directory`` exists and is not an empty folder.
        """
        directory = Path(directory)
        create_folder(protocol, directory, seed=seed, manoeuvre_exists=manoeuvre_exists)
        return cls.open(directory)

    @classmethod
    def open(cls, directory: str | Path) -> Study:
        """Open an existing study folder (migrating study.db to the current schema).

        Raises
        ------
        StudyFolderError
            If the folder, its protocol or its database is missing, or the protocol file no
            longer has the sha256 recorded at ``study init``.
        """
        directory = Path(directory)
        conn, protocol, seed = open_folder(directory)
        return cls(directory, conn, protocol, seed)

    def close(self) -> None:
        """Close the database connection."""
        self._conn.close()
        if self._db_fd >= 0:
            os.close(self._db_fd)
            self._db_fd = -1

    def __enter__(self) -> Study:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    @property
    def db_path(self) -> Path:
        """Path of the study database."""
        return self.directory / DB_NAME

    def check_store(self) -> None:
        """Check that study.db on disk is still the file this Study opened, and sound.

        A session calls it before every drive: a store deleted, replaced or damaged since it
        was opened would otherwise take every later state change with it unseen.

        Raises
        ------
        StoreLostError
            If the file is gone, is another file (inode or header), or fails SQLite's quick
            integrity check; the message says how to rebuild it from the store journal.
        """
        what = None
        try:
            on_disk = os.stat(self.db_path)
        except OSError:
            what = "has disappeared (deleted or moved)"
        else:
            if (on_disk.st_dev, on_disk.st_ino) != self._identity[:2]:
                what = "was replaced by another file"
            elif _file_identity(self._db_fd)[2] != self._identity[2]:
                what = "was overwritten (its header changed)"
        if what is None:
            try:
                result = self._conn.execute("PRAGMA quick_check").fetchall()
            except sqlite3.Error as error:
                result = [(str(error),)]
            if [tuple(r) for r in result] != [("ok",)]:
                what = f"is damaged ({'; '.join(str(r[0]) for r in result[:3])})"
        if what is not None:
            raise StoreLostError(
                f"{self.db_path}: the study database {what} while it was open; nothing more is "
                "written to it. Every recording and the store journal beside them are kept: "
                f"rebuild the store with `cuelab study repair {self.directory}`, then continue "
                "with `cuelab session resume`")

    def motion_file(self, condition: Condition) -> Path | None:
        """Return the path of an external condition's motion file (None for computed MCAs)."""
        return None if condition.motion_file is None else self.directory / condition.motion_file

    def missing_motion_files(self) -> list[tuple[str, Path]]:
        """Return (condition, path) of every external motion file not (yet) in the folder."""
        return [(c.name, path) for c in self.protocol.conditions
                if (path := self.motion_file(c)) is not None and not path.is_file()]

    # -- participants ----------------------------------------------------------------------

    def enrol_participant(
        self,
        participant: str,
        *,
        age: int | None = None,
        gender: str | None = None,
        experience: str | None = None,
        mileage_km: int | None = None,
        licence: bool | None = None,
        synthetic: bool = False,
        planted: dict[str, Any] | None = None,
    ) -> ParticipantRecord:
        """Enrol a participant: store demographics, generate and store the session plan.

        Raises
        ------
        DuplicateParticipantError
            If the id is already enrolled.
        ParticipantDataError
            If the id or a demographic value is malformed.
        """
        check_participant_id(participant)
        person = Demographics(age, gender, experience, mileage_km, licence)
        planted_json = check_planted(synthetic, planted)
        with transaction(self._conn) as conn:
            same = conn.execute("SELECT id FROM participants WHERE lower(id) = lower(?)",
                                (participant,)).fetchone()
            if same is not None:
                as_ = "" if same[0] == participant else f" as {same[0]!r} (ids differing only " \
                    "in case name the same person)"
                raise DuplicateParticipantError(
                    f"{self.db_path}: participant {participant!r}: expected a new id, found it "
                    f"already enrolled{as_} (ids are never reused)")
            index = conn.execute("SELECT COUNT(*) FROM participants").fetchone()[0]
            plan = build_plan(self.protocol, study_seed=self.seed, participant=participant,
                              participant_index=index)
            stamp = now()
            conn.execute(
                "INSERT INTO participants (id, enrol_index, age, gender, sim_experience, "
                "annual_mileage_km, licence, synthetic, planted_json, status, enrolled) "
                "VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, 'enrolled', ?)",
                (participant, index, person.age, person.gender, person.experience,
                 person.mileage_km, None if licence is None else int(licence), int(synthetic),
                 planted_json, stamp),
            )
            session = conn.execute(
                "INSERT INTO sessions (participant, seed, algorithm_version, plan_json, created)"
                " VALUES (?, ?, ?, ?, ?) RETURNING id",
                (participant, self.seed, plan.algorithm_version, plan.to_json(), stamp),
            ).fetchone()[0]
            conn.executemany(
                "INSERT INTO trials (session, idx, attempt, phase, kind, condition, code, "
                "repetition, loop, manoeuvre, ratings, sections, break_after_s, status) "
                "VALUES (?, ?, 1, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?)",
                [(session, t.index, t.phase, t.kind, t.condition, t.code, t.repetition, t.loop,
                  t.manoeuvre, json.dumps(t.ratings), json.dumps(t.sections), t.break_after_s,
                  TrialStatus.RESERVE if t.reserve else TrialStatus.PLANNED) for t in plan.trials],
            )
            self._rows.event(participant, "enrolled", synthetic=synthetic, index=index,
                        trials=len(plan.trials), algorithm_version=plan.algorithm_version)
        return self.participant(participant)

    def participant(self, participant: str) -> ParticipantRecord:
        """Return the participant's record."""
        return ParticipantRecord.from_row(self._rows.participant_row(participant))

    def participants(self) -> list[ParticipantRecord]:
        """Return all participants in enrolment order."""
        rows = self._conn.execute("SELECT * FROM participants ORDER BY enrol_index").fetchall()
        return [ParticipantRecord.from_row(row) for row in rows]

    def plan(self, participant: str) -> Plan:
        """Return the plan stored at enrolment (never regenerated)."""
        self._rows.participant_row(participant)
        row = self._conn.execute("SELECT plan_json FROM sessions WHERE participant = ?",
                                 (participant,)).fetchone()
        return Plan.from_json(row["plan_json"])

    def verify_plan(self, participant: str) -> str | None:
        """Check a stored plan against the current algorithm.

        Returns a note if the plan was made with another algorithm version (it is kept as
        stored), None if it equals the regenerated plan.

        Raises
        ------
        PlanError
            If the versions agree but the regenerated plan differs (the store was altered or
            the algorithm changed without a version bump).
        """
        stored = self.plan(participant)
        if stored.algorithm_version != ALGORITHM_VERSION:
            return (f"participant {participant}: plan made with randomization algorithm "
                    f"version {stored.algorithm_version}, current is {ALGORITHM_VERSION}; the "
                    "stored order is kept")
        fresh = build_plan(self.protocol, study_seed=stored.study_seed, participant=participant,
                           participant_index=self.participant(participant).index)
        if fresh != stored:
            raise PlanError(f"{self.db_path}: participant {participant}: stored plan differs from"
                            f" the plan regenerated with algorithm version {ALGORITHM_VERSION}")
        return None

    def trials(self, participant: str) -> list[TrialRecord]:
        """Return every attempt of every slot, in slot and attempt order."""
        self._rows.participant_row(participant)
        return [TrialRecord.from_row(r) for r in self._conn.execute(TRIALS_OF, (participant,))]

    def recording_path(self, trial: TrialRecord) -> Path:
        """Return where the runner writes a trial's recording, one file per attempt.

        ``recordings/<participant>/<nn>_<code>_r<rep>[_a<attempt>].mcap``: named by the
        blinded code, so that the folder tells the leader no condition.
        """
        suffix = "" if trial.attempt == 1 else f"_a{trial.attempt}"
        name = f"{trial.index:02d}_{trial.code}_r{trial.repetition}{suffix}.mcap"
        return self.directory / RECORDINGS / trial.participant / name

    # -- trial lifecycle ---------------------------------------------------------------------

    def next_trial(self, participant: str) -> TrialRecord | None:
        """Return the first slot whose latest attempt is planned or running (None: all done)."""
        self._rows.participant_row(participant)
        row = self._rows.next_row(participant)
        return None if row is None else TrialRecord.from_row(row)

    def start_trial(self, participant: str, index: int | None = None) -> TrialRecord:
        """Mark the next trial running (``index``, if given, must be that trial).

        Raises
        ------
        IllegalTransitionError
            If the participant is finished or dropped out, another trial is running, or
            ``index`` is not the next trial.
        RecordingFileError
            If the trial's condition is external and its motion file is missing.
        """
        with transaction(self._conn):
            person = self._rows.participant_row(participant)
            row = self._rows.next_row(participant)
            if row is None:
                raise IllegalTransitionError(f"participant {participant}: cannot start a trial; "
                                             f"status {person['status']}, no trial left")
            if index is not None and row["idx"] != index:
                raise IllegalTransitionError(f"participant {participant}: cannot start trial "
                                             f"{index}; the next trial is {row['idx']}")
            if row["status"] == TrialStatus.RUNNING:
                raise IllegalTransitionError(
                    f"participant {participant}: trial {row['idx']} is already running (since "
                    f"{row['started']}); complete or abort it, or continue with cuelab session "
                    "resume after a crash")
            motion = self.motion_file(self.protocol.condition(row["condition"]))
            if motion is not None and not motion.is_file():
                raise RecordingFileError(
                    f"{motion}: motion file of external condition {row['condition']}: expected "
                    f"a file, found none; trial {row['idx']} cannot run without it")
            for reserve in self._rows.latest_rows(participant).values():
                if reserve["status"] == TrialStatus.RESERVE and reserve["idx"] < row["idx"]:
                    self._rows.transition(participant, reserve, TrialAction.SKIP)
            self._rows.transition(participant, row, TrialAction.START, started=now())
            if person["status"] == ParticipantStatus.ENROLLED:
                self._rows.participant_transition(participant, ParticipantAction.START)
                self._conn.execute("UPDATE sessions SET started = ? WHERE participant = ?",
                                   (now(), participant))
            return self._rows.trial(row["id"])

    def complete_trial(self, participant: str, file: str | Path, sha256: str) -> TrialRecord:
        """Mark the running trial completed with its recording file and that file's sha256.

        ``file`` relative paths are relative to the study folder. The file must exist and
        hash to ``sha256``.
        """
        self._rows.running_row(participant, "complete")  # fail fast, before hashing the file
        stored = checked_recording(self.directory, file, sha256)
        with transaction(self._conn):
            row = self._rows.running_row(participant, "complete")
            self._rows.check_file_unused(stored)
            self._rows.transition(participant, row, TrialAction.COMPLETE, file=stored,
                                  sha256=sha256.lower(), ended=now())
            self._rows.finish_if_done(participant)
            return self._rows.trial(row["id"])

    def abort_trial(
        self,
        participant: str,
        reason: str,
        *,
        detail: str = "",
        repeat: bool | None = None,
        file: str | Path | None = None,
        sha256: str | None = None,
    ) -> AbortOutcome:
        """Abort the running trial, keeping its partial recording if given.

        ``sickness`` ends the session (participant dropped out, remaining trials cancelled).
        ``technical`` is repeated as a new attempt unless ``repeat=False`` or the protocol's
        ``policy.technical`` is ``skip``; ``other`` is repeated only with ``repeat=True``.
        """
        if reason not in tuple(AbortReason):
            raise IllegalTransitionError(f"abort reason: expected one of "
                                         f"{', '.join(AbortReason)}, found {reason!r}")
        if reason == AbortReason.SICKNESS and repeat:
            raise IllegalTransitionError("abort reason 'sickness' ends the session: expected "
                                         "repeat=None or False, found True")
        if repeat is None:
            repeat = reason == AbortReason.TECHNICAL and self.protocol.policy.technical == "repeat"
        stored = None
        if file is not None:
            if sha256 is None:
                raise RecordingFileError(f"{file}: partial recording: expected its sha256 too, "
                                         "found none")
            stored = checked_recording(self.directory, file, sha256)
        with transaction(self._conn):
            row = self._rows.running_row(participant, "abort")
            if stored is not None:
                self._rows.check_file_unused(stored)
            self._rows.transition(participant, row, TrialAction.ABORT, abort_reason=reason,
                                  detail=detail, file=stored,
                                  sha256=None if sha256 is None else sha256.lower(), ended=now())
            new, refused = None, False
            if reason == AbortReason.SICKNESS:
                self._rows.drop(participant, AbortReason.SICKNESS, detail)
            elif repeat:
                new, refused = self._rows.repeat(participant, row)
            status = self._rows.participant_row(participant)["status"]
            return AbortOutcome(self._rows.trial(row["id"]), new, status, refused)

    def undecided_trials(self, participant: str) -> list[TrialRecord]:
        """Trials whose last attempt was aborted and the leader has not decided what follows.

        Each needs a decision before the session goes on: another attempt
        (:meth:`repeat_trial`) or the trial is missing (:meth:`mark_missing`).
        """
        self._rows.participant_row(participant)
        return [TrialRecord.from_row(r) for r in self._rows.undecided_rows(participant)]

    def repeat_trial(self, participant: str, index: int, *, later: bool = False,
                     by: str = "leader", why: str = "") -> TrialRecord:
        """Add an attempt of trial ``index`` (the leader's decision), now or ``later``.

        Allowed after an aborted attempt (also when the protocol's ``max_attempts`` are used:
        the override is journalled) or a completed one whose data quality the leader rejects.
        A ``later`` attempt runs after every other trial of the session.

        Raises
        ------
        IllegalTransitionError
            The participant is not active, or the trial's last attempt is planned or running.
        """
        with transaction(self._conn):
            person = self._rows.participant_row(participant)
            row = self._rows.latest_rows(participant).get(index)
            what = f"participant {participant}: cannot repeat trial {index}"
            if person["status"] != ParticipantStatus.ACTIVE:
                raise IllegalTransitionError(f"{what}: status {person['status']}")
            if row is None or row["status"] not in (TrialStatus.ABORTED, TrialStatus.COMPLETED):
                found = "no such trial" if row is None else f"its last attempt is {row['status']}"
                raise IllegalTransitionError(f"{what}: expected an aborted or completed last "
                                             f"attempt, found {found}")
            override = row["attempt"] >= self.protocol.policy.max_attempts
            new, _ = self._rows.repeat(participant, row, override=override)
            if override:
                self._rows.event(participant, "attempt_limit_override", trial=new.id,
                                 index=index, attempt=new.attempt,
                                 max_attempts=self.protocol.policy.max_attempts, by=by)
            if later:
                self._rows.event(participant, "trial_deferred", trial=new.id, index=index, by=by,
                                 why=why)
            return new

    def mark_missing(self, participant: str, index: int, reason: str, *,
                     by: str = "leader") -> TrialRecord:
        """Record the leader's decision that trial ``index`` stays missing, with ``reason``.

        Raises
        ------
        IllegalTransitionError
            The trial's last attempt was not aborted, or no reason is given.
        """
        if not isinstance(reason, str) or not reason.strip():
            raise IllegalTransitionError(f"participant {participant}: trial {index} missing: "
                                         "expected a reason, found none")
        with transaction(self._conn):
            row = self._rows.latest_rows(participant).get(index)
            if row is None or row["status"] != TrialStatus.ABORTED:
                found = "no such trial" if row is None else f"its last attempt is {row['status']}"
                raise IllegalTransitionError(f"participant {participant}: cannot mark trial "
                                             f"{index} missing: expected an aborted last "
                                             f"attempt, found {found}")
            self._rows.event(participant, "trial_missing", trial=row["id"], index=index,
                             attempt=row["attempt"], reason=reason.strip(), by=by)
            self._rows.finish_if_done(participant)
            return self._rows.trial(row["id"])

    def mark_training_inconsistent(self, participant: str, note: str = "") -> TrialRecord:
        """Add a training drive because the leader judged the ratings inconsistent (ch. 6.4.2).

        Allowed right after the last regular (or already added) drive of a training phase.

        Raises
        ------
        TrainingRepeatLimitError
            If the phase's ``max_extra`` drives were all added already.
        IllegalTransitionError
            If a trial is running, the last drive was not training, or drives of the training
            are still to run.
        """
        with transaction(self._conn):
            self._rows.participant_row(participant)
            slots = self._rows.latest_rows(participant).values()
            started = [r for r in slots if r["started"] is not None]
            if not started:
                raise IllegalTransitionError(f"participant {participant}: no training drive has "
                                             "run yet; nothing to mark inconsistent")
            last = max(started, key=lambda r: r["idx"])
            what = f"participant {participant}: cannot mark training inconsistent"
            if last["status"] != TrialStatus.COMPLETED or last["kind"] != "training":
                raise IllegalTransitionError(
                    f"{what}: expected the last drive to be a completed training drive, found "
                    f"trial {last['idx']} ({last['kind']}, {last['status']})")
            same = [r for r in slots if r["phase"] == last["phase"]]
            if any(r["status"] == TrialStatus.PLANNED for r in same):
                raise IllegalTransitionError(f"{what}: regular drives of training "
                                             f"{last['phase']!r} are still to run")
            reserves = [r for r in same
                        if r["status"] == TrialStatus.RESERVE and r["idx"] > last["idx"]]
            if not reserves:
                phase = next(p for p in self.protocol.phases if p.name == last["phase"])
                added = sum(r["repetition"] > phase.repetitions for r in same)
                raise TrainingRepeatLimitError(
                    f"{what}: training {phase.name!r} was already repeated {added} extra "
                    f"time(s); the protocol allows max_extra = {phase.max_extra}")
            self._rows.transition(participant, reserves[0], "activate", detail=note)
            self._rows.event(participant, "training_inconsistent", trial=last["id"], note=note)
            return self._rows.trial(reserves[0]["id"])

    def drop_out(self, participant: str, reason: str, detail: str = "") -> ParticipantRecord:
        """End a participant's session early (a running trial is aborted with ``reason``)."""
        if reason not in tuple(AbortReason):
            raise IllegalTransitionError(f"drop-out reason: expected one of "
                                         f"{', '.join(AbortReason)}, found {reason!r}")
        with transaction(self._conn):
            self._rows.participant_row(participant)
            running = [r for r in self._rows.latest_rows(participant).values()
                       if r["status"] == TrialStatus.RUNNING]
            for row in running:
                self._rows.transition(participant, row, TrialAction.ABORT, abort_reason=reason,
                                      detail=detail, ended=now())
            self._rows.drop(participant, reason, detail)
        return self.participant(participant)

    def resume_point(self, participant: str) -> ResumePoint:
        """Close an interrupted trial per the protocol's policy and say where to continue.

        Call it when (re)starting a participant's session, never while a runner process is
        still running that participant: a trial found ``running`` is taken as interrupted —
        ``repeated`` with a new attempt (policy ``repeat``; ``aborted``/technical once the
        slot has used ``max_attempts``), or ``aborted``/technical (policy ``skip``).
        """
        with transaction(self._conn):
            self._rows.participant_row(participant)
            recovered = []
            for row in self._rows.latest_rows(participant).values():
                if row["status"] != TrialStatus.RUNNING:
                    continue
                recovered.append(row["id"])
                limit = self.protocol.policy.max_attempts
                if self.protocol.policy.interrupted == "repeat" and row["attempt"] < limit:
                    self._rows.transition(participant, row, TrialAction.INTERRUPT, ended=now(),
                                          detail="found running at resume (interrupted)")
                    self._rows.repeat(participant, row)
                else:
                    why = ("policy: skip" if self.protocol.policy.interrupted == "skip"
                           else f"attempt limit {limit} reached")
                    self._rows.transition(participant, row, TrialAction.ABORT,
                                          abort_reason=AbortReason.TECHNICAL,
                                          ended=now(), detail=f"interrupted ({why})")
            self._rows.finish_if_done(participant)
            status = self._rows.participant_row(participant)["status"]
            done, total = slot_counts(self._rows.latest_rows(participant).values())
            nxt = self._rows.next_row(participant)
            return ResumePoint(
                participant, status, None if nxt is None else TrialRecord.from_row(nxt), done,
                total, tuple(self._rows.trial(i) for i in recovered),
                self._rows.pending_break(participant) if nxt is not None else 0.0,
            )

    # -- breaks, leader actions, ratings ------------------------------------------------------

    def record_break(self, participant: str, taken_s: float, *, skipped: bool = False,
                     extended_s: float = 0.0) -> None:
        """Journal that the break after the last completed trial is over.

        ``taken_s`` [s] of wall clock (of this part of it, after a resume); ``skipped``: the
        leader cut it short; ``extended_s`` [s]: the leader added that much.
        """
        for name, value in (("break length", taken_s), ("break extension", extended_s)):
            if not (isinstance(value, int | float) and math.isfinite(value) and value >= 0):
                raise IllegalTransitionError(f"{name}: expected a finite number ≥ 0 [s], "
                                             f"found {value!r}")
        with transaction(self._conn):
            last = self._last_completed_or_fail(participant)
            self._rows.event(participant, "break", trial=last["id"],
                             planned_s=last["break_after_s"], taken_s=float(taken_s),
                             skipped=skipped, extended_s=float(extended_s))

    def record_break_progress(self, participant: str, taken_s: float, left_s: float) -> None:
        """Journal how far a break has come, so that an interrupted one resumes with ``left_s``."""
        with transaction(self._conn):
            last = self._last_completed_or_fail(participant)
            self._rows.event(participant, "break_progress", trial=last["id"],
                             taken_s=float(taken_s), left_s=float(left_s))

    def _last_completed_or_fail(self, participant: str) -> sqlite3.Row:
        last = self._rows.last_completed(participant)
        if last is None:
            raise IllegalTransitionError(f"participant {participant}: no completed trial to hold "
                                         "a break after")
        return last

    def log_event(self, participant: str | None, kind: str, **detail: Any) -> None:
        """Append a leader action or runner observation to the journal (JSON ``detail``).

        ``kind`` must not be one the store writes itself (transitions, ratings, breaks).
        """
        if not isinstance(kind, str) or not kind or kind in RESERVED_EVENTS or kind.startswith(
                ("participant_", "rating_")):
            raise IllegalTransitionError(f"event kind: expected a non-empty name not used by the "
                                         f"store itself, found {kind!r}")
        with transaction(self._conn):
            if participant is not None:
                self._rows.participant_row(participant)
            self._rows.event(participant, kind, **detail)

    def record_posthoc(
        self, participant: str, value: float, *, entered_by: str, index: int | None = None,
        replaces: int | None = None,
    ) -> RatingRecord:
        """Store a post-hoc rating (PR, ≥ 0, may exceed 10 — ch. 6.4.1) of a trial.

        ``index`` None: the running trial, else the last completed one. A second PR of the
        same trial must name the rating it corrects in ``replaces``.
        """
        with transaction(self._conn):
            return self._rows.add_rating(participant, "PR", None, value, entered_by, index,
                                         replaces)

    def record_section_rating(
        self, participant: str, section: int, value: float, *, entered_by: str,
        index: int | None = None, replaces: int | None = None,
    ) -> RatingRecord:
        """Store a section-wise post-hoc rating (SPR, 0-10 — ch. 8.5.4) of one section."""
        with transaction(self._conn):
            return self._rows.add_rating(participant, "SPR", section, value, entered_by, index,
                                         replaces)

    def ratings(self, participant: str, *, current_only: bool = True) -> list[RatingRecord]:
        """Return PR and SPR of a participant (``current_only``: without replaced ones)."""
        self._rows.participant_row(participant)
        rows = self._conn.execute(
            "SELECT r.*, t.idx, s.participant FROM ratings r JOIN trials t ON r.trial = t.id "
            "JOIN sessions s ON t.session = s.id WHERE s.participant = ? "
            + ("AND NOT EXISTS (SELECT 1 FROM ratings x WHERE x.replaces = r.id) "
               if current_only else "") + "ORDER BY r.id", (participant,)).fetchall()
        return [RatingRecord.from_row(row) for row in rows]

    def events(self, participant: str | None = None) -> list[dict[str, Any]]:
        """Return the journal (of one participant, or all), oldest first."""
        query = "SELECT * FROM events" + (" WHERE participant = ?" if participant else "")
        rows = self._conn.execute(query + " ORDER BY id",
                                  (participant,) if participant else ()).fetchall()
        return [{"id": r["id"], "wall_time": r["wall_time"], "participant": r["participant"],
                 "trial": r["trial"], "kind": r["kind"], **json.loads(r["detail_json"])}
                for r in rows]

    def progress(self) -> list[ParticipantProgress]:
        """Summarise each participant: trials done/total, aborts, repeats, drop-out."""
        out = []
        for person in self.participants():
            rows = self._conn.execute(TRIALS_OF, (person.id,)).fetchall()
            slots = latest(rows).values()
            done, total = slot_counts(slots)
            reserve = {t.index for t in self.plan(person.id).trials if t.reserve}
            out.append(ParticipantProgress(
                participant=person.id, synthetic=person.synthetic, status=person.status,
                done=done, total=total,
                aborted=sum(r["status"] == TrialStatus.ABORTED for r in rows),
                repeated=sum(r["status"] == TrialStatus.REPEATED for r in rows),
                extra_training=sum(r["idx"] in reserve and r["status"] not in
                                   (TrialStatus.RESERVE, TrialStatus.SKIPPED,
                                    TrialStatus.CANCELLED) for r in slots),
                cancelled=sum(r["status"] == TrialStatus.CANCELLED for r in slots),
            ))
        return out


def _file_identity(fd: int) -> tuple[int, int, bytes]:
    """(device, inode, SQLite header: magic string and page size) of an open database file."""
    info = os.fstat(fd)
    return info.st_dev, info.st_ino, os.pread(fd, 18, 0)
