"""A study folder as tidy pandas frames: the input of every study-level analysis.

:func:`load_study` opens ``DIR`` (``study.db``, the frozen protocol, the recordings), checks
that it can be analysed, reads the recordings of the analysed trials (only the topics the
analysis needs, in ``processes`` processes, reusing derived data cached by sha256 — see
:mod:`analysis.data.trial_cache`) and returns a :class:`StudyData` of tidy frames, one row per
observation. Every frame has the ``participant`` and ``synthetic`` columns.

Which participants are analysed (stated in ``quality``, never silently):

* completed sessions are analysed; a **missing trial** (a slot aborted and not repeated,
  e.g. after the protocol's ``max_attempts``) leaves a gap that the statistics treat as
  missing (subjects without a value for a test are listed in its ``excluded``);
* **dropped-out** participants (``dropped_out``: sickness, or ended by the leader) are not
  analysed — their data are incomplete, as in the thesis (ch. 6.4, 7.3: "aborted the
  experiment" and left out); their completed trials are counted in ``quality``;
* sessions **in progress** (``enrolled``, ``active``) make the study incomplete: an
  :class:`~analysis.exceptions.IncompleteStudyError` names them, unless ``allow_incomplete``
  is set, in which case they are left out and listed;
* **real and synthetic participants are never pooled unflagged**: a study with both raises
  :class:`~analysis.exceptions.MixedParticipantsError` unless ``participants`` says
  ``"real"``, ``"synthetic"`` (analyse one group, list the other as not analysed) or
  ``"all"`` (pool them on purpose; every frame still carries ``synthetic``).

Inconsistencies raise one :class:`~analysis.exceptions.StudyDataError` listing every problem
(participant, trial, file, what is wrong): a completed trial without a recording, a missing
or unreadable file, a sha256 that differs from study.db, a recording whose ``trial`` record
names another participant, condition, repetition or trial, or whose synthetic flag differs
from the participant's, a CR trial without knob samples. Damaged but recovered recordings
are analysed with what was recovered and listed in ``problems``.

PR and SPR come from study.db (the store of record, with who entered them and corrections:
the current value of each correction chain counts); the value in the recording is kept next
to it, used when study.db has none, and a difference is listed in ``quality``.
"""

from __future__ import annotations

import json
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import numpy as np
import pandas as pd

from analysis.data.reading import ReadJob, read_all
from analysis.data.study_ratings import current_ratings, rating_row, ratings_frame
from analysis.data.trial_cache import CACHE_DIR
from analysis.data.trial_data import CUE_TERMS, TrialData
from analysis.exceptions import (
    IncompleteStudyError,
    MixedParticipantsError,
    StudyDataError,
)
from mca_runtime.motion import CUE_CHANNELS
from study.store.states import ParticipantStatus, TrialStatus

__all__ = ["SELECTIONS", "StudyData", "load_study"]

Selection = Literal["auto", "real", "synthetic", "all"]
SELECTIONS = ("auto", "real", "synthetic", "all")
"""Values of ``participants``: which participants :func:`load_study` analyses."""
_IN_PROGRESS = (ParticipantStatus.ENROLLED, ParticipantStatus.ACTIVE)
_MAX_LISTED = 12


