"""What ``flowtrack compare`` writes: compare.md with its plots, the JSON and the terminal summary.

The judgement itself is flowtrack.sim.batch.compare; every verdict is printed with its evidence
(flowtrack.sim.batch.verdicts).
"""

from __future__ import annotations

import math
from dataclasses import fields as dataclass_fields
from enum import Enum
from pathlib import Path

import numpy as np

from flowtrack.sim.batch.compare import METRICS, Comparison, Verdict
from flowtrack.sim.batch.stats import min_wilcoxon_pairs


def _g(x: float | None, digits: int = 4) -> str:
    return "-" if x is None or not math.isfinite(x) else f"{x:.{digits}g}"


def to_markdown(c: Comparison, plots: dict[str, str]) -> str:
    from flowtrack.sim.batch.document import Heading, Image, Para, Table
    from flowtrack.sim.batch.document import to_markdown as render

    n_pairs = sum(s.pairs for s in c.scenarios)
    conf = f"{100 * (1 - c.alpha):g} %"
    blocks: list = [
        Heading(1, "Batch comparison"),
        Para(
            f"Base `{c.base_dir}`, new `{c.new_dir}`: {n_pairs} paired runs in {len(c.scenarios)} "
            f"scenarios; alpha {c.alpha:g}; differences are new - base."
        ),
        *[Para(f"Warning: {n}") for n in c.notes],
        Heading(2, "Gate: " + ("passed" if c.passed else "FAILED")),
    ]
    if c.gate_failures:
        blocks.append(Table(("why the gate failed",), tuple((g,) for g in c.gate_failures)))
    else:
        blocks.append(
            Para(
                "No new collision, no run that stopped completing, no regression of min_clearance_m or "
                "standoff_error_rms_m, and neither worse by more than its tolerance on every pair"
                + (", and neither inconclusive (--strict)." if c.strict else ".")
            )
        )
    blocks.append(Heading(2, "Scenarios"))
    blocks.append(
        Table(
            ("scenario", "model", "planner", "pairs", "verdict", "why"),
            tuple(
                (s.scenario, s.model, s.planners, str(s.pairs), s.verdict.value, "; ".join(s.reasons) or "-")
                for s in c.scenarios
            ),
        )
    )
    blocks.append(Heading(2, "Metrics"))
    blocks.append(
        Table(
            (
                "scenario",
                "metric",
                "better",
                "pairs",
                "mean base",
                "mean new",
                "mean diff",
                f"{conf} t-interval",
                "p (Wilcoxon)",
                "tolerance",
                "left out: collision",
                "only base / only new has a value",
                "verdict",
                "evidence",
            ),
            tuple(
                (
                    m.scenario,
                    m.metric,
                    m.direction.value,
                    str(m.pairs),
                    _g(m.mean_base),
                    _g(m.mean_new),
                    _g(m.mean_diff),
                    f"[{_g(m.ci_low)}, {_g(m.ci_high)}]",
                    _g(m.p_value, 3),
                    _g(m.tolerance, 3),
                    str(m.excluded_for_collision),
                    f"{m.missing_new} / {m.missing_base}",
                    m.verdict.value,
                    m.why,
                )
                for s in c.scenarios
                for m in s.metrics
            ),
        )
    )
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
        blocks.append(
            Table(("only in", "run"), tuple([("base", r) for r in c.only_base] + [("new", r) for r in c.only_new]))
        )
    else:
        blocks.append(Para("None: every run of each batch has its pair in the other."))
    if plots:
        blocks.append(Heading(2, "Regressed metrics, run by run"))
    for metric, name in plots.items():
        blocks.append(Heading(3, f"{metric}: new against base, one dot per paired run"))
        blocks.append(Image(name, f"{metric} paired"))
    blocks.append(Para(verdict_rules(c.alpha)))
    return render(blocks)


def verdict_rules(alpha: float) -> str:
    """The paragraph under compare.md: what each verdict means and when the gate fails."""
    conf = f"{100 * (1 - alpha):g} %"
    return (
        f"Tolerances: 1 m for min_clearance_m, 5 % of the base mean for the standoff, height and settle-time "
        f"errors, any change for collisions; the tracking errors are compared on the pairs where neither run "
        f"collided. A metric regressed (improved) when the Wilcoxon p-value is below alpha = {alpha:g} and the "
        f"mean difference is worse (better) than the tolerance; equivalent when the whole {conf} Student-t "
        f"interval of the mean difference lies inside ±tolerance; unchanged only when every difference is "
        f"exactly 0; unpaired when only one batch has the metric; inconclusive otherwise, with why and about "
        f"how many pairs an effect of the observed size would need. Below {min_wilcoxon_pairs(alpha)} pairs with "
        f"a non-zero difference the two-sided Wilcoxon p-value cannot fall below alpha. The gate fails on a new "
        f"collision, a run that no longer completes, a regressed gate metric (min_clearance_m, "
        f"standoff_error_rms_m), and a gate metric worse by more than its tolerance on every pair (the "
        f"consistent-regression rule: a false alarm with n pairs at most 2^-n when the differences are "
        f"symmetric about 0); --strict also fails on any inconclusive gate metric."
    )


def plot_pairs(c: Comparison, metric: str, path: Path) -> None:
    """New against base for every pair of ``metric`` (one colour per scenario), with the diagonal."""
    from flowtrack.sim.batch.report_plots import pyplot

    plt = pyplot()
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
    regressed = sorted(
        {m.metric for s in c.scenarios for m in s.metrics if m.verdict is Verdict.REGRESSED},
        key=[r.name for r in METRICS].index,
    )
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
        "scenarios": [
            {
                **fields(s, skip=("metrics", "pair_rows")),
                "planners": s.planners,
                "metrics": [fields(m) for m in s.metrics],
            }
            for s in c.scenarios
        ],
    }


def text_summary(c: Comparison) -> str:
    lines = []
    width = max([len(s.label) for s in c.scenarios] + [8])
    for s in c.scenarios:
        label = s.label
        lines.append(f"{label.ljust(width)}  {s.verdict.value:<9}  {s.pairs} pairs  {'; '.join(s.reasons)}".rstrip())
        for rid in s.new_collisions:
            lines.append(f"    new collision: {rid}")
        for m in s.metrics:
            if m.verdict is not Verdict.UNCHANGED:
                lines.append(f"    {m.metric}: {m.verdict.value}: {m.why}")
    for note in c.notes:
        lines.append(f"warning: {note}")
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
