import math

import numpy as np
import pytest

from mca_runtime.exceptions import McaConfigError
from mca_runtime.hybrid.position_matching import MatchingConfig, PositionMatcher, match_drive
from mca_runtime.manoeuvres.catalogue import load_manoeuvre

T = 0.01
COURSE = load_manoeuvre("thesis-urban")
PART = slice(500, 12500)  # moving: the acceleration, overland curves and the roundabout
REF_P, REF_V = COURSE.p[PART], COURSE.speed[PART]


def _heron_foot(a, b, c):
    """Eq. 8.4-8.6: distance of the foot of A on BC from B, by Heron's formula."""
    side_a, side_b, side_c = (np.linalg.norm(x - y) for x, y in ((c, b), (c, a), (b, a)))
    s = 0.5 * (side_a + side_b + side_c)
    area = math.sqrt(max(s * (s - side_a) * (s - side_b) * (s - side_c), 0.0))
    height = 2.0 * area / side_a
    return math.sqrt(max(side_c**2 - height**2, 0.0)) / side_a


def test_a_reference_matched_with_itself_gives_the_identity():
    index = match_drive(REF_P, REF_V, REF_P, REF_V, T)
    np.testing.assert_allclose(index, np.arange(len(index)), atol=1e-6)


def test_projection_equals_the_heron_form_of_eq_8_4_to_8_6():
    rng = np.random.default_rng(4)
    matcher = PositionMatcher(REF_P, REF_V, T)
    for k in rng.integers(100, 11000, 20):
        matcher._index = float(k)
        b, c = REF_P[k, :2], REF_P[k + 1, :2]
        u = rng.uniform(0.1, 0.9)
        normal = np.array([-(c - b)[1], (c - b)[0]]) / np.linalg.norm(c - b)
        a = b + u * (c - b) + rng.uniform(-3, 3) * normal  # beside the segment
        match = matcher.step(a, 10.0)
        assert match.index == pytest.approx(k + _heron_foot(a, b, c), abs=1e-6)


def test_a_time_warped_copy_recovers_the_warp_and_never_goes_back():
    n = len(REF_V)
    tau = np.arange(n)
    # online sample j is at reference index warp⁻¹(0.8 j): 20 % slower on average, and
    # first slower, then faster than that
    warp = tau + 600 * np.sin(np.pi * tau / n) ** 2
    online = np.arange(0, warp[-1], 0.8)
    true_index = np.interp(online, warp, tau)
    positions = np.column_stack([np.interp(true_index, tau, REF_P[:, i]) for i in range(2)])
    speeds = np.interp(true_index, tau, REF_V) * np.gradient(true_index)
    index = match_drive(REF_P, REF_V, positions, speeds, T)
    keep = true_index < n - 2
    np.testing.assert_allclose(index[keep], true_index[keep], atol=0.05)
    assert np.all(np.diff(index) >= 0)


def test_stops_keep_the_index_and_lateral_offsets_still_match():
    matcher = PositionMatcher(REF_P, REF_V, T)
    for k in range(3000):
        heading = math.atan2(*(REF_P[k + 1, 1::-1] - REF_P[k, 1::-1]))
        offset = 1.5 * np.array([-math.sin(heading), math.cos(heading)])  # 1.5 m to the left
        match = matcher.step(REF_P[k, :2] + offset, REF_V[k])
        assert match.matched and match.offset == pytest.approx(1.5, abs=0.05)
        assert match.index == pytest.approx(k, abs=0.5)
    before = matcher.index
    for _ in range(50):  # standing: the index stays even if the position noise moves
        match = matcher.step(REF_P[int(before) + 40, :2], 0.0)
        assert match.index == before and match.rate == 0.0


def test_leaving_the_line_falls_back_to_dead_reckoning_without_jumps():
    matcher = PositionMatcher(REF_P, REF_V, T)
    for k in range(1000):
        matcher.step(REF_P[k, :2], REF_V[k])
    start = matcher.index
    away = REF_P[1000, :2] + np.array([50.0, 50.0])
    matches = [matcher.step(away, REF_V[1000]) for _ in range(100)]
    assert not any(m.matched for m in matches)
    np.testing.assert_allclose([m.rate for m in matches], 1.0, rtol=0.05)  # reference pace
    assert matcher.index == pytest.approx(start + 100, rel=0.05)
    back = int(matcher.index)
    match = matcher.step(REF_P[back + 1, :2], REF_V[back])
    assert match.matched and match.rate <= MatchingConfig().max_rate


def test_a_standstill_of_the_reference_is_run_through_not_jumped():
    stand = np.repeat(REF_P[:1], 300, axis=0)
    positions = np.concatenate([stand, REF_P[:2000]])
    speeds = np.concatenate([np.zeros(300), REF_V[:2000]])
    index = match_drive(positions, speeds, REF_P[:2000], REF_V[:2000], T)
    assert np.max(np.diff(index)) <= MatchingConfig().max_rate + 1e-9
    assert index[-1] == pytest.approx(2299, abs=1.0)  # caught up after the standstill


def test_bad_parameters_are_named():
    with pytest.raises(McaConfigError, match="'max_rate': expected a number > 0"):
        MatchingConfig(max_rate=0)
