from datetime import UTC, datetime

import pytest

from ratings.exceptions import RatingInputError
from ratings.inputs.leader_ratings import (
    PosthocRating,
    SectionRating,
    correction,
    effective_section_ratings,
)
from ratings.recording.corrections import chain_problems

WALL = "2025-03-01T09:15:02+00:00"


def test_posthoc_rating_has_provenance_and_may_exceed_ten():
    rating = PosthocRating(t=300.0, value=12.0, entered_by="EL1", wall_time=WALL)
    assert rating.message() == {"t": 300.0, "value": 12.0, "entered_by": "EL1", "wall_time": WALL}
    before = datetime.now(UTC).replace(microsecond=0)
    stamped = PosthocRating(1.0, 3.0, "EL1").wall_time  # default: now, in UTC
    after = datetime.now(UTC)
    assert stamped.endswith("+00:00")
    assert before <= datetime.fromisoformat(stamped) <= after


def test_zero_is_a_rating_and_a_time():
    # "no incongruence" (0) at the very start of a trial (t = 0) are valid entries
    assert PosthocRating(0.0, 0.0, "EL1", WALL).message() == {
        "t": 0.0, "value": 0.0, "entered_by": "EL1", "wall_time": WALL}
    assert SectionRating(0.0, 1, 0.0, "EL1", WALL).message()["value"] == 0.0


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"value": -1.0}, "value must be finite and >= 0"),
        ({"value": float("nan")}, "value must be finite and >= 0"),
        ({"entered_by": " "}, "entered_by must name who entered"),
        ({"wall_time": "09:15"}, "wall_time must be ISO 8601"),
        ({"t": -0.1}, "t must be a finite time >= 0 s"),
    ],
)
def test_bad_entries_are_refused(kwargs, match):
    arguments = {"t": 1.0, "value": 3.0, "entered_by": "EL1", "wall_time": WALL} | kwargs
    with pytest.raises(RatingInputError, match=match):
        PosthocRating(**arguments)
    with pytest.raises(RatingInputError, match=match):
        SectionRating(section=1, **arguments)
    with pytest.raises(RatingInputError, match="section must be an id >= 1"):
        SectionRating(t=1.0, section=0, value=1.0, entered_by="EL1")


def test_section_corrections_form_a_chain_and_nothing_is_overwritten():
    records = [
        SectionRating(10.0, 1, 4.0, "EL1", WALL),
        SectionRating(20.0, 2, 6.0, "EL1", WALL),
    ]
    records.append(correction(records, 0, t=21.0, value=5.0, entered_by="EL2", wall_time=WALL))
    records.append(correction(records, 2, t=22.0, value=5.5, entered_by="EL1", wall_time=WALL))
    assert records[2].replaces == 0 and records[2].section == 1
    assert records[3].message()["replaces"] == 2
    assert records[0].value == 4.0  # the original stays as it was
    assert effective_section_ratings(records) == {1: 3, 2: 1}
    with pytest.raises(
        RatingInputError,
        match="record 0 was already corrected by record 2; correct record 2 instead",
    ):
        correction(records, 0, t=23.0, value=1.0, entered_by="EL1")
    with pytest.raises(RatingInputError, match="no record 9"):
        correction(records, 9, t=23.0, value=1.0, entered_by="EL1")


def test_broken_chains_are_found():
    sections = [1, 1, 2, 1, 3]
    replaces = [None, None, 0, 5, None]
    problems = dict(chain_problems(sections, replaces))
    assert "already has a first entry (record 0)" in problems[1]
    assert "of section 1, not of section 2" in problems[2]
    assert "not an earlier record" in problems[3]
    assert 4 not in problems and 0 not in problems
    assert chain_problems([1, 1], [None, 10], records=[10, 12]) == []
    broken = [SectionRating(1.0, 1, 1.0, "EL", WALL), SectionRating(2.0, 1, 2.0, "EL", WALL)]
    with pytest.raises(RatingInputError, match="record 1: section 1 already has a first entry"):
        effective_section_ratings(broken)
