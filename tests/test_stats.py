"""Statistics of the study against their definitions."""

from __future__ import annotations

import numpy as np
import pytest

from vcep_mj.study.stats import (
    iqm,
    mean_ci,
    mean_score,
    probability_of_improvement,
    smooth,
    stratified_bootstrap_ci,
    wilson_interval,
)


def test_iqm_is_mean_of_middle_half():
    assert iqm(np.array([0, 1, 2, 3, 4, 5, 6, 100])) == pytest.approx(np.mean([2, 3, 4, 5]))
    assert iqm(np.arange(4)) == pytest.approx(1.5)


def test_mean_score_counts_what_the_iqm_drops():
    # one lost seed of eight: the IQM trims it away, the mean does not
    scores = np.array([1, 1, 1, 1, 1, 1, 1, 0], dtype=float)
    assert iqm(scores) == 1.0
    assert mean_score(scores) == pytest.approx(7 / 8)
    assert mean_score(np.array([[0.0, 1.0], [1.0, 1.0]])) == pytest.approx(0.75)
    with pytest.raises(ValueError, match="shape"):
        mean_score(np.zeros((2, 2, 2)))


def test_bootstrap_ci_brackets_estimate_and_narrows_with_more_runs():
    rng = np.random.default_rng(0)
    small = rng.normal(size=(5, 2))
    big = rng.normal(size=(200, 2))
    est, lo, hi = stratified_bootstrap_ci(small, reps=500)
    assert lo <= est <= hi
    _, lo2, hi2 = stratified_bootstrap_ci(big, reps=500)
    assert hi2 - lo2 < hi - lo
    assert lo2 < 0.0 < hi2  # the true IQM of a standard normal is 0


def test_probability_of_improvement():
    same = np.arange(10.0)[:, None]
    assert probability_of_improvement(same, same, reps=100)[0] == pytest.approx(0.5)
    assert probability_of_improvement(same + 100, same, reps=100)[0] == pytest.approx(1.0)
    assert probability_of_improvement(same, same + 100, reps=100)[0] == pytest.approx(0.0)
    with pytest.raises(ValueError, match="same tasks"):
        probability_of_improvement(np.zeros((3, 2)), np.zeros((3, 1)))


def test_mean_ci_and_smooth():
    curves = np.array([[0.0, 2.0], [2.0, 4.0]])
    mean, lo, hi = mean_ci(curves)
    np.testing.assert_allclose(mean, [1.0, 3.0])
    # two seeds: t(1 dof) = 12.706, sample std sqrt(2), standard error 1
    np.testing.assert_allclose(hi - mean, 12.706)
    assert np.all(lo < mean)
    np.testing.assert_allclose(smooth(np.array([1.0, 3.0, 5.0, 7.0]), 2), [1.0, 2.0, 4.0, 6.0])


def test_wilson_interval_matches_the_closed_form_and_rejects_bad_counts():
    # Wilson (1927): 1 of 5 -> (0.0362, 0.6245); 0 of 5 -> (0, z^2 / (n + z^2)) = (0, 0.4345).
    assert np.allclose(wilson_interval(1, 5), (0.03622, 0.62449), atol=1e-4)
    assert wilson_interval(0, 5)[0] == 0.0 and np.isclose(wilson_interval(0, 5)[1], 1.96**2 / (5 + 1.96**2))
    lo, hi = wilson_interval(10, 20)
    assert np.isclose(lo + hi, 1.0) and np.isclose(lo, 0.2993, atol=1e-4)  # symmetric about 1/2
    with pytest.raises(ValueError, match="got 6 of 5"):
        wilson_interval(6, 5)
