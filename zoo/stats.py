"""Statistics of the report: seeded bootstrap intervals, IQM, probability of improvement.

These follow rliable (Agarwal et al., NeurIPS 2021; `rliable.metrics`, `rliable.library`)
and give the same point estimates: IQM is the 25%-trimmed mean over all runs and tasks
(`scipy.stats.trim_mean(scores, 0.25, axis=None)`), the probability of improvement is the
Mann-Whitney U statistic over run pairs, averaged over tasks, and intervals are percentile
intervals of a stratified bootstrap (runs resampled within each task). They are written
here with numpy because rliable 1.2 pulls in `arch<8`, which fails to import with pandas 3.
tests/test_zoo_stats.py checks them against independent implementations: scipy's
`trim_mean`, Mann-Whitney U and percentile `bootstrap`.
"""

from __future__ import annotations

from typing import Callable

import numpy as np
from scipy import stats


def iqm(scores: np.ndarray) -> float:
    """Interquartile mean over every entry (runs x tasks), as `rliable.metrics.aggregate_iqm`."""
    scores = np.asarray(scores, dtype=np.float64)
    return float(stats.trim_mean(scores, proportiontocut=0.25, axis=None))


def mean(scores: np.ndarray) -> float:
    return float(np.mean(scores))


def probability_of_improvement(x: np.ndarray, y: np.ndarray) -> float:
    """P(X > Y) (ties count one half) per task, averaged over tasks; x, y are (runs, tasks)."""
    x, y = np.asarray(x, float), np.asarray(y, float)
    x, y = (x[:, None] if x.ndim == 1 else x), (y[:, None] if y.ndim == 1 else y)
    values = []
    for task in range(x.shape[1]):
        a, b = x[:, task][:, None], y[:, task][None, :]
        values.append(np.mean((a > b) + 0.5 * (a == b)))
    return float(np.mean(values))


def _percentile(samples: np.ndarray, confidence: float) -> tuple[float, float]:
    alpha = 100 * (1 - confidence) / 2
    lo, hi = np.percentile(samples, [alpha, 100 - alpha])
    return float(lo), float(hi)


def stratified_bootstrap_ci(
    scores: np.ndarray, statistic: Callable[[np.ndarray], float], reps: int = 2000, seed: int = 0, confidence: float = 0.95,
) -> tuple[float, float, float]:
    """(point estimate, low, high) of `statistic` over a (runs, tasks) score matrix.

    Each bootstrap sample redraws the runs of every task with replacement (rliable's
    StratifiedBootstrap); the interval is the percentile interval.
    """
    scores = np.asarray(scores, dtype=np.float64)
    if scores.ndim == 1:
        scores = scores[:, None]
    rng = np.random.default_rng(seed)
    n_runs, n_tasks = scores.shape
    point = statistic(scores)
    if n_runs < 2:
        return point, point, point
    idx = rng.integers(0, n_runs, size=(reps, n_runs, n_tasks))
    samples = np.array([statistic(np.take_along_axis(scores, idx[r], axis=0)) for r in range(reps)])
    lo, hi = _percentile(samples, confidence)
    return point, lo, hi


def poi_ci(x: np.ndarray, y: np.ndarray, reps: int = 2000, seed: int = 0, confidence: float = 0.95) -> tuple[float, float, float]:
    """Probability of improvement of x over y with a stratified-bootstrap percentile interval."""
    x, y = np.asarray(x, float), np.asarray(y, float)
    x, y = (x[:, None] if x.ndim == 1 else x), (y[:, None] if y.ndim == 1 else y)
    point = probability_of_improvement(x, y)
    if min(x.shape[0], y.shape[0]) < 2:
        return point, point, point
    rng = np.random.default_rng(seed)
    samples = np.empty(reps)
    for r in range(reps):
        ix = rng.integers(0, x.shape[0], size=x.shape)
        iy = rng.integers(0, y.shape[0], size=y.shape)
        samples[r] = probability_of_improvement(np.take_along_axis(x, ix, 0), np.take_along_axis(y, iy, 0))
    lo, hi = _percentile(samples, confidence)
    return point, lo, hi


def bootstrap_mean_ci(values: np.ndarray, reps: int = 2000, seed: int = 0, confidence: float = 0.95) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Mean over seeds (axis 0) and its percentile bootstrap interval, for each column.

    `values` is (seeds, points), e.g. a learning curve per seed; NaNs are ignored.
    """
    values = np.asarray(values, dtype=np.float64)
    if values.ndim == 1:
        values = values[:, None]
    with np.errstate(invalid="ignore"), _quiet():
        center = np.nanmean(values, axis=0)
        if values.shape[0] < 2:
            return center, center.copy(), center.copy()
        rng = np.random.default_rng(seed)
        idx = rng.integers(0, values.shape[0], size=(reps, values.shape[0]))
        means = np.nanmean(values[idx], axis=1)  # (reps, points)
        alpha = 100 * (1 - confidence) / 2
        lo, hi = np.nanpercentile(means, [alpha, 100 - alpha], axis=0)
    return center, lo, hi


class _quiet:
    """Silence numpy's 'mean of empty slice' warnings for all-NaN columns."""

    def __enter__(self):
        import warnings

        self._catch = warnings.catch_warnings()
        self._catch.__enter__()
        warnings.simplefilter("ignore", RuntimeWarning)

    def __exit__(self, *exc):
        return self._catch.__exit__(*exc)
