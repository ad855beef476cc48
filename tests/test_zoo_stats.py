"""The report's statistics: IQM, probability of improvement and bootstrap intervals, as rliable defines them,
checked against independent implementations (scipy's trim_mean, Mann-Whitney U and percentile bootstrap)."""

import numpy as np
import pytest
from scipy import stats as scipy_stats

from zoo import stats


def test_iqm_is_the_25_percent_trimmed_mean_over_all_runs_and_tasks():
    scores = np.arange(20, dtype=float).reshape(5, 4)
    assert stats.iqm(scores) == pytest.approx(scipy_stats.trim_mean(scores.ravel(), 0.25))
    assert stats.iqm(np.array([1.0, 2.0, 3.0, 100.0])) == pytest.approx(2.5)


def test_probability_of_improvement_counts_ties_as_half():
    assert stats.probability_of_improvement(np.array([2.0, 3.0]), np.array([1.0, 1.0])) == 1.0
    assert stats.probability_of_improvement(np.array([1.0]), np.array([1.0])) == 0.5
    x, y = np.array([[1.0, 0.0], [3.0, 0.0]]), np.array([[2.0, 1.0], [2.0, 1.0]])  # task 0: 0.5, task 1: 0
    assert stats.probability_of_improvement(x, y) == pytest.approx(0.25)


def test_bootstrap_intervals_are_seeded_and_contain_the_estimate():
    rng = np.random.default_rng(0)
    scores = rng.normal(size=(10, 3))
    a = stats.stratified_bootstrap_ci(scores, stats.iqm, reps=500, seed=1)
    assert a == stats.stratified_bootstrap_ci(scores, stats.iqm, reps=500, seed=1)
    assert a[1] <= a[0] <= a[2]
    center, lo, hi = stats.bootstrap_mean_ci(scores, reps=500, seed=1)
    np.testing.assert_allclose(center, scores.mean(axis=0))
    assert np.all(lo <= center) and np.all(center <= hi)
    one = stats.bootstrap_mean_ci(scores[:1], reps=10)
    np.testing.assert_array_equal(one[1], one[2])  # one seed: no interval


def test_probability_of_improvement_is_the_mann_whitney_u_statistic():
    """rliable's definition, checked against scipy's Mann-Whitney U (an independent implementation): P(X > Y) + P(X = Y) / 2."""
    rng = np.random.default_rng(3)
    x, y = rng.integers(0, 5, size=(8, 3)).astype(float), rng.integers(0, 5, size=(6, 3)).astype(float)  # ties included
    per_task = [scipy_stats.mannwhitneyu(x[:, t], y[:, t]).statistic / (len(x) * len(y)) for t in range(3)]
    assert stats.probability_of_improvement(x, y) == pytest.approx(np.mean(per_task))


def test_bootstrap_interval_matches_scipys_percentile_bootstrap():
    """One task: the stratified bootstrap is the ordinary one; scipy.stats.bootstrap (percentile method) is an independent implementation."""
    rng = np.random.default_rng(4)
    scores = rng.normal(size=12)
    _, lo, hi = stats.stratified_bootstrap_ci(scores, stats.iqm, reps=20000, seed=0)
    reference = scipy_stats.bootstrap((scores,), lambda s, axis=-1: scipy_stats.trim_mean(s, 0.25, axis=axis), n_resamples=20000,
                                      method="percentile", confidence_level=0.95, random_state=1).confidence_interval
    spread = scores.std() / np.sqrt(len(scores))
    assert lo == pytest.approx(reference.low, abs=0.1 * spread) and hi == pytest.approx(reference.high, abs=0.1 * spread)
    center, lo, hi = stats.bootstrap_mean_ci(scores, reps=20000, seed=0)
    reference = scipy_stats.bootstrap((scores,), np.mean, n_resamples=20000, method="percentile", random_state=1).confidence_interval
    assert lo[0] == pytest.approx(reference.low, abs=0.1 * spread) and hi[0] == pytest.approx(reference.high, abs=0.1 * spread)


def test_bootstrap_is_stratified_by_task():
    """Runs are redrawn within each task: with every task's runs equal to each other, each resample has the same mean (an
    unstratified bootstrap over all entries would not), and resampling only one task's varied runs spreads only its share."""
    scores = np.column_stack([np.zeros(6), np.ones(6)])
    assert stats.stratified_bootstrap_ci(scores, stats.mean, reps=500) == (0.5, 0.5, 0.5)
    scores[:, 0] = np.arange(6)  # task 0 varies: mean over tasks = (mean of task 0 + 1) / 2
    _, lo, hi = stats.stratified_bootstrap_ci(scores, stats.mean, reps=4000, seed=2)
    _, lo0, hi0 = stats.stratified_bootstrap_ci(scores[:, :1], stats.mean, reps=4000, seed=2)
    assert lo == pytest.approx((lo0 + 1) / 2, abs=0.1) and hi == pytest.approx((hi0 + 1) / 2, abs=0.1)
