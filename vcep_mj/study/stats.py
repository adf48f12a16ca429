"""Aggregate statistics across seeds, after rliable (Agarwal et al. 2021).

- `iqm`: interquartile mean, the mean of the middle 50% of runs (robust to outlier seeds).
- `stratified_bootstrap_ci`: a percentile confidence interval of a statistic, resampling runs with
  replacement within each task (column) independently.
- `probability_of_improvement`: P(X > Y) + P(X = Y) / 2 for a run X of one algorithm and a run Y of
  another, averaged over tasks (the Mann-Whitney U statistic over n m), with a bootstrap CI.
- `wilson_interval`: the score interval of a proportion, for the rate of seeds that never learn.
"""

from __future__ import annotations

import math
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


def mean_score(scores: np.ndarray) -> float:
    """The plain mean over all runs and tasks, the statistic reports give beside the IQM: unlike the
    IQM it counts every lost seed and failed layout."""
    return float(_as_matrix(scores).mean())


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


# Two-sided 95% quantiles of Student's t for 1..30 degrees of freedom (then the normal 1.96).
_T95 = (12.706, 4.303, 3.182, 2.776, 2.571, 2.447, 2.365, 2.306, 2.262, 2.228, 2.201, 2.179, 2.160, 2.145,
        2.131, 2.120, 2.110, 2.101, 2.093, 2.086, 2.080, 2.074, 2.069, 2.064, 2.060, 2.056, 2.052, 2.048,
        2.045, 2.042)  # fmt: skip


def t95(dof: int) -> float:
    return _T95[dof - 1] if dof <= len(_T95) else 1.96


def mean_ci(curves: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Mean across seeds (rows) of learning curves and its 95% confidence band, mean +- t * standard
    error with Student's t for n - 1 degrees of freedom (few seeds: a wide band, as it should be).
    One seed: no band."""
    c = np.asarray(curves, dtype=np.float64)
    mean = c.mean(axis=0)
    n = c.shape[0]
    if n < 2:
        return mean, mean.copy(), mean.copy()
    half = t95(n - 1) * c.std(axis=0, ddof=1) / np.sqrt(n)
    return mean, mean - half, mean + half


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


def wilson_interval(successes: int, n: int, z: float = 1.96) -> tuple[float, float]:
    """95% Wilson score interval (low, high) of a proportion `successes / n` (Wilson 1927): unlike
    the normal interval it stays inside [0, 1] and is not empty at 0 of n, which is what a rate
    of failed seeds over a handful of seeds needs (0 of 5 still allows up to 0.43)."""
    if n < 1 or not 0 <= successes <= n:
        raise ValueError(f"need 0 <= successes <= n and n >= 1, got {successes} of {n}")
    p = successes / n
    centre = (p + z * z / (2 * n)) / (1 + z * z / n)
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / (1 + z * z / n)
    return max(0.0, centre - half), min(1.0, centre + half)
