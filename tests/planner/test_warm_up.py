"""Warm-up happens in one place: flowtrack.planner.interface.build_planner calls a planner's
optional ``warm_up()`` once, after building it; constructors compile nothing, so a planner built
directly (a test, a tool) pays its compilation on its first cycle instead."""

from __future__ import annotations

import math

import pytest

from flowtrack.planner import (
    GuidancePlanner,
    KnownObstacle,
    ObstacleGeometry,
    PlannerConfig,
    Shape,
    UavLimits,
    build_planner,
)
from flowtrack.planner.avoidance.avoider import Avoider
from flowtrack.planner.lgvf_ifds import LgvfIfdsPlanner
from flowtrack.planner.optimize.optimizer import RecedingHorizonOptimizer

LIMITS = UavLimits(20.0, math.radians(30.0), math.radians(15.0), math.radians(15.0), 30.0, 400.0)
CONFIG = PlannerConfig.from_keys(standoff_radius_m=150.0, standoff_height_m=100.0)
TOWER = KnownObstacle("tower", ObstacleGeometry(Shape.CYLINDER, (300.0, 0.0, 0.0), radius_m=30.0, height_m=120.0))


class NoWarmUp:
    """A planner without a warm_up: build_planner builds it and calls nothing else."""

    def __init__(self, config, limits, obstacles):
        self.config, self.limits = config, limits

    def update(self, time_s, uav, target_fix, obstacle_fixes):
        raise NotImplementedError


def test_build_planner_warms_up_once_and_constructors_do_not(monkeypatch):
    calls = []
    # The planner's warm-up runs its steps, avoidance's among them (Avoider.warm_up_steps).
    for cls, name in ((LgvfIfdsPlanner, "warm_up"), (Avoider, "warm_up_steps"), (RecedingHorizonOptimizer, "warm_up")):
        original = getattr(cls, name)
        monkeypatch.setattr(cls, name, lambda self, _o=original, _c=cls: (calls.append(_c.__name__), _o(self))[1])
    LgvfIfdsPlanner(CONFIG, LIMITS, [TOWER])
    assert calls == []
    build_planner(CONFIG, LIMITS, [TOWER], warm=False)
    assert calls == [], "build_planner(warm=False) warmed up"
    planner = build_planner(CONFIG, LIMITS, [TOWER])
    assert isinstance(planner, GuidancePlanner)
    assert calls == ["LgvfIfdsPlanner", "Avoider", "RecedingHorizonOptimizer"]


def test_a_planner_without_warm_up_is_built_as_it_is():
    planner = build_planner(CONFIG, LIMITS, [], kind="test_warm_up:NoWarmUp")
    assert isinstance(planner, NoWarmUp)


@pytest.mark.parametrize("kind", ["lgvf-apf", "l1-avoid"])
def test_the_baselines_warm_up_their_trackers(monkeypatch, kind):
    from flowtrack.planner.baselines import common

    seen = []
    monkeypatch.setattr(common, "warm_up_tracker", lambda *a: seen.append(a))
    build_planner(CONFIG, LIMITS, [TOWER], kind=kind)
    assert len(seen) == 1
