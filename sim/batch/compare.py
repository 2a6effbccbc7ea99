"""``flowtrack compare BASE NEW``: did a change make the batch's runs worse?  A regression gate.

Rows of two batch directories are paired by scenario, model, seed and grid point (the same run
flown before and after the change: common random numbers, so the paired difference is the effect
of the change).  Per scenario (and model) and metric it reports the mean paired difference
``new - base``, a 95 % bootstrap interval of that mean (resampled pairs, fixed seed: the same
numbers every time) and the two-sided Wilcoxon signed-rank p-value (``scipy.stats.wilcoxon``;
p = 1 when every difference is zero).

Each metric gets one verdict with its evidence (flowtrack.sim.batch.verdicts): *regressed* or
*improved* (Wilcoxon p below ``--alpha`` and the mean difference beyond the metric's tolerance,
:data:`METRICS`), *equivalent* (the ``1 - alpha`` t-interval of the mean difference inside
±tolerance), *inconclusive* (neither; the line says why and about how many pairs would settle it),
*unchanged* (every difference exactly zero) or *unpaired* (only one batch has the metric).  A
scenario is *regressed* when a metric regressed, a paired run collides that did not in the base,
or a run that completed in the base no longer completes; otherwise *inconclusive* when a metric is;
otherwise *improved* when a metric improved, a base collision is gone or a base failure completes;
otherwise *equivalent*, or *unchanged* when every metric is.

The gate fails (exit 1) on a new collision, a run that no longer completes, a gate metric (minimum
clearance, standoff error RMS) that regressed, and a gate metric that is inconclusive with every
pair worse by more than the tolerance (the consistent-regression rule: with n pairs a false alarm
at most 2**-n under a symmetric null; docs/batch.md).  ``--strict`` also fails on any inconclusive
gate metric.  Exit 2: a directory without readable results, no pair in common, fewer pairs than
``--min-pairs``, an ``--alpha`` outside (0, 0.5).

The tracking errors (standoff, height, settle time) are compared on the pairs where neither run
collided (the count left out is reported): a base that tracked well by flying through an
obstacle is no standard for a planner that flies around it.

Values a run did not report (None in the row: no obstacle present, never settled, the run raised)
are never averaged: a pair enters a metric's statistics only when both runs have a value, and the
pairs where only one side has a value are counted per metric (``missing_base``, ``missing_new``).
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import Enum
from pathlib import Path

import numpy as np

from flowtrack.sim.batch.rows import RESULTS_FILE, ResultRow, read_rows

# Re-exported: flowtrack.sim.batch.compare.bootstrap_ci etc. were defined here first.
from flowtrack.sim.batch.stats import (  # noqa: F401
    BOOTSTRAP_RESAMPLES,
    BOOTSTRAP_SEED,
    CONFIDENCE,
    bootstrap_ci,
    min_wilcoxon_pairs,
    wilcoxon_p,
)
from flowtrack.sim.batch.verdicts import Verdict, judge


class Direction(Enum):
    HIGHER_IS_BETTER = "higher"
    LOWER_IS_BETTER = "lower"


@dataclass(frozen=True, slots=True)
class MetricRule:
    """How a metric is judged: which way is better, how big a change counts, whether it gates.

    A mean difference counts when it exceeds ``max(abs_tol, rel_tol * |mean of the base|)``.
    ``collision_free`` metrics (the tracking errors) are compared on the pairs where neither run
    collided: a run that tracked well by flying through an obstacle is no baseline to hold a
    planner to, and a new collision fails the gate by itself.
    """

    name: str
    direction: Direction
    abs_tol: float
    rel_tol: float
    gate: bool
    collision_free: bool = False


#: The compared metrics.  Tolerances: 1 m of clearance is below what a planner change that matters
#: moves (and above the point-mass run-to-run jitter of a code refactor, which is 0); 5 % of the
#: standoff, height error and settle time is the smallest change worth a second look.
METRICS: tuple[MetricRule, ...] = (
    MetricRule("min_clearance_m", Direction.HIGHER_IS_BETTER, 1.0, 0.0, gate=True),
    MetricRule("collisions", Direction.LOWER_IS_BETTER, 0.0, 0.0, gate=False),
    MetricRule("standoff_error_rms_m", Direction.LOWER_IS_BETTER, 0.0, 0.05, gate=True, collision_free=True),
    MetricRule("standoff_error_max_m", Direction.LOWER_IS_BETTER, 0.0, 0.05, gate=False, collision_free=True),
    MetricRule("height_error_rms_m", Direction.LOWER_IS_BETTER, 0.0, 0.05, gate=False, collision_free=True),
    MetricRule("settle_time_s", Direction.LOWER_IS_BETTER, 0.0, 0.05, gate=False, collision_free=True),
)

DEFAULT_ALPHA = 0.05
#: Below this many non-zero differences a two-sided Wilcoxon test cannot reach p < 0.05.
MIN_PAIRS_FOR_WILCOXON = min_wilcoxon_pairs(DEFAULT_ALPHA)


class CompareError(ValueError):
    """Input that cannot be compared (the message is one line for the user; exit 2)."""


PairKey = tuple[str, str, int, tuple[tuple[str, str], ...]]


def pair_key(row: ResultRow) -> PairKey:
    """What makes two rows the same run: scenario, model, seed and grid point."""
    return (row.scenario, row.model, row.seed, row.grid)


@dataclass(frozen=True, slots=True)
class Pair:
    base: ResultRow
    new: ResultRow


@dataclass(frozen=True, slots=True)
class MetricComparison:
    """One metric of one scenario over its pairs (differences are ``new - base``)."""

    scenario: str
    model: str
    metric: str
    direction: Direction
    pairs: int
    excluded_for_collision: int
    missing_base: int
    missing_new: int
    mean_base: float | None
    mean_new: float | None
    mean_diff: float | None
    ci_low: float | None
    ci_high: float | None
    p_value: float | None
    tolerance: float
    verdict: Verdict
    why: str = ""
    every_pair_worse: bool = False
    pairs_needed: int | None = None


@dataclass(frozen=True, slots=True)
class ScenarioComparison:
    scenario: str
    model: str
    pairs: int
    verdict: Verdict
    metrics: tuple[MetricComparison, ...]
    new_collisions: tuple[str, ...]
    removed_collisions: tuple[str, ...]
    new_failures: tuple[str, ...]
    fixed_failures: tuple[str, ...]
    reasons: tuple[str, ...]
    pair_rows: tuple[Pair, ...] = ()

    @property
    def planners(self) -> str:
        """The planner kinds of the pairs: ``lgvf-ifds``, or ``lgvf-ifds -> my-planner`` when base
        and new flew different kinds (``?`` for rows of a file from before the planner column)."""
        base = ", ".join(sorted({p.base.planner_label for p in self.pair_rows})) or "?"
        new = ", ".join(sorted({p.new.planner_label for p in self.pair_rows})) or "?"
        return base if base == new else f"{base} -> {new}"

    @property
    def label(self) -> str:
        """``scenario (model, planners)``: how every output names this scenario's comparison."""
        return f"{self.scenario} ({self.model}, {self.planners})"


