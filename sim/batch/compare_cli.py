"""``flowtrack compare BASE NEW``: the command line of :mod:`flowtrack.sim.batch.compare` (the
judgement), its outputs (:mod:`flowtrack.sim.batch.compare_output`) and ``--record``
(:mod:`flowtrack.sim.recording.diff`)."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from flowtrack.sim.batch import compare as _compare
from flowtrack.sim.batch.compare import DEFAULT_ALPHA, CompareError, compare_batches
from flowtrack.sim.batch.rows import ResultsError
from flowtrack.sim.scenario.spec import one_line


def compare_handler(args: argparse.Namespace) -> int:
    """``flowtrack compare``: 0 when the gate passes, 1 when it fails, 2 for unreadable input."""
    from flowtrack.sim.batch.compare_output import text_summary, to_json, write_outputs

    try:
        if not 0.0 < args.alpha < 0.5:
            raise CompareError(f"--alpha {args.alpha:g}: must lie strictly between 0 and 0.5")
        if args.min_pairs < 1:
            raise CompareError(f"--min-pairs {args.min_pairs}: must be at least 1")
        c = compare_batches(args.base, args.new, alpha=args.alpha, strict=args.strict, min_pairs=args.min_pairs)
    except (CompareError, ResultsError) as exc:
        print(f"flowtrack compare: error: {one_line(str(exc))}", file=sys.stderr)
        return 2
    for note in c.notes:
        print(f"flowtrack compare: warning: {note}", file=sys.stderr)
    files = write_outputs(c, Path(args.out) if args.out else Path(args.new))
    if args.json:
        print(json.dumps({**to_json(c), "files": [str(f) for f in files]}, indent=2))
    else:
        print(text_summary(c))
        for f in files:
            print(f"wrote {f}")
    if getattr(args, "record", None) is not None:  # the worst regressed pairs, both flights in one .rrd
        from flowtrack.sim.recording.diff import record_handler

        if record_handler(c, args, Path(args.out) if args.out else Path(args.new)):
            return 2
    return 0 if c.passed else 1


def register_cli(subparsers) -> None:
    p = subparsers.add_parser(
        "compare",
        help="pair the runs of two batches and gate on regressions (exit 1)",
        description=_compare.__doc__.split("\n\n")[0],
    )
    p.add_argument("base", metavar="BASE", help="batch directory before the change")
    p.add_argument("new", metavar="NEW", help="batch directory after the change")
    p.add_argument(
        "--alpha",
        type=float,
        default=DEFAULT_ALPHA,
        help=f"significance level of the Wilcoxon test (default {DEFAULT_ALPHA:g})",
    )
    p.add_argument("--strict", action="store_true", help="fail the gate on any inconclusive gate metric too")
    p.add_argument(
        "--min-pairs",
        type=int,
        default=1,
        metavar="N",
        help="refuse to judge (exit 2) a scenario with fewer than N pairs (default 1)",
    )
    p.add_argument("--json", action="store_true", help="print the comparison as JSON")
    p.add_argument("--out", metavar="DIR", help="write compare.md and the plots here (default: NEW)")
    from flowtrack.sim.search.cli import add_compare_arguments

    add_compare_arguments(p)
    p.set_defaults(func=compare_handler)


handler = compare_handler
