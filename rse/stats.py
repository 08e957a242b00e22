"""The intervals the book draws: a Student-t interval of a mean over seeds (every
decision on seeds: the claims, a baseline's level, whether an agent learned, and the
curves' bands; it keeps its coverage at 5 seeds, where a percentile bootstrap is too
narrow), and a percentile bootstrap for means over episodes (tens of them: the reward
checks)."""

from __future__ import annotations

import numpy as np
from scipy import stats


def bootstrap_mean(
    values: np.ndarray, confidence: float = 0.95, resamples: int = 2000, seed: int = 0
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The mean over axis 0 and a percentile bootstrap interval of it, resampling the
    rows (seeds, episodes): the interval stays within the range the rows span.

    Args:
        values: ``(n, *shape)``.

    Returns:
        ``(mean, low, high)``, each ``shape``; ``low == high == mean`` for one row.
    """
    values = np.asarray(values, dtype=np.float64)
    mean = values.mean(0)
    n = values.shape[0]
    if n < 2:
        return mean, np.copy(mean), np.copy(mean)
    rng = np.random.default_rng(seed)
    means = values[rng.integers(0, n, (resamples, n))].mean(1)  # (resamples, *shape)
    tail = 50 * (1 - confidence)
    low, high = np.percentile(means, [tail, 100 - tail], axis=0)
    return mean, low, high


def bootstrap_interval(values: np.ndarray, seed: int = 0, n: int = 2000) -> tuple[float, float]:
    """95% percentile bootstrap interval of the mean of ``values`` ``(n_values,)``."""
    _, low, high = bootstrap_mean(values, resamples=n, seed=seed)
    return float(low), float(high)


def mean_interval(values: np.ndarray, confidence: float = 0.95) -> tuple[np.ndarray, np.ndarray]:
    """Mean over seeds and the half-width of its Student-t interval.

    Args:
        values: ``(n_seeds, n_points)``.

    Returns:
        ``(mean, half_width)``, each ``(n_points,)``; the half-width is 0 for one seed.
    """
    values = np.asarray(values, dtype=np.float64)
    mean = values.mean(0)
    n = values.shape[0]
    if n < 2:
        return mean, np.zeros_like(mean)
    sem = values.std(0, ddof=1) / np.sqrt(n)
    return mean, sem * stats.t.ppf(0.5 + confidence / 2, n - 1)


def seed_interval(values: np.ndarray, confidence: float = 0.95) -> tuple[float, float]:
    """The Student-t interval ``(low, high)`` of the mean of ``values`` ``(n_seeds,)``
    (:func:`mean_interval`): what every decision on seeds reads."""
    mean, half = mean_interval(np.asarray(values, dtype=np.float64)[:, None], confidence)
    return float(mean[0] - half[0]), float(mean[0] + half[0])


def probability_of_improvement(a: np.ndarray, b: np.ndarray) -> float:
    """P(X > Y), X a seed's value of ``a`` ``(n,)`` and Y one of ``b`` ``(m,)``, over
    every pair of seeds, a tie counting half: the probability of improvement that
    rliable reports beside a difference (Agarwal et al. 2021, *Deep Reinforcement
    Learning at the Edge of the Statistical Precipice*, §4)."""
    a = np.asarray(a, dtype=np.float64)[:, None]
    b = np.asarray(b, dtype=np.float64)[None, :]
    if a.size == 0 or b.size == 0:
        raise ValueError("probability_of_improvement needs a value on each side")
    return float(((a > b) + 0.5 * (a == b)).mean())
