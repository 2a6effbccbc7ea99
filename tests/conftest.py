import os
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
SCENARIOS = ROOT / "scenarios"
VENV_PYTHON = Path(sys.executable)

# tests/ by block: planner/, sim/, batch/, docs/, e2e/ hold the tests, support/ what they share
# (the reference implementations, the fuzz generator, the user-planner package).  Each block's
# folder and support/ are importable, so a test imports a helper of another block by its module
# name (``from test_batch import write_scenario``, ``from reference import ifds_log``).
TESTS = Path(__file__).resolve().parent
BLOCKS = ("planner", "sim", "batch", "docs", "e2e")
for _folder in (TESTS / "support", *(TESTS / b for b in BLOCKS)):
    if str(_folder) not in sys.path:
        sys.path.insert(0, str(_folder))

# Headless everywhere: no viewer windows from tests.
os.environ.setdefault("MPLBACKEND", "Agg")


def flown_velocity(p, u, tp, centers, axes, exps, yaw, vel, coeffs, active=None):
    """ū the UAV flies (flowtrack.planner.avoidance.ifds.modulated_velocity) for K obstacles
    given as arrays: centres, semi-axes, exponents (K, 3), yaw (K,), velocities (K, 3),
    coefficients (K, 3) (ρ0, σ0, θ), the active mask (K,) (default all)."""

    from flowtrack.planner.avoidance.obstacles import obstacle_set
    from flowtrack.planner.avoidance.velocity import modulated_velocity_py

    return modulated_velocity_py(p, u, tp, obstacle_set(centers, axes, exps, yaw, vel), coeffs, active)
