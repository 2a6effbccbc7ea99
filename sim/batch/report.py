"""``flowtrack report DIR``: a Markdown (and HTML) report of a batch's results.csv, with PNG plots.

What it shows: per scenario and model the pass rate and the percentiles of the metrics; the
distributions of obstacle clearance and standoff error over the runs; each metric against each
grid key; and the worst runs, each with the command that re-runs it and the one that views it.
Plots use matplotlib's Agg backend (headless).
"""

from __future__ import annotations

import argparse
import html
import json
import shlex
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from flowtrack.sim.batch.rows import MANIFEST_FILE, RESULTS_FILE, ResultRow, ResultsError, column, read_rows
from flowtrack.sim.overrides import OverrideError, format_value, parse_value

#: Metrics summarised by percentiles, with the direction that is bad (for the worst-run ranking).
SUMMARY_METRICS: tuple[str, ...] = (
    "min_clearance_m",
    "collisions",
    "standoff_error_rms_m",
    "standoff_error_max_m",
    "height_error_rms_m",
    "settle_time_s",
    "target_estimate_rmse_m",
    "path_length_m",
    "real_time_factor",
)
PERCENTILES: tuple[int, ...] = (5, 50, 95)
#: Metrics plotted against every grid key.
GRID_METRICS: tuple[str, ...] = ("min_clearance_m", "standoff_error_rms_m", "height_error_rms_m")
WORST_RUNS = 5


# ----------------------------------------------------------------------------------------------
# A tiny document model rendered to both Markdown and HTML
# ----------------------------------------------------------------------------------------------
@dataclass(frozen=True, slots=True)
class Heading:
    level: int
    text: str


@dataclass(frozen=True, slots=True)
class Para:
    text: str


@dataclass(frozen=True, slots=True)
class Table:
    header: tuple[str, ...]
    rows: tuple[tuple[str, ...], ...]


@dataclass(frozen=True, slots=True)
class Image:
    path: str
    alt: str


@dataclass(frozen=True, slots=True)
class Code:
    text: str


def to_markdown(blocks: list) -> str:
    out: list[str] = []
    for b in blocks:
        if isinstance(b, Heading):
            out.append("#" * b.level + " " + b.text)
        elif isinstance(b, Para):
            out.append(b.text)
        elif isinstance(b, Table):
            esc = lambda s: str(s).replace("|", "\\|")  # noqa: E731
            out.append("| " + " | ".join(map(esc, b.header)) + " |")
            out.append("|" + "|".join("---" for _ in b.header) + "|")
            out.extend("| " + " | ".join(map(esc, r)) + " |" for r in b.rows)
        elif isinstance(b, Image):
            out.append(f"![{b.alt}]({b.path})")
        elif isinstance(b, Code):
            out.append("```\n" + b.text + "\n```")
        out.append("")
    return "\n".join(out)


def to_html(blocks: list, title: str) -> str:
    e = html.escape
    out = [
        "<!doctype html><html><head><meta charset='utf-8'>",
        f"<title>{e(title)}</title>",
        "<style>body{font-family:sans-serif;max-width:72em;margin:auto}table{border-collapse:collapse}"
        "td,th{border:1px solid #ccc;padding:2px 6px;text-align:right}img{max-width:100%}"
        "pre{background:#f4f4f4;padding:6px;overflow-x:auto}</style></head><body>",
    ]
    for b in blocks:
        if isinstance(b, Heading):
            out.append(f"<h{b.level}>{e(b.text)}</h{b.level}>")
        elif isinstance(b, Para):
            out.append(f"<p>{e(b.text)}</p>")
        elif isinstance(b, Table):
            out.append("<table><tr>" + "".join(f"<th>{e(h)}</th>" for h in b.header) + "</tr>")
            out.extend("<tr>" + "".join(f"<td>{e(str(c))}</td>" for c in r) + "</tr>" for r in b.rows)
            out.append("</table>")
        elif isinstance(b, Image):
            out.append(f"<p><img src='{e(b.path)}' alt='{e(b.alt)}'></p>")
        elif isinstance(b, Code):
            out.append(f"<pre>{e(b.text)}</pre>")
    out.append("</body></html>")
    return "\n".join(out)


# ----------------------------------------------------------------------------------------------
# Numbers
# ----------------------------------------------------------------------------------------------
def _fmt(x: float) -> str:
    return "-" if not np.isfinite(x) else f"{x:.4g}"


def percentile_row(values: np.ndarray) -> tuple[str, ...]:
    v = values[np.isfinite(values)]
    if v.size == 0:
        return ("0",) + ("-",) * (len(PERCENTILES) + 2)
    return (str(v.size), _fmt(v.min())) + tuple(_fmt(np.percentile(v, p)) for p in PERCENTILES) + (_fmt(v.max()),)


