import numpy as np
import pandas as pd
import pytest

from analysis._measures import condition_matrix, mean_course, trial_values

RNG = np.random.default_rng(21)


def _trial(participant, condition, trial, n, repetition=1):
    sample = np.arange(n)
    return pd.DataFrame({"participant": participant, "block": "main", "condition": condition,
                         "repetition": repetition, "trial": trial, "sample": sample,
                         "t": 0.095 + 0.2 * sample, "section": 1 + sample // 3,
                         "cr": RNG.uniform(0, 10, n)})


CR = pd.concat([_trial("P1", "A", 1, 6), _trial("P1", "A", 2, 5, repetition=2),
                _trial("P2", "A", 3, 7), _trial("P3", "A", 4, 8), _trial("P3", "B", 5, 4)],
               ignore_index=True)


def test_mean_course_is_the_mean_over_participants_with_sigma_star_of_eq_6_6():
    course = mean_course(CR, "A", ["P1", "P2", "P3"])
    assert course["sample"].tolist() == list(range(5))  # cut to the shortest trial of A
    np.testing.assert_allclose(course["t"], 0.095 + 0.2 * np.arange(5))
    assert course["section"].tolist() == [1, 1, 1, 2, 2]
    for k in range(5):
        own = CR[(CR["condition"] == "A") & (CR["sample"] == k)]
        p1 = own[own["participant"] == "P1"]["cr"].mean()  # mean over its two repetitions
        values = np.array([p1, *own[own["participant"] != "P1"]["cr"]])
        assert course.loc[k, "n"] == 3
        assert course.loc[k, "mean"] == pytest.approx(values.sum() / 3)
        # σ* = σ / √N with σ of divisor N (eq. 6.5-6.6)
        sigma = np.sqrt(np.sum((values - values.mean()) ** 2) / 3)
        assert course.loc[k, "se"] == pytest.approx(sigma / np.sqrt(3))
    # only the participants asked for contribute
    two = mean_course(CR, "A", ["P2", "P3"])
    assert (two["n"] == 2).all() and len(two) == 7
    assert mean_course(CR, "C", ["P1"]).empty


def test_condition_matrix_averages_the_repetitions_and_leaves_missing_as_nan():
    table = condition_matrix(trial_values(CR), "max", ["A", "B"], ["P1", "P2", "P3", "P4"])
    assert list(table.index) == ["P1", "P2", "P3", "P4"] and list(table.columns) == ["A", "B"]
    peaks = [CR[CR["trial"] == trial]["cr"].max() for trial in (1, 2)]
    assert table.loc["P1", "A"] == pytest.approx((peaks[0] + peaks[1]) / 2)
    assert table.loc["P3", "B"] == CR[CR["trial"] == 5]["cr"].max()
    assert np.isnan(table.loc["P2", "B"]) and table.loc["P4"].isna().all()
