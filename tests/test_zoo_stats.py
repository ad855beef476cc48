"""The report's statistics: IQM, probability of improvement and bootstrap intervals, as rliable defines them."""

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


def test_matches_rliable_when_it_imports():
    try:
        from rliable import library as rly
        from rliable import metrics
    except Exception as error:  # noqa: BLE001 - rliable 1.2 fails to import with pandas 3
        pytest.skip(f"rliable not importable: {error}")
    rng = np.random.default_rng(3)
    x, y = rng.random((8, 3)), rng.random((6, 3))
    assert stats.iqm(x) == pytest.approx(metrics.aggregate_iqm(x))
    assert stats.probability_of_improvement(x, y) == pytest.approx(metrics.probability_of_improvement(x, y))
    _, intervals = rly.get_interval_estimates({"x": x}, lambda s: np.array([metrics.aggregate_iqm(s)]), reps=4000)
    _, lo, hi = stats.stratified_bootstrap_ci(x, stats.iqm, reps=4000)
    assert lo == pytest.approx(intervals["x"][0, 0], abs=0.02) and hi == pytest.approx(intervals["x"][1, 0], abs=0.02)