@dataclass(frozen=True)
class StudyData:
    """A loaded study (see :func:`load_study`); frames are tidy, one row per observation.

    Attributes
    ----------
    directory : Path
    study_id, title : str
    protocol : study.protocol.definition.Protocol
    selection : str
        ``real``, ``synthetic`` or ``all`` (what was analysed).
    conditions : DataFrame
        block, condition, code (blinded), mca, loop, manoeuvre, ratings (``CR+PR``).
    participants : DataFrame
        participant, synthetic, status, dropout_reason, age, gender, experience, mileage_km,
        licence, trials_planned, trials_completed, analysed, note, planted (JSON or "").
    trials : DataFrame
        One row per attempt: participant, synthetic, block, kind, index, attempt, latest,
        condition, code, repetition, loop, manoeuvre, ratings, status, abort_reason, file,
        sha256, analysed, samples, duration_s, knob_invalid, supervision_stops,
        deadline_misses, problems, loss.
    cr : DataFrame
        5 Hz CR: participant, synthetic, block, condition, code, repetition, trial, sample,
        t [s], section, cr [0-10] (NaN: no valid knob sample), cr_valid [0-1].
    omi : DataFrame
        5 Hz signed OMI block means: participant, synthetic, block, condition, repetition,
        trial, sample, t, section, f_x … omega_z [m/s², rad/s].
    omi_stats : DataFrame
        100 Hz OMI per trial and section: participant, synthetic, block, condition,
        repetition, trial, section, n, sumsq_<channel>, maxabs_<channel>, and the sums of
        the cue terms (``TrialData.stats_cues``) as ``<term>_<channel>`` for the terms
        physical_rest, perceived, perceived_rest (squared errors), false, missing,
        missing_rest (counts).
    pr : DataFrame
        participant, synthetic, block, condition, code, repetition, trial, pr, source
        (study.db or recording), entered_by, wall_time, rating_id, corrections, recorded.
    spr : DataFrame
        As ``pr`` with section, section_name and spr.
    problems : DataFrame
        participant, trial, condition, file, kind, topic, message (from the reader).
    quality : DataFrame
        category, participant, trial, message: everything that makes the data less than
        complete, in words.
    section_names : Mapping
        block → {section id: name} (from the block's manoeuvre; "section k" if unknown).
    """

    directory: Path
    study_id: str
    title: str
    protocol: object
    selection: str
    conditions: pd.DataFrame
    participants: pd.DataFrame
    trials: pd.DataFrame
    cr: pd.DataFrame
    omi: pd.DataFrame
    omi_stats: pd.DataFrame
    pr: pd.DataFrame
    spr: pd.DataFrame
    problems: pd.DataFrame
    quality: pd.DataFrame
    section_names: Mapping[str, Mapping[int, str]]

    def blocks(self, method: str) -> list[str]:
        """Blocks whose trials are rated by ``method`` (CR, PR or SPR), in protocol order."""
        return [b.name for b in self.protocol.blocks if method in b.ratings]

    def block_conditions(self, block: str) -> list[str]:
        """Conditions of a block in protocol order."""
        return list(self.conditions.loc[self.conditions["block"] == block, "condition"])

    def codes(self) -> dict[str, str]:
        """Condition name → blinded code."""
        return dict(zip(self.conditions["condition"], self.conditions["code"], strict=True))

    def section_name(self, block: str, section: int) -> str:
        """Name of a section of a block's manoeuvre."""
        return self.section_names.get(block, {}).get(int(section), f"section {int(section)}")


def _section_names(manoeuvre: str) -> dict[int, str]:
    from mca_runtime.exceptions import McaRuntimeError
    from mca_runtime.manoeuvres.course_file import load_course
    from study.protocol.definition import manoeuvre_base

    try:
        names = load_course(manoeuvre_base(manoeuvre)).rated_sections
    except (McaRuntimeError, OSError, ValueError):
        return {}
    return {k: name for k, name in enumerate(names, start=1)}


def _motion_source(directory: Path, motion_file: str | None) -> str:
    """Describe what produced an external condition's motion file (its recorded ``mca``).

    The demo's MCA_BM, for example, is a stand-in computed with MCA_FILT; the report must say
    so next to the condition rather than leave it to the protocol's name.
    """
    if motion_file is None:
        return ""
    from ratings.exceptions import RatingsError
    from ratings.recording.reader import read_recording

    try:
        recording = read_recording(directory / motion_file, topics=(), warn=False)  # metadata
    except (OSError, RatingsError) as error:
        return f"{motion_file} (unreadable: {error})"
    produced_by = recording.metadata.extra.get("mca") if recording.metadata else None
    return f"{motion_file}: {produced_by or 'no mca recorded'}"


def _conditions(protocol, directory: Path) -> pd.DataFrame:
    rows = []
    for block in protocol.blocks:
        for name in block.conditions:
            condition = protocol.condition(name)
            rows.append({"block": block.name, "condition": name, "code": condition.code,
                         "mca": condition.mca, "loop": block.loop, "manoeuvre": block.manoeuvre,
                         "ratings": "+".join(block.ratings),
                         "motion": _motion_source(directory, condition.motion_file)})
    return pd.DataFrame(rows)


def _selected(person, selection: str) -> bool:
    return selection == "all" or person.synthetic == (selection == "synthetic")


def _choose_selection(people, selection: str) -> str:
    if selection not in SELECTIONS:
        raise StudyDataError(f"participants: expected one of {', '.join(SELECTIONS)}, found "
                             f"{selection!r}")
    synthetic = sum(p.synthetic for p in people)
    real = len(people) - synthetic
    if selection != "auto":
        return selection
    if real and synthetic:
        raise MixedParticipantsError(
            f"study mixes {real} real and {synthetic} synthetic participants; analyse one "
            "group (--participants real or --participants synthetic) or pool them on purpose "
            "(--participants all)")
    return "synthetic" if synthetic else "real"


def _trial_label(trial) -> str:
    return (f"participant {trial.participant}, trial {trial.index} ({trial.condition} "
            f"r{trial.repetition}, attempt {trial.attempt})")


