"""``flowtrack report DIR``: a Markdown (and HTML) report of a batch's results.csv, with PNG plots.

What it shows: per scenario and model the pass rate and the percentiles of the metrics; the
distributions of obstacle clearance and standoff error over the runs; each metric against each
grid key; and the worst runs, each with the command that re-runs it and the one that views it.
Plots use matplotlib's Agg backend (headless).
"""

from __future__ import annotations

import argparse
import json
import shlex
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from flowtrack.sim.batch.document import Code, Heading, Image, Para, Table, to_html, to_markdown
from flowtrack.sim.batch.report_numbers import (
    PERCENTILES,
    SUMMARY_METRICS,
    badness,
    by_family,
    family_table,
    fmt_number,
    groups_of,
    percentile_row,
    rerun_command,
    worst_per_family,
)

# The plots live beside this module; their names are re-exported here (compare, tests).
from flowtrack.sim.batch.report_plots import GRID_METRICS, plot_against_grid, plot_distribution, pyplot  # noqa: F401
from flowtrack.sim.batch.rows import MANIFEST_FILE, RESULTS_FILE, ResultRow, ResultsError, column, read_rows
from flowtrack.sim.scenario.generate import family_of
from flowtrack.sim.scenario.overrides import OverrideError, format_value
from flowtrack.sim.scenario.spec import one_line

WORST_RUNS = 5


@dataclass(frozen=True, slots=True)
class ScenarioFacts:
    """What the report needs from a scenario file that results.csv does not hold."""

    bounds: dict[str, float]  # [expect] bound per metric, for the model flown
    duration_s: float
    settle_s: float | None


def scenario_facts(rows: list[ResultRow]) -> dict[tuple[str, str], ScenarioFacts | str]:
    """Per (scenario, model): its bounds and timing, or why they could not be read (a string)."""
    from flowtrack.sim.scenario.loader import load_scenario
    from flowtrack.sim.scenario.spec import ScenarioError

    out: dict[tuple[str, str], ScenarioFacts | str] = {}
    for r in rows:
        key = (r.scenario, r.model)
        if key in out:
            continue
        try:
            s = load_scenario(r.scenario_path, overrides=r.overrides, model=r.model)
        except ScenarioError as exc:
            out[key] = f"bounds not shown: {exc}"
            continue
        e = s.expect
        bounds = {
            k: float(getattr(e, k))
            for k in (
                "min_clearance_m",
                "standoff_error_rms_m",
                "standoff_error_max_m",
                "height_error_rms_m",
                "collisions",
            )
            if getattr(e, k) is not None
        }
        out[key] = ScenarioFacts(bounds, s.duration_s, e.settle_s)
    return out


def settle_warnings(facts: dict[tuple[str, str], ScenarioFacts | str]) -> list[str]:
    """One warning per (scenario, model) whose run ends before its tracking window starts."""
    return [
        f"{s} ({m}): duration_s {f.duration_s:g} s <= [expect] settle_s {f.settle_s:g} s: the standoff and "
        f"height metrics have no settled samples"
        for (s, m), f in facts.items()
        if isinstance(f, ScenarioFacts) and f.settle_s is not None and f.duration_s <= f.settle_s
    ]


def failure_text(row: ResultRow, facts: ScenarioFacts | str | None) -> str:
    """``failed: standoff_error_rms_m 57.3 (bound <= 50)`` for each failed bound of a run."""
    parts = []
    for k in row.expect_failed:
        value = row.value(k)
        bound = facts.bounds.get(k) if isinstance(facts, ScenarioFacts) else None
        op = ">=" if k.startswith("min_") else "<="
        parts.append(
            f"{k} {fmt_number(value)}" + (f" (bound {op} {bound:g})" if bound is not None else " (bound unknown)")
        )
    return "failed: " + "; ".join(parts)


