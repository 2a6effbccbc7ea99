"""The oracle's columns of ``flowtrack report --oracle`` for a campaign of generated encounters:
for each family, model and planner, its worst run and its median run (by standoff RMS after
``settle_s``), each with the clairvoyant point-mass oracle's RMS of that encounter and the
planner over the oracle.  Only those two runs of each family are solved: every encounter is a
file of its own, and a campaign of a thousand would need a thousand solves (the bundled
scenarios' table, one solve per file, is in flowtrack.sim.batch.report)."""

from __future__ import annotations

import math

from flowtrack.sim.batch.ablation_tables import ratio_text
from flowtrack.sim.batch.document import Table
from flowtrack.sim.batch.report_numbers import badness, by_family, fmt_number
from flowtrack.sim.batch.rows import ResultRow

METRIC = "standoff_error_rms_m"


def family_picks(rs: list[ResultRow]) -> list[tuple[str, ResultRow]]:
    """("worst", the run ranked worst by the report's badness) and ("median", the run at the
    lower middle of the runs with a standoff RMS, ties by run index), or the worst alone."""
    scored = sorted((r for r in rs if math.isfinite(r.value(METRIC))), key=lambda r: (r.value(METRIC), r.index))
    picks = [("worst", sorted(rs, key=badness)[0])]
    if scored:
        picks.append(("median", scored[(len(scored) - 1) // 2]))
    return picks


def family_oracle_table(rows: list[ResultRow]) -> Table | None:
    """The table (module docstring); None when no row is a generated encounter.  An oracle that
    finds no path passing its replay check shows as "-"."""
    from flowtrack.sim.oracle.command import OracleFailed, oracle_standoff_rms

    fams = by_family(rows)
    if not fams:
        return None
    out = []
    for (fam, model, planner), rs in fams.items():
        for which, r in family_picks(rs):
            try:
                oracle = oracle_standoff_rms(r.scenario_path, seed=r.seed)
            except OracleFailed:
                oracle = math.nan
            rms = r.value(METRIC)
            ratio = rms / oracle if oracle > 0 else math.nan
            out.append(
                (
                    fam,
                    model,
                    planner,
                    which,
                    f"#{r.index} {r.run_id}",
                    fmt_number(rms),
                    fmt_number(oracle),
                    ratio_text(ratio),
                )
            )
    return Table(
        ("family", "model", "planner", "run", "id", "standoff RMS m", "oracle m", "standoff RMS ÷ oracle"), tuple(out)
    )
