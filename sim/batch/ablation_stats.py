"""The numbers of ``flowtrack ablate``: its metrics, means with bootstrap intervals, paired tests
with their verdicts, and the per-mode row type (flowtrack.sim.batch.ablation flies, ablation_tables
writes)."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from flowtrack.sim.batch.stats import bootstrap_ci, wilcoxon_p
from flowtrack.sim.batch.verdicts import Judgement, judge

#: The significance level of the paired verdicts (flowtrack compare's default).
ALPHA = 0.05
POOLED = "all scenarios"


@dataclass(frozen=True, slots=True)
class Metric:
    """A column of the ablation, and how a paired difference of it is judged (flowtrack compare's
    tolerances: 1 m of clearance, 5 % of the second mode's mean for the rest, any change of the
    collision count)."""

    key: str  # results.csv column
    label: str  # Markdown header
    digits: int
    in_table: bool = True
    higher_is_better: bool = False
    abs_tol: float = 0.0
    rel_tol: float = 0.05


METRICS: tuple[Metric, ...] = (
    Metric("standoff_error_rms_settled_m", "settled standoff RMS m", 2),
    # The contract's RMS from [expect] settle_s (every run, settled or not; the oracle's measure).
    Metric("standoff_error_rms_m", "standoff RMS after settle_s m", 1),
    Metric("min_clearance_m", "min clearance m", 1, higher_is_better=True, abs_tol=1.0, rel_tol=0.0),
    Metric("collisions", "collisions per run", 2, rel_tol=0.0),
    Metric("settle_time_s", "settle time s", 1),
    Metric("planner_ms_mean", "planner ms mean", 2),
    Metric("planner_ms_max", "planner ms max", 1),
)
#: Metrics measured only on runs that settled (NaN otherwise).
SETTLED_ONLY = frozenset({"standoff_error_rms_settled_m", "settle_time_s"})


# ----------------------------------------------------------------------------------------------
# Statistics
# ----------------------------------------------------------------------------------------------
@dataclass(frozen=True, slots=True)
class Estimate:
    """The mean of ``n`` values with its percentile-bootstrap interval (NaN when n = 0)."""

    n: int
    mean: float
    lo: float
    hi: float


def estimate(values: np.ndarray) -> Estimate:
    """Mean and 95 % percentile-bootstrap interval of the finite entries of ``values``."""
    x = np.asarray(values, dtype=float)
    x = x[np.isfinite(x)]
    if x.size == 0:
        return Estimate(0, math.nan, math.nan, math.nan)
    lo, hi = bootstrap_ci(x)
    return Estimate(int(x.size), float(x.mean()), lo, hi)


@dataclass(frozen=True, slots=True)
class PairedTest:
    """``first`` against ``second`` on one metric over the pairs where both values are finite.

    ``diff`` is the mean of first − second with its interval; ``p`` the two-sided Wilcoxon
    signed-rank p-value (1 when every difference is zero: ``all_zero``; NaN without pairs);
    ``judgement`` the verdict on first against second (flowtrack.sim.batch.verdicts).
    """

    scenario: str
    first: str
    second: str
    metric: str
    pairs: int
    diff: Estimate
    p: float
    all_zero: bool
    judgement: Judgement | None = None


def paired_test(scenario: str, first: str, second: str, metric: str, a: np.ndarray, b: np.ndarray) -> PairedTest:
    """Paired comparison of ``a`` (first mode) and ``b`` (second), entries paired by position; the
    verdict treats ``b`` as the base, with the tolerance of ``metric`` (:data:`METRICS`)."""
    a = np.asarray(a, dtype=float)
    b = np.asarray(b, dtype=float)
    both = np.isfinite(a) & np.isfinite(b)
    d = a[both] - b[both]
    rule = next((m for m in METRICS if m.key == metric), Metric(metric, metric, 2))
    tol = max(rule.abs_tol, rule.rel_tol * abs(float(b[both].mean()))) if d.size else rule.abs_tol
    j = judge(
        d,
        higher_is_better=rule.higher_is_better,
        tolerance=tol,
        alpha=ALPHA,
        missing_base=int(np.sum(np.isfinite(a) & ~np.isfinite(b))),
        missing_new=int(np.sum(~np.isfinite(a) & np.isfinite(b))),
        why_none="no pair has this metric",
    )
    if d.size == 0:
        return PairedTest(scenario, first, second, metric, 0, estimate(d), math.nan, False, j)
    all_zero = not np.any(d != 0.0)
    return PairedTest(scenario, first, second, metric, int(d.size), estimate(d), wilcoxon_p(d), all_zero, j)


# ----------------------------------------------------------------------------------------------
# The summary
# ----------------------------------------------------------------------------------------------
@dataclass(frozen=True, slots=True)
class AblationRow:
    """One scenario (or :data:`POOLED`) in one mode: counts and a mean with interval per metric."""

    scenario: str
    mode: str
    runs: int
    errors: int  # runs that raised: no metrics, counted here and nowhere else
    aborted: int  # runs that ended early (stall, departure, ...): their metrics count
    unsettled: int  # runs with metrics that never settled
    runs_with_collision: int
    worst_min_clearance_m: float
    estimates: dict[str, Estimate]
    oracle_m: float = math.nan  # the clairvoyant point-mass oracle's settled standoff RMS (flowtrack oracle)

    @property
    def measured(self) -> int:
        """Runs that have metrics (all but the ones that raised)."""
        return self.runs - self.errors

    @property
    def standoff_over_oracle(self) -> float:
        """Mean standoff RMS after settle_s over the oracle's (the same measure); NaN without an oracle."""
        return self.estimates["standoff_error_rms_m"].mean / self.oracle_m if self.oracle_m > 0.0 else math.nan
