"""Participant ids and demographics: what ch. 6.4 / 7.3 / 8.5 report, validated at enrolment."""

from __future__ import annotations

import json
import re
from dataclasses import dataclass
from typing import Any

from study.exceptions import ParticipantDataError

__all__ = ["EXPERIENCE", "GENDERS", "Demographics", "check_participant_id", "check_planted"]

GENDERS = ("female", "male", "diverse", "undisclosed")
EXPERIENCE = ("0", "1-3", "4-6", ">6")
"""Driving-simulator experience classes of ch. 6.4 (times in a simulator before)."""

_ID = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_-]{0,31}$")
_AGE = (16, 110)
_MILEAGE_MAX_KM = 500_000


def check_participant_id(participant: str) -> str:
    """Return ``participant`` if it is a valid pseudonymous id (it becomes a folder name)."""
    if not isinstance(participant, str) or not _ID.match(participant):
        raise ParticipantDataError(
            f"participant id: expected 1-32 letters, digits, '_' or '-' starting with a letter "
            f"or digit (a pseudonym, never a name), found {participant!r}"
        )
    return participant


@dataclass(frozen=True)
class Demographics:
    """What the thesis reports per participant; every field optional (None: not recorded)."""

    age: int | None = None
    """[years]"""
    gender: str | None = None
    """One of :data:`GENDERS`."""
    experience: str | None = None
    """Driving-simulator experience, one of :data:`EXPERIENCE`."""
    mileage_km: int | None = None
    """Annual mileage [km/year]."""
    licence: bool | None = None
    """Holds a driving licence."""

    def __post_init__(self) -> None:
        def bad(field: str, expected: str, found: object) -> ParticipantDataError:
            return ParticipantDataError(
                f"participant {field}: expected {expected}, found {found!r}")

        if self.age is not None and (
            not isinstance(self.age, int) or isinstance(self.age, bool)
            or not _AGE[0] <= self.age <= _AGE[1]
        ):
            raise bad("age", f"an integer from {_AGE[0]} to {_AGE[1]} [years]", self.age)
        if self.gender is not None and self.gender not in GENDERS:
            raise bad("gender", "one of " + ", ".join(GENDERS), self.gender)
        if self.experience is not None and self.experience not in EXPERIENCE:
            raise bad("simulator experience", "one of " + ", ".join(EXPERIENCE), self.experience)
        if self.mileage_km is not None and (
            not isinstance(self.mileage_km, int) or isinstance(self.mileage_km, bool)
            or not 0 <= self.mileage_km <= _MILEAGE_MAX_KM
        ):
            raise bad("annual mileage", f"an integer from 0 to {_MILEAGE_MAX_KM} [km/year]",
                      self.mileage_km)
        if self.licence is not None and not isinstance(self.licence, bool):
            raise bad("licence", "true or false", self.licence)


def check_planted(synthetic: bool, planted: dict[str, Any] | None) -> str | None:
    """Return the planted parameters as JSON text (only synthetic participants have them)."""
    if planted is None:
        return None
    if not synthetic:
        raise ParticipantDataError(
            "planted parameters: expected none for a real participant, found "
            f"{sorted(planted)!r}; enrol it as synthetic"
        )
    if not isinstance(planted, dict):
        raise ParticipantDataError(f"planted parameters: expected a mapping, found {planted!r}")
    try:
        return json.dumps(planted, sort_keys=True, allow_nan=False)
    except (TypeError, ValueError) as error:
        raise ParticipantDataError(
            f"planted parameters: expected JSON-serialisable finite values, found {error}"
        ) from error
