"""``flowtrack batch SCENARIOS --triage K``: fly everything point-mass, the K worst again in 6-DOF.

The screen is an ordinary batch flown point-mass (``OUT/point-mass/``); its runs are ranked worst
first (errors, failed bounds, least clearance, largest standoff error: the report's order) and
the K worst are flown again, same scenario, seed and overrides, with ``--triage-model`` (default
:data:`DEFAULT_MODEL`) in ``OUT/6dof/``.  Both are batch folders (``flowtrack report`` reads them;
``--resume`` continues either).

How well the fidelities agree, over the K pairs (``OUT/triage.md``, ``OUT/triage.json``): the
Spearman rank correlation (``scipy.stats.spearmanr``) of the minimum clearance and of the
standoff RMS error, and every pair where they disagree about pass/fail (each fidelity judged by
the file's bounds for its model).  The K worst are a chosen slice of the runs, so their ranks
correlate less than all runs' would (range restriction): ``--triage`` with K at least the number
of runs confirms them all.

Exit status: as ``flowtrack batch``: 0 every run passed in both fidelities, 1 one failed, 2 a usage
error, 130 stopped.
"""

from __future__ import annotations

import argparse
import json
import math
import shlex
import sys
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from flowtrack.sim.batch.plan import BatchError, BatchPlan, RunSpec, describe_scenario, make_run_id, plan_batch
from flowtrack.sim.batch.report_numbers import badness
from flowtrack.sim.batch.rows import MANIFEST_FILE, ResultRow, ResultsError
from flowtrack.sim.run.results import OutputError, check_output_dir
from flowtrack.sim.scenario.overrides import OverrideError, parse_grid, parse_override
from flowtrack.sim.scenario.spec import POINT_MASS, ScenarioError, one_line
from flowtrack.sim.search.ledger import atomic_write

DEFAULT_MODEL = "aerosonde"
METRICS = ("min_clearance_m", "standoff_error_rms_m")


@dataclass(frozen=True, slots=True)
class Agreement:
    metric: str
    pairs: int
    rho: float | None
    p_value: float | None


@dataclass(frozen=True)
class Triage:
    screen: list[ResultRow]
    pairs: list[tuple[ResultRow, ResultRow]]
    agreement: list[Agreement]
    disagree: list[tuple[ResultRow, ResultRow]]
    model: str

    @property
    def failed(self) -> bool:
        return any(not r.passed for r in self.screen) or any(not b.passed for _, b in self.pairs)


def spearman(a: np.ndarray, b: np.ndarray) -> tuple[int, float | None, float | None]:
    """(pairs with both values, rho, p) over the finite pairs; rho None below 3 pairs or for a constant side."""
    from scipy.stats import spearmanr

    ok = np.isfinite(a) & np.isfinite(b)
    n = int(ok.sum())
    if n < 3 or np.ptp(a[ok]) == 0.0 or np.ptp(b[ok]) == 0.0:
        return n, None, None
    res = spearmanr(a[ok], b[ok])
    return n, float(res.statistic), float(res.pvalue)


def confirm_plan(screen_plan: BatchPlan, worst: list[ResultRow], model: str) -> BatchPlan:
    """The 6-DOF runs of ``worst``: the same scenario, seed and overrides, flown with ``model``."""
    by_id = {s.run_id: s for s in screen_plan.specs}
    specs = []
    for i, row in enumerate(worst):
        s = by_id[row.run_id]
        specs.append(
            RunSpec(
                i,
                make_run_id(s.scenario_name, s.seed, s.grid, model),
                s.scenario_path,
                s.scenario_name,
                s.seed_index,
                s.seed,
                model,
                model,
                s.overrides,
                s.grid,
            )
        )
    manifest = {"format": 1, "triage_of": [r.run_id for r in worst], "model": model, "runs": len(specs)}
    return BatchPlan(tuple(specs), screen_plan.grid_keys, manifest)


def triage(
    scenarios,
    out: Path,
    k: int,
    *,
    model: str = DEFAULT_MODEL,
    seeds: int = 1,
    sets=(),
    grid=(),
    workers=None,
    dask=None,
    resume=False,
    runner=None,
    progress=True,
) -> Triage:
    from flowtrack.sim.batch.engines import run_batch, run_from_file

    if k < 1:
        raise BatchError(f"--triage must be >= 1, got {k}")
    if model == POINT_MASS:
        raise BatchError("--triage-model point-mass: the confirmation is the 6-DOF fidelity; name a JSBSim model")
    try:
        screen_plan = plan_batch(scenarios, seeds=seeds, sets=sets, grid=grid, models=[POINT_MASS])
        for path in sorted({s.scenario_path for s in screen_plan.specs}):  # the 6-DOF model flies them all
            describe_scenario(Path(path), {**dict(sets), "uav.model": model})
    except ScenarioError as exc:
        raise BatchError(str(exc)) from None
    common = dict(workers=workers, dask=dask, runner=runner or run_from_file, progress=progress)
    screen_dir, six_dir = out / "point-mass", out / "6dof"
    screen = run_batch(screen_plan, screen_dir, resume=resume and (screen_dir / MANIFEST_FILE).is_file(), **common)
    if screen.interrupted:
        raise KeyboardInterrupt
    worst = sorted(screen.rows, key=badness)[:k]
    six = run_batch(
        confirm_plan(screen_plan, worst, model),
        six_dir,
        resume=resume and (six_dir / MANIFEST_FILE).is_file(),
        **common,
    )
    if six.interrupted:
        raise KeyboardInterrupt
    by_key = {(r.scenario, r.seed, r.grid): r for r in six.rows}
    pairs = [(w, by_key[(w.scenario, w.seed, w.grid)]) for w in worst]
    agreement = []
    for metric in METRICS:
        a = np.array([p.value(metric) for p, _ in pairs])
        b = np.array([s.value(metric) for _, s in pairs])
        agreement.append(Agreement(metric, *spearman(a, b)))
    disagree = [(p, s) for p, s in pairs if p.passed != s.passed]
    t = Triage(sorted(screen.rows, key=lambda r: r.index), pairs, agreement, disagree, model)
    write_report(t, out)
    return t


