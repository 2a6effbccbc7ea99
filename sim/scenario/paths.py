"""Where flowtrack's data lives: the bundled aircraft and scenarios, and the user's own folders.

The aircraft definitions (``aircraft/``) and the bundled scenarios (``scenarios/``) are package
data of the ``flowtrack`` namespace: beside ``flowtrack/sim`` both in the repository and in an
installed wheel, located with :mod:`importlib.resources`, so the installed package flies from any
directory.  A user's own folders come first:

- ``FLOWTRACK_AIRCRAFT_PATH``: folders (``os.pathsep``-separated) holding ``<name>/<name>.xml``
  (a JSBSim model) and/or ``<name>/autopilot.toml`` (its gains and envelope); also set by
  ``flowtrack --aircraft-path DIR``;
- ``FLOWTRACK_SCENARIO_PATH``: folders searched for a scenario given by name
  (``flowtrack run tower-and-dome``); also set by ``flowtrack --scenario-path DIR``.
"""

from __future__ import annotations

import os
from importlib.resources import files
from pathlib import Path

AIRCRAFT_PATH_ENV = "FLOWTRACK_AIRCRAFT_PATH"
SCENARIO_PATH_ENV = "FLOWTRACK_SCENARIO_PATH"

#: The ``flowtrack`` package folder: the repository root in a checkout, site-packages/flowtrack installed.
PROJECT_ROOT = Path(str(files("flowtrack.sim"))).resolve().parent
AIRCRAFT_DIR = PROJECT_ROOT / "aircraft"
SCENARIOS_DIR = PROJECT_ROOT / "scenarios"
DEFAULT_SCENARIO = SCENARIOS_DIR / "demo.toml"
RUN_FILE_NAME = "run.rrd"  # a run directory's recording


def _env_dirs(variable: str) -> list[Path]:
    return [Path(p).expanduser() for p in os.environ.get(variable, "").split(os.pathsep) if p.strip()]


def aircraft_dirs(bundled: Path = AIRCRAFT_DIR) -> list[Path]:
    """The folders searched for an aircraft, in order: the user's (``FLOWTRACK_AIRCRAFT_PATH``), then ``bundled``."""
    return _env_dirs(AIRCRAFT_PATH_ENV) + [bundled]


def find_aircraft_file(model: str, name: str, bundled: Path = AIRCRAFT_DIR) -> Path | None:
    """The first ``<dir>/<model>/<name>`` over :func:`aircraft_dirs` that is a file, or None."""
    for d in aircraft_dirs(bundled):
        candidate = d / model / name
        if candidate.is_file():
            return candidate
    return None


def scenario_dirs() -> list[Path]:
    """The folders searched for a scenario given by name: the user's, then the bundled ones."""
    return _env_dirs(SCENARIO_PATH_ENV) + [SCENARIOS_DIR]


def resolve_scenario(text: str | os.PathLike) -> Path:
    """A scenario argument as a path: an existing file as given, else a bare name (``demo`` or
    ``demo.toml``) found in :func:`scenario_dirs`; otherwise the path as given (the loader then
    says it does not exist)."""
    path = Path(text)
    if path.is_file() or len(path.parts) != 1:
        return path
    for d in scenario_dirs():
        for candidate in (d / path.name, d / f"{path.name}.toml"):
            if candidate.is_file():
                return candidate
    return path
