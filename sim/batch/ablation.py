"""``flowtrack ablate``: every obstacle scenario in four planner modes over many seeds.

Modes (pure LGVF, fixed IFDS coefficients with and without the turn guard of docs/method.md §6.7, and the optimised coefficients):

- ``lgvf``: pure LGVF, no avoidance (``planner.avoidance = "none"``);
- ``ifds-flow``: IFDS with the scenario's fixed coefficients and no turn guard
  (``planner.optimize = false``, ``planner.turn_guard = false``): the flow alone;
- ``ifds-fixed``: IFDS with the scenario's fixed coefficients (``planner.optimize = false``);
- ``ifds-optimised``: IFDS with the receding-horizon optimisation (``planner.optimize = true``).

Each mode is one batch (flowtrack.sim.batch) in ``DIR/<mode>/``, so an interrupted ablation resumes
with ``--resume`` and loses nothing.  The table (``DIR/ablation.md`` and ``ablation.csv``)
gives per scenario and mode: runs with a collision, total collisions, the minimum and mean over
seeds of the minimum clearance, the mean standoff error RMS, the mean settle time (and how
many runs never settled) and the planner's mean and max cycle time.
"""

from __future__ import annotations

import argparse
import csv
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from flowtrack.sim.batch.engines import run_batch
from flowtrack.sim.batch.plan import BatchError, plan_batch
from flowtrack.sim.batch.rows import ResultRow, ResultsError, column
from flowtrack.sim.scenario import obstacle_scenarios  # noqa: F401  (flowtrack ablate's default set)

MODES: dict[str, tuple[tuple[str, object], ...]] = {
    "lgvf": (("planner.avoidance", "none"),),
    "ifds-flow": (("planner.avoidance", "ifds"), ("planner.optimize", False), ("planner.turn_guard", False)),
    "ifds-fixed": (("planner.avoidance", "ifds"), ("planner.optimize", False)),
    "ifds-optimised": (("planner.avoidance", "ifds"), ("planner.optimize", True)),
}


@dataclass(frozen=True, slots=True)
class AblationRow:
    scenario: str
    mode: str
    runs: int
    errors: int
    runs_with_collision: int
    collisions: int
    min_clearance_m: float
    mean_min_clearance_m: float
    standoff_error_rms_m: float
    settle_time_s: float
    unsettled: int
    planner_ms_mean: float
    planner_ms_max: float
    oracle_m: float = math.nan   # the clairvoyant point-mass oracle's settled standoff RMS (flowtrack oracle)

    @property
    def standoff_over_oracle(self) -> float:
        """The planner's score: its mean settled standoff RMS over the oracle's (NaN without an oracle)."""
        return self.standoff_error_rms_m / self.oracle_m if self.oracle_m > 0.0 else math.nan


def oracle_values(rows: list[ResultRow]) -> dict[str, float]:
    """The oracle's settled standoff RMS per scenario (file seed; cached by flowtrack oracle)."""
    from flowtrack.sim.oracle.command import OracleFailed, oracle_standoff_rms

    out: dict[str, float] = {}
    for r in rows:
        if r.scenario not in out:
            try:
                out[r.scenario] = oracle_standoff_rms(r.scenario_path)
            except OracleFailed:
                out[r.scenario] = math.nan
    return out


def summarise(rows_by_mode: dict[str, list[ResultRow]], oracle: dict[str, float] | None = None) -> list[AblationRow]:
    """Per scenario and mode, the numbers of the ablation table; rows of runs that raised are counted, not averaged.
    ``oracle``: the oracle's settled standoff RMS per scenario, for the "÷ oracle" column."""
    out = []
    scenarios = sorted({r.scenario for rows in rows_by_mode.values() for r in rows})
    for scenario in scenarios:
        for mode, rows in rows_by_mode.items():
            mine = [r for r in rows if r.scenario == scenario]
            ok = [r for r in mine if not r.error]
            if not mine:
                continue
            coll = column(ok, "collisions")
            clear = column(ok, "min_clearance_m")
            settle = column(ok, "settle_time_s")
            nan_mean = (lambda a: float(np.nanmean(a)) if np.isfinite(a).any() else math.nan)
            out.append(AblationRow(
                scenario, mode, len(mine), len(mine) - len(ok),
                int(np.sum(coll > 0)), int(np.nansum(coll)),
                float(np.nanmin(clear)) if np.isfinite(clear).any() else math.nan, nan_mean(clear),
                nan_mean(column(ok, "standoff_error_rms_m")),
                nan_mean(settle), int(np.sum(~np.isfinite(settle))),
                nan_mean(column(ok, "planner_ms_mean")),
                float(np.nanmax(column(ok, "planner_ms_max"))) if ok else math.nan,
                (oracle or {}).get(scenario, math.nan),
            ))
    return out


HEADER = ("scenario", "mode", "runs", "runs with collision", "collisions", "min clearance m",
          "mean min clearance m", "standoff RMS m", "settle s (mean)", "never settled", "planner ms mean",
          "planner ms max", "standoff RMS ÷ oracle")


