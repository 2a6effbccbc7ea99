"""Where the project's data lives: aircraft definitions and scenarios (repository root)."""

from __future__ import annotations

from pathlib import Path

PROJECT_ROOT = Path(__file__).resolve().parent.parent
AIRCRAFT_DIR = PROJECT_ROOT / "aircraft"
SCENARIOS_DIR = PROJECT_ROOT / "scenarios"
DEFAULT_SCENARIO = SCENARIOS_DIR / "demo.toml"


def model_exists(name: str) -> bool:
    """A JSBSim aircraft of that name exists in the project's aircraft/ or the stock set."""
    from .jsbsim_fdm import known_model  # the JSBSim adapter owns where JSBSim looks

    return known_model(name)
