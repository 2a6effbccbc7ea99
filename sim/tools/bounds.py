"""``python -m flowtrack.sim.tools.bounds``: set the ``[expect]`` bounds of scenario files by one rule.

The rule (docs/scenario-format.md, "How the bundled bounds are set"): fly each file N seeds
(seed 0 is the file's own seed, the others ``flowtrack batch --seeds N`` derives) with the model
the bounds are for; for each bound the file sets, take the worst seed and add 10 % of its size,
rounded outward to 0.1 m:

- an upper bound (``standoff_error_rms_m``, ``standoff_error_max_m``, ``height_error_rms_m``):
  ``worst + 0.1 * |worst|``, rounded up;
- the lower bound ``min_clearance_m``: ``worst - 0.1 * |worst|``, rounded down.

``collisions`` is a requirement, not a statistic: it is left as written, and a seed that
collides is reported.  ``settle_s`` is where the measurement starts, not a bound.  The bounds of
the file's own model are set from its own model's flights (``[expect]``, or ``[expect.<model>]``
where that table sets the key), and an ``[expect.point-mass]`` table of a 6-DOF file from
point-mass flights; a table for another model is left as written (its flights are not flown).
Since seed 0 is among the N, the pytest item of each file (its own seed and model) meets the
new bounds as long as the flights stay the same.

Usage::

    python -m flowtrack.sim.tools.bounds scenarios/ --seeds 20 --out runs/bounds          # print
    python -m flowtrack.sim.tools.bounds scenarios/ --seeds 20 --out runs/bounds --write  # and rewrite

The flights are ordinary batches in ``OUT/<model>/`` (resumed when they are already there);
``--from DIR ...`` takes them from batches flown before (their first ``--seeds`` seeds).
"""

from __future__ import annotations

import argparse
import math
import re
import sys
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

from flowtrack.sim.scenario.loader import read_table

MARGIN = 0.10  # of the worst seed's |value|
STEP_M = 0.1  # rounding, outward
UPPER = ("standoff_error_rms_m", "standoff_error_max_m", "height_error_rms_m")
LOWER = ("min_clearance_m",)
POINT_MASS = "point-mass"


def rule(key: str, worst: float) -> float:
    """The bound for ``key`` from the worst seed's value (see the module docstring)."""
    if key in LOWER:
        steps = math.floor(round((worst - MARGIN * abs(worst)) / STEP_M, 6))
    else:
        steps = math.ceil(round((worst + MARGIN * abs(worst)) / STEP_M, 6))
    return round(steps * STEP_M, 6)


@dataclass(frozen=True, slots=True)
class Bound:
    path: Path
    table: str  # "expect" or "expect.<model>"
    model: str  # the model whose flights set it
    key: str
    old: float
    worst: float | None  # None: some seed has no value (or did not complete)
    new: float | None
    seeds: int
    note: str = ""


def _tables(path: Path) -> tuple[str, dict, dict]:
    raw = read_table(path)
    expect = raw.get("expect", {})
    return (
        raw["uav"]["model"],
        {k: v for k, v in expect.items() if not isinstance(v, dict)},
        {k: v for k, v in expect.items() if isinstance(v, dict)},
    )


def targets(path: Path) -> list[tuple[str, str, str, float]]:
    """(table, model, key, current bound) of every bound this rule sets in ``path``."""
    own, base, per_model = _tables(path)
    out = []
    for model in dict.fromkeys([own] + ([POINT_MASS] if POINT_MASS in per_model else [])):
        extra = per_model.get(model, {})
        for key in LOWER + UPPER:
            if key in extra:
                out.append((f"expect.{model}", model, key, float(extra[key])))
            elif key in base and model == own:
                out.append(("expect", model, key, float(base[key])))
    return out


def fly(files: Sequence[Path], seeds: int, out: Path, workers: int | None) -> dict[str, list]:
    """Every model's batch of ``files`` (N seeds), in ``out/<model>/``; rows by model."""
    from flowtrack.sim.batch.engines import run_batch
    from flowtrack.sim.batch.plan import plan_batch

    models: dict[str, list[Path]] = {}
    for f in files:
        for _, model, _, _ in targets(f):
            models.setdefault(model, [])
            if f not in models[model]:
                models[model].append(f)
    rows = {}
    for model, mine in models.items():
        d = out / model
        plan = plan_batch(mine, seeds=seeds, models=(model,))
        rows[model] = run_batch(plan, d, workers=workers, resume=(d / "batch.json").exists(), progress=False).rows
    return rows


