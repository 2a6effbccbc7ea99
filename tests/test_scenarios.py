"""Every scenario in scenarios/ is a regression test: it loads, flies headless with its own
model, and meets its [expect] bounds.  A failure names the metric, the bound and the value."""

import pytest

from flowtrack.sim.loop import run_scenario
from flowtrack.sim.results import Termination
from flowtrack.sim.scenario import load_scenario

from conftest import SCENARIOS

ALL = sorted(SCENARIOS.glob("*.toml"))


@pytest.mark.parametrize("path", ALL, ids=[p.stem for p in ALL])
def test_scenario_meets_its_expectations(path):
    scenario = load_scenario(path)
    result = run_scenario(scenario)
    assert result.termination is Termination.COMPLETED, \
        f"{path.name}: run ended {result.termination.value}: {result.termination_message}"
    assert result.expectations, f"{path.name} has no [expect] bounds, so it tests nothing"
    failed = [e.describe() for e in result.expectations if not e.passed]
    assert not failed, f"{path.name} [{result.model}]: " + "; ".join(failed)


OBSTACLE_SCENARIOS = [p for p in ALL if load_scenario(p).obstacles]


def test_pure_lgvf_collides_in_at_least_half_of_the_obstacle_scenarios():
    """Issue 3's comparison: with avoidance = "none" the same flights hit things; IFDS is what
    keeps them clear (the regression test above runs each with IFDS)."""
    colliding = []
    for path in OBSTACLE_SCENARIOS:
        scenario = load_scenario(path, model="point-mass", overrides={"planner.avoidance": "none"})
        if run_scenario(scenario).metrics.collisions > 0:
            colliding.append(path.stem)
    assert len(OBSTACLE_SCENARIOS) >= 6
    assert 2 * len(colliding) >= len(OBSTACLE_SCENARIOS), colliding
