import hashlib
import itertools
import json
from collections import Counter

import numpy as np
import pytest
from scipy import stats

from study.exceptions import PlanError
from study.protocol.randomize import (
    ALGORITHM_VERSION,
    balance,
    block_order,
    derive_seed,
    williams_square,
)

CONDITIONS = ("A", "B", "C")


def order(scheme, participant="P01", index=0, conditions=CONDITIONS, repetitions=3, seed=7,
          block="main"):
    trials, _ = block_order(conditions, repetitions, scheme, study_seed=seed,
                            participant=participant, participant_index=index, block=block)
    return [name for name, _ in trials]


def test_seed_is_sha256_of_canonical_inputs():
    text = json.dumps({"algorithm_version": ALGORITHM_VERSION, "block": "main",
                       "participant": "P01", "scheme": "full", "study_seed": 7},
                      sort_keys=True, separators=(",", ":"))
    assert derive_seed(7, "P01", "main", "full") == hashlib.sha256(text.encode()).hexdigest()


def test_full_order_is_the_seeded_numpy_permutation():
    """Independent reference: the documented derivation sha256 → SeedSequence → permutation."""
    digest = derive_seed(7, "P01", "main", "full")
    rng = np.random.Generator(np.random.PCG64(np.random.SeedSequence(int(digest, 16))))
    trials = list(CONDITIONS) * 3
    expected = [trials[i] for i in rng.permutation(9)]
    assert order("full") == expected


@pytest.mark.parametrize("scheme", ["full", "within_repetition", "williams"])
def test_orders_are_deterministic_and_differ_between_participants(scheme):
    assert order(scheme, "P01", 0) == order(scheme, "P01", 0)
    others = {tuple(order(scheme, f"P{k:02d}", k)) for k in range(12)}
    assert len(others) > 1
    if scheme != "williams":  # random schemes: the id, not the index, decides
        assert order(scheme, "P01", 0) != order(scheme, "P02", 0)
        assert order(scheme, "P01", 0) != order(scheme, "P01", 0, block="other")
        assert order(scheme, "P01", 0) != order(scheme, "P01", 0, seed=8)


def test_repetitions_count_occurrences():
    trials, _ = block_order(CONDITIONS, 3, "full", study_seed=7, participant="P01",
                            participant_index=0, block="main")
    seen = Counter()
    for name, repetition in trials:
        seen[name] += 1
        assert repetition == seen[name]
    assert seen == {"A": 3, "B": 3, "C": 3}


def test_full_is_uniform_over_positions():
    """Across many participants every condition is equally likely at every position."""
    orders = [order("full", f"P{k}") for k in range(900)]
    counts = balance(orders, CONDITIONS)
    assert counts.sum(axis=0).tolist() == [900] * 9
    result = stats.chisquare(counts.ravel(), np.full(27, 300.0))
    assert result.pvalue > 1e-3


def test_within_repetition_has_each_condition_once_per_repetition():
    for k in range(20):
        trials = order("within_repetition", f"P{k}", repetitions=4)
        for rep in range(4):
            assert sorted(trials[3 * rep: 3 * rep + 3]) == sorted(CONDITIONS)


def test_pairwise_pairs_contain_both_conditions_in_both_orders():
    first_of_pairs = Counter()
    for k in range(40):
        trials = order("pairwise", f"P{k}", conditions=("FILT", "HYB"), repetitions=2)
        pairs = [trials[0:2], trials[2:4]]
        for pair in pairs:
            assert sorted(pair) == ["FILT", "HYB"]
            first_of_pairs[pair[0]] += 1
    # the order within a pair is a fair coin: 80 pairs, FILT first about half the time
    assert first_of_pairs["FILT"] + first_of_pairs["HYB"] == 80
    assert stats.binomtest(first_of_pairs["FILT"], 80).pvalue > 0.01
    with pytest.raises(PlanError, match="'pairwise' expects exactly 2 conditions, found 3"):
        order("pairwise")


@pytest.mark.parametrize("n", [2, 3, 4, 5, 6, 7])
def test_williams_square_is_latin_and_carry_over_balanced(n):
    rows = williams_square(n)
    assert len(rows) == (n if n % 2 == 0 else 2 * n)
    for square in (rows[:n], rows[n:]) if n % 2 else (rows,):
        for position in range(n):
            assert sorted(row[position] for row in square) == list(range(n))
    pairs = Counter((row[i], row[i + 1]) for row in rows for i in range(n - 1))
    wanted = 1 if n % 2 == 0 else 2
    assert set(pairs) == {(a, b) for a, b in itertools.permutations(range(n), 2)}
    assert set(pairs.values()) == {wanted}


@pytest.mark.parametrize("conditions", [("A", "B", "C", "D"), ("A", "B", "C")])
def test_williams_orders_balance_positions_and_carry_over_across_participants(conditions):
    n = len(conditions)
    rows = n if n % 2 == 0 else 2 * n
    orders = [order("williams", f"P{k}", k, conditions=conditions, repetitions=1)
              for k in range(rows)]
    counts = balance(orders, conditions)
    assert (counts == rows // n).all()
    carry = Counter((o[i], o[i + 1]) for o in orders for i in range(n - 1))
    assert set(carry.values()) == {rows // n}
    # the symbol mapping depends on the study, not on the participant id
    assert order("williams", "X", 0, conditions=conditions, repetitions=1) == orders[0]
    # repetitions repeat the row
    assert order("williams", "P1", 1, conditions=conditions, repetitions=2) == orders[1] * 2


def test_other_algorithm_versions_are_not_regenerated():
    with pytest.raises(PlanError, match=r"version 0 requested.*never regenerated"):
        block_order(CONDITIONS, 1, "full", study_seed=1, participant="P", participant_index=0,
                    block="b", version=0)


def test_balance_counts_positions():
    counts = balance([["A", "B"], ["B", "A"], ["A", "B"]], ["A", "B"])
    assert counts.tolist() == [[2, 1], [1, 2]]
    with pytest.raises(PlanError, match="equal length"):
        balance([["A"], ["A", "B"]], ["A", "B"])
