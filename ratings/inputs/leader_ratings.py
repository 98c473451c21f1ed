"""Post-hoc (PR) and section-wise (SPR) ratings entered by the experiment leader.

After each drive the participant gives a post-hoc rating of the whole drive; during closed-loop
drives they rate each announced section orally and the leader enters it (thesis ch. 8.5.4).
Both use the 0-10 scale but may exceed 10. Every entry carries provenance (who, wall-clock
time). Nothing is overwritten: a correction is a new record that names the record it
replaces. Record ids are the positions of the section ratings of a trial in entry order —
the MCAP sequence numbers of ``/rating/section`` in the recording. A post-hoc rating
entered again supersedes the earlier one (the last record counts; all are kept).
"""

from __future__ import annotations

import math
import re
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

from ratings.exceptions import RatingInputError
from ratings.recording.corrections import chain_problems
from ratings.recording.metadata import wall_clock_now
from ratings.recording.topics import WALL_TIME_PATTERN

__all__ = [
    "PosthocRating",
    "SectionRating",
    "correction",
    "effective_section_ratings",
]


def _check_entry(kind: str, t: float, value: float, entered_by: str, wall_time: str) -> None:
    if not (isinstance(t, int | float) and math.isfinite(t) and t >= 0):
        raise RatingInputError(f"{kind}: t must be a finite time >= 0 s, got {t!r}")
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise RatingInputError(f"{kind}: value must be a number, got {value!r}")
    if not (math.isfinite(value) and value >= 0):
        raise RatingInputError(f"{kind}: value must be finite and >= 0, got {value!r}")
    if not isinstance(entered_by, str) or not entered_by.strip():
        raise RatingInputError(f"{kind}: entered_by must name who entered the rating")
    if not isinstance(wall_time, str) or not re.match(WALL_TIME_PATTERN, wall_time):
        raise RatingInputError(
            f"{kind}: wall_time must be ISO 8601 with seconds and UTC offset, got {wall_time!r}"
        )


@dataclass(frozen=True)
class PosthocRating:
    """A post-hoc rating of a whole drive (``/rating/posthoc``).

    Attributes
    ----------
    t : float
        Trial time of entry [s] (the end of the drive).
    value : float
        Rating, >= 0 (0-10 scale, may exceed 10).
    entered_by : str
        Who entered it.
    wall_time : str
        Wall-clock time of entry, ISO 8601 with UTC offset (default: now).
    """

    t: float
    value: float
    entered_by: str
    wall_time: str = field(default_factory=wall_clock_now)

    def __post_init__(self) -> None:
        _check_entry("post-hoc rating", self.t, self.value, self.entered_by, self.wall_time)

    def message(self) -> dict[str, Any]:
        """Return the ``/rating/posthoc`` message."""
        return {
            "t": float(self.t),
            "value": float(self.value),
            "entered_by": self.entered_by,
            "wall_time": self.wall_time,
        }


@dataclass(frozen=True)
class SectionRating:
    """A section-wise rating or a correction of one (``/rating/section``).

    Attributes
    ----------
    t : float
        Trial time of entry [s].
    section : int
        Rated-section id (1-based).
    value : float
        Rating, >= 0 (0-10 scale, may exceed 10).
    entered_by : str
        Who entered it.
    wall_time : str
        Wall-clock time of entry, ISO 8601 with UTC offset (default: now).
    replaces : int or None
        Record id of the rating this one corrects; None for a first entry.
    """

    t: float
    section: int
    value: float
    entered_by: str
    wall_time: str = field(default_factory=wall_clock_now)
    replaces: int | None = None

    def __post_init__(self) -> None:
        _check_entry("section rating", self.t, self.value, self.entered_by, self.wall_time)
        if isinstance(self.section, bool) or not isinstance(self.section, int) or self.section < 1:
            raise RatingInputError(
                f"section rating: section must be an id >= 1, got {self.section!r}"
            )
        if self.replaces is not None and (
            isinstance(self.replaces, bool)
            or not isinstance(self.replaces, int)
            or self.replaces < 0
        ):
            raise RatingInputError(
                f"section rating: replaces must be a record id >= 0 or None, got {self.replaces!r}"
            )

    def message(self) -> dict[str, Any]:
        """Return the ``/rating/section`` message."""
        return {
            "t": float(self.t),
            "section": self.section,
            "value": float(self.value),
            "entered_by": self.entered_by,
            "wall_time": self.wall_time,
            "replaces": self.replaces,
        }



def effective_section_ratings(records: Sequence[SectionRating]) -> dict[int, int]:
    """Return the record id of the current rating of every section (end of its chain).

    Raises
    ------
    RatingInputError
        The correction chains are broken (see :func:`ratings.recording.corrections.chain_problems`).
    """
    sections = [r.section for r in records]
    replaces = [r.replaces for r in records]
    problems = chain_problems(sections, replaces)
    if problems:
        record, reason = problems[0]
        raise RatingInputError(f"section ratings: record {record}: {reason}")
    superseded = {r for r in replaces if r is not None}
    return {sections[i]: i for i in range(len(records)) if i not in superseded}


def correction(
    records: Sequence[SectionRating],
    record: int,
    t: float,
    value: float,
    entered_by: str,
    wall_time: str | None = None,
) -> SectionRating:
    """Return a new section rating that corrects record ``record`` of ``records``.

    Raises
    ------
    RatingInputError
        ``record`` does not exist or was already corrected (correct the newest one instead).
    """
    if not 0 <= record < len(records):
        raise RatingInputError(f"section rating: no record {record} (have 0..{len(records) - 1})")
    for later, other in enumerate(records):
        if other.replaces == record:
            raise RatingInputError(
                f"section rating: record {record} was already corrected by record {later}; "
                f"correct record {later} instead"
            )
    return SectionRating(
        t=t,
        section=records[record].section,
        value=value,
        entered_by=entered_by,
        wall_time=wall_time or wall_clock_now(),
        replaces=record,
    )