def build_report(batch_dir: str | Path, html_too: bool = True, oracle: bool = False) -> "Report":
    """Write ``report.md`` (and ``report.html``) and the PNG plots into ``batch_dir``; returns what it wrote."""
    d = Path(batch_dir)
    rows = read_rows(d / RESULTS_FILE)
    if not rows:
        raise FileNotFoundError(f"{d / RESULTS_FILE}: no results (is this a batch directory?)")
    rows.sort(key=lambda r: r.index)
    manifest = read_manifest(d / MANIFEST_FILE)
    grid_keys = list(rows[0].grid_keys)
    groups = groups_of(rows)
    facts = scenario_facts(rows)
    written: list[Path] = []
    blocks: list = [Heading(1, f"Batch report: {d.name}")]
    for w in settle_warnings(facts):
        blocks.append(Para("Warning: " + w))
    total = manifest.get("runs", len(rows))
    n_pass = sum(r.passed for r in rows)
    blocks.append(
        Para(
            f"{len(rows)} of {total} runs done; {n_pass} passed ({100.0 * n_pass / len(rows):.1f} %). "
            f"Seeds per point: {manifest.get('seeds', '?')}. "
            + (
                f"Overrides: {', '.join(f'{k}={format_value(v)}' for k, v in manifest.get('sets', []))}. "
                if manifest.get("sets")
                else ""
            )
            + (f"Grid: {', '.join(grid_keys)}." if grid_keys else "")
        )
    )

    # A campaign of generated encounters (each file its own scenario, flown once): the families
    # summarise it, so the per-scenario table keeps only the encounters with a failed run.
    campaign = all(family_of(s) is not None and len(rs) == 1 for (s, _, _), rs in groups.items())
    blocks.append(Heading(2, "Encounters with a failed run" if campaign else "Per scenario"))
    summary_rows = []
    for (s, m, p), rs in groups.items():
        n = len(rs)
        passed = sum(r.passed for r in rs)
        errors = sum(not r.completed for r in rs)
        if campaign and passed == n:
            continue
        failed_keys: dict[str, int] = {}
        for r in rs:
            for k in r.expect_failed:
                failed_keys[k] = failed_keys.get(k, 0) + 1
        summary_rows.append(
            (
                s,
                m,
                p,
                str(n),
                str(passed),
                f"{100.0 * passed / n:.1f} %",
                str(errors),
                ", ".join(f"{k} x{c}" for k, c in sorted(failed_keys.items())) or "-",
            )
        )
    if campaign:
        n_failed = f"{len(summary_rows)} with a failed run" if summary_rows else "none with a failed run"
        blocks.append(Para(f"{len(groups)} generated encounters, {n_failed}; the families below summarise them all."))
    if summary_rows or not campaign:
        blocks.append(
            Table(
                ("scenario", "model", "planner", "runs", "passed", "pass rate", "errors/aborts", "failed bounds"),
                tuple(summary_rows),
            )
        )
    if oracle:
        from flowtrack.sim.batch.ablation import oracle_values, ratio_text

        values = oracle_values([r for r in rows if family_of(r.scenario) is None])
        blocks.append(Heading(2, "The planner's score against the oracle"))
        blocks.append(
            Para(
                "Settled standoff RMS (median over the runs) ÷ the clairvoyant point-mass oracle's "
                "(flowtrack oracle, file seed): how far the planner is from the best path possible."
            )
        )
        score_rows = []
        for (s, m, p), rs in groups.items():
            if family_of(s) is not None:
                continue  # a generated encounter: its family's worst and median run below
            sto = column(rs, "standoff_error_rms_m")
            med = float(np.median(sto[np.isfinite(sto)])) if np.isfinite(sto).any() else float("nan")
            o = values.get(s, float("nan"))
            score_rows.append((s, m, p, fmt_number(med), fmt_number(o), ratio_text(med / o if o > 0 else float("nan"))))
        blocks.append(
            Table(
                ("scenario", "model", "planner", "standoff RMS p50 m", "oracle m", "standoff RMS ÷ oracle"),
                tuple(score_rows),
            )
        )

    families = family_table(rows)
    if families is not None:
        blocks.append(Heading(2, "Per family (generated encounters)"))
        blocks.append(
            Para(
                "Settled standoff RMS is over the runs that settled (settle_time_s not null); "
                "the runs that never settled are counted in their own column."
            )
        )
        blocks.append(families)
        if oracle:
            from flowtrack.sim.batch.report_oracle import family_oracle_table

            blocks.append(
                Para(
                    "Each family's worst and median run (standoff RMS after settle_s) against the clairvoyant "
                    "point-mass oracle of that encounter (flowtrack oracle, the run's seed):"
                )
            )
            blocks.append(family_oracle_table(rows))
        for fam, r in worst_per_family(rows):
            blocks.append(
                Para(
                    f"Worst {fam} run: #{r.index} {r.run_id} ({r.planner_label}): min clearance "
                    f"{fmt_number(r.value('min_clearance_m'))} m, termination {r.termination.value}."
                )
            )
            blocks.append(Code(rerun_command(r)))

    pct_head = ("metric", "n", "min") + tuple(f"p{p}" for p in PERCENTILES) + ("max",)
    for (s, m, p), rs in (by_family(rows) if campaign else groups).items():
        blocks.append(Heading(3, f"{s} ({m}, {p}): metric percentiles over {len(rs)} runs"))
        blocks.append(Table(pct_head, tuple((k,) + percentile_row(column(rs, k)) for k in SUMMARY_METRICS)))

    blocks.append(Heading(2, "Distributions"))
    for key, xlabel, title, name in (
        (
            "min_clearance_m",
            "minimum clearance to any obstacle surface (m)",
            "Minimum clearance per run",
            "clearance.png",
        ),
        (
            "standoff_error_rms_m",
            "standoff error RMS after settle_s (m)",
            "Standoff error RMS per run",
            "standoff_error.png",
        ),
    ):
        drawn, notes = plot_distribution(groups, key, xlabel, d / name, title, facts)
        if drawn:
            blocks.append(Image(name, title))
            written.append(d / name)
        blocks.extend(Para("Note: " + n) for n in notes)

    if grid_keys:
        blocks.append(Heading(2, "Metrics against grid values"))
        for key in grid_keys:
            name = "grid-" + "".join(ch if ch.isalnum() or ch in "-_." else "_" for ch in key) + ".png"
            if plot_against_grid(groups, key, d / name):
                blocks.append(Heading(3, key))
                blocks.append(Image(name, f"metrics against {key}"))
                written.append(d / name)

    if grid_keys:
        from flowtrack.sim.batch.report_pairs import grid_verdicts

        blocks.append(Heading(2, "Grid points against the first, run by run"))
        blocks.extend(grid_verdicts(rows))

    blocks.append(Heading(2, f"Worst runs (up to {WORST_RUNS})"))
    blocks.append(
        Para(
            "Ranked: errors and aborts first, then most failed bounds, then least clearance, then largest standoff error."
        )
    )
    for r in sorted(rows, key=badness)[:WORST_RUNS]:
        why = (
            r.error
            or r.termination_message
            or (failure_text(r, facts.get((r.scenario, r.model))) if r.expect_failed else "passed")
        )
        blocks.append(Heading(3, f"#{r.index} {r.run_id} ({r.planner_label})"))
        blocks.append(
            Para(
                f"termination {r.termination.value}; {why}; min clearance {fmt_number(r.value('min_clearance_m'))} m; "
                f"standoff error RMS {fmt_number(r.value('standoff_error_rms_m'))} m."
            )
        )
        view_dir = str(d / "worst" / str(r.index))
        blocks.append(Code(rerun_command(r, view_dir) + "\nflowtrack view " + shlex.quote(view_dir)))

    md = d / "report.md"
    md.write_text(to_markdown(blocks), encoding="utf-8")
    written.insert(0, md)
    if html_too:
        (d / "report.html").write_text(to_html(blocks, f"flowtrack batch {d.name}"), encoding="utf-8")
        written.insert(1, d / "report.html")
    return Report(tuple(written), tuple(settle_warnings(facts)))


