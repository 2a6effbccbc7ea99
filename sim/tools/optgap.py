"""``flowtrack optgap``: how close the real-time optimiser gets to the best it could, on one
scenario (docs/method.md §6, "Measuring convergence: flowtrack optgap").

    flowtrack optgap SCENARIO [--model M] [--seed N] [--set KEY=VALUE ...] [--json] [--out FILE] [--save FILE]
    flowtrack optgap --replay FILE [--set planner.KEY=VALUE ...] [--json] [--out FILE]

The scenario is flown once (point-mass unless ``--model``) with ``planner.optimize`` on (a
``--set planner.optimize=false`` wins) and the optimiser recording every full optimisation
(flowtrack.planner.optimize.optgap.OptProblem); each is then solved offline
(flowtrack.planner.optimize.optgap.solve_offline, seeded by the run's seed) and the attained fractions
summarised.  A scenario with no obstacles, or whose planner builds no optimiser, is not flown:
the result is 0 cycles, said so in the table (the JSON has ``cycles`` 0 and a ``note``), exit 0.
``--save`` keeps the recorded problems and ``--replay`` runs the search again on them
(flowtrack.sim.tools.optgap_replay).
"""

from __future__ import annotations

import csv
import json
import sys
import time
from pathlib import Path

from flowtrack.planner.types import Avoidance
from flowtrack.sim.run.results import OutputError
from flowtrack.sim.scenario.spec import POINT_MASS, ScenarioError

CSV_FIELDS = (
    "time_s",
    "n_steps",
    "n_obstacles",
    "n_variables",
    "cost_default",
    "cost_realtime",
    "cost_best",
    "attained_fraction",
    "guard_rejected",
    "evaluations_realtime",
    "evaluations_offline",
    "solve_wall_s",
    "solve_cpu_s",
    "x_best",
    "x_realtime",
)
VECTOR_FIELDS = ("x_best", "x_realtime")  # (ρ0, σ0, θ) per optimised obstacle, space-separated


def _overrides(items: list[str]) -> dict:
    from flowtrack.sim.scenario.overrides import parse_set_items

    return parse_set_items(items, {"planner.optimize": True})


def optgap(scenario, *, progress=None) -> dict:
    """Fly ``scenario`` recording the optimiser's problems, solve each offline; returns the
    JSON object of the command (``per_cycle``: the flowtrack.planner.optimize.optgap.CycleGap list)."""
    from flowtrack.planner.optimize.optgap import solve_offline, summarize
    from flowtrack.sim.run.loop import run_scenario

    head = {"scenario": scenario.name, "model": scenario.uav.model, "seed": scenario.seed}
    note = None
    if not scenario.obstacles:
        note = "no obstacles: the optimiser never runs"
    elif not (scenario.planner.optimiser.enabled and scenario.planner.avoidance.law is Avoidance.IFDS):
        note = "the planner builds no optimiser (planner.optimize off or planner.avoidance not ifds)"
    if note is not None:
        return {**head, **summarize([]).as_dict(), "run_wall_s": 0.0, "note": note, "per_cycle": [], "problems": []}
    optimizers = []

    def record(planner):
        opt = planner.avoid.optimizer
        opt.problem_log = []
        optimizers.append(opt)

    t0 = time.perf_counter()
    run_scenario(scenario, on_planner=record)
    run_wall = time.perf_counter() - t0
    opt = optimizers[0]
    problems = opt.problem_log
    if len(problems) != len(opt.stats.full):  # a capture hook missing from a return path
        raise RuntimeError(f"optgap: {len(problems)} problems recorded, {len(opt.stats.full)} full optimisations")
    gaps = []
    for k, p in enumerate(problems):
        gaps.append(solve_offline(p, seed=scenario.seed))
        if progress is not None:
            progress(k + 1, len(problems))
    out = {
        **head,
        **summarize(gaps).as_dict(),
        "run_wall_s": run_wall,
        "note": None if gaps else "no full optimisation in this run",
        "per_cycle": gaps,
        "problems": problems,
    }
    return out


def write_csv(gaps, path: Path) -> None:
    with open(path, "w", newline="", encoding="utf-8") as fh:
        w = csv.writer(fh)
        w.writerow(CSV_FIELDS)
        for g in gaps:
            w.writerow(
                [
                    " ".join(f"{v:.9g}" for v in getattr(g, f))
                    if f in VECTOR_FIELDS
                    else (f"{getattr(g, f):.12g}" if isinstance(getattr(g, f), float) else getattr(g, f))
                    for f in CSV_FIELDS
                ]
            )


