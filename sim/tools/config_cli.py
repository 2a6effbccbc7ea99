"""``flowtrack config``: the table of ``[planner]`` keys, generated from the planner's metadata.

    flowtrack config                                   # print it (Markdown)
    flowtrack config --write docs/scenario-format.md   # replace the table between the file's markers
    flowtrack config --check docs/scenario-format.md   # exit 1 if the file's table is not the code's

Exit status: 0 done (or equal), 1 the file's table differs (the first differing line is named),
2 the file cannot be read or has no markers.
"""

from __future__ import annotations

import sys
from pathlib import Path

from flowtrack.planner.config_table import first_difference, replace_table, table

EXIT_OK, EXIT_DIFFERS, EXIT_USAGE = 0, 1, 2


def config_command(write: str | None = None, check: str | None = None) -> int:
    target = write or check
    if not target:
        print(table())
        return EXIT_OK
    path = Path(target)
    try:
        text = path.read_text(encoding="utf-8")
        wanted = replace_table(text, table())
    except (OSError, UnicodeDecodeError, ValueError) as exc:
        print(f"flowtrack: error: {path}: {exc}", file=sys.stderr)
        return EXIT_USAGE
    if write:
        if wanted != text:
            try:
                path.write_text(wanted, encoding="utf-8")
            except OSError as exc:
                print(f"flowtrack: error: {path}: cannot write: {exc.strerror}", file=sys.stderr)
                return EXIT_USAGE
        return EXIT_OK
    where = first_difference(text, wanted)
    if where is not None:
        print(
            f"flowtrack config: {path}: the planner-key table is not the code's ({where}); "
            f"run flowtrack config --write {path}",
            file=sys.stderr,
        )
        return EXIT_DIFFERS
    return EXIT_OK


def register_cli(subparsers) -> None:
    p = subparsers.add_parser(
        "config",
        help="the table of [planner] keys (key, block, type, unit, default, range, meaning)",
        description="Print the table of [planner] keys generated from the planner's own metadata "
        "(flowtrack.planner.config), or write it into / check it against a Markdown "
        "file between its planner-keys markers (docs/scenario-format.md).",
    )
    group = p.add_mutually_exclusive_group()
    group.add_argument("--write", metavar="FILE", help="replace the table between FILE's markers")
    group.add_argument("--check", metavar="FILE", help="exit 1 if FILE's table is not the code's")
    p.set_defaults(func=lambda args: config_command(args.write, args.check))
