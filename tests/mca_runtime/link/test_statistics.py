import pytest

from mca_runtime.link.statistics import SequenceTracker


def test_sequence_tracker_counts_gaps_late_and_duplicates():
    tracker = SequenceTracker("vehicle")
    arrivals = [0, 1, 4, 2, 2, 5, 9, 3, 0]
    kinds = [tracker.observe(seq, 1000 * (i + 1), 0)[0] for i, seq in enumerate(arrivals)]
    assert kinds == ["in_order", "in_order", "gap", "late", "duplicate", "in_order", "gap",
                     "late", "duplicate"]  # fmt: skip
    stats = tracker.statistics()
    # Missing after all arrivals: 6, 7, 8 (2 and 3 came late).
    assert (stats.received, stats.lost, stats.late, stats.duplicated) == (7, 3, 2, 2)
    assert (stats.max_gap, stats.last_seq) == (3, 9)
    assert stats.max_interval_s == pytest.approx(1e-6)
    assert tracker.expect_until(11) == 2 and tracker.statistics().lost == 5
    assert tracker.observe(10, 10_000, 0)[0] == "late"
    lifetime = SequenceTracker("status", first=None)
    assert lifetime.observe(500, 1, 0) == ("in_order", 0)
    assert lifetime.observe(502, 2, 0) == ("gap", 1)