def groups_of(rows: list[ResultRow]) -> dict[tuple[str, str], list[ResultRow]]:
    out: dict[tuple[str, str], list[ResultRow]] = {}
    for r in rows:
        out.setdefault((r.scenario, r.model), []).append(r)
    return dict(sorted(out.items()))


def badness(row: ResultRow) -> tuple:
    """Sort key, worst first: errors/aborts, then failed expectations, then least clearance, then largest standoff error."""
    clear = row.value("min_clearance_m")
    sto = row.value("standoff_error_rms_m")
    return (
        row.completed,
        -len(row.expect_failed),
        clear if np.isfinite(clear) else np.inf,
        -sto if np.isfinite(sto) else np.inf,
        row.index,
    )


def rerun_command(row: ResultRow, view_dir: str | None = None) -> str:
    """``flowtrack run SCENARIO --seed N --model M --set K=V ...`` for one row of results.csv."""
    args = ["flowtrack", "run", row.scenario_path, "--seed", str(row.seed), "--model", row.model]
    for key, value in row.overrides.items():
        args += ["--set", f"{key}={format_value(value)}"]
    if view_dir:
        args += ["--out", view_dir]
    return " ".join(shlex.quote(a) for a in args)


# ----------------------------------------------------------------------------------------------
# Plots
# ----------------------------------------------------------------------------------------------
def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def plot_distribution(groups, key: str, xlabel: str, path: Path) -> bool:
    data = {f"{s} ({m})": column(rs, key) for (s, m), rs in groups.items()}
    data = {k: v[np.isfinite(v)] for k, v in data.items()}
    data = {k: v for k, v in data.items() if v.size}
    if not data:
        return False
    plt = _plt()
    fig, ax = plt.subplots(figsize=(7, 3.6), dpi=100)
    allv = np.concatenate(list(data.values()))
    lo, hi = float(allv.min()), float(allv.max())
    bins = np.linspace(lo, hi if hi > lo else lo + 1.0, 25)
    for label, v in data.items():
        ax.hist(v, bins=bins, histtype="step", linewidth=1.5, label=f"{label}, n={v.size}")
    ax.set_xlabel(xlabel)
    ax.set_ylabel("runs")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
    return True


def _grid_number(text: str) -> float:
    """A grid value (TOML literal text) as a number for the x axis; NaN if it is no int or float."""
    try:
        value = parse_value(text)
    except OverrideError:
        return float("nan")
    return float(value) if isinstance(value, (int, float)) and not isinstance(value, bool) else float("nan")


def plot_against_grid(groups, grid_key: str, path: Path) -> bool:
    plt = _plt()
    fig, axes = plt.subplots(1, len(GRID_METRICS), figsize=(4.2 * len(GRID_METRICS), 3.4), dpi=100)
    any_data = False
    labels_all = sorted({r.grid_value(grid_key) for rs in groups.values() for r in rs}, key=lambda s: (_grid_number(s), s))
    numeric = all(np.isfinite(_grid_number(s)) for s in labels_all)
    for ax, metric in zip(np.atleast_1d(axes), GRID_METRICS):
        for color_index, ((s, m), rs) in enumerate(groups.items()):
            color = f"C{color_index % 10}"
            xs_text = [r.grid_value(grid_key) for r in rs]
            x = np.array([_grid_number(t) if numeric else labels_all.index(t) for t in xs_text], dtype=float)
            y = column(rs, metric)
            ok = np.isfinite(y)
            if not ok.any():
                continue
            any_data = True
            ax.plot(x[ok], y[ok], "o", color=color, alpha=0.35, markersize=4)
            ux = np.unique(x[ok])
            med = [np.median(y[ok][x[ok] == u]) for u in ux]
            ax.plot(ux, med, "-", color=color, linewidth=1.5, label=f"{s} ({m}) median")
        ax.set_xlabel(grid_key)
        ax.set_ylabel(metric)
        if not numeric:
            ax.set_xticks(range(len(labels_all)), labels_all, rotation=30, fontsize=7)
        ax.grid(alpha=0.3)
    first = np.atleast_1d(axes)[0]
    if first.get_legend_handles_labels()[0]:
        first.legend(fontsize=7)
    fig.tight_layout()
    if any_data:
        fig.savefig(path)
    plt.close(fig)
    return any_data