def _table(res: dict) -> str:
    lines = [f"optgap {res['scenario']}  model {res['model']}  seed {res['seed']}"]
    if res["note"]:
        lines.append(f"  {res['note']}" + (": 0 cycles" if not res["cycles"] else ""))
    keys = [k for k in res if k not in ("scenario", "model", "seed", "note", "per_cycle")]
    width = max(len(k) for k in keys)
    for k in keys:
        v = res[k]
        lines.append(f"  {k.ljust(width)}  {'-' if v is None else f'{v:.4g}' if isinstance(v, float) else v}")
    lines.append(
        "  (attained fraction = (J_default - J_realtime) / (J_default - J_best), per full "
        "optimisation, clipped to [0, 1] for the summary)"
    )
    return "\n".join(lines)


def cmd_optgap(args) -> int:
    from flowtrack.sim.scenario.loader import load_scenario
    from flowtrack.sim.scenario.paths import resolve_scenario

    out, save = _output(args.out, "--out"), _output(args.save, "--save")
    if args.replay is not None:
        return _cmd_replay(args, out)
    if args.scenario is None:
        raise ScenarioError("optgap: give a SCENARIO (or --replay FILE)")
    path = resolve_scenario(args.scenario)
    overrides = _overrides(args.set)
    scenario = load_scenario(path, overrides=overrides, model=args.model or POINT_MASS, seed=args.seed)
    show = None
    if not args.json and sys.stderr.isatty():

        def show(k, n):
            print(f"\rsolving {k}/{n}", end="" if k < n else "\n", file=sys.stderr, flush=True)

    try:
        res = optgap(scenario, progress=show)
    except Exception as exc:
        from flowtrack.sim.vehicles.jsbsim_fdm import JsbsimModelError

        if isinstance(exc, JsbsimModelError):
            raise ScenarioError(f"{scenario.path}: uav: {exc}") from None
        raise
    gaps, problems = res.pop("per_cycle"), res.pop("problems")
    if save is not None:
        from flowtrack.sim.tools.optgap_replay import write_problems

        write_problems(save, scenario, overrides, problems, gaps)
    return _report(args, res, gaps, out)


def _output(name: str | None, flag: str) -> Path | None:
    """The output path of ``flag``, checked before anything is flown."""
    out = Path(name) if name else None
    if out is not None and (out.is_dir() or not out.parent.is_dir()):
        raise OutputError(
            f"{flag} {out}: " + ("is a folder, not a file" if out.is_dir() else f"folder {out.parent} does not exist")
        )
    return out


def _cmd_replay(args, out: Path | None) -> int:
    from flowtrack.sim.scenario.overrides import parse_set_items
    from flowtrack.sim.tools.optgap_replay import read_problems, replay, replay_config

    if args.scenario is not None or args.model or args.seed is not None or args.save:
        raise ScenarioError(
            "--replay FILE: the scenario, model, seed and problems are the file's (no SCENARIO, --model, --seed or --save)"
        )
    path = Path(args.replay)
    data = read_problems(path)
    res = replay(data, replay_config(data, path, parse_set_items(args.set)))
    return _report(args, res, res.pop("per_cycle"), out)


def _report(args, res: dict, gaps: list, out: Path | None) -> int:
    if out is not None:
        try:
            write_csv(gaps, out)
        except OSError as exc:
            raise OutputError(f"--out {out}: cannot write: {exc.strerror or exc}") from None
    if args.json:
        print(json.dumps(res, indent=2))
    else:
        print(_table(res))
        if out is not None:
            print(f"  wrote {out}")
    return 0


def register_cli(subparsers) -> None:
    p = subparsers.add_parser(
        "optgap",
        help="how close the real-time optimiser gets to the best it could",
        description="Fly one scenario (point-mass unless --model) recording every full optimisation "
        "of the real-time optimiser, solve each again offline with at least 100x its "
        "rollouts, and print the attained fraction (J_default - J_realtime) / "
        "(J_default - J_best): median, 10th percentile, share >= 0.9, costs and budgets.",
    )
    p.add_argument("scenario", metavar="SCENARIO", nargs="?", help="scenario TOML file or the name of a bundled one")
    p.add_argument("--model", help=f'fly this model (default "{POINT_MASS}")')
    p.add_argument("--seed", type=int, help="override the scenario seed (also seeds the offline solve)")
    p.add_argument(
        "--set", action="append", default=[], metavar="KEY=VALUE", help="override a scenario key (repeatable)"
    )
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.add_argument("--out", metavar="FILE", help="write the per-cycle CSV here")
    p.add_argument("--save", metavar="FILE", help="also write the recorded problems here, for --replay")
    p.add_argument(
        "--replay",
        metavar="FILE",
        help="do not fly: run the search again on the problems a --save wrote, with the search keys "
        "--set changes (planner.pso_min_iterations, planner.optimizer_work_budget, ...)",
    )
    p.set_defaults(func=cmd_optgap)