def _listed(problems: Sequence[str]) -> str:
    shown = "; ".join(problems[:_MAX_LISTED])
    more = len(problems) - _MAX_LISTED
    return shown + (f"; and {more} more" if more > 0 else "")


def _check_recording(trial, data: TrialData, synthetic: bool, cr_expected: bool) -> list[str]:
    where = f"{data.path}: recording of {_trial_label(trial)}"
    wrong = []
    if data.sha256 != (trial.sha256 or "").lower():
        wrong.append(f"{where}: sha256 expected {trial.sha256} (study.db), found {data.sha256}; "
                     "the file changed after the trial")
    meta = data.info["metadata"]
    if meta:
        expected = {"participant": trial.participant, "condition": trial.condition,
                    "repetition": str(trial.repetition), "trial_index": str(trial.index),
                    "synthetic": "true" if synthetic else "false"}
        for key, value in expected.items():
            if meta.get(key, "") != value:
                wrong.append(f"{where}: trial record {key}: expected {value!r} (study.db), found "
                             f"{meta.get(key, '')!r}")
    if cr_expected and not data.info["messages"].get("/rating/continuous", 0):
        wrong.append(f"{where}: the trial is rated by CR but the recording has no "
                     "/rating/continuous message")
    return wrong


def _trial_frames(trial, data: TrialData, labels: dict, cr_wanted: bool) -> dict[str, dict]:
    m = data.t.size
    base = {**labels, "trial": trial.index}
    frames = {"omi": {**base, "sample": np.arange(m), "t": data.t, "section": data.section,
                      **{c: data.omi[:, j] for j, c in enumerate(CUE_CHANNELS)}}}
    if cr_wanted:
        frames["cr"] = {**base, "code": trial.code, "sample": np.arange(m), "t": data.t,
                        "section": data.section, "cr": data.cr, "cr_valid": data.cr_valid}
    frames["omi_stats"] = {**base, "section": data.stats_section, "n": data.stats_n,
                           **{f"sumsq_{c}": data.stats_sumsq[:, j]
                              for j, c in enumerate(CUE_CHANNELS)},
                           **{f"maxabs_{c}": data.stats_maxabs[:, j]
                              for j, c in enumerate(CUE_CHANNELS)},
                           **{f"{term}_{c}": data.stats_cues[:, k, j]
                              for k, term in enumerate(CUE_TERMS) if term != "physical"
                              for j, c in enumerate(CUE_CHANNELS)}}
    return frames


def _frame(parts: list[dict], columns: Sequence[str]) -> pd.DataFrame:
    if not parts:
        return pd.DataFrame({c: [] for c in columns})
    return pd.concat([pd.DataFrame(p) for p in parts], ignore_index=True)


