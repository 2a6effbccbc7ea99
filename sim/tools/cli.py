"""The ``flowtrack`` command line.

    flowtrack run [SCENARIO] [--model NAME] [--seed N] [--set KEY=VALUE ...] [--out DIR] [--no-rrd | --rrd PATH]
    flowtrack check SCENARIO...
    flowtrack batch ... / report DIR / view RUN / bench [--json] / ablate / optgap SCENARIO

Exit status: 0 every run passed; 1 a run failed (a failed ``[expect]`` bound, an early end such
as ``diverged-nan``, or a metric that is not a finite number); 2 a user mistake (bad scenario,
bad override, bad or missing ``aircraft/<name>/autopilot.toml``, an aircraft that does not trim at
the scenario's initial condition, an output folder that cannot be written), reported in one line
naming the file, key and problem; 130 interrupted.
"""

from __future__ import annotations

import argparse
import math
import os
import sys
from pathlib import Path

from flowtrack.sim.run.outputs import write_outputs
from flowtrack.sim.run.results import OutputError, RunResult, check_output_dir
from flowtrack.sim.scenario.loader import load_scenario
from flowtrack.sim.scenario.paths import AIRCRAFT_PATH_ENV, DEFAULT_SCENARIO, SCENARIO_PATH_ENV, resolve_scenario
from flowtrack.sim.scenario.spec import Scenario, ScenarioError
from flowtrack.sim.vehicles.aircraft_data import AircraftDataError

EXIT_OK, EXIT_FAILED, EXIT_USAGE = 0, 1, 2


def _fmt(value) -> str:
    if value is None:
        return "null"
    if isinstance(value, float):
        if math.isinf(value):
            return "inf"
        return f"{value:.3f}" if abs(value) < 1e5 else f"{value:.4g}"
    return str(value)


def metrics_table(result: RunResult) -> str:
    rows = []
    for key, value in result.metrics.as_dict().items():
        if isinstance(value, dict):
            for name, v in value.items():
                rows.append((f"  {key}[{name}]", _fmt(v)))
            if not value:
                rows.append((key, "{}"))
        else:
            rows.append((key, _fmt(value)))
    width = max(len(k) for k, _ in rows)
    lines = [
        f"scenario {result.scenario_name}  model {result.model}  seed {result.seed}  "
        f"termination {result.termination.value}"
        + (f" ({result.termination_message})" if result.termination_message else "")
    ]
    lines += [f"  {k.ljust(width)}  {v}" for k, v in rows]
    if result.expectations:
        lines.append("  expect:")
        lines += [f"    {e.describe()}" for e in result.expectations]
    bad = result.metrics.non_finite()
    if bad:
        lines.append(f"  not finite (the run cannot pass): {', '.join(bad)}")
    return "\n".join(lines)


def _parse_overrides(items: list[str]) -> dict:
    from flowtrack.sim.scenario.overrides import parse_set_items

    return parse_set_items(items)


def fly_with_progress(scenario: Scenario) -> RunResult:
    """Run one scenario (with a progress bar on a terminal); an aircraft that cannot start from
    the file's [uav] is a user error."""
    from flowtrack.sim.run.loop import run_scenario
    from flowtrack.sim.run.progress import run_progress

    try:
        with run_progress(scenario.duration_s, f"{scenario.name} [{scenario.uav.model}]") as progress:
            return run_scenario(scenario, progress=progress)
    except Exception as exc:
        # Imported only here: the adapter loads JSBSim, which point-mass runs never need.
        from flowtrack.sim.vehicles.jsbsim_fdm import JsbsimModelError

        if isinstance(exc, JsbsimModelError):  # e.g. no trim at uav.speed_mps
            raise ScenarioError(f"{scenario.path}: uav: {exc}") from None
        raise


def cmd_run(args) -> int:
    path = resolve_scenario(args.scenario) if args.scenario else DEFAULT_SCENARIO
    scenario = load_scenario(path, overrides=_parse_overrides(args.set), model=args.model, seed=args.seed)
    from flowtrack.sim.scenario.flight_check import scenario_warnings

    for warning in scenario_warnings(scenario):  # e.g. a circle tighter than the UAV can turn
        print(f"flowtrack run: warning: {warning}", file=sys.stderr)
    out_dir = check_output_dir(Path(args.out) if args.out else Path("runs") / scenario.name)
    rrd = None if args.no_rrd else Path(args.rrd) if args.rrd else out_dir / "run.rrd"
    if rrd is not None:
        if rrd.is_dir():
            raise OutputError(f"--rrd {rrd}: is a folder, not a file")
        check_output_dir(rrd.parent, "--rrd")
    result = fly_with_progress(scenario)
    try:
        write_outputs(result, out_dir)
    except OSError as exc:
        raise OutputError(f"{out_dir}: cannot write the run's files: {exc.strerror or exc}") from None
    print(metrics_table(result))
    print(f"  wrote {out_dir / 'metrics.json'} and {out_dir / 'trajectory.csv'}")
    if rrd is not None:
        from flowtrack.sim.recording.writer import write_recording

        try:
            stats = write_recording(
                result,
                rrd,
                standoff_radius_m=scenario.planner.tracking.standoff_radius_m,
                standoff_height_m=scenario.planner.tracking.standoff_height_m,
                safety_margin_m=scenario.planner.avoidance.safety_margin_m,
                expect=scenario.expect,
            )
        except OSError as exc:
            raise OutputError(f"{rrd}: cannot write the recording: {exc.strerror or exc}") from None
        print(f"  wrote {stats.path} ({stats.seconds:.2f} s); view it with: flowtrack view {rrd}")
    return EXIT_OK if result.passed else EXIT_FAILED


