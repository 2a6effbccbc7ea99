"""`flowtrack ablate`: its command line, its handler (runs, tables, exit status) and the command
each table names as its source."""

from __future__ import annotations

import argparse
import shlex
import sys
from collections.abc import Sequence
from pathlib import Path

from flowtrack.sim.batch.ablation import DEFAULT_MODES, DEFAULT_SEEDS, MODES, run_ablation, select_modes
from flowtrack.sim.batch.plan import BatchError
from flowtrack.sim.batch.rows import ResultsError
from flowtrack.sim.scenario.loader import obstacle_scenarios
from flowtrack.sim.scenario.overrides import OverrideError, parse_override
from flowtrack.sim.scenario.spec import one_line


def command_line(args: argparse.Namespace, modes: Sequence[str]) -> str:
    """The command that makes this table, every option that changes a number spelled out."""
    parts = [
        "flowtrack",
        "ablate",
        *args.scenarios,
        "--modes",
        ",".join(modes),
        "--seeds",
        str(args.seeds),
        "--model",
        args.model,
    ]
    for s in args.set or []:
        parts += ["--set", s]
    if args.oracle:
        parts.append("--oracle")
    parts += ["--out", args.out]
    return shlex.join(parts)


def ablate_handler(args: argparse.Namespace) -> int:
    """``flowtrack ablate``: 0 when every run flew, 1 when a run raised, 2 on a usage error, 130 when stopped."""
    out = Path(args.out)
    try:
        modes = select_modes(args.modes)
        sets = [parse_override(s) for s in args.set or []]
        if args.seeds < 1:
            raise BatchError(f"--seeds must be >= 1, got {args.seeds}")
        scenarios = [Path(p) for p in args.scenarios] if args.scenarios else obstacle_scenarios()
        outcome = run_ablation(
            out,
            scenarios,
            seeds=args.seeds,
            model=args.model,
            modes=modes,
            sets=sets,
            workers=args.workers,
            dask=args.dask,
            resume=args.resume,
            oracle=args.oracle,
            progress=not args.no_progress,
            command=command_line(args, modes),
        )
    except (BatchError, ResultsError, OverrideError) as exc:
        print(f"flowtrack ablate: error: {one_line(str(exc))}", file=sys.stderr)
        return 2
    if outcome.interrupted:
        print(f"flowtrack ablate: stopped; continue with: {command_line(args, modes)} --resume", file=sys.stderr)
        return 130
    print((out / "ablation.md").read_text(encoding="utf-8"))
    for mode, r in outcome.failed:
        print(
            f"flowtrack ablate: mode {mode}: run {r.run_id} raised: {r.error} "
            f"(traceback in {out / mode / 'errors' / f'{r.index}.txt'})",
            file=sys.stderr,
        )
    print(f"wrote {out / 'ablation.md'}, ablation.csv and ablation.json")
    return 1 if outcome.failed else 0


def register_cli(subparsers) -> None:
    known = "; ".join(f"{m.name}: {m.about}" for m in MODES.values())
    p = subparsers.add_parser(
        "ablate",
        help="the obstacle scenarios in several planner modes over many seeds, with intervals and p-values",
        description="Fly every obstacle scenario in several planner modes over the same seeds and tabulate, per "
        "scenario and mode, each metric's mean with a 95 % bootstrap interval, and optimised against "
        "fixed (fixed-horizon, 2d-lgvf) as paired Wilcoxon tests. One batch per mode in DIR/<mode>/ "
        "(resumable); the table goes to DIR/ablation.md, every number to DIR/ablation.csv and the "
        f"p-values to DIR/ablation.json. Modes: {known}.",
    )
    p.add_argument("scenarios", nargs="*", help="scenario files (default: every scenario with obstacles)")
    p.add_argument(
        "--modes",
        metavar="M1,M2,...",
        help=f"modes to fly (default {','.join(DEFAULT_MODES)}; also: "
        f"{','.join(m for m in MODES if m not in DEFAULT_MODES)}; or any planner kind of "
        "flowtrack planners --list, flown at its settings)",
    )
    p.add_argument(
        "--seeds",
        type=int,
        default=DEFAULT_SEEDS,
        help=f"seeds per scenario and mode, the same in every mode (default {DEFAULT_SEEDS})",
    )
    p.add_argument(
        "--set",
        action="append",
        metavar="KEY=VALUE",
        help="override a scenario key in every run of every mode (repeatable; not a key a mode sets)",
    )
    p.add_argument("--model", default="point-mass", help="model to fly (default point-mass)")
    p.add_argument("--workers", type=int, help="local worker processes (default: one per core; 0 = serial)")
    p.add_argument("--dask", help="run on a Dask cluster (ADDRESS or 'local')")
    p.add_argument("--out", default="runs/ablation", help="output folder (default runs/ablation)")
    p.add_argument("--resume", action="store_true", help="skip runs already in DIR/<mode>/results.csv")
    p.add_argument("--no-progress", action="store_true", help="no progress bars")
    p.add_argument(
        "--oracle",
        action="store_true",
        help="add the planner's score, standoff RMS after settle_s ÷ the clairvoyant oracle's (flowtrack "
        "oracle; 10-70 s per scenario the first time, then cached)",
    )
    p.set_defaults(func=ablate_handler)