class _Collector:
    """Rows of the frames and the notes, gathered participant by participant."""

    def __init__(self, directory: Path, selection: str) -> None:
        self.directory = directory
        self.selection = selection
        self.people: list[dict] = []
        self.trials: list[dict] = []
        self.quality: list[dict] = []
        self.wrong: list[str] = []
        self.jobs: list[ReadJob] = []
        self.attempts: dict[tuple[str, int], tuple] = {}

    def note(self, category: str, message: str, participant: str = "",
             trial: object = "") -> None:
        self.quality.append({"category": category, "participant": participant,
                             "trial": trial, "message": message})

    def participant(self, study, person) -> None:
        attempts = study.trials(person.id)
        latest = {t.index: t for t in attempts}
        slots = [t for t in latest.values() if t.kind == "trial"]
        completed = [t for t in slots if t.status == TrialStatus.COMPLETED]
        selected = _selected(person, self.selection)
        analysed = selected and person.status == ParticipantStatus.COMPLETED
        why = ""
        if not selected:
            why = (f"{'synthetic' if person.synthetic else 'real'} participant; analysed: "
                   f"{self.selection}")
        elif person.status == ParticipantStatus.DROPPED_OUT:
            why = (f"dropped out ({person.dropout_reason or 'no reason given'}) after "
                   f"{len(completed)} of {len(slots)} trials; not analysed")
        elif person.status in _IN_PROGRESS:
            why = f"session in progress ({person.status}); left out (--allow-incomplete)"
        if why:
            self.note("not analysed", why, person.id)
        self.people.append({
            "participant": person.id, "synthetic": person.synthetic, "status": person.status,
            "dropout_reason": person.dropout_reason or "", "age": person.age,
            "gender": person.gender, "experience": person.experience,
            "mileage_km": person.mileage_km, "licence": person.licence,
            "trials_planned": len(slots), "trials_completed": len(completed),
            "analysed": analysed, "note": why,
            "planted": "" if person.planted is None else json.dumps(person.planted,
                                                                    sort_keys=True)})
        for t in attempts:
            is_latest = latest[t.index] is t
            use = analysed and is_latest and t.kind == "trial" and t.status == TrialStatus.COMPLETED
            self._note_attempt(person, t, analysed, selected, is_latest)
            self.trials.append({
                "participant": person.id, "synthetic": person.synthetic, "block": t.phase,
                "kind": t.kind, "index": t.index, "attempt": t.attempt, "latest": is_latest,
                "condition": t.condition, "code": t.code, "repetition": t.repetition,
                "loop": t.loop, "manoeuvre": t.manoeuvre, "ratings": "+".join(t.ratings),
                "status": t.status, "abort_reason": t.abort_reason or "", "file": t.file or "",
                "sha256": t.sha256 or "", "analysed": use})
            if use:
                self._job(person, t)

    def _note_attempt(self, person, t, analysed: bool, selected: bool, latest: bool) -> None:
        what = f"trial {t.index} ({t.condition} r{t.repetition})"
        reason = f": {t.abort_reason}" if t.abort_reason else ""
        if analysed and latest and t.kind == "trial" and t.status != TrialStatus.COMPLETED:
            detail = f" — {t.detail}" if t.detail else ""
            self.note("missing trial", f"{what} {t.status}{reason}{detail}; treated as missing",
                      person.id, t.index)
        elif selected and t.status in (TrialStatus.ABORTED, TrialStatus.REPEATED):
            self.note("aborted attempt", f"{what} attempt {t.attempt} {t.status}{reason}",
                      person.id, t.index)

    def _job(self, person, t) -> None:
        if not t.file:
            self.wrong.append(f"{self.directory / 'study.db'}: {_trial_label(t)}: status "
                              "completed but no recording file")
            return
        path = Path(t.file) if Path(t.file).is_absolute() else self.directory / t.file
        self.jobs.append(ReadJob((person.id, t.index), path, (t.sha256 or "").lower()))
        self.attempts[(person.id, t.index)] = (person, t)


def _trial_extra(data: TrialData) -> dict:
    info = data.info
    flags = info["knob_flags"]
    return {"samples": data.samples, "duration_s": data.samples * 0.01,
            "knob_invalid": int(sum(v for k, v in flags.items() if k != "ok")),
            "supervision_stops": int(info["events"].get("supervision_stop", 0)),
            "deadline_misses": int(info["events"].get("deadline_miss", 0)),
            "problems": len(info["problems"]), "loss": info["loss"] or ""}


