"""``flowtrack batch``: the command line of a batch, and the summary it prints."""

from __future__ import annotations

import argparse
import shlex
import signal
import sys
import time
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from flowtrack.sim.batch.engines import run_batch, run_from_file
from flowtrack.sim.batch.plan import BatchError, plan_batch
from flowtrack.sim.batch.process import load_runner as _load_runner
from flowtrack.sim.batch.process import sigterm_to_interrupt as _sigterm_to_interrupt
from flowtrack.sim.batch.rows import RESULTS_FILE, ResultRow, ResultsError, column
from flowtrack.sim.run.results import OutputError, check_output_dir
from flowtrack.sim.scenario.overrides import OverrideError, parse_grid, parse_override
from flowtrack.sim.scenario.spec import ScenarioError, one_line


def summary_table(rows: list[ResultRow]) -> str:
    """A plain-text table: per scenario and model, runs, passed, failed, errors, clearance and standoff error."""
    groups: dict[tuple[str, str], list[ResultRow]] = {}
    for r in rows:
        groups.setdefault((r.scenario, r.model), []).append(r)
    head = ("scenario", "model", "runs", "passed", "exp.failed", "errors", "min clear. m", "standoff rms p50 m")
    lines = [head]
    for (scen, model), rs in sorted(groups.items()):
        clear = column(rs, "min_clearance_m")
        clear = clear[np.isfinite(clear)]
        sto = column(rs, "standoff_error_rms_m")
        sto = sto[np.isfinite(sto)]
        lines.append(
            (
                scen,
                model,
                str(len(rs)),
                str(sum(r.passed for r in rs)),
                str(sum(bool(r.expect_failed) for r in rs)),
                str(sum(not r.completed for r in rs)),
                f"{clear.min():.1f}" if clear.size else "-",
                f"{np.median(sto):.2f}" if sto.size else "-",
            )
        )
    widths = [max(len(line[i]) for line in lines) for i in range(len(head))]
    out = [
        "  ".join(c.ljust(w) if i < 2 else c.rjust(w) for i, (c, w) in enumerate(zip(line, widths))) for line in lines
    ]
    out.insert(1, "  ".join("-" * w for w in widths))
    return "\n".join(out)


def batch_handler(args: argparse.Namespace) -> int:
    """``flowtrack batch``: 0 when every run passed, 1 when a run failed or errored, 2 on a usage error
    (including an output folder that cannot be written or resumed, and an unreachable Dask
    scheduler), 130 when stopped."""
    if getattr(args, "triage", None) is not None:  # point-mass, then the worst in 6-DOF
        from flowtrack.sim.search.triage import triage_handler

        return triage_handler(args)
    try:
        sets = [parse_override(s) for s in args.set or []]
        grid = [parse_grid(g) for g in args.grid or []]
        models: list[str | None] = (
            [m.strip() for m in args.model.split(",") if m.strip()] if args.model is not None else [None]
        )
        if not models:
            raise BatchError(f"--model {args.model!r}: names no model (give M or M1,M2,...)")
        if args.workers is not None and args.workers < 0:
            raise BatchError(f"--workers must be >= 0 (0 runs serially in this process), got {args.workers}")
        runner = _load_runner(args.runner) if args.runner else run_from_file
        if args.resume and not args.out:
            raise BatchError("--resume needs --out DIR (the batch to continue)")
        try:
            plan = plan_batch(args.scenarios, seeds=args.seeds, sets=sets, grid=grid, models=models)
        except ScenarioError as exc:  # the loader's message names file, key, problem
            raise BatchError(str(exc)) from None
        for w in plan.warnings:
            print(f"flowtrack batch: warning: {w}", file=sys.stderr)
        out = check_output_dir(Path(args.out) if args.out else Path("runs") / time.strftime("batch-%Y%m%d-%H%M%S"))
        previous = signal.signal(signal.SIGTERM, _sigterm_to_interrupt)
        try:
            print(f"flowtrack batch: {len(plan.specs)} runs -> {out / RESULTS_FILE}", file=sys.stderr)
            outcome = run_batch(
                plan,
                out,
                workers=args.workers,
                dask=args.dask,
                resume=args.resume,
                runner=runner,
                progress=not args.no_progress,
            )
        finally:
            signal.signal(signal.SIGTERM, previous)
    except (BatchError, OverrideError, ResultsError) as exc:
        print(f"flowtrack batch: error: {one_line(str(exc))}", file=sys.stderr)
        return 2
    except OutputError as exc:
        print(f"flowtrack batch: error: {exc.message}", file=sys.stderr)
        return 2
    except OSError as exc:  # the output folder or a file in it cannot be created or written
        where = f"{exc.filename}: " if exc.filename else ""
        print(f"flowtrack batch: error: {where}cannot write: {exc.strerror or exc}", file=sys.stderr)
        return 2
    if outcome.interrupted:
        print(
            f"flowtrack batch: stopped after {len(outcome.rows)}/{outcome.total} runs; "
            f"continue with: flowtrack batch ... --out {shlex.quote(str(out))} --resume",
            file=sys.stderr,
        )
        return 130
    print(summary_table(outcome.rows))
    failed = outcome.failed
    if outcome.skipped:
        print(f"({outcome.skipped} runs were already done, {outcome.ran} run now)")
    print(f"{len(outcome.rows) - len(failed)}/{len(outcome.rows)} runs passed; results in {out / RESULTS_FILE}")
    return 1 if failed else 0


def add_batch_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("scenarios", nargs="+", metavar="SCENARIO_OR_DIR", help="scenario TOML files or directories of them")
    p.add_argument(
        "--seeds", type=int, default=1, help="seeds per scenario and grid point (default 1: the scenario's seed)"
    )
    p.add_argument(
        "--set", action="append", metavar="KEY=VALUE", help="override a scenario key in every run (repeatable)"
    )
    p.add_argument(
        "--grid", action="append", metavar="KEY=V1,V2,...", help="sweep a key; several --grid give the cross product"
    )
    p.add_argument(
        "--model", metavar="M[,M2...]", help="fly this uav.model instead of the scenario's (a list sweeps models)"
    )
    p.add_argument(
        "--workers", type=int, default=None, help="processes (default: all cores); 0 = serial in this process"
    )
    p.add_argument(
        "--dask", metavar="ADDRESS", help="run on a Dask cluster: a scheduler address, or 'local' for a LocalCluster"
    )
    p.add_argument("--out", metavar="DIR", help="output directory (default runs/batch-<timestamp>)")
    p.add_argument("--resume", action="store_true", help="continue the batch in --out DIR, skipping finished runs")
    p.add_argument(
        "--runner", metavar="MODULE:FUNCTION", help="fly runs with this function instead of the simulator (testing)"
    )
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    from flowtrack.sim.search.cli import add_batch_arguments as add_triage_arguments

    add_triage_arguments(p)


def register_cli(subparsers) -> None:
    """Add the ``batch`` subcommand to an argparse subparsers object."""
    p = subparsers.add_parser("batch", help="run a sweep / Monte Carlo batch on all cores or a Dask cluster")
    add_batch_arguments(p)
    p.set_defaults(func=batch_handler)


handler = batch_handler


def main(argv: Sequence[str] | None = None) -> int:
    """Stand-alone entry point (``python -m flowtrack.sim.batch.cli batch ...``)."""
    parser = argparse.ArgumentParser(prog="flowtrack")
    sub = parser.add_subparsers(dest="command", required=True)
    register_cli(sub)
    args = parser.parse_args(argv)
    return args.func(args)


if __name__ == "__main__":
    sys.exit(main())