@dataclass(frozen=True, slots=True)
class Comparison:
    base_dir: str
    new_dir: str
    alpha: float
    scenarios: tuple[ScenarioComparison, ...]
    only_base: tuple[str, ...]
    only_new: tuple[str, ...]
    gate_failures: tuple[str, ...]
    strict: bool = False
    notes: tuple[str, ...] = ()

    @property
    def passed(self) -> bool:
        return not self.gate_failures


# ----------------------------------------------------------------------------------------------
# Statistics
# ----------------------------------------------------------------------------------------------
# bootstrap_ci and wilcoxon_p: flowtrack.sim.batch.stats (shared with flowtrack ablate).


def _worse_by(rule: MetricRule, mean_diff: float) -> float:
    """How much worse ``new`` is than ``base`` (positive: worse), in the metric's unit."""
    return -mean_diff if rule.direction is Direction.HIGHER_IS_BETTER else mean_diff


def compare_metric(rule: MetricRule, scenario: str, model: str, pairs: list[Pair], alpha: float) -> MetricComparison:
    excluded = 0
    if rule.collision_free:
        kept = [p for p in pairs if not (_collided(p.base) or _collided(p.new))]
        excluded = len(pairs) - len(kept)
        pairs = kept
    base = np.array([p.base.value(rule.name) for p in pairs], dtype=float)
    new = np.array([p.new.value(rule.name) for p in pairs], dtype=float)
    both = np.isfinite(base) & np.isfinite(new)
    missing_base = int(np.sum(~np.isfinite(base) & np.isfinite(new)))
    missing_new = int(np.sum(np.isfinite(base) & ~np.isfinite(new)))
    n = int(both.sum())
    mean_base = float(base[both].mean()) if n else None
    tol = max(rule.abs_tol, rule.rel_tol * abs(mean_base)) if mean_base is not None else rule.abs_tol
    why_none = (
        f"every pair has a collision ({excluded}); {rule.name} is compared on collision-free pairs"
        if excluded and not pairs
        else f"not measured: {rule.name} has no value in any run of either batch"
    )
    j = judge(
        new[both] - base[both],
        higher_is_better=rule.direction is Direction.HIGHER_IS_BETTER,
        tolerance=tol,
        alpha=alpha,
        missing_base=missing_base,
        missing_new=missing_new,
        why_none=why_none,
    )
    return MetricComparison(
        scenario,
        model,
        rule.name,
        rule.direction,
        n,
        excluded,
        missing_base,
        missing_new,
        mean_base,
        float(new[both].mean()) if n else None,
        j.mean_diff,
        j.ci_low,
        j.ci_high,
        j.p_value,
        tol,
        j.verdict,
        j.why,
        j.every_pair_worse,
        j.pairs_needed,
    )


