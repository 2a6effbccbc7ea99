"""The numbers of `flowtrack report`: the metrics it summarises and their percentile rows, the
runs grouped by scenario, model and planner, the worst-first ranking of runs and the command
that re-runs one, and the per-family table of generated campaigns."""

from __future__ import annotations

import shlex

import numpy as np

from flowtrack.sim.batch.document import Table
from flowtrack.sim.batch.rows import ResultRow, column
from flowtrack.sim.scenario.generate import SAFETY_MARGIN_M, family_of
from flowtrack.sim.scenario.overrides import format_value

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


# ----------------------------------------------------------------------------------------------
# Numbers
# ----------------------------------------------------------------------------------------------
def fmt_number(x: float) -> str:
    return "-" if not np.isfinite(x) else f"{x:.4g}"


def percentile_row(values: np.ndarray) -> tuple[str, ...]:
    v = values[np.isfinite(values)]
    if v.size == 0:
        return ("0",) + ("-",) * (len(PERCENTILES) + 2)
    return (
        (str(v.size), fmt_number(v.min()))
        + tuple(fmt_number(np.percentile(v, p)) for p in PERCENTILES)
        + (fmt_number(v.max()),)
    )


def groups_of(rows: list[ResultRow]) -> dict[tuple[str, str, str], list[ResultRow]]:
    """The runs per (scenario, model, planner kind), sorted by that key."""
    out: dict[tuple[str, str, str], list[ResultRow]] = {}
    for r in rows:
        out.setdefault((r.scenario, r.model, r.planner_label), []).append(r)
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


def by_family(rows: list[ResultRow]) -> dict[tuple[str, str, str], list[ResultRow]]:
    out: dict[tuple[str, str, str], list[ResultRow]] = {}
    for r in rows:
        fam = family_of(r.scenario)
        if fam is not None:
            out.setdefault((fam, r.model, r.planner_label), []).append(r)
    return dict(sorted(out.items()))


def safety_margin_of(row: ResultRow) -> float:
    """The planner's ``safety_margin_m`` of a generated encounter's run: the generator's, unless the
    run overrode it (``--set planner.safety_margin_m`` or a grid)."""
    return float(row.overrides.get("planner.safety_margin_m", SAFETY_MARGIN_M))


def inside_margin(rs: list[ResultRow]) -> int:
    """How many of the runs passed closer to an obstacle than their ``safety_margin_m``."""
    return sum(bool(r.value("min_clearance_m") < safety_margin_of(r)) for r in rs)


def family_table(rows: list[ResultRow]) -> Table | None:
    """Per family, model and planner: collisions, runs inside the safety margin, diverged runs,
    clearance and settled-standoff percentiles, settle rate; None when no row is a generated encounter."""
    fams = by_family(rows)
    if not fams:
        return None
    out = []
    for (fam, model, planner), rs in fams.items():
        coll = column(rs, "collisions")
        clear = column(rs, "min_clearance_m")
        settled = [r for r in rs if np.isfinite(r.value("settle_time_s"))]
        sto = column(settled, "standoff_error_rms_m")
        sto = sto[np.isfinite(sto)]
        c = clear[np.isfinite(clear)]
        out.append(
            (
                fam,
                model,
                planner,
                str(len(rs)),
                str(int(np.nansum(coll))),
                str(int(np.sum(coll > 0))),
                str(inside_margin(rs)),
                str(sum(not r.completed for r in rs)),
                *(fmt_number(np.percentile(c, q)) if c.size else "-" for q in (0, 5, 50)),
                *(fmt_number(np.percentile(sto, q)) if sto.size else "-" for q in (50, 90)),
                str(len(rs) - len(settled)),
                f"{100.0 * len(settled) / len(rs):.1f} %",
            )
        )
    return Table(
        (
            "family",
            "model",
            "planner",
            "runs",
            "collisions",
            "runs with collision",
            "runs inside safety margin",
            "diverged/aborted",
            "min clearance min m",
            "p5 m",
            "p50 m",
            "settled standoff RMS p50 m",
            "p90 m",
            "never settled",
            "settle rate",
        ),
        tuple(out),
    )


def worst_per_family(rows: list[ResultRow]) -> list[tuple[str, ResultRow]]:
    return [(fam, sorted(rs, key=badness)[0]) for (fam, _, _), rs in by_family(rows).items()]
