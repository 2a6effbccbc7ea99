"""What ``flowtrack ablate`` writes: ablation.md (the per-mode table, the paired tests with their
verdicts and evidence), the records of ablation.csv and the document of ablation.json."""

from __future__ import annotations

import math
import subprocess
from collections.abc import Sequence
from pathlib import Path

from flowtrack.sim.batch.ablation_stats import METRICS, SETTLED_ONLY, AblationRow, Estimate, PairedTest
from flowtrack.sim.batch.stats import BOOTSTRAP_RESAMPLES, BOOTSTRAP_SEED, CONFIDENCE


def _num(x: float, digits: int) -> str:
    return "–" if not math.isfinite(x) else f"{x:.{digits}f}"


def _interval(e: Estimate, digits: int) -> str:
    if e.n == 0:
        return "–"
    return f"{_num(e.mean, digits)} [{_num(e.lo, digits)}, {_num(e.hi, digits)}]"


def ratio_text(x: float) -> str:
    # An oracle error of millimetres (no conflict with the circle) makes the ratio meaningless.
    return "–" if not math.isfinite(x) else ("> 1000" if x > 1000.0 else f"{x:.1f}")


def format_p(p: float) -> str:
    if not math.isfinite(p):
        return "–"
    return f"{p:.3f}" if p >= 0.001 else f"{p:.1e}"


def _mode_cells(r: AblationRow, with_oracle: bool) -> list[str]:
    runs = str(r.runs)
    extra = [f"{r.errors} raised"] * bool(r.errors) + [f"{r.aborted} ended early"] * bool(r.aborted)
    if extra:
        runs += f" ({', '.join(extra)})"
    cells = [r.scenario, r.mode, runs, f"{r.unsettled}/{r.measured}"]
    for m in METRICS:
        if not m.in_table:
            continue
        e = r.estimates[m.key]
        cell = _interval(e, m.digits)
        # Say over how many runs a mean is whenever that is not every run with metrics.
        if m.key in SETTLED_ONLY or e.n != r.measured:
            cell += f" (n = {e.n})"
        cells.append(cell)
        if m.key == "min_clearance_m":
            cells.append(_num(r.worst_min_clearance_m, 1))
        if m.key == "collisions":
            cells.append(f"{r.runs_with_collision}/{r.measured}")
    if with_oracle:
        cells.append(ratio_text(r.standoff_over_oracle))
    return cells


def _mode_header(with_oracle: bool) -> list[str]:
    head = ["scenario", "mode", "runs", "unsettled"]
    for m in METRICS:
        if not m.in_table:
            continue
        head.append(m.label)
        if m.key == "min_clearance_m":
            head.append("worst min clearance m")
        if m.key == "collisions":
            head.append("runs with collision")
    if with_oracle:
        head.append("standoff RMS after settle_s ÷ oracle")
    return head


def _test_cell(t: PairedTest, digits: int) -> str:
    verdict = t.judgement.verdict.value if t.judgement else ""
    if t.pairs == 0:
        return f"no pairs: {verdict}" if verdict == "unpaired" else "no pairs"
    if t.all_zero:
        return f"Δ 0, p = 1 (all {t.pairs} differences zero): unchanged"
    return f"Δ {_interval(t.diff, digits)}, p = {format_p(t.p)} ({t.pairs} pairs): {verdict}"


def evidence_lines(tests: Sequence[PairedTest]) -> list[str]:
    """One Markdown list line per paired test with pairs: its verdict and why."""
    labels = {m.key: m.label for m in METRICS}
    return [
        f"- {t.scenario}, {t.first} − {t.second}, {labels.get(t.metric, t.metric)}: "
        f"**{t.judgement.verdict.value}**: {t.judgement.why}"
        for t in tests
        if t.judgement is not None and t.pairs and not t.all_zero
    ]


def _table(head: Sequence[str], body: Sequence[Sequence[str]]) -> list[str]:
    return ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)] + [
        "| " + " | ".join(cells) + " |" for cells in body
    ]


def markdown_table(
    rows: list[AblationRow], tests: Sequence[PairedTest] = (), *, command: str = "", commit: str = ""
) -> str:
    """The ablation in Markdown: a header line, the per-mode table, the paired tests and notes."""
    lines = []
    if command or commit:
        lines += [f"Made by `{command}` at commit `{commit}`.", ""]
    with_oracle = any(math.isfinite(r.oracle_m) for r in rows)
    lines += _table(_mode_header(with_oracle), [_mode_cells(r, with_oracle) for r in rows])
    shown = [m for m in METRICS if m.in_table]
    if tests:
        lines.append("")
        body = []
        keyed = {(t.scenario, t.first, t.second, t.metric): t for t in tests}
        for scenario, first, second in dict.fromkeys((t.scenario, t.first, t.second) for t in tests):
            body.append(
                [scenario, f"{first} − {second}"]
                + [_test_cell(keyed[(scenario, first, second, m.key)], m.digits) for m in shown]
            )
        lines += _table(["scenario", "paired difference"] + [m.label for m in shown], body)
        lines += [
            "",
            "Verdicts, each with its evidence (first − second; tolerance 1 m of clearance, 5 % of the "
            "second mode's mean otherwise, any change of collisions):",
            "",
            *evidence_lines([t for t in tests if any(t.metric == m.key for m in shown)]),
        ]
    lines += ["", _NOTES]
    return "\n".join(lines) + "\n"


