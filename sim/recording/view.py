"""``flowtrack view``: open a run's recording in the Rerun viewer (or say how, without a display).

It starts the viewer binary that ships with rerun-sdk; it never imports ``rerun`` itself (only
:mod:`flowtrack.sim.recording.writer` does).
"""

from __future__ import annotations

import argparse
import os
import shutil
import subprocess
import sys
from pathlib import Path

from flowtrack.sim.scenario.paths import RUN_FILE_NAME


def _has_display() -> bool:
    if sys.platform in ("darwin", "win32"):
        return True
    return bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))


def resolve_recording(target: Path) -> Path:
    """The ``.rrd`` of a run directory (its ``run.rrd``) or the file itself."""
    target = Path(target)
    return target / RUN_FILE_NAME if target.is_dir() else target


def view(target: Path) -> int:
    """Open the Rerun viewer on a run directory or an ``.rrd`` file.

    Returns the viewer's exit code; 0 after printing how to view the file elsewhere when there
    is no display; 2 when there is no recording at ``target``.
    """
    rrd = resolve_recording(target)
    if not rrd.is_file():
        where = f"{target} has no {RUN_FILE_NAME}" if Path(target).is_dir() else f"{rrd} does not exist"
        print(
            f"flowtrack view: no recording: {where}. Record a run first (flowtrack run writes "
            f"<run dir>/{RUN_FILE_NAME}).",
            file=sys.stderr,
        )
        return 2
    if not _has_display():
        print(
            f"No display here (neither DISPLAY nor WAYLAND_DISPLAY is set). To view this run:\n"
            f"  - on a machine with a display and rerun-sdk 0.41:  rerun {rrd}\n"
            f"  - or copy it there first:  scp <this host>:{rrd.resolve()} . && rerun {rrd.name}"
        )
        return 0
    # The viewer that ships with this interpreter's rerun-sdk first: it reads its own files.
    sibling = Path(sys.executable).with_name("rerun")
    exe = str(sibling) if sibling.is_file() else (shutil.which("rerun") or "rerun")
    return subprocess.call([exe, str(rrd)])


def _view_handler(args: argparse.Namespace) -> int:
    return view(args.target)


def register_cli(subparsers) -> None:
    """Add ``view RUN_DIR_OR_FILE`` to an ``argparse`` subparsers object."""
    p = subparsers.add_parser(
        "view",
        help="open the Rerun viewer on a run directory or .rrd file",
        description="Open a run's recording (RUN_DIR/run.rrd, or an .rrd file) in the Rerun "
        "viewer that ships with rerun-sdk; without a display, say how to view it "
        "elsewhere.",
    )
    p.add_argument(
        "target",
        metavar="RUN_DIR_OR_FILE",
        type=Path,
        help=f"a run directory (its {RUN_FILE_NAME} is opened) or an .rrd file",
    )
    p.set_defaults(func=_view_handler)
