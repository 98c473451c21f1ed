"""Reliability when trials are constant or invalid, and when the design has no repetitions.

Issue 19, cases 3 and 6: what cannot be computed is said, the computable α is kept, and a
protocol without repeated trials does not exclude everyone silently.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from analysis.reliability import assess_reliability
from analysis.stats import cronbach_alpha, mean_interitem_correlation
from tests.analysis.planted_study import INCONSISTENT

OPEN = ("MCA_BM", "MCA_MPC", "MCA_OFF")


def _with_trial(data, participant: str, condition: str, repetition: int, value: float):
    cr = data.cr.copy()
    rows = ((cr["participant"] == participant) & (cr["condition"] == condition)
            & (cr["repetition"] == repetition))
    cr.loc[rows, "cr"] = value
    return dataclasses.replace(data, cr=cr)


def _items(data, participant: str, condition: str, drop: tuple[int, ...] = ()):
    own = data.cr[(data.cr["participant"] == participant) & (data.cr["condition"] == condition)]
    items = own.pivot(index="sample", columns="repetition", values="cr")
    return items.drop(columns=list(drop)).dropna()


def test_a_constant_trial_keeps_alpha_and_says_why_r_is_missing(planted_data):
    data = _with_trial(planted_data, "P01", "MCA_BM", 2, 4.0)
    result = assess_reliability(data)
    per = result.by_condition.set_index(["participant", "condition"])
    bm = per.loc[("P01", "MCA_BM")]
    assert bm["alpha"] == pytest.approx(cronbach_alpha(_items(data, "P01", "MCA_BM")))
    assert np.isnan(bm["mean_interitem_r"])
    assert "r undefined" in bm["note"] and "constant" in bm["note"]
    row = result.table.set_index("participant").loc["P01"]
    # α over all three conditions, r over the two where it is defined
    alphas = [cronbach_alpha(_items(data, "P01", c)) for c in OPEN]
    rs = [mean_interitem_correlation(_items(data, "P01", c)) for c in OPEN[1:]]
    assert row["alpha"] == pytest.approx(np.mean(alphas))
    assert row["mean_interitem_r"] == pytest.approx(np.mean(rs))
    assert row["included"] and row["measure"] == "interitem_r"
    assert (row["conditions"], row["conditions_planned"]) == (2, 3)
    assert row["note"].startswith("inclusion rests on 2 of 3 conditions")
    assert "MCA_BM: r undefined" in row["note"]


def test_a_trial_without_valid_cr_is_left_out_of_its_condition(planted_data):
    data = _with_trial(planted_data, "P02", "MCA_OFF", 3, np.nan)
    per = assess_reliability(data).by_condition.set_index(["participant", "condition"])
    off = per.loc[("P02", "MCA_OFF")]
    assert off["trials"] == 2 and "r3: no valid CR sample, left out" in off["note"]
    two = _items(data, "P02", "MCA_OFF", drop=(3,))
    assert off["alpha"] == pytest.approx(cronbach_alpha(two))
    assert off["mean_interitem_r"] == pytest.approx(mean_interitem_correlation(two))


def test_a_protocol_with_one_repetition_includes_everyone_and_says_so(planted_data):
    protocol = planted_data.protocol
    phases = tuple(dataclasses.replace(p, repetitions=1) if p.kind == "block" else p
                   for p in protocol.phases)
    data = dataclasses.replace(
        planted_data, protocol=dataclasses.replace(protocol, phases=phases),
        cr=planted_data.cr[planted_data.cr["repetition"] == 1])
    result = assess_reliability(data)
    assert "reliability not assessable" in result.note
    assert result.table["included"].all()
    assert set(result.table["category"]) == {"not assessed"}
    assert INCONSISTENT in result.included
    assert (result.table["reason"] == result.note).all()
