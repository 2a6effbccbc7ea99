"""The statistics of paired batches (``flowtrack compare`` and ``flowtrack ablate``).

A percentile-bootstrap interval of a mean with a fixed generator seed (the same numbers every
time), the two-sided Wilcoxon signed-rank p-value of paired differences (``scipy.stats.wilcoxon``),
the Student-t interval of a mean, the fewest pairs a Wilcoxon test needs to reach a level at all,
and about how many pairs an effect of a given size and spread needs (flowtrack.sim.batch.verdicts).
"""

from __future__ import annotations

import math
import warnings

import numpy as np

CONFIDENCE = 0.95
BOOTSTRAP_RESAMPLES = 10_000
#: Fixed, so that a comparison gives the same interval every time it is run.
BOOTSTRAP_SEED = 20_240_601
#: The power at which :func:`pairs_needed` sizes a sample.
POWER = 0.8
#: Asymptotic relative efficiency of the Wilcoxon signed-rank test to the t-test (normal data).
WILCOXON_EFFICIENCY = 3.0 / math.pi


def bootstrap_ci(
    diffs: np.ndarray, confidence: float = CONFIDENCE, resamples: int = BOOTSTRAP_RESAMPLES, seed: int = BOOTSTRAP_SEED
) -> tuple[float, float]:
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


def min_wilcoxon_pairs(alpha: float) -> int:
    """The fewest non-zero differences whose two-sided exact Wilcoxon p-value (at best 2 / 2**n,
    every sign alike) can fall below ``alpha``."""
    n = 1
    while 2.0 * 0.5**n >= alpha:
        n += 1
    return n


def t_interval(diffs: np.ndarray, confidence: float) -> tuple[float, float]:
    """Student-t interval of the mean of ``diffs`` (n >= 2); a point when every difference is equal."""
    from scipy.stats import t as student_t

    n = diffs.size
    mean = float(diffs.mean())
    sd = float(diffs.std(ddof=1))
    half = float(student_t.ppf(0.5 + confidence / 2.0, n - 1)) * sd / math.sqrt(n)
    return mean - half, mean + half


def pairs_needed(mean: float, sd: float, tolerance: float, alpha: float) -> int:
    """About how many pairs an effect of this mean and spread needs for a verdict at ``alpha``.

    Beyond the tolerance: the normal-approximation sample size of a two-sided test at ``alpha``
    with :data:`POWER`, ``((z(1 - alpha/2) + z(POWER)) * sd / mean)**2``, divided by the Wilcoxon's
    efficiency 3/pi, and never below :func:`min_wilcoxon_pairs`.  Inside the tolerance: the pairs at
    which the interval ``mean ± z(1 - alpha/2) * sd / sqrt(n)`` fits inside ``±tolerance``.
    """
    from scipy.stats import norm

    floor = min_wilcoxon_pairs(alpha)
    z = float(norm.ppf(1.0 - alpha / 2.0))
    if abs(mean) > tolerance:
        if sd == 0.0:
            return floor
        n = ((z + float(norm.ppf(POWER))) * sd / abs(mean)) ** 2 / WILCOXON_EFFICIENCY
        return max(floor, math.ceil(n))
    room = tolerance - abs(mean)
    if room <= 0.0:
        return floor
    return max(2, math.ceil((z * sd / room) ** 2))
