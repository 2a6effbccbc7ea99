"""``flowtrack planners``: the planner kinds a ``[planner] kind`` may name.

    flowtrack planners --list            # every kind: name, origin, class, its own keys, summary
    flowtrack planners --show KIND       # one kind resolved (any of the above, or "package.module:Class")

A kind is a planner flowtrack ships, an installed ``flowtrack.planners`` entry point or a
``"package.module:Class"`` on the Python path (flowtrack.planner.registry).  Exit status 0, or 2
when a kind cannot be resolved (its one-line reason).
"""

from __future__ import annotations

import sys

from flowtrack.planner.registry import PlannerKind, PlannerKindError, known_kinds, resolve

EXIT_OK, EXIT_USAGE = 0, 2


def describe(kind: PlannerKind) -> str:
    """One line: name, origin, target, own keys (with defaults), summary."""
    keys = ", ".join(f"{name}={kf.toml_default()!r}" for name, kf in kind.keys.items()) or "no own keys"
    summary = f" — {kind.summary}" if kind.summary else ""
    return f"{kind.name}  ({kind.origin}: {kind.target}; {keys}){summary}"


def planners_command(show: str | None = None) -> int:
    names = [show] if show else known_kinds()
    status = EXIT_OK
    for name in names:
        try:
            print(describe(resolve(name)))
        except PlannerKindError as exc:
            # A broken entry point is listed with why; an unknown --show is a usage error.
            print(
                f"flowtrack: error: {exc.message}" if show else f"{name}  (cannot be flown: {exc.message})",
                file=sys.stderr if show else sys.stdout,
            )
            status = EXIT_USAGE
    return status


def register_cli(subparsers) -> None:
    p = subparsers.add_parser(
        "planners",
        help="the planner kinds [planner] kind may name (shipped, entry points)",
        description="List the planner kinds: the ones flowtrack ships, then the installed "
        "'flowtrack.planners' entry points; any 'package.module:Class' on the Python "
        "path works too (--show it). Each line: kind, origin and class, its own "
        "[planner] keys with their defaults, and what it is.",
    )
    group = p.add_mutually_exclusive_group()
    group.add_argument("--list", action="store_true", help="every installed kind (the default)")
    group.add_argument("--show", metavar="KIND", help="resolve one kind and describe it (exit 2 if it cannot be flown)")
    p.set_defaults(func=lambda args: planners_command(args.show))
