"""The statistics of paired batches (``flowtrack compare`` and ``flowtrack ablate``).

A percentile-bootstrap interval of a mean with a fixed generator seed (the same numbers every
time) and the two-sided Wilcoxon signed-rank p-value of paired differences (``scipy.stats.wilcoxon``).
"""

from __future__ import annotations

import warnings

import numpy as np

CONFIDENCE = 0.95
BOOTSTRAP_RESAMPLES = 10_000
#: Fixed, so that a comparison gives the same interval every time it is run.
BOOTSTRAP_SEED = 20_240_601


def bootstrap_ci(diffs: np.ndarray, confidence: float = CONFIDENCE, resamples: int = BOOTSTRAP_RESAMPLES,
                 seed: int = BOOTSTRAP_SEED) -> tuple[float, float]:
    """Percentile bootstrap interval of the mean of ``diffs`` (n,), resampling pairs; deterministic."""
    rng = np.random.default_rng(seed)
    idx = rng.integers(0, diffs.size, size=(resamples, diffs.size))
    means = diffs[idx].mean(axis=1)
    tail = 100.0 * (1.0 - confidence) / 2.0
    return float(np.percentile(means, tail)), float(np.percentile(means, 100.0 - tail))


def wilcoxon_p(diffs: np.ndarray) -> float:
    """Two-sided Wilcoxon signed-rank p-value of paired differences; 1 when all are zero."""
    if not np.any(diffs != 0.0):
        return 1.0
    from scipy.stats import wilcoxon

    with warnings.catch_warnings():
        # scipy warns when it falls back from the exact to the normal distribution (ties, zeros).
        warnings.simplefilter("ignore")
        return float(wilcoxon(diffs).pvalue)
