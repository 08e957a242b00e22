"""The one bootstrap every interval over seeds or episodes uses."""

from __future__ import annotations

import numpy as np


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
