"""``flowtrack compare BASE NEW``: did a change make the batch's runs worse?  A regression gate.

Rows of two batch directories are paired by scenario, model, seed and grid point (the same run
flown before and after the change: common random numbers, so the paired difference is the effect
of the change).  Per scenario (and model) and metric it reports the mean paired difference
``new - base``, a 95 % bootstrap interval of that mean (resampled pairs, fixed seed: the same
numbers every time) and the two-sided Wilcoxon signed-rank p-value (``scipy.stats.wilcoxon``;
p = 1 when every difference is zero).

A metric *regressed* (or *improved*) in a scenario when its p-value is below ``--alpha`` and the
mean difference is worse (better) than the metric's tolerance, :data:`METRICS`.  A scenario is
*regressed* when a metric regressed, a paired run collides that did not in the base, or a run
that completed in the base no longer completes; *improved* when nothing regressed and a metric
improved, a base collision is gone or a base failure completes; *unchanged* otherwise.

Exit status: 1 when the gate fails: a paired run collides that did not in the base, a run that
completed in the base errors or aborts, or a gate metric (minimum clearance, standoff error RMS)
regressed; 0 otherwise; 2 when a directory holds no readable results.  With fewer than 6 pairs
with a non-zero difference the two-sided Wilcoxon p-value cannot go below 0.0625 (2 / 2**5), so
no metric can regress at alpha = 0.05: only new collisions and new failures can fail the gate.

The tracking errors (standoff, height, settle time) are compared on the pairs where neither run
collided (the count left out is reported): a base that tracked well by flying through an
obstacle is no standard for a planner that flies around it.

Values a run did not report (None in the row: no obstacle present, never settled, the run raised)
are never averaged: a pair enters a metric's statistics only when both runs have a value, and the
pairs where only one side has a value are counted per metric (``missing_base``, ``missing_new``).
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from dataclasses import dataclass
from dataclasses import fields as dataclass_fields
from enum import Enum
from pathlib import Path

import numpy as np

from flowtrack.sim.batch.rows import RESULTS_FILE, ResultRow, ResultsError, read_rows
# Re-exported: flowtrack.sim.batch.compare.bootstrap_ci etc. were defined here first.
from flowtrack.sim.batch.stats import BOOTSTRAP_RESAMPLES, BOOTSTRAP_SEED, CONFIDENCE, bootstrap_ci, wilcoxon_p  # noqa: F401


class Direction(Enum):
    HIGHER_IS_BETTER = "higher"
    LOWER_IS_BETTER = "lower"


class Verdict(Enum):
    REGRESSED = "regressed"
    IMPROVED = "improved"
    UNCHANGED = "unchanged"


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
MIN_PAIRS_FOR_WILCOXON = 6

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


@dataclass(frozen=True, slots=True)
class Comparison:
    base_dir: str
    new_dir: str
    alpha: float
    scenarios: tuple[ScenarioComparison, ...]
    only_base: tuple[str, ...]
    only_new: tuple[str, ...]
    gate_failures: tuple[str, ...]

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
    if n == 0:
        return MetricComparison(scenario, model, rule.name, rule.direction, 0, excluded, missing_base, missing_new,
                                None, None, None, None, None, None, rule.abs_tol, Verdict.UNCHANGED)
    d = new[both] - base[both]
    mean_base = float(base[both].mean())
    mean_diff = float(d.mean())
    lo, hi = bootstrap_ci(d)
    p = wilcoxon_p(d)
    tol = max(rule.abs_tol, rule.rel_tol * abs(mean_base))
    worse = _worse_by(rule, mean_diff)
    verdict = Verdict.UNCHANGED
    if p < alpha and worse > tol:
        verdict = Verdict.REGRESSED
    elif p < alpha and -worse > tol:
        verdict = Verdict.IMPROVED
    return MetricComparison(scenario, model, rule.name, rule.direction, n, excluded, missing_base, missing_new, mean_base,
                            float(new[both].mean()), mean_diff, lo, hi, p, tol, verdict)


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
    reasons = []
    if new_coll:
        reasons.append(f"{len(new_coll)} paired runs collide that did not in the base")
    if new_fail:
        reasons.append(f"{len(new_fail)} runs that completed in the base no longer complete")
    reasons += [f"{m.metric} regressed: mean {m.mean_base:.4g} -> {m.mean_new:.4g} (p = {m.p_value:.3g})" for m in regressed]
    if reasons:
        verdict = Verdict.REGRESSED
    elif improved or gone_coll or fixed:
        verdict = Verdict.IMPROVED
        if gone_coll:
            reasons.append(f"{len(gone_coll)} base collisions are gone")
        if fixed:
            reasons.append(f"{len(fixed)} runs that failed in the base complete")
        reasons += [f"{m.metric} improved: mean {m.mean_base:.4g} -> {m.mean_new:.4g} (p = {m.p_value:.3g})"
                    for m in improved]
    else:
        verdict = Verdict.UNCHANGED
    return ScenarioComparison(scenario, model, len(pairs), verdict, metrics, new_coll, gone_coll, new_fail, fixed,
                              tuple(reasons), tuple(pairs))


def _read(batch_dir: Path) -> list[ResultRow]:
    rows = read_rows(batch_dir / RESULTS_FILE)
    if not rows:
        raise FileNotFoundError(f"{batch_dir / RESULTS_FILE}: no results (is this a batch directory?)")
    return rows


def compare_batches(base_dir: str | Path, new_dir: str | Path, alpha: float = DEFAULT_ALPHA) -> Comparison:
    """Pair the rows of two batch directories and judge every scenario (see the module docstring)."""
    base_rows, new_rows = _read(Path(base_dir)), _read(Path(new_dir))
    base_by = {pair_key(r): r for r in base_rows}
    new_by = {pair_key(r): r for r in new_rows}
    groups: dict[tuple[str, str], list[Pair]] = {}
    for r in sorted(new_rows, key=lambda r: r.index):
        b = base_by.get(pair_key(r))
        if b is not None:
            groups.setdefault((r.scenario, r.model), []).append(Pair(b, r))
    only_base = tuple(r.run_id for r in sorted(base_rows, key=lambda r: r.index) if pair_key(r) not in new_by)
    only_new = tuple(r.run_id for r in sorted(new_rows, key=lambda r: r.index) if pair_key(r) not in base_by)
    scenarios = tuple(compare_scenario(s, m, pairs, alpha) for (s, m), pairs in sorted(groups.items()))
    gate = []
    for sc in scenarios:
        label = f"{sc.scenario} ({sc.model})"
        gate += [f"{label}: new collision in {rid}" for rid in sc.new_collisions]
        gate += [f"{label}: {rid} no longer completes" for rid in sc.new_failures]
        rules = {r.name: r for r in METRICS}
        gate += [f"{label}: {m.metric} regressed beyond {m.tolerance:.3g} (mean {m.mean_base:.4g} -> {m.mean_new:.4g}, "
                 f"p = {m.p_value:.3g})" for m in sc.metrics if m.verdict is Verdict.REGRESSED and rules[m.metric].gate]
    return Comparison(str(base_dir), str(new_dir), alpha, scenarios, only_base, only_new, tuple(gate))


# ----------------------------------------------------------------------------------------------
# Output
# ----------------------------------------------------------------------------------------------
def _g(x: float | None, digits: int = 4) -> str:
    return "-" if x is None or not math.isfinite(x) else f"{x:.{digits}g}"


def to_markdown(c: Comparison, plots: dict[str, str]) -> str:
    from flowtrack.sim.batch.report import Heading, Image, Para, Table
    from flowtrack.sim.batch.report import to_markdown as render

    n_pairs = sum(s.pairs for s in c.scenarios)
    blocks: list = [Heading(1, "Batch comparison"),
                    Para(f"Base `{c.base_dir}`, new `{c.new_dir}`: {n_pairs} paired runs in {len(c.scenarios)} "
                         f"scenarios; alpha {c.alpha:g}; differences are new - base."),
                    Heading(2, "Gate: " + ("passed" if c.passed else "FAILED"))]
    if c.gate_failures:
        blocks.append(Table(("why the gate failed",), tuple((g,) for g in c.gate_failures)))
    else:
        blocks.append(Para("No new collision, no run that stopped completing, no significant regression of "
                           "min_clearance_m or standoff_error_rms_m."))
    blocks.append(Heading(2, "Scenarios"))
    blocks.append(Table(("scenario", "model", "pairs", "verdict", "why"),
                        tuple((s.scenario, s.model, str(s.pairs), s.verdict.value, "; ".join(s.reasons) or "-")
                              for s in c.scenarios)))
    blocks.append(Heading(2, "Metrics"))
    blocks.append(Table(
        ("scenario", "metric", "better", "pairs", "mean base", "mean new", "mean diff", "95 % CI", "p (Wilcoxon)",
         "tolerance", "left out: collision", "only base / only new has a value", "verdict"),
        tuple((m.scenario, m.metric, m.direction.value, str(m.pairs), _g(m.mean_base), _g(m.mean_new), _g(m.mean_diff),
               f"[{_g(m.ci_low)}, {_g(m.ci_high)}]", _g(m.p_value, 3), _g(m.tolerance, 3), str(m.excluded_for_collision),
               f"{m.missing_new} / {m.missing_base}", m.verdict.value)
              for s in c.scenarios for m in s.metrics)))
    collisions = [(s.scenario, rid) for s in c.scenarios for rid in s.new_collisions]
    if collisions:
        blocks.append(Heading(2, "New collisions"))
        blocks.append(Table(("scenario", "run"), tuple(collisions)))
    failures = [(s.scenario, rid) for s in c.scenarios for rid in s.new_failures]
    if failures:
        blocks.append(Heading(2, "Runs that no longer complete"))
        blocks.append(Table(("scenario", "run"), tuple(failures)))
    blocks.append(Heading(2, "Unpaired runs"))
    if c.only_base or c.only_new:
        blocks.append(Table(("only in", "run"), tuple([("base", r) for r in c.only_base] + [("new", r) for r in c.only_new])))
    else:
        blocks.append(Para("None: every run of each batch has its pair in the other."))
    if plots:
        blocks.append(Heading(2, "Regressed metrics, run by run"))
    for metric, name in plots.items():
        blocks.append(Heading(3, f"{metric}: new against base, one dot per paired run"))
        blocks.append(Image(name, f"{metric} paired"))
    blocks.append(Para(
        "A metric regresses (improves) when the Wilcoxon p-value is below alpha and the mean difference is worse "
        "(better) than the tolerance: 1 m for min_clearance_m, 5 % of the base mean for the standoff, height and "
        "settle-time errors, any change for collisions. The standoff, height and settle-time errors are compared on "
        "the pairs where neither run collided. With fewer than 6 pairs with a non-zero difference the "
        "two-sided p-value cannot go below 0.0625, so only new collisions and runs that stop completing can fail "
        "the gate."))
    return render(blocks)


def plot_pairs(c: Comparison, metric: str, path: Path) -> None:
    """New against base for every pair of ``metric`` (one colour per scenario), with the diagonal."""
    from flowtrack.sim.batch.report import _plt

    plt = _plt()
    fig, ax = plt.subplots(figsize=(5.2, 5.0), dpi=100)
    lo, hi = math.inf, -math.inf
    for i, sc in enumerate(c.scenarios):
        base = np.array([p.base.value(metric) for p in sc.pair_rows])
        new = np.array([p.new.value(metric) for p in sc.pair_rows])
        ok = np.isfinite(base) & np.isfinite(new)
        if not ok.any():
            continue
        marker = "x" if sc.verdict is Verdict.REGRESSED else "o"
        ax.plot(base[ok], new[ok], marker, color=f"C{i % 10}", label=f"{sc.scenario} ({sc.verdict.value})")
        lo, hi = min(lo, base[ok].min(), new[ok].min()), max(hi, base[ok].max(), new[ok].max())
    if math.isfinite(lo):
        pad = 0.05 * (hi - lo) if hi > lo else 1.0
        ax.plot([lo - pad, hi + pad], [lo - pad, hi + pad], "k--", linewidth=1, label="new = base")
    ax.set_xlabel(f"{metric} (base)")
    ax.set_ylabel(f"{metric} (new)")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


def write_outputs(c: Comparison, out_dir: Path) -> list[Path]:
    """compare.md and one paired plot per regressed metric in ``out_dir``; returns the files written."""
    out_dir.mkdir(parents=True, exist_ok=True)
    regressed = sorted({m.metric for s in c.scenarios for m in s.metrics if m.verdict is Verdict.REGRESSED},
                       key=[r.name for r in METRICS].index)
    written: list[Path] = []
    plots: dict[str, str] = {}
    for metric in regressed:
        name = f"compare-{metric}.png"
        plot_pairs(c, metric, out_dir / name)
        plots[metric] = name
        written.append(out_dir / name)
    md = out_dir / "compare.md"
    md.write_text(to_markdown(c, plots), encoding="utf-8")
    return [md, *written]


def _plain(x):
    if isinstance(x, Enum):
        return x.value
    if isinstance(x, tuple):
        return [_plain(v) for v in x]
    return x


def to_json(c: Comparison) -> dict:
    """The comparison as JSON-ready data (the paired rows themselves are left out)."""
    def fields(obj, skip=()):
        return {f.name: _plain(getattr(obj, f.name)) for f in dataclass_fields(obj) if f.name not in skip}

    return {
        **fields(c, skip=("scenarios",)),
        "passed": c.passed,
        "scenarios": [{**fields(s, skip=("metrics", "pair_rows")), "metrics": [fields(m) for m in s.metrics]}
                      for s in c.scenarios],
    }


def text_summary(c: Comparison) -> str:
    lines = []
    width = max([len(f"{s.scenario} ({s.model})") for s in c.scenarios] + [8])
    for s in c.scenarios:
        label = f"{s.scenario} ({s.model})"
        lines.append(f"{label.ljust(width)}  {s.verdict.value:<9}  {s.pairs} pairs  {'; '.join(s.reasons)}".rstrip())
        for rid in s.new_collisions:
            lines.append(f"    new collision: {rid}")
    for rid in c.only_base:
        lines.append(f"unpaired (only in base): {rid}")
    for rid in c.only_new:
        lines.append(f"unpaired (only in new): {rid}")
    if c.passed:
        lines.append("gate passed")
    else:
        lines.append("gate FAILED:")
        lines += [f"  {g}" for g in c.gate_failures]
    return "\n".join(lines)


def compare_handler(args: argparse.Namespace) -> int:
    """``flowtrack compare``: 0 when the gate passes, 1 when it fails, 2 for unreadable input."""
    if not 0.0 < args.alpha < 1.0:
        print(f"flowtrack compare: error: --alpha {args.alpha:g}: must be between 0 and 1", file=sys.stderr)
        return 2
    try:
        c = compare_batches(args.base, args.new, alpha=args.alpha)
    except (FileNotFoundError, ResultsError) as exc:
        print(f"flowtrack compare: error: {exc}", file=sys.stderr)
        return 2
    files = write_outputs(c, Path(args.out) if args.out else Path(args.new))
    if args.json:
        print(json.dumps({**to_json(c), "files": [str(f) for f in files]}, indent=2))
    else:
        print(text_summary(c))
        for f in files:
            print(f"wrote {f}")
    return 0 if c.passed else 1


def register_cli(subparsers) -> None:
    p = subparsers.add_parser("compare", help="pair the runs of two batches and gate on regressions (exit 1)",
                              description=__doc__.split("\n\n")[0])
    p.add_argument("base", metavar="BASE", help="batch directory before the change")
    p.add_argument("new", metavar="NEW", help="batch directory after the change")
    p.add_argument("--alpha", type=float, default=DEFAULT_ALPHA,
                   help=f"significance level of the Wilcoxon test (default {DEFAULT_ALPHA:g})")
    p.add_argument("--json", action="store_true", help="print the comparison as JSON")
    p.add_argument("--out", metavar="DIR", help="write compare.md and the plots here (default: NEW)")
    p.set_defaults(func=compare_handler)


handler = compare_handler
