import numpy as np
import pytest

from analysis.data.resample import block_factor, block_majority, block_mean
from analysis.exceptions import AnalysisInputError


def test_block_factor():
    assert block_factor(0.01, 0.2) == 20
    assert block_factor(0.01, 0.01) == 1
    with pytest.raises(AnalysisInputError, match=r"multiple of dt_in = 0\.01 s, got 0\.015"):
        block_factor(0.01, 0.015)
    with pytest.raises(AnalysisInputError, match="expected sample times > 0"):
        block_factor(0.0, 0.2)


def test_block_mean_of_known_series():
    x = np.arange(10.0)
    np.testing.assert_allclose(block_mean(x, 3), [1.0, 4.0, 7.0, 9.0])
    np.testing.assert_allclose(block_mean(x, 3, tail="drop"), [1.0, 4.0, 7.0])
    np.testing.assert_allclose(block_mean(x, 1), x)
    wide = np.column_stack([x, -2 * x])
    np.testing.assert_allclose(block_mean(wide, 5), [[2.0, -4.0], [7.0, -14.0]])
    # 100 Hz time stamps → 5 Hz block centres
    t = np.arange(3000) * 0.01
    t5 = block_mean(t, block_factor(0.01, 0.2))
    assert t5.shape == (150,)
    np.testing.assert_allclose(t5, 0.095 + 0.2 * np.arange(150), atol=1e-12)
    # no sample is lost: the weighted block means give back the total
    rng = np.random.default_rng(3)
    y = rng.normal(size=1234)
    means = block_mean(y, 20)
    sizes = np.r_[np.full(61, 20), 14]
    assert np.sum(means * sizes) == pytest.approx(y.sum())


def test_block_majority():
    labels = np.array([1, 1, 2, 2, 2, 3, 3, 4, 4, 5, 6, 6, 7])
    np.testing.assert_array_equal(block_majority(labels, 5), [2, 3, 6])
    np.testing.assert_array_equal(block_majority(labels, 5, tail="drop"), [2, 3])
    assert block_majority(labels, 5).dtype == labels.dtype
    with pytest.raises(AnalysisInputError, match="integer ids"):
        block_majority(np.array([0.5, 1.0]), 2)


def test_bad_block_arguments():
    with pytest.raises(AnalysisInputError, match=r"factor: expected an integer ≥ 1, got 0"):
        block_mean(np.ones(4), 0)
    with pytest.raises(AnalysisInputError, match="tail: expected 'keep' or 'drop'"):
        block_mean(np.ones(4), 2, tail="pad")
    with pytest.raises(AnalysisInputError, match="x: expected at least one sample"):
        block_mean(np.ones(0), 2)
