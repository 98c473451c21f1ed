"""Correction chains of section ratings: the ``replaces`` field of ``/rating/section``.

A section rating that corrects an earlier one names the record it replaces; the current value
of a section is the end of its chain. Both the leader's input (at entry) and the recording's
checks (on reading) hold a trial's section ratings to these rules.
"""

from __future__ import annotations

from collections.abc import Sequence

__all__ = ["chain_problems"]


def chain_problems(
    sections: Sequence[int],
    replaces: Sequence[int | None],
    records: Sequence[int] | None = None,
) -> list[tuple[int, str]]:
    """Check the correction chains of a trial's section ratings.

    A correction must name an earlier record of the same section that nobody corrected yet;
    a section may have only one first entry.

    Parameters
    ----------
    sections, replaces : sequence
        Section id and ``replaces`` of every record, in entry order.
    records : sequence of int, optional
        Record ids (default: positions 0, 1, ...; a recording gives its MCAP sequences).

    Returns
    -------
    list of (int, str)
        Record id and reason of every record that breaks a chain.
    """
    ids = list(range(len(sections))) if records is None else list(records)
    section_of = dict(zip(ids, sections, strict=True))
    problems = []
    corrected_by: dict[int, int] = {}
    first_entry: dict[int, int] = {}
    for record, section, target in zip(ids, sections, replaces, strict=True):
        if target is None:
            if section in first_entry:
                problems.append(
                    (
                        record,
                        f"section {section} already has a first entry "
                        f"(record {first_entry[section]}); a new value must "
                        "be a correction naming the record it replaces",
                    )
                )
            first_entry.setdefault(section, record)
        elif target >= record or target not in section_of:
            problems.append((record, f"replaces record {target}, which is not an earlier record"))
        elif section_of[target] != section:
            problems.append(
                (
                    record,
                    f"replaces record {target} of section {section_of[target]}, "
                    f"not of section {section}",
                )
            )
        elif target in corrected_by:
            problems.append(
                (
                    record,
                    f"replaces record {target}, already corrected by record {corrected_by[target]}",
                )
            )
        else:
            corrected_by[target] = record
    return problems
