"""The command-line hookups of :mod:`flowtrack.sim.search`: ``falsify``, ``shrink``, and the
options it adds to ``check`` (``--repeat``), ``batch`` (``--triage``) and ``compare`` (``--record``)."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path


def register_cli(subparsers) -> None:
    from flowtrack.sim.search import falsify, shrink

    falsify.register_cli(subparsers)
    shrink.register_cli(subparsers)


def add_check_arguments(check: argparse.ArgumentParser) -> None:
    from flowtrack.sim.search.flaky import DEFAULT_PASS_RATE

    check.add_argument(
        "--repeat",
        type=int,
        default=1,
        metavar="N",
        help="fly N seeds drawn from each file's seed and report each bound's pass rate with a "
        "Wilson 95 %% interval (flaky: the interval straddles --pass-rate)",
    )
    check.add_argument(
        "--pass-rate",
        type=float,
        default=DEFAULT_PASS_RATE,
        metavar="P",
        help=f"with --repeat: the pass rate a bound must show (default {DEFAULT_PASS_RATE:g})",
    )


def check_repeat_handler(args: argparse.Namespace) -> int:
    """``flowtrack check --repeat N``: 0 every scenario passes, 1 one is flaky or fails, 2 usage."""
    from flowtrack.sim.scenario.paths import resolve_scenario
    from flowtrack.sim.search.flaky import check_repeat

    if args.repeat < 1:
        print(f"flowtrack check: error: --repeat must be >= 1, got {args.repeat}", file=sys.stderr)
        return 2
    if not 0.0 < args.pass_rate <= 1.0:
        print(f"flowtrack check: error: --pass-rate must be in (0, 1], got {args.pass_rate:g}", file=sys.stderr)
        return 2
    return check_repeat([Path(resolve_scenario(p)) for p in args.scenarios], args.repeat, args.model, args.pass_rate)


def add_batch_arguments(p: argparse.ArgumentParser) -> None:
    from flowtrack.sim.search.triage import DEFAULT_MODEL

    p.add_argument(
        "--triage",
        type=int,
        metavar="K",
        help="fly everything point-mass, then the K worst runs again in 6-DOF (--triage-model), and "
        "report how the fidelities agree (OUT/triage.md)",
    )
    p.add_argument(
        "--triage-model",
        default=DEFAULT_MODEL,
        metavar="M",
        help=f"the 6-DOF model of --triage (default {DEFAULT_MODEL})",
    )


def add_compare_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--record",
        type=int,
        metavar="K",
        help="fly the K worst regressed pairs again and write one .rrd each (both flights, one timeline, "
        "one 3-D view) into OUT/recordings/",
    )
    p.add_argument(
        "--base-flowtrack",
        metavar="EXE",
        help="with --record: fly the base runs with this flowtrack executable (another checkout); "
        "default: this code, in this process",
    )
    p.add_argument("--new-flowtrack", metavar="EXE", help="with --record: the same for the new runs")
