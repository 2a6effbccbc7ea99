"""The verdict on one metric over paired runs: what the evidence shows at its sample size.

``judge`` takes the paired differences ``new - base`` of one metric, which way is better, the
metric's tolerance and the significance level, and gives one of:

- *unchanged*: every difference is exactly zero (nothing else earns this word);
- *regressed* / *improved*: the two-sided Wilcoxon signed-rank p-value is below alpha and the mean
  difference is worse / better than the tolerance;
- *equivalent*: the ``1 - alpha`` Student-t interval of the mean difference lies inside
  ``[-tolerance, +tolerance]`` (two one-sided tests at alpha / 2 each);
- *inconclusive*: none of these.  The reason says why (too few pairs for the Wilcoxon test to reach
  alpha, a p-value at or above alpha, an interval that crosses the tolerance), whether every pair is
  worse (or better) by more than the tolerance, and about how many pairs an effect of the observed
  size and spread would need;
- *unpaired*: no pair has the metric on both sides, but one batch has it.

The consistent-regression rule (``Judgement.every_pair_worse``): every one of the n differences
is worse than the tolerance.  Under a null of no effect whose differences are symmetric about zero
(each sign equally likely, independently of the others), the chance that all n point the worse way
is 2**-n; being beyond the tolerance too can only lower it.  So a gate that fails on it raises a
false alarm with probability at most 2**-n (docs/batch.md).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import Enum
from typing import TypedDict

import numpy as np

from flowtrack.sim.batch.stats import min_wilcoxon_pairs, pairs_needed, t_interval, wilcoxon_p


class Verdict(Enum):
    REGRESSED = "regressed"
    IMPROVED = "improved"
    EQUIVALENT = "equivalent"
    INCONCLUSIVE = "inconclusive"
    UNCHANGED = "unchanged"
    UNPAIRED = "unpaired"


@dataclass(frozen=True, slots=True)
class Judgement:
    """A verdict with its evidence: ``why`` is one line for a table cell."""

    verdict: Verdict
    why: str
    pairs: int
    mean_diff: float | None = None
    ci_low: float | None = None  # the 1 - alpha Student-t interval of the mean difference
    ci_high: float | None = None
    p_value: float | None = None
    every_pair_worse: bool = False
    pairs_needed: int | None = None


class _Evidence(TypedDict):
    """The keyword arguments of :class:`Judgement` that every tested verdict shares."""

    pairs: int
    mean_diff: float
    ci_low: float | None
    ci_high: float | None
    p_value: float
    every_pair_worse: bool


def _fmt(x: float) -> str:
    return f"{x:.4g}"


def judge(
    diffs: np.ndarray,
    *,
    higher_is_better: bool,
    tolerance: float,
    alpha: float,
    missing_base: int = 0,
    missing_new: int = 0,
    why_none: str = "",
) -> Judgement:
    """The verdict on paired differences ``new - base`` (finite entries; see the module docstring).

    ``missing_base`` / ``missing_new``: pairs where only one side has a value (for *unpaired*);
    ``why_none``: what to say when there is no pair and no value on either side.
    """
    d = np.asarray(diffs, dtype=float)
    n = int(d.size)
    tol = _fmt(tolerance)
    if n == 0:
        if missing_base or missing_new:
            side = "new" if missing_base else "base"
            return Judgement(
                Verdict.UNPAIRED,
                f"only the {side} batch has this metric ({missing_base + missing_new} runs); no pair to compare",
                0,
            )
        return Judgement(Verdict.INCONCLUSIVE, f"0 pairs: {why_none or 'no pair has this metric'}", 0)
    mean = float(d.mean())
    if not np.any(d != 0.0):
        return Judgement(Verdict.UNCHANGED, f"all {n} differences are exactly 0", n, 0.0, 0.0, 0.0, 1.0)
    sign = -1.0 if higher_is_better else 1.0
    worse = sign * d  # positive: new is worse
    mean_worse = sign * mean
    p = wilcoxon_p(d)
    lo, hi = t_interval(d, 1.0 - alpha) if n >= 2 else (-math.inf, math.inf)
    every_worse = bool(np.all(worse > tolerance))
    every_better = bool(np.all(-worse > tolerance))
    interval = f"{100 * (1 - alpha):g} % t-interval [{_fmt(lo)}, {_fmt(hi)}]"
    common = _Evidence(
        pairs=n,
        mean_diff=mean,
        ci_low=lo if n >= 2 else None,
        ci_high=hi if n >= 2 else None,
        p_value=p,
        every_pair_worse=every_worse,
    )
    if p < alpha and abs(mean) > tolerance:
        verdict = Verdict.REGRESSED if mean_worse > 0 else Verdict.IMPROVED
        return Judgement(verdict, f"p = {p:.3g} < α = {alpha:g}, mean {_fmt(mean)} beyond ±{tol}", **common)
    if n >= 2 and -tolerance < lo and hi < tolerance:
        return Judgement(Verdict.EQUIVALENT, f"{n} pairs: {interval} inside ±{tol}", **common)
    floor = min_wilcoxon_pairs(alpha)
    nonzero = int(np.count_nonzero(d))
    reasons = []
    if nonzero < floor:
        reasons.append(f"{n} pairs: Wilcoxon cannot reach α = {alpha:g} below {floor} pairs")
    elif p >= alpha:
        reasons.append(f"{n} pairs: p = {p:.3g} ≥ α = {alpha:g}")
    else:
        reasons.append(f"{n} pairs: p = {p:.3g} but mean {_fmt(mean)} within ±{tol}")
    if every_worse:
        reasons.append("every pair is worse by more than the tolerance")
    elif every_better:
        reasons.append("every pair is better by more than the tolerance")
    reasons.append(f"{interval} not inside ±{tol}" if n >= 2 else "1 pair: no interval")
    sd = float(d.std(ddof=1)) if n >= 2 else 0.0
    needed = pairs_needed(mean, sd, tolerance, alpha)
    goal = f"reach α = {alpha:g}" if abs(mean) > tolerance else f"show equivalence within ±{tol}"
    reasons.append(f"about {needed} pairs would {goal} for an effect of this size")
    return Judgement(Verdict.INCONCLUSIVE, "; ".join(reasons), pairs_needed=needed, **common)
