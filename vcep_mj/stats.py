"""Aggregate statistics across seeds, after rliable (Agarwal et al. 2021).

- `iqm`: interquartile mean, the mean of the middle 50% of runs (robust to outlier seeds).
- `stratified_bootstrap_ci`: a percentile confidence interval of a statistic, resampling runs with
  replacement within each task (column) independently.
- `probability_of_improvement`: P(X > Y) + P(X = Y) / 2 for a run X of one algorithm and a run Y of
  another, averaged over tasks (the Mann-Whitney U statistic over n m), with a bootstrap CI.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np


def _as_matrix(scores: np.ndarray) -> np.ndarray:
    x = np.asarray(scores, dtype=np.float64)
    if x.ndim == 1:
        x = x[:, None]
    if x.ndim != 2 or x.shape[0] < 1:
        raise ValueError(f"scores must be (runs,) or (runs, tasks) with at least one run, got shape {x.shape}")
    return x


def iqm(scores: np.ndarray) -> float:
    """Interquartile mean over all runs and tasks: drop the lowest and highest 25% (scipy's
    `trim_mean(x, 0.25)`), average the rest."""
    x = np.sort(_as_matrix(scores).reshape(-1))
    cut = int(0.25 * x.size)
    return float(x[cut : x.size - cut].mean())


def stratified_bootstrap_ci(
    scores: np.ndarray,
    statistic: Callable[[np.ndarray], float] = iqm,
    reps: int = 2000,
    confidence: float = 0.95,
    seed: int = 0,
) -> tuple[float, float, float]:
    """(point estimate, low, high) of `statistic` over a (runs, tasks) score matrix."""
    x = _as_matrix(scores)
    rng = np.random.default_rng(seed)
    n, tasks = x.shape
    draws = rng.integers(0, n, size=(reps, n, tasks))
    resampled = np.take_along_axis(x[None, :, :].repeat(reps, axis=0), draws, axis=1)
    values = np.array([statistic(r) for r in resampled])
    alpha = (1.0 - confidence) / 2
    return float(statistic(x)), float(np.quantile(values, alpha)), float(np.quantile(values, 1 - alpha))


def _prob_improvement(x: np.ndarray, y: np.ndarray) -> float:
    per_task = []
    for t in range(x.shape[1]):
        a, b = x[:, t][:, None], y[:, t][None, :]
        per_task.append(float(np.mean((a > b) + 0.5 * (a == b))))
    return float(np.mean(per_task))


def probability_of_improvement(
    x: np.ndarray, y: np.ndarray, reps: int = 2000, confidence: float = 0.95, seed: int = 0
) -> tuple[float, float, float]:
    """(P(X > Y), low, high): X and Y are (runs, tasks) matrices of two algorithms on the same tasks."""
    x, y = _as_matrix(x), _as_matrix(y)
    if x.shape[1] != y.shape[1]:
        raise ValueError(f"x and y must cover the same tasks, got {x.shape[1]} and {y.shape[1]} columns")
    rng = np.random.default_rng(seed)
    values = []
    for _ in range(reps):
        xi = np.take_along_axis(x, rng.integers(0, x.shape[0], size=x.shape), axis=0)
        yi = np.take_along_axis(y, rng.integers(0, y.shape[0], size=y.shape), axis=0)
        values.append(_prob_improvement(xi, yi))
    alpha = (1.0 - confidence) / 2
    return _prob_improvement(x, y), float(np.quantile(values, alpha)), float(np.quantile(values, 1 - alpha))


def mean_ci(curves: np.ndarray, confidence: float = 0.95) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Mean across seeds (rows) of learning curves and a normal-approximation band
    (mean +- z * standard error; z = 1.96 at 95%)."""
    c = np.asarray(curves, dtype=np.float64)
    z = {0.9: 1.645, 0.95: 1.96, 0.99: 2.576}.get(confidence)
    if z is None:
        raise ValueError(f"confidence must be 0.9, 0.95 or 0.99, got {confidence}")
    mean = c.mean(axis=0)
    se = c.std(axis=0, ddof=1) / np.sqrt(c.shape[0]) if c.shape[0] > 1 else np.zeros_like(mean)
    return mean, mean - z * se, mean + z * se


def smooth(values: np.ndarray, window: int) -> np.ndarray:
    """Trailing moving average along the last axis (the first points average what exists)."""
    v = np.asarray(values, dtype=np.float64)
    if window <= 1:
        return v
    c = np.cumsum(v, axis=-1)
    out = np.empty_like(v)
    out[..., :window] = c[..., :window] / np.arange(1, min(window, v.shape[-1]) + 1)
    if v.shape[-1] > window:
        out[..., window:] = (c[..., window:] - c[..., :-window]) / window
    return out
