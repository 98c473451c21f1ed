"""The trial and participant state machines, declared as data.

Trial attempts (rows of the ``trials`` table)::

    reserve ──activate──► planned ──start──► running ──complete──► completed
       │ skip                 │ cancel           ├──abort──────► aborted  (sickness|technical|other)
       ▼                      ▼                  └──interrupt──► repeated (found running at resume)
    skipped                cancelled

``repeated`` and a repeatable ``aborted`` are followed by a new attempt of the same slot in
status ``planned``; the finished attempt keeps its row, file and ratings. ``reserve`` is an
extra training drive that runs only if the leader marks the training inconsistent.

Participants::

    enrolled ──start──► active ──finish──► completed
        └────drop────────┴──drop──► dropped_out
"""

from __future__ import annotations

from collections.abc import Mapping
from enum import StrEnum
from types import MappingProxyType

from study.exceptions import IllegalTransitionError

__all__ = [
    "FINISHED",
    "PARTICIPANT_TRANSITIONS",
    "TRIAL_TRANSITIONS",
    "UNFINISHED",
    "AbortReason",
    "ParticipantAction",
    "ParticipantStatus",
    "SessionEnd",
    "TrialAction",
    "TrialStatus",
    "next_participant_status",
    "next_trial_status",
]


class TrialStatus(StrEnum):
    """Status of a trial attempt (the ``status`` column of ``trials``)."""

    RESERVE = "reserve"
    PLANNED = "planned"
    RUNNING = "running"
    COMPLETED = "completed"
    ABORTED = "aborted"
    REPEATED = "repeated"
    SKIPPED = "skipped"
    CANCELLED = "cancelled"


class TrialAction(StrEnum):
    """What moves a trial attempt from one status to the next (journalled as the event kind)."""

    ACTIVATE = "activate"
    SKIP = "skip"
    START = "start"
    CANCEL = "cancel"
    COMPLETE = "complete"
    ABORT = "abort"
    INTERRUPT = "interrupt"


class AbortReason(StrEnum):
    """Why a running trial was aborted: sickness ends the participant's session (drop-out)."""

    SICKNESS = "sickness"
    TECHNICAL = "technical"
    OTHER = "other"


class ParticipantStatus(StrEnum):
    """Status of a participant (the ``status`` column of ``participants``)."""

    ENROLLED = "enrolled"
    ACTIVE = "active"
    COMPLETED = "completed"
    DROPPED_OUT = "dropped_out"


class ParticipantAction(StrEnum):
    """What moves a participant from one status to the next."""

    START = "start"
    FINISH = "finish"
    DROP = "drop"


class SessionEnd(StrEnum):
    """How a run of a participant's session ended."""

    COMPLETED = "completed"
    """Every trial done."""
    DROPPED_OUT = "dropped_out"
    """The participant dropped out (abort for motion sickness)."""
    PAUSED = "paused"
    """The leader aborted a trial and chose to pause; resume later."""
    SIMULATOR_LOST = "simulator_lost"
    """The simulator link failed; resume when it is back."""
    STORE_LOST = "store_lost"
    """study.db was deleted, replaced or damaged; repair it (``study repair``), then resume."""
    DISK_FULL = "disk_full"
    """Too little free space for the next drive's recording; free some, then resume."""


_T, _A = TrialStatus, TrialAction
TRIAL_TRANSITIONS: Mapping[tuple[TrialStatus, TrialAction], TrialStatus] = MappingProxyType({
    (_T.RESERVE, _A.ACTIVATE): _T.PLANNED,
    (_T.RESERVE, _A.SKIP): _T.SKIPPED,
    (_T.PLANNED, _A.START): _T.RUNNING,
    (_T.PLANNED, _A.CANCEL): _T.CANCELLED,
    (_T.RUNNING, _A.COMPLETE): _T.COMPLETED,
    (_T.RUNNING, _A.ABORT): _T.ABORTED,
    (_T.RUNNING, _A.INTERRUPT): _T.REPEATED,
})
"""(status, action) → new status of a trial attempt; anything else is illegal."""

UNFINISHED = frozenset({_T.PLANNED, _T.RUNNING})
"""Statuses of an attempt that still has to run (or to end)."""
FINISHED = frozenset({_T.COMPLETED, _T.ABORTED, _T.REPEATED, _T.SKIPPED, _T.CANCELLED})
"""Final statuses: no transition leaves them."""

_P, _PA = ParticipantStatus, ParticipantAction
PARTICIPANT_TRANSITIONS: Mapping[tuple[ParticipantStatus, ParticipantAction],
                                 ParticipantStatus] = MappingProxyType({
    (_P.ENROLLED, _PA.START): _P.ACTIVE,
    (_P.ACTIVE, _PA.FINISH): _P.COMPLETED,
    (_P.ENROLLED, _PA.DROP): _P.DROPPED_OUT,
    (_P.ACTIVE, _PA.DROP): _P.DROPPED_OUT,
})
"""(status, action) → new status of a participant."""


def _next(table: Mapping, status: str, action: str, what: str) -> StrEnum:
    try:
        return table[(status, action)]
    except KeyError:
        allowed = sorted(a for (s, a) in table if s == status)
        options = ", ".join(allowed) if allowed else "none (final status)"
        raise IllegalTransitionError(
            f"{what}: cannot {action} from status '{status}'; allowed actions from "
            f"'{status}': {options}"
        ) from None


def next_trial_status(status: str, action: str, what: str) -> TrialStatus:
    """Return the status after ``action`` or raise IllegalTransitionError naming ``what``."""
    return _next(TRIAL_TRANSITIONS, status, action, what)


def next_participant_status(status: str, action: str, what: str) -> ParticipantStatus:
    """Return the participant status after ``action`` or raise IllegalTransitionError."""
    return _next(PARTICIPANT_TRANSITIONS, status, action, what)
