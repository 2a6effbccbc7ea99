"""Every scenario in scenarios/ is a regression test: it loads, flies headless with its own
model, and meets its [expect] bounds.  Those runs are the flowtrack pytest plugin's items
(sim/tools/pytest_plugin.py, ini option ``flowtrack_scenarios = ["scenarios"]`` in pyproject.toml): a
failure names each failed bound (metric, bound, value) and the ``flowtrack run`` command that
reproduces it.  ``pytest`` runs them with the suite; ``pytest scenarios/`` runs only them.
The tests here check that the plugin really collects them, and the IFDS-against-LGVF comparison."""

import os
import subprocess
import sys

from conftest import ROOT, SCENARIOS

from flowtrack.sim.run.loop import run_scenario
from flowtrack.sim.scenario.loader import load_scenario

ALL = sorted(SCENARIOS.glob("*.toml"))


def _collect(*args: str) -> list[str]:
    env = {k: v for k, v in os.environ.items() if not k.startswith(("PYTEST_", "PYTEST_XDIST"))}
    out = subprocess.run(
        [sys.executable, "-m", "pytest", "--collect-only", "-q", "-p", "no:cacheprovider", *args],
        cwd=ROOT,
        env=env,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert out.returncode == 0, out.stdout + out.stderr
    return [line for line in out.stdout.splitlines() if "::" in line]


def test_the_plugin_is_active(request):
    assert request.config.pluginmanager.has_plugin("flowtrack"), (
        "the flowtrack pytest plugin is not registered (reinstall: make install): scenarios/ would not be tested"
    )


def test_every_scenario_is_collected_once_by_the_plain_pytest_run():
    items = [i for i in _collect() if ".toml::" in i]
    files = sorted(i.split("::")[0] for i in items)
    assert files == sorted(f"scenarios/{p.name}" for p in ALL)  # one item each: its own model and seed
    for path, item in zip(sorted(ALL), sorted(items)):
        scenario = load_scenario(path)
        assert item == f"scenarios/{path.name}::{scenario.name}[{scenario.uav.model}-seed={scenario.seed}]"


def test_a_run_of_some_test_files_collects_no_scenario():
    assert not [i for i in _collect("tests/batch/test_ablation.py") if ".toml::" in i]


OBSTACLE_SCENARIOS = [p for p in ALL if load_scenario(p).obstacles]


def test_pure_lgvf_collides_in_at_least_half_of_the_obstacle_scenarios():
    """With avoidance = "none" the same flights hit things; IFDS is what keeps them clear (the
    scenario items run each with IFDS)."""
    colliding = []
    for path in OBSTACLE_SCENARIOS:
        scenario = load_scenario(path, model="point-mass", overrides={"planner.avoidance": "none"})
        if run_scenario(scenario).metrics.collisions > 0:
            colliding.append(path.stem)
    assert len(OBSTACLE_SCENARIOS) >= 6
    assert 2 * len(colliding) >= len(OBSTACLE_SCENARIOS), colliding