# ----------------------------------------------------------------------------------------------
# The report
# ----------------------------------------------------------------------------------------------
def build_report(batch_dir: str | Path, html_too: bool = True) -> Path:
    """Write ``report.md`` (and ``report.html``) and the PNG plots into ``batch_dir``; returns the .md path."""
    d = Path(batch_dir)
    rows = read_rows(d / RESULTS_FILE)
    if not rows:
        raise FileNotFoundError(f"{d / RESULTS_FILE}: no results (is this a batch directory?)")
    rows.sort(key=lambda r: r.index)
    manifest: dict[str, Any] = {}
    if (d / MANIFEST_FILE).exists():
        manifest = json.loads((d / MANIFEST_FILE).read_text())
    grid_keys = list(rows[0].grid_keys)
    groups = groups_of(rows)
    blocks: list = [Heading(1, f"Batch report: {d.name}")]
    total = manifest.get("runs", len(rows))
    n_pass = sum(r.passed for r in rows)
    blocks.append(
        Para(
            f"{len(rows)} of {total} runs done; {n_pass} passed ({100.0 * n_pass / len(rows):.1f} %). "
            f"Seeds per point: {manifest.get('seeds', '?')}. "
            + (f"Overrides: {', '.join(f'{k}={format_value(v)}' for k, v in manifest.get('sets', []))}. " if manifest.get("sets") else "")
            + (f"Grid: {', '.join(grid_keys)}." if grid_keys else "")
        )
    )

    blocks.append(Heading(2, "Per scenario"))
    summary_rows = []
    for (s, m), rs in groups.items():
        n = len(rs)
        passed = sum(r.passed for r in rs)
        errors = sum(not r.completed for r in rs)
        failed_keys: dict[str, int] = {}
        for r in rs:
            for k in r.expect_failed:
                failed_keys[k] = failed_keys.get(k, 0) + 1
        summary_rows.append(
            (s, m, str(n), str(passed), f"{100.0 * passed / n:.1f} %", str(errors),
             ", ".join(f"{k} x{c}" for k, c in sorted(failed_keys.items())) or "-")
        )
    blocks.append(Table(("scenario", "model", "runs", "passed", "pass rate", "errors/aborts", "failed bounds"), tuple(summary_rows)))

    pct_head = ("metric", "n", "min") + tuple(f"p{p}" for p in PERCENTILES) + ("max",)
    for (s, m), rs in groups.items():
        blocks.append(Heading(3, f"{s} ({m}): metric percentiles over {len(rs)} runs"))
        blocks.append(Table(pct_head, tuple((k,) + percentile_row(column(rs, k)) for k in SUMMARY_METRICS)))

    blocks.append(Heading(2, "Distributions"))
    if plot_distribution(groups, "min_clearance_m", "minimum clearance to any obstacle surface (m)", d / "clearance.png"):
        blocks.append(Image("clearance.png", "minimum clearance distribution"))
    if plot_distribution(groups, "standoff_error_rms_m", "standoff error RMS after settle (m)", d / "standoff_error.png"):
        blocks.append(Image("standoff_error.png", "standoff error distribution"))

    if grid_keys:
        blocks.append(Heading(2, "Metrics against grid values"))
        for key in grid_keys:
            name = "grid-" + "".join(ch if ch.isalnum() or ch in "-_." else "_" for ch in key) + ".png"
            if plot_against_grid(groups, key, d / name):
                blocks.append(Heading(3, key))
                blocks.append(Image(name, f"metrics against {key}"))

    blocks.append(Heading(2, f"Worst runs (up to {WORST_RUNS})"))
    blocks.append(
        Para("Ranked: errors and aborts first, then most failed bounds, then least clearance, then largest standoff error.")
    )
    for r in sorted(rows, key=badness)[:WORST_RUNS]:
        why = r.error or r.termination_message or (f"failed: {';'.join(r.expect_failed)}" if r.expect_failed else "passed")
        blocks.append(Heading(3, f"#{r.index} {r.run_id}"))
        blocks.append(
            Para(
                f"termination {r.termination.value}; {why}; min clearance {_fmt(r.value('min_clearance_m'))} m; "
                f"standoff error RMS {_fmt(r.value('standoff_error_rms_m'))} m."
            )
        )
        view_dir = str(d / "worst" / str(r.index))
        blocks.append(Code(rerun_command(r, view_dir) + "\nflowtrack view " + shlex.quote(view_dir)))

    md = d / "report.md"
    md.write_text(to_markdown(blocks), encoding="utf-8")
    if html_too:
        (d / "report.html").write_text(to_html(blocks, f"flowtrack batch {d.name}"), encoding="utf-8")
    return md


def report_handler(args: argparse.Namespace) -> int:
    """``flowtrack report DIR``: 0 on success, 2 when DIR holds no results or a corrupt results.csv."""
    try:
        path = build_report(args.dir, html_too=not args.no_html)
    except (FileNotFoundError, ResultsError) as exc:
        print(f"flowtrack report: error: {exc}", file=sys.stderr)
        return 2
    print(path)
    return 0


def register_cli(subparsers) -> None:
    p = subparsers.add_parser("report", help="write report.md (+ HTML, PNG plots) for a batch directory")
    p.add_argument("dir", metavar="DIR", help="a batch output directory (holding results.csv)")
    p.add_argument("--no-html", action="store_true", help="Markdown only")
    p.set_defaults(func=report_handler)


handler = report_handler