def propose(files: Sequence[Path], rows_by_model: dict[str, list]) -> list[Bound]:
    out = []
    for f in files:
        for table, model, key, old in targets(f):
            name = read_table(f)["name"]
            mine = [r for r in rows_by_model.get(model, []) if r.scenario == name]
            values = [r.value(key) for r in mine]
            collided = sum(1 for r in mine if r.collisions)
            note = f"{collided} seeds collide" if collided else ""
            if not mine:
                out.append(Bound(f, table, model, key, old, None, None, 0, f"no {model} flights: left as is"))
                continue
            if any(not r.completed for r in mine) or any(not math.isfinite(v) for v in values):
                out.append(Bound(f, table, model, key, old, None, None, len(mine), "a seed has no value: left as is"))
                continue
            worst = min(values) if key in LOWER else max(values)
            out.append(Bound(f, table, model, key, old, worst, rule(key, worst), len(mine), note))
    return out


def rewrite(path: Path, bounds: Sequence[Bound]) -> str:
    """The file's text with each bound's ``key = value`` line in its table set to the new value."""
    lines = path.read_text(encoding="utf-8").splitlines(keepends=True)
    table = ""
    todo = {(b.table, b.key): b.new for b in bounds if b.new is not None}
    for i, line in enumerate(lines):
        head = re.match(r"\s*\[([^\[\]]+)\]\s*(#.*)?$", line)
        if head:
            table = head.group(1).strip()
            continue
        m = re.match(r"(\s*)([A-Za-z0-9_]+)(\s*=\s*)([^#\n]*?)(\s*#.*)?(\n?)$", line)
        if m and (table, m.group(2)) in todo:
            value = todo.pop((table, m.group(2)))
            lines[i] = f"{m.group(1)}{m.group(2)}{m.group(3)}{value:.1f}{m.group(5) or ''}{m.group(6)}"
    if todo:
        raise ValueError(f"{path}: could not find {', '.join(f'[{t}] {k}' for t, k in todo)}")
    return "".join(lines)


def main(argv: Sequence[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m flowtrack.sim.tools.bounds", description=__doc__.split("\n\n")[0])
    p.add_argument("scenarios", nargs="+", help="scenario files or folders")
    p.add_argument("--seeds", type=int, default=20, help="seeds per file (default 20; seed 0 is the file's)")
    p.add_argument("--out", default="runs/bounds", help="where the batches go (default runs/bounds)")
    p.add_argument("--workers", type=int, default=None, help="processes (default: all cores)")
    p.add_argument(
        "--from",
        dest="batches",
        nargs="+",
        metavar="BATCH_DIR",
        help="take the flights from these batch folders instead of flying (rows by their model)",
    )
    p.add_argument("--write", action="store_true", help="rewrite the files' bounds (else only print them)")
    args = p.parse_args(argv)
    from flowtrack.sim.batch.plan import BatchError, expand_scenarios
    from flowtrack.sim.batch.rows import RESULTS_FILE, ResultsError, read_rows

    try:
        if args.seeds < 1:
            raise BatchError(f"--seeds must be >= 1, got {args.seeds}")
        files = expand_scenarios(args.scenarios)
        if args.batches:
            rows: dict[str, list] = {}
            for d in args.batches:
                for r in read_rows(Path(d) / RESULTS_FILE):
                    if r.seed_index < args.seeds:
                        rows.setdefault(r.model, []).append(r)
        else:
            rows = fly(files, args.seeds, Path(args.out), args.workers)
        bounds = propose(files, rows)
    except (BatchError, ResultsError) as exc:
        print(f"bounds: error: {exc}", file=sys.stderr)
        return 2
    print("| file | table | model | key | seeds | worst seed | bound before | bound now | note |")
    print("|---|---|---|---|---|---|---|---|---|")
    for b in bounds:
        worst = "-" if b.worst is None else f"{b.worst:.2f}"
        new = "-" if b.new is None else f"{b.new:.1f}"
        print(
            f"| {b.path.name} | [{b.table}] | {b.model} | {b.key} | {b.seeds} | {worst} | {b.old:g} | {new} | {b.note} |"
        )
    if args.write:
        for f in files:
            mine = [b for b in bounds if b.path == f]
            if mine:
                f.write_text(rewrite(f, mine), encoding="utf-8")
    return 0


if __name__ == "__main__":
    sys.exit(main())
