"""What ``flowtrack falsify`` writes when its search is done: the worst files, ``summary.json``,
``falsify.md`` and the summary it prints.

A worst file is its candidate's scenario file, unchanged (the family's own ``[expect]`` bounds:
``flowtrack check`` on it fails exactly when the planner misses the family's contract), under a
comment that gives the search, the objective and the values of both fidelities.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import overload

from flowtrack.sim.batch.rows import ResultRow
from flowtrack.sim.search.ledger import CandidateRow, atomic_write
from flowtrack.sim.search.strategies import OBJECTIVES

SUMMARY_FILE = "summary.json"
REPORT_FILE = "falsify.md"
WORST_DIR = "worst"


def _num(x) -> str:
    return "-" if x is None or (isinstance(x, float) and not math.isfinite(x)) else f"{x:.2f}"


@overload
def _facts(row: CandidateRow | ResultRow) -> dict: ...
@overload
def _facts(row: None) -> None: ...
def _facts(row: CandidateRow | ResultRow | None) -> dict | None:
    """The values a report gives of one run (a candidates.csv row or a batch row)."""
    if row is None:
        return None
    term = row.termination if isinstance(row.termination, str) else row.termination.value
    return {
        "model": row.model,
        "termination": term,
        "collisions": row.collisions,
        "min_clearance_m": row.min_clearance_m,
        "standoff_error_rms_m": row.standoff_error_rms_m,
    }


def summary(out) -> dict:
    req, ledger = out.req, out.ledger
    metric = OBJECTIVES[req.objective][0]
    ranked = ledger.ranked()
    confirmed = []
    for rank, (cand, conf) in enumerate(out.confirmed, 1):
        confirmed.append(
            {
                "rank": rank,
                "id": cand.id,
                "file": cand.file,
                "score": cand.score,
                "worst_file": str((req.out / WORST_DIR / f"{cand.id}.toml").resolve()),
                "screen": _facts(cand),
                "confirm": _facts(conf),
            }
        )
    screen = list(out.screen_rows.values())
    return {
        "family": req.family,
        "search": req.search,
        "seed": req.seed,
        "objective": req.objective,
        "metric": metric,
        "budget": req.budget,
        "screened": len(ledger),
        "popsize": req.popsize,
        "screen_model": req.screen_model,
        "overrides": req.overrides,
        "screened_collisions": sum(1 for r in ranked if (r.collisions or 0) > 0),
        "screened_failed": sum(1 for r in screen if not r.passed),
        "worst_screen": _facts(ranked[0]) | {"id": ranked[0].id} if ranked else None,
        "confirmed": confirmed,
    }


def _worst_file(cand, conf: ResultRow | None, req, metric: str) -> str:
    lines = [
        f"# flowtrack falsify {req.family} --search {req.search} --seed {req.seed} --objective {req.objective}: "
        f"candidate {cand.eval} of {req.budget}",
        f"# {req.screen_model}: {metric} {_num(getattr(cand, metric))}, collisions {cand.collisions}, "
        f"{cand.termination}",
    ]
    if conf is not None:
        lines.append(
            f"# {conf.model}: {metric} {_num(getattr(conf, metric))}, collisions {conf.collisions}, "
            f"{conf.termination.value}"
        )
    return "\n".join(lines) + "\n" + Path(cand.file).read_text(encoding="utf-8")


def write_report(out) -> None:
    req = out.req
    data = summary(out)
    worst_dir = req.out / WORST_DIR
    worst_dir.mkdir(exist_ok=True)
    for cand, conf in out.confirmed:
        atomic_write(worst_dir / f"{cand.id}.toml", _worst_file(cand, conf, req, data["metric"]))
    atomic_write(req.out / SUMMARY_FILE, json.dumps(data, indent=2) + "\n")
    atomic_write(req.out / REPORT_FILE, to_markdown(data))


def _confirm_table(data: dict) -> list[str]:
    m = data["metric"]
    head = f"| rank | candidate | {data['screen_model']} {m} | 6-DOF model | 6-DOF {m} | collisions screen / 6-DOF |"
    lines = [head, "|---|---|---|---|---|---|"]
    for c in data["confirmed"]:
        conf = c["confirm"] or {}
        lines.append(
            f"| {c['rank']} | {c['id']} | {_num(c['screen'][m])} | {conf.get('model', '-')} | "
            f"{_num(conf.get(m))} | {c['screen']['collisions']} / {conf.get('collisions', '-')} |"
        )
    return lines


def to_markdown(data: dict) -> str:
    m = data["metric"]
    w = data["worst_screen"] or {}
    lines = [
        f"# flowtrack falsify: {data['family']}",
        "",
        f"Search {data['search']} (seed {data['seed']}, {data['popsize']} a generation), objective "
        f"{data['objective']} ({m}), {data['screened']} of {data['budget']} candidates screened "
        f"{data['screen_model']}; overrides {json.dumps(data['overrides']) if data['overrides'] else 'none'}.",
        "",
        f"- Worst screened: {w.get('id', '-')}, {m} {_num(w.get(m))}, collisions {w.get('collisions', '-')}.",
        f"- Screened candidates that collide: {data['screened_collisions']}; that fail the family's "
        f"[expect]: {data['screened_failed']}.",
        "",
        "## Confirmed in 6-DOF",
        "",
    ]
    lines += _confirm_table(data) if data["confirmed"] else ["None (--confirm 0)."]
    return "\n".join(lines) + "\n"


def text_summary(out) -> str:
    data = summary(out)
    m = data["metric"]
    w = data["worst_screen"] or {}
    lines = [
        f"falsify {data['family']}: {data['search']}, objective {data['objective']}, "
        f"{data['screened']} candidates screened {data['screen_model']} (seed {data['seed']})",
        f"  worst screened {m}: {_num(w.get(m))} ({w.get('id', '-')}); "
        f"{data['screened_collisions']} of {data['screened']} collide",
    ]
    if data["confirmed"]:
        lines.append(f"  the {len(data['confirmed'])} worst, confirmed:")
        lines += ["  " + line for line in _confirm_table(data) if not line.startswith("|---")]
    lines.append(f"  wrote {out.req.out / 'candidates.csv'}, {out.req.out / WORST_DIR}/, {out.req.out / REPORT_FILE}")
    return "\n".join(lines)
