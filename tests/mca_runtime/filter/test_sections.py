import numpy as np
import pytest
from scipy.signal import bilinear, lfilter, lsim

from mca_runtime.filter.sections import (
    PositionSection,
    RateLimitedTracker,
    Section,
    high_pass,
    integrate,
    low_pass,
)

T = 0.01


def _run(section, u):
    return np.array([section.step(x) for x in u])


@pytest.mark.parametrize(
    "num, den",
    [low_pass(0.7), high_pass(2.0), ([1.0, 0.0, 0.0], [1.0, 1.2, 0.36]), ([0.5], [1.0, 0.3, 2.0])],
)
def test_section_equals_scipy_tustin_filter(num, den):
    u = np.random.default_rng(0).normal(size=3000)
    b, a = bilinear(num, den, fs=1 / T)
    np.testing.assert_allclose(_run(Section(num, den, T, gain=0.3), u), 0.3 * lfilter(b, a, u),
                               atol=1e-12)


def test_complementary_pair_sums_to_input():
    u = np.random.default_rng(1).normal(size=2000)
    lp, hp = Section(*low_pass(1.3), T), Section(*high_pass(1.3), T)
    np.testing.assert_allclose(_run(lp, u) + _run(hp, u), u, atol=1e-12)


@pytest.mark.parametrize("num", [[1.0], [1.0, 0.0], [0.4, 1.0]])
def test_position_section_outputs_tustin_position_and_its_discrete_derivatives(num):
    den = [1.0, 1.0, 0.25]
    u = np.random.default_rng(2).normal(size=4000)
    out = _run(PositionSection(num, den, T, gain=2.0), u)
    p, v, a = out.T
    b, a_ = bilinear(num, den, fs=1 / T)
    np.testing.assert_allclose(p, 2.0 * lfilter(b, a_, u), atol=1e-10)
    np.testing.assert_allclose(np.diff(p), 0.5 * T * (v[1:] + v[:-1]), atol=1e-12)
    np.testing.assert_allclose(np.diff(v), T * a[1:], atol=1e-10)
    # and they approximate the continuous-time system (100 Hz is far above ω)
    t = np.arange(u.size) * T
    smooth = np.sin(0.5 * t) + 0.3 * np.sin(1.7 * t)
    out = _run(PositionSection(num, den, T), smooth)
    _, y, _ = lsim((num, den), smooth, t)
    np.testing.assert_allclose(out[:, 0], y, atol=2e-4 * np.abs(y).max())


def test_position_section_rejects_a_biproper_q():
    with pytest.raises(ValueError, match="strictly proper"):
        PositionSection([1.0, 0.0, 0.0], [1.0, 1.0, 1.0], T)


def test_washout_of_a_step_returns_to_zero():
    # limit theorem (eq. 3.15): HP¹ × (W₂ / s²) on an acceleration step -> position 0
    hp, wash = Section(*high_pass(0.5), T), PositionSection([1.0], [1.0, 1.0, 0.25], T)
    out = np.array([wash.step(hp.step(1.0)) for _ in range(12000)])
    assert np.abs(out[:, 0]).max() > 0.5
    np.testing.assert_allclose(out[-1], 0.0, atol=1e-6)


def test_integrate_is_exact_for_constant_acceleration():
    p, v = 0.2, -0.3
    for _ in range(100):
        p, v = integrate(p, v, 1.5, T)
    assert p == pytest.approx(0.2 - 0.3 * 1.0 + 0.5 * 1.5 * 1.0**2)
    assert v == pytest.approx(-0.3 + 1.5 * 1.0)


def test_rate_limited_tracker_respects_its_limits_and_settles():
    rng = np.random.default_rng(3)
    tracker = RateLimitedTracker(rate_max=0.05, acc_max=0.1, gain=3.0, dt=T)
    targets = np.repeat(rng.uniform(-0.3, 0.3, 40), 300)
    targets = np.concatenate((targets, np.full(2000, 0.25)))
    out = np.array([tracker.step(x) for x in targets])
    assert np.abs(out[:, 1]).max() <= 0.05
    assert np.abs(out[:, 2]).max() <= 0.1
    assert np.abs(out[:, 1]).max() > 0.049  # the limit is reached
    np.testing.assert_allclose(np.diff(out[:, 0]), 0.5 * T * (out[1:, 1] + out[:-1, 1]),
                               atol=1e-14)
    # settles on a held target without overshooting by more than 1 % of the step
    assert out[-1, 0] == pytest.approx(0.25, abs=1e-6)
    step = 0.25 - out[-2001, 0]
    overshoot = (out[-2000:, 0] - 0.25) * np.sign(step)
    assert overshoot.max() <= 0.01 * abs(step)