def cmd_check(args) -> int:
    if args.repeat != 1:  # flakiness: flowtrack.sim.search.flaky
        from flowtrack.sim.search.cli import check_repeat_handler

        return check_repeat_handler(args)
    scenarios = [
        load_scenario(resolve_scenario(p), model=args.model) for p in args.scenarios
    ]  # all load before any runs
    from flowtrack.sim.scenario.flight_check import scenario_warnings

    for warning in dict.fromkeys(w for s in scenarios for w in scenario_warnings(s)):
        print(f"flowtrack check: warning: {warning}", file=sys.stderr)
    failed = 0
    for scenario in scenarios:
        result = fly_with_progress(scenario)
        status = "PASS" if result.passed else "FAIL"
        print(
            f"{status} {scenario.name} [{result.model}] termination {result.termination.value} "
            f"({result.metrics.wall_time_s:.1f} s wall)"
        )
        for e in result.expectations:
            print(f"    {e.describe()}")
        if not result.expectations:
            print("    (no [expect] bounds)")
        bad = result.metrics.non_finite()
        if bad:
            print(f"    not finite (the run cannot pass): {', '.join(bad)}")
        failed += not result.passed
    print(f"{len(scenarios) - failed} passed, {failed} failed")
    return EXIT_FAILED if failed else EXIT_OK


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="flowtrack",
        description=(
            "UAV target tracking and obstacle avoidance testbed (EKF + 3-D LGVF + IFDS with "
            "receding-horizon optimisation), point-mass or 6-DOF JSBSim."
        ),
    )
    parser.add_argument(
        "--aircraft-path",
        metavar="DIR",
        action="append",
        default=[],
        help=f"also look for aircraft (<name>/<name>.xml, <name>/autopilot.toml) in DIR, before "
        f"the bundled ones (repeatable; adds to ${AIRCRAFT_PATH_ENV})",
    )
    parser.add_argument(
        "--scenario-path",
        metavar="DIR",
        action="append",
        default=[],
        help=f"also look for scenarios given by name in DIR (repeatable; adds to ${SCENARIO_PATH_ENV})",
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)

    run = sub.add_parser(
        "run",
        help="fly one scenario and write its metrics, trajectory and recording",
        description="Fly one scenario headless; print its metrics; write metrics.json, "
        "trajectory.csv and run.rrd into the output folder.",
    )
    run.add_argument(
        "scenario",
        nargs="?",
        help="scenario TOML file, or the name of a bundled one or one on "
        f"${SCENARIO_PATH_ENV} (default: the bundled demo)",
    )
    run.add_argument(
        "--model", help='fly this model instead of the file\'s uav.model ("point-mass", "aerosonde", "c172p", ...)'
    )
    run.add_argument("--seed", type=int, help="override the scenario seed")
    run.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="override a scenario key, e.g. --set planner.rho0=1.5 (repeatable)",
    )
    run.add_argument("--out", help="output folder (default: runs/<scenario name>/)")
    rrd = run.add_mutually_exclusive_group()
    rrd.add_argument("--no-rrd", action="store_true", help="do not write the Rerun recording")
    rrd.add_argument("--rrd", metavar="PATH", help="write the Rerun recording here instead of DIR/run.rrd")
    run.set_defaults(func=cmd_run)

    check = sub.add_parser(
        "check",
        help="fly scenarios and check their [expect] bounds (exit 1 on a failure)",
        description="Fly each scenario and check its [expect] bounds; print each "
        "metric, bound and value; exit 1 if any bound fails.",
    )
    check.add_argument("scenarios", nargs="+", metavar="SCENARIO")
    check.add_argument("--model", help="fly this model instead of each file's uav.model")
    check.set_defaults(func=cmd_check)
    from flowtrack.sim.search.cli import add_check_arguments

    add_check_arguments(check)

    from flowtrack.sim.batch import ablation_cli as ablation
    from flowtrack.sim.batch import cli as batch_cli
    from flowtrack.sim.batch import compare_cli as compare
    from flowtrack.sim.batch import report
    from flowtrack.sim.oracle import command as oracle
    from flowtrack.sim.recording import view
    from flowtrack.sim.scenario import generate
    from flowtrack.sim.tools import bench, config_cli, optgap, planners_cli

    for module in (
        view,
        batch_cli,
        report,
        compare,
        bench,
        ablation,
        generate,
        oracle,
        optgap,
        config_cli,
        planners_cli,
    ):
        module.register_cli(sub)
    from flowtrack.sim.search import cli as search_cli
    from flowtrack.sim.tools import results_page, warmup

    search_cli.register_cli(sub)
    results_page.register_cli(sub)
    warmup.register_cli(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    # Through the environment, so batch workers (process pool, LocalCluster) see the same folders.
    for option, variable in ((args.aircraft_path, AIRCRAFT_PATH_ENV), (args.scenario_path, SCENARIO_PATH_ENV)):
        if option:
            old = os.environ.get(variable)
            os.environ[variable] = os.pathsep.join([str(Path(d).resolve()) for d in option] + ([old] if old else []))
    try:
        return args.func(args)
    except (ScenarioError, AircraftDataError, OutputError) as exc:
        print(f"flowtrack: error: {exc.message}", file=sys.stderr)
        return EXIT_USAGE
    except KeyboardInterrupt:
        print("flowtrack: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