def _verdict(row: ResultRow) -> str:
    if row.passed:
        return "pass"
    return "fail: " + (", ".join(row.expect_failed) or row.termination.value)


def _g(x: float | None) -> str:
    return "-" if x is None or not math.isfinite(x) else f"{x:.3g}"


def to_markdown(t: Triage) -> str:
    lines = [
        "# Triage across fidelities",
        "",
        f"{len(t.screen)} runs flown point-mass; the {len(t.pairs)} worst flown again with {t.model}.",
        "",
        "## Rank agreement (Spearman, over the confirmed pairs)",
        "",
        "| metric | pairs | rho | p |",
        "|---|---|---|---|",
    ]
    lines += [f"| {a.metric} | {a.pairs} | {_g(a.rho)} | {_g(a.p_value)} |" for a in t.agreement]
    lines += [
        "",
        "## Pairs",
        "",
        f"| run | point-mass clearance m | {t.model} clearance m | point-mass standoff RMS m | "
        f"{t.model} standoff RMS m | point-mass | {t.model} |",
        "|---|---|---|---|---|---|---|",
    ]
    for p, s in t.pairs:
        lines.append(
            f"| {p.scenario}/seed={p.seed} | {_g(p.min_clearance_m)} | {_g(s.min_clearance_m)} | "
            f"{_g(p.standoff_error_rms_m)} | {_g(s.standoff_error_rms_m)} | {_verdict(p)} | {_verdict(s)} |"
        )
    lines += ["", "## Where the fidelities disagree about pass/fail", ""]
    if t.disagree:
        lines += [
            f"- {p.scenario}/seed={p.seed}: point-mass {_verdict(p)}, {t.model} {_verdict(s)}" for p, s in t.disagree
        ]
    else:
        lines.append("Nowhere: every confirmed pair has the same verdict in both.")
    return "\n".join(lines) + "\n"


def write_report(t: Triage, out: Path) -> None:
    data = {
        "model": t.model,
        "runs": len(t.screen),
        "confirmed": len(t.pairs),
        "agreement": [asdict(a) for a in t.agreement],
        "disagree": [{"run": p.run_id, "point_mass": _verdict(p), "six_dof": _verdict(s)} for p, s in t.disagree],
    }
    atomic_write(out / "triage.json", json.dumps(data, indent=2) + "\n")
    atomic_write(out / "triage.md", to_markdown(t))


def triage_handler(args: argparse.Namespace) -> int:
    """``flowtrack batch ... --triage K`` (called by the batch command)."""
    from flowtrack.sim.batch.process import load_runner as _load_runner

    out = Path(args.out or "runs")
    try:
        if args.model is not None:
            raise BatchError("--triage flies point-mass and then --triage-model: give no --model")
        out = check_output_dir(Path(args.out) if args.out else Path("runs") / time.strftime("triage-%Y%m%d-%H%M%S"))
        t = triage(
            args.scenarios,
            out,
            args.triage,
            model=args.triage_model,
            seeds=args.seeds,
            sets=[parse_override(s) for s in args.set or []],
            grid=[parse_grid(g) for g in args.grid or []],
            workers=args.workers,
            dask=args.dask,
            resume=args.resume,
            runner=_load_runner(args.runner) if args.runner else None,
            progress=not args.no_progress,
        )
    except (BatchError, OverrideError, ResultsError) as exc:
        print(f"flowtrack batch: error: {one_line(str(exc))}", file=sys.stderr)
        return 2
    except OutputError as exc:
        print(f"flowtrack batch: error: {exc.message}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(
            f"flowtrack batch: stopped; continue with: flowtrack batch ... --triage {args.triage} "
            f"--out {shlex.quote(str(out))} --resume",
            file=sys.stderr,
        )
        return 130
    print(to_markdown(t).split("## Pairs")[0].rstrip())
    print(f"{len(t.disagree)} of {len(t.pairs)} confirmed runs disagree about pass/fail; report in {out / 'triage.md'}")
    return 1 if t.failed else 0