def load_study(
    directory: str | Path,
    *,
    participants: Selection = "auto",
    allow_incomplete: bool = False,
    processes: int = 2,
    cache: bool = True,
    progress: bool = False,
) -> StudyData:
    """Load a study folder for analysis (see the module docstring for what is analysed).

    Parameters
    ----------
    directory : str or Path
        The study folder (``cuelab study init``).
    participants : {"auto", "real", "synthetic", "all"}
        Which participants to analyse; ``auto`` refuses a study that mixes both kinds.
    allow_incomplete : bool
        Leave sessions in progress out (listed) instead of refusing the study.
    processes : int
        Processes reading recordings (2 on the lab machine).
    cache : bool
        Reuse and store derived per-trial data in ``DIR/.cache/analysis``.
    progress : bool
        Show a progress bar on stderr.

    Raises
    ------
    study.exceptions.StudyFolderError
        The folder is not a study folder.
    IncompleteStudyError, MixedParticipantsError, StudyDataError
        See the module docstring.
    """
    from study.store.folder import Study

    directory = Path(directory)
    with Study.open(directory) as study:
        protocol = study.protocol
        people = study.participants()
        selection = _choose_selection(people, participants)
        running = [p for p in people if _selected(p, selection) and p.status in _IN_PROGRESS]
        if running and not allow_incomplete:
            described = [f"{p.id} ({p.status}, "
                         f"{sum(t.status == 'completed' for t in study.trials(p.id))} trials "
                         "completed)" for p in running]
            raise IncompleteStudyError(
                f"{directory}: study incomplete: sessions in progress for {_listed(described)}"
                "; finish or resume them (cuelab session resume), or analyse the completed "
                "participants only (--allow-incomplete)")
        rows = _Collector(directory, selection)
        for person in people:
            rows.participant(study, person)
        if not any(r["analysed"] for r in rows.people):
            raise StudyDataError(f"{directory}: no participant to analyse ({len(people)} "
                                 f"enrolled; analysed: {selection}; completed sessions are "
                                 "analysed)")
        results = read_all(rows.jobs, processes, directory / CACHE_DIR if cache else None,
                           progress)
        parts: dict[str, list[dict]] = {"cr": [], "omi": [], "omi_stats": [], "pr": [],
                                        "spr": [], "problems": []}
        extra, ratings = {}, {}
        for job in rows.jobs:
            person, trial = rows.attempts[job.key]
            data = results[job.key]
            if isinstance(data, str):
                rows.wrong.append(f"{job.path}: recording of {_trial_label(trial)}: {data}")
                continue
            rows.wrong += _check_recording(trial, data, person.synthetic, "CR" in trial.ratings)
            if person.id not in ratings:
                mine = {t.id: t for p, t in rows.attempts.values() if p.id == person.id}
                ratings[person.id] = {kind: current_ratings(study, person, mine, kind)
                                      for kind in ("PR", "SPR")}
            _add_trial(parts, person, trial, data, ratings[person.id], job.path.name,
                       rows.note)
            extra[job.key] = _trial_extra(data)
    if rows.wrong:
        raise StudyDataError(f"{directory}: study inconsistent ({len(rows.wrong)} problems): "
                             f"{_listed(rows.wrong)}")
    for (pid, index), values in extra.items():
        if values["loss"]:
            rows.note("recording", f"trial {index}: recovered a damaged recording: "
                      f"{values['loss']}", pid, index)
        if values["knob_invalid"]:
            rows.note("recording", f"trial {index}: {values['knob_invalid']} knob samples "
                      "without a valid value (left out of the 5 Hz means)", pid, index)
    trials = pd.DataFrame(rows.trials)
    for column in ("samples", "duration_s", "knob_invalid", "supervision_stops",
                   "deadline_misses", "problems", "loss"):
        trials[column] = [extra[(p, i)][column] if (p, i) in extra and a else None
                          for p, i, a in zip(trials["participant"], trials["index"],
                                             trials["analysed"], strict=True)]
    names = {b.name: _section_names(b.manoeuvre) for b in protocol.blocks}
    spr = ratings_frame(parts["spr"], "spr")
    spr["section_name"] = [names[b].get(int(s), f"section {int(s)}")
                           for b, s in zip(spr["block"], spr["section"], strict=True)]
    return StudyData(
        directory=directory, study_id=protocol.study_id, title=protocol.title,
        protocol=protocol, selection=selection, conditions=_conditions(protocol, directory),
        participants=pd.DataFrame(rows.people), trials=trials,
        cr=_frame(parts["cr"], _CR_COLUMNS), omi=_frame(parts["omi"], _OMI_COLUMNS),
        omi_stats=_frame(parts["omi_stats"], (*_OMI_COLUMNS[:6], "section", "n")),
        pr=ratings_frame(parts["pr"], "pr"), spr=spr,
        problems=pd.DataFrame(parts["problems"], columns=["participant", "trial", "condition",
                                                          "file", "kind", "topic",
                                                          "message"]),
        quality=pd.DataFrame(rows.quality, columns=["category", "participant", "trial",
                                                    "message"]),
        section_names=names)


_CR_COLUMNS = ("participant", "synthetic", "block", "condition", "repetition", "trial", "code",
               "sample", "t", "section", "cr", "cr_valid")
_OMI_COLUMNS = ("participant", "synthetic", "block", "condition", "repetition", "trial",
                "sample", "t", "section", *CUE_CHANNELS)


def _add_trial(parts: dict[str, list], person, trial, data: TrialData, ratings: dict,
               file: str, note) -> None:
    labels = {"participant": person.id, "synthetic": person.synthetic, "block": trial.phase,
              "condition": trial.condition, "repetition": trial.repetition}
    for name, frame in _trial_frames(trial, data, labels, "CR" in trial.ratings).items():
        parts[name].append(frame)
    info = data.info
    for kind, topic, message in info["problems"]:
        parts["problems"].append({"participant": person.id, "trial": trial.index,
                                  "condition": trial.condition, "file": file, "kind": kind,
                                  "topic": topic, "message": message})
    row = {**labels, "code": trial.code, "trial": trial.index}
    if "PR" in trial.ratings:
        parts["pr"].append(rating_row(row, ratings["PR"].get((trial.id, None)),
                                      info["posthoc"], "pr", note, trial))
    if "SPR" in trial.ratings:
        recorded = {int(k): v for k, v in info["sections"].items()}
        for section in trial.sections:
            parts["spr"].append({**rating_row(row, ratings["SPR"].get((trial.id, section)),
                                              recorded.get(section), "spr", note, trial,
                                              section), "section": section})
