import os
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
SCENARIOS = ROOT / "scenarios"
VENV_PYTHON = Path(sys.executable)

# Headless everywhere: no viewer windows from tests.
os.environ.setdefault("MPLBACKEND", "Agg")
