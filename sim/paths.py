"""Where the project's data lives: aircraft definitions and scenarios (repository root)."""

from __future__ import annotations

from pathlib import Path

PROJECT_ROOT = Path(__file__).resolve().parent.parent
AIRCRAFT_DIR = PROJECT_ROOT / "aircraft"
SCENARIOS_DIR = PROJECT_ROOT / "scenarios"
DEFAULT_SCENARIO = SCENARIOS_DIR / "demo.toml"
RUN_FILE_NAME = "run.rrd"  # a run directory's recording