def read_manifest(path: Path) -> dict[str, Any]:
    """The batch.json a report shows (``runs``, ``seeds``, ``sets``), checked; {} when absent.

    Raises :class:`ResultsError` naming the file and what is wrong with it.
    """
    if not path.exists():
        return {}
    try:
        value = json.loads(path.read_bytes().decode("utf-8"))
    except IsADirectoryError:
        raise ResultsError(f"{path}: is a folder, not a batch manifest") from None
    except OSError as exc:
        raise ResultsError(f"{path}: cannot read: {exc.strerror or exc}") from None
    except UnicodeDecodeError as exc:
        raise ResultsError(f"{path}: not UTF-8 text ({exc.reason} at byte {exc.start})") from None
    except json.JSONDecodeError as exc:
        raise ResultsError(f"{path}: not JSON ({exc.msg} at character {exc.pos})") from None
    if not isinstance(value, dict):
        raise ResultsError(f"{path}: expected a JSON object, got {type(value).__name__}")
    for key in ("runs", "seeds"):
        v = value.get(key)
        if v is not None and (not isinstance(v, int) or isinstance(v, bool) or v < 0):
            raise ResultsError(f"{path}: {key!r} must be a whole number >= 0, got {json.dumps(v)}")
    sets = value.get("sets", [])
    if not isinstance(sets, list) or not all(
        isinstance(kv, list) and len(kv) == 2 and isinstance(kv[0], str) for kv in sets
    ):
        raise ResultsError(f"{path}: 'sets' must be a list of [key, value] pairs")
    for k, v in sets:
        try:
            format_value(v)
        except OverrideError:
            raise ResultsError(f"{path}: 'sets' value of {k!r} is no override value: {json.dumps(v)}") from None
    return value


@dataclass(frozen=True, slots=True)
class Report:
    """The files a report wrote (report.md first) and its warnings."""

    files: tuple[Path, ...]
    warnings: tuple[str, ...]


def report_handler(args: argparse.Namespace) -> int:
    """``flowtrack report DIR``: 0 on success, 2 when DIR holds no results or a corrupt results.csv."""
    try:
        report = build_report(args.dir, html_too=not args.no_html, oracle=getattr(args, "oracle", False))
    except (FileNotFoundError, ResultsError) as exc:
        print(f"flowtrack report: error: {one_line(str(exc))}", file=sys.stderr)
        return 2
    except OSError as exc:  # the report or a plot cannot be written into DIR
        where = f"{exc.filename}: " if exc.filename else ""
        print(f"flowtrack report: error: {where}cannot write: {exc.strerror or exc}", file=sys.stderr)
        return 2
    for w in report.warnings:
        print(f"flowtrack report: warning: {w}", file=sys.stderr)
    for path in report.files:
        print(f"wrote {path}")
    return 0


def register_cli(subparsers) -> None:
    p = subparsers.add_parser("report", help="write report.md (+ HTML, PNG plots) for a batch directory")
    p.add_argument("dir", metavar="DIR", help="a batch output directory (holding results.csv)")
    p.add_argument("--no-html", action="store_true", help="Markdown only")
    p.add_argument(
        "--oracle",
        action="store_true",
        help="add each scenario's settled standoff RMS ÷ the oracle's "
        "(flowtrack oracle; slow the first time, then cached)",
    )
    p.set_defaults(func=report_handler)


handler = report_handler