def _collided(row: ResultRow) -> bool:
    return row.collisions is not None and row.collisions > 0


def compare_scenario(scenario: str, model: str, pairs: list[Pair], alpha: float) -> ScenarioComparison:
    metrics = tuple(compare_metric(rule, scenario, model, pairs, alpha) for rule in METRICS)
    new_coll = tuple(p.new.run_id for p in pairs if _collided(p.new) and not _collided(p.base))
    gone_coll = tuple(p.new.run_id for p in pairs if _collided(p.base) and p.new.collisions == 0)
    new_fail = tuple(p.new.run_id for p in pairs if p.base.completed and not p.new.completed)
    fixed = tuple(p.new.run_id for p in pairs if not p.base.completed and p.new.completed)
    regressed = [m for m in metrics if m.verdict is Verdict.REGRESSED]
    improved = [m for m in metrics if m.verdict is Verdict.IMPROVED]
    # A metric without a single pair (every pair collided, or no run has it) is reported, but no evidence.
    inconclusive = [m for m in metrics if m.verdict is Verdict.INCONCLUSIVE and m.pairs]
    reasons = []
    if new_coll:
        reasons.append(f"{len(new_coll)} paired runs collide that did not in the base")
    if new_fail:
        reasons.append(f"{len(new_fail)} runs that completed in the base no longer complete")
    reasons += [
        f"{m.metric} regressed: mean {m.mean_base:.4g} -> {m.mean_new:.4g} (p = {m.p_value:.3g})" for m in regressed
    ]
    if reasons:
        verdict = Verdict.REGRESSED
    elif inconclusive:
        verdict = Verdict.INCONCLUSIVE
        reasons += [
            f"{m.metric} inconclusive" + (" (worse on every pair)" if m.every_pair_worse else "") for m in inconclusive
        ]
    elif improved or gone_coll or fixed:
        verdict = Verdict.IMPROVED
    elif all(m.verdict in (Verdict.UNCHANGED, Verdict.UNPAIRED) or not m.pairs for m in metrics):
        verdict = Verdict.UNCHANGED
    else:
        verdict = Verdict.EQUIVALENT
    if verdict is not Verdict.REGRESSED:
        if gone_coll:
            reasons.append(f"{len(gone_coll)} base collisions are gone")
        if fixed:
            reasons.append(f"{len(fixed)} runs that failed in the base complete")
        reasons += [
            f"{m.metric} improved: mean {m.mean_base:.4g} -> {m.mean_new:.4g} (p = {m.p_value:.3g})" for m in improved
        ]
    return ScenarioComparison(
        scenario,
        model,
        len(pairs),
        verdict,
        metrics,
        new_coll,
        gone_coll,
        new_fail,
        fixed,
        tuple(reasons),
        tuple(pairs),
    )