def _cells(r: AblationRow) -> list[str]:
    def num(x, digits=1):
        return "–" if not math.isfinite(x) else f"{x:.{digits}f}"

    return [r.scenario, r.mode, str(r.runs) + (f" ({r.errors} errors)" if r.errors else ""),
            str(r.runs_with_collision), str(r.collisions), num(r.min_clearance_m), num(r.mean_min_clearance_m),
            num(r.standoff_error_rms_m), num(r.settle_time_s), str(r.unsettled), num(r.planner_ms_mean, 2),
            num(r.planner_ms_max, 1), _ratio(r.standoff_over_oracle)]


def _ratio(x: float) -> str:
    # An oracle error of millimetres (no conflict with the circle) makes the ratio meaningless.
    return "–" if not math.isfinite(x) else ("> 1000" if x > 1000.0 else f"{x:.1f}")


def markdown_table(rows: list[AblationRow]) -> str:
    lines = ["| " + " | ".join(HEADER) + " |", "|" + "---|" * len(HEADER)]
    lines += ["| " + " | ".join(_cells(r)) + " |" for r in rows]
    # The summary over the obstacle scenarios: means per mode.
    lines.append("")
    lines.append("| mode | scenarios | runs with collision | worst min clearance m | mean standoff RMS m | mean settle s |")
    lines.append("|---|---|---|---|---|---|")
    for mode in dict.fromkeys(r.mode for r in rows):
        mine = [r for r in rows if r.mode == mode]
        lines.append(f"| {mode} | {len(mine)} | {sum(r.runs_with_collision for r in mine)} | "
                     f"{min(r.min_clearance_m for r in mine):.1f} | "
                     f"{np.nanmean([r.standoff_error_rms_m for r in mine]):.1f} | "
                     f"{np.nanmean([r.settle_time_s for r in mine]):.1f} |")
    return "\n".join(lines) + "\n"


def run_ablation(out_dir: Path, scenarios: list[Path], *, seeds: int, model: str | None, workers: int | None,
                 dask: str | None, resume: bool, progress: bool = True, oracle: bool = False) -> list[AblationRow]:
    rows_by_mode = {}
    for mode, sets in MODES.items():
        plan = plan_batch(scenarios, seeds=seeds, sets=sets, models=(model,))
        mode_dir = out_dir / mode
        # A mode that never started has nothing to resume: start it.
        outcome = run_batch(plan, mode_dir, workers=workers, dask=dask,
                            resume=resume and (mode_dir / "batch.json").exists(), progress=progress)
        rows_by_mode[mode] = outcome.rows
    all_rows = [r for rows in rows_by_mode.values() for r in rows]
    rows = summarise(rows_by_mode, oracle_values(all_rows) if oracle else None)
    out_dir.mkdir(parents=True, exist_ok=True)
    (out_dir / "ablation.md").write_text(markdown_table(rows))
    with open(out_dir / "ablation.csv", "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow([f.name for f in AblationRow.__dataclass_fields__.values()])
        for r in rows:
            w.writerow([getattr(r, f) for f in AblationRow.__dataclass_fields__])
    return rows


def ablate_handler(args: argparse.Namespace) -> int:
    scenarios = [Path(p) for p in args.scenarios] if args.scenarios else obstacle_scenarios()
    try:
        rows = run_ablation(Path(args.out), scenarios, seeds=args.seeds, model=args.model, workers=args.workers,
                            dask=args.dask, resume=args.resume, oracle=args.oracle)
    except (BatchError, ResultsError) as exc:
        print(f"flowtrack ablate: error: {exc}")
        return 2
    print(markdown_table(rows))
    print(f"wrote {Path(args.out) / 'ablation.md'} and ablation.csv")
    return 0


def register_cli(subparsers) -> None:
    p = subparsers.add_parser("ablate", help="every obstacle scenario in four planner modes over many seeds",
                              description="Fly every obstacle scenario in four planner modes over many seeds: "
                                          "lgvf (no avoidance), ifds-flow (fixed coefficients, no turn guard), "
                                          "ifds-fixed (fixed coefficients with the guard) and ifds-optimised "
                                          "(the default). One batch per mode in DIR/<mode>/ (resumable); the "
                                          "table goes to DIR/ablation.md and DIR/ablation.csv.")
    p.add_argument("scenarios", nargs="*", help="scenario files (default: every scenario with obstacles)")
    p.add_argument("--seeds", type=int, default=10, help="seeds per scenario and mode (default 10)")
    p.add_argument("--model", default="point-mass", help="model to fly (default point-mass)")
    p.add_argument("--workers", type=int, help="local worker processes (default: one per core)")
    p.add_argument("--dask", help="run on a Dask cluster (ADDRESS or 'local')")
    p.add_argument("--out", default="runs/ablation", help="output folder (default runs/ablation)")
    p.add_argument("--resume", action="store_true", help="skip runs already in DIR/<mode>/results.csv")
    p.add_argument("--oracle", action="store_true",
                   help="add the planner's score, settled standoff RMS ÷ the clairvoyant oracle's (flowtrack oracle; "
                        "10-70 s per scenario the first time, then cached)")
    p.set_defaults(func=ablate_handler)