_NOTES = (
    f"Each cell is the mean over the seeds with its {100 * CONFIDENCE:.0f} % percentile-bootstrap interval "
    f"({BOOTSTRAP_RESAMPLES} resamples, generator seed {BOOTSTRAP_SEED}). Every mode flies the same seeds, so "
    'the runs pair by (scenario, seed). "settled standoff RMS" is the standoff error RMS from each run\'s '
    'own settle time (the error stays within 10 % of r_d from then to the end) and "settle time" that '
    'time: both are over the runs that settled, whose number is n; "unsettled" counts the others over the '
    'runs with metrics. Runs that raised have no metrics and are counted in "runs" only; runs that ended '
    'early count with the metrics they have. "all scenarios" pools every (scenario, seed). A paired row '
    "gives the mean of first − second over the pairs where both have the metric, its interval and the "
    "two-sided Wilcoxon signed-rank p-value (p = 1 when every difference is zero; with fewer than 6 "
    "non-zero differences no p-value can fall below 0.05), and its verdict: regressed or improved (p < 0.05 "
    "and the mean difference beyond the tolerance), equivalent (the 95 % Student-t interval of the mean "
    "difference inside ±tolerance), unchanged (every difference zero), unpaired, or inconclusive (with why "
    "and about how many pairs would settle it). Planner times are wall clock and depend on the machine's load."
)


def csv_records(rows: list[AblationRow], tests: list[PairedTest]) -> list[dict[str, object]]:
    """Every number of the ablation, one per record (the lines of ablation.csv)."""
    out: list[dict[str, object]] = []

    def rec(kind, scenario, mode, metric, n, value, lo=math.nan, hi=math.nan, p=math.nan, note=""):
        out.append(
            dict(
                kind=kind,
                scenario=scenario,
                mode=mode,
                metric=metric,
                n=n,
                value=value,
                ci_low=lo,
                ci_high=hi,
                p_value=p,
                note=note,
            )
        )

    for r in rows:
        for name in ("runs", "errors", "aborted", "unsettled", "runs_with_collision"):
            rec("count", r.scenario, r.mode, name, r.runs, getattr(r, name))
        rec("worst", r.scenario, r.mode, "min_clearance_m", r.measured, r.worst_min_clearance_m)
        for m in METRICS:
            e = r.estimates[m.key]
            rec(
                "mean",
                r.scenario,
                r.mode,
                m.key,
                e.n,
                e.mean,
                e.lo,
                e.hi,
                note="over the runs that settled" if m.key in SETTLED_ONLY else "",
            )
        if math.isfinite(r.oracle_m):
            rec("oracle", r.scenario, r.mode, "oracle_standoff_rms_m", 1, r.oracle_m)
            rec("oracle", r.scenario, r.mode, "standoff_over_oracle", r.measured, r.standoff_over_oracle)
    for t in tests:
        verdict = f"{t.judgement.verdict.value}: {t.judgement.why}" if t.judgement else ""
        rec(
            "paired",
            t.scenario,
            f"{t.first} - {t.second}",
            t.metric,
            t.pairs,
            t.diff.mean,
            t.diff.lo,
            t.diff.hi,
            t.p,
            note=verdict,
        )
    return out


def _finite_or_none(x: float) -> float | None:
    return float(x) if math.isfinite(x) else None


def json_document(
    rows: list[AblationRow], tests: list[PairedTest], *, command: str, commit: str, modes: Sequence[str], seeds: int
) -> dict:
    """The ablation for scripts: per comparison, metric and scenario (and pooled) the paired test."""
    comparisons: dict[str, dict] = {}
    for t in tests:
        name = f"{t.first} vs {t.second}"
        comparisons.setdefault(name, {}).setdefault(t.metric, {})[t.scenario] = {
            "p": _finite_or_none(t.p),
            "pairs": t.pairs,
            "mean_diff": _finite_or_none(t.diff.mean),
            "ci": [_finite_or_none(t.diff.lo), _finite_or_none(t.diff.hi)],
            "all_zero": t.all_zero,
            "verdict": t.judgement.verdict.value if t.judgement else None,
            "why": t.judgement.why if t.judgement else None,
        }
    summary = [
        {
            "scenario": r.scenario,
            "mode": r.mode,
            "runs": r.runs,
            "errors": r.errors,
            "aborted": r.aborted,
            "unsettled": r.unsettled,
            "runs_with_collision": r.runs_with_collision,
            "worst_min_clearance_m": _finite_or_none(r.worst_min_clearance_m),
            "metrics": {
                k: {"n": e.n, "mean": _finite_or_none(e.mean), "ci": [_finite_or_none(e.lo), _finite_or_none(e.hi)]}
                for k, e in r.estimates.items()
            },
        }
        for r in rows
    ]
    return {
        "command": command,
        "commit": commit,
        "modes": list(modes),
        "seeds": seeds,
        "confidence": CONFIDENCE,
        "bootstrap_resamples": BOOTSTRAP_RESAMPLES,
        "comparisons": comparisons,
        "summary": summary,
    }


def git_commit() -> str:
    """Short hash of the checkout this code runs from, ``+dirty`` with uncommitted changes to
    tracked files; ``unknown`` outside a git checkout."""
    root = Path(__file__).resolve().parents[2]
    try:
        head = subprocess.run(
            ["git", "-C", str(root), "rev-parse", "--short", "HEAD"], capture_output=True, text=True, timeout=10
        )
        if head.returncode != 0:
            return "unknown"
        status = subprocess.run(
            ["git", "-C", str(root), "status", "--porcelain", "--untracked-files=no"],
            capture_output=True,
            text=True,
            timeout=10,
        )
    except (OSError, subprocess.SubprocessError):
        return "unknown"
    dirty = status.returncode != 0 or bool(status.stdout.strip())
    return head.stdout.strip() + ("+dirty" if dirty else "")