def read_batch(batch_dir: Path) -> tuple[list[ResultRow], str | None]:
    """The rows of a batch directory, and a note when its last row is torn (no line end: a batch
    killed mid-write), which is left out: the rows before it are read."""
    path = batch_dir / RESULTS_FILE
    rows = read_rows(path)
    if not rows:
        raise CompareError(f"{path}: no results (is this a batch directory?)")
    note = None
    with open(path, "rb") as fh:
        fh.seek(0, 2)
        size = fh.tell()
        fh.seek(max(0, size - 1))
        if size and fh.read(1) != b"\n":
            note = f"{path}: the last row is torn (no line end); read up to its last complete row ({len(rows)} rows)"
    return rows, note


def gate_failures(sc: ScenarioComparison, strict: bool) -> list[str]:
    """Why ``sc`` fails the gate (empty: it passes); see the module docstring."""
    label = sc.label
    out = [f"{label}: new collision in {rid}" for rid in sc.new_collisions]
    out += [f"{label}: {rid} no longer completes" for rid in sc.new_failures]
    rules = {r.name: r for r in METRICS}
    for m in sc.metrics:
        if not rules[m.metric].gate:
            continue
        if m.verdict is Verdict.REGRESSED:
            out.append(
                f"{label}: {m.metric} regressed beyond {m.tolerance:.3g} (mean {m.mean_base:.4g} -> "
                f"{m.mean_new:.4g}, p = {m.p_value:.3g})"
            )
        elif m.verdict is Verdict.INCONCLUSIVE and m.every_pair_worse:
            out.append(
                f"{label}: {m.metric} worse by more than {m.tolerance:.3g} on every one of {m.pairs} pairs "
                f"(consistent-regression rule; mean {m.mean_base:.4g} -> {m.mean_new:.4g}; about {m.pairs_needed} "
                f"pairs would reach alpha)"
            )
        elif m.verdict is Verdict.INCONCLUSIVE and strict:
            out.append(f"{label}: {m.metric} inconclusive (--strict): {m.why}")
    return out


def compare_batches(
    base_dir: str | Path, new_dir: str | Path, alpha: float = DEFAULT_ALPHA, *, strict: bool = False, min_pairs: int = 1
) -> Comparison:
    """Pair the rows of two batch directories and judge every scenario (see the module docstring).

    Raises :class:`CompareError` for input that cannot be judged (no results, no pair in common,
    a scenario with fewer than ``min_pairs`` pairs).
    """
    (base_rows, base_note), (new_rows, new_note) = read_batch(Path(base_dir)), read_batch(Path(new_dir))
    notes = tuple(n for n in (base_note, new_note) if n)
    return compare_rows(
        base_rows, new_rows, str(base_dir), str(new_dir), alpha, strict=strict, min_pairs=min_pairs, notes=notes
    )


def compare_rows(
    base_rows: list[ResultRow],
    new_rows: list[ResultRow],
    base_label: str,
    new_label: str,
    alpha: float = DEFAULT_ALPHA,
    *,
    strict: bool = False,
    min_pairs: int = 1,
    notes: tuple[str, ...] = (),
) -> Comparison:
    """:func:`compare_batches` on rows already read (the pytest plugin's flights, for one)."""
    base_dir, new_dir = base_label, new_label
    base_by = {pair_key(r): r for r in base_rows}
    new_by = {pair_key(r): r for r in new_rows}
    groups: dict[tuple[str, str], list[Pair]] = {}
    for r in sorted(new_rows, key=lambda r: r.index):
        b = base_by.get(pair_key(r))
        if b is not None:
            groups.setdefault((r.scenario, r.model), []).append(Pair(b, r))
    if not groups:
        raise CompareError(
            f"{base_dir} and {new_dir} have no run in common (pairs need the same scenario, model, seed and grid point)"
        )
    few = [f"{s} ({m}) has {len(p)}" for (s, m), p in sorted(groups.items()) if len(p) < min_pairs]
    if few:
        raise CompareError(f"--min-pairs {min_pairs}: refusing to judge: {', '.join(few)} pairs")
    only_base = tuple(r.run_id for r in sorted(base_rows, key=lambda r: r.index) if pair_key(r) not in new_by)
    only_new = tuple(r.run_id for r in sorted(new_rows, key=lambda r: r.index) if pair_key(r) not in base_by)
    scenarios = tuple(compare_scenario(s, m, pairs, alpha) for (s, m), pairs in sorted(groups.items()))
    gate = [g for sc in scenarios for g in gate_failures(sc, strict)]
    return Comparison(base_dir, new_dir, alpha, scenarios, only_base, only_new, tuple(gate), strict, notes)
