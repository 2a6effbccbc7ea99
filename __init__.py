"""flowtrack: a testbed for real-time UAV path planning (EKF + 3-D LGVF + IFDS with a receding-horizon
optimiser, flown point-mass or 6-DOF in JSBSim).

The public Python API (docs/api.md)::

    import flowtrack

    path = flowtrack.resolve_scenario("demo")        # a bundled name, or a file path
    scenario = flowtrack.load_scenario(path, overrides={"uav.model": "point-mass"})
    result = flowtrack.run_scenario(scenario)
    print(result.metrics.min_clearance_m)

Names are imported on first use, so ``import flowtrack`` stays cheap and ``flowtrack.planner``
never pulls in the simulator.
"""

from __future__ import annotations

from importlib import import_module
from typing import TYPE_CHECKING, Any

#: Public name -> the module that defines it.
_API = {
    "load_scenario": "flowtrack.sim.scenario.loader",
    "resolve_scenario": "flowtrack.sim.scenario.paths",
    "Scenario": "flowtrack.sim.scenario.spec",
    "ScenarioError": "flowtrack.sim.scenario.spec",
    "run_scenario": "flowtrack.sim.run.loop",
    "RunResult": "flowtrack.sim.run.results",
    "Metrics": "flowtrack.sim.run.results",
    "Termination": "flowtrack.sim.run.results",
    "build_planner": "flowtrack.planner.interface",
    "GuidancePlanner": "flowtrack.planner.interface",
    "known_kinds": "flowtrack.planner.registry",
}

__all__ = [
    "GuidancePlanner",
    "Metrics",
    "RunResult",
    "Scenario",
    "ScenarioError",
    "Termination",
    "build_planner",
    "known_kinds",
    "load_scenario",
    "resolve_scenario",
    "run_scenario",
]
assert sorted(__all__) == sorted(_API)

if TYPE_CHECKING:
    from flowtrack.planner.interface import GuidancePlanner, build_planner
    from flowtrack.planner.registry import known_kinds
    from flowtrack.sim.run.loop import run_scenario
    from flowtrack.sim.run.results import Metrics, RunResult, Termination
    from flowtrack.sim.scenario.loader import load_scenario
    from flowtrack.sim.scenario.paths import resolve_scenario
    from flowtrack.sim.scenario.spec import Scenario, ScenarioError


def __getattr__(name: str) -> Any:
    module = _API.get(name)
    if module is None:
        raise AttributeError(f"module 'flowtrack' has no attribute {name!r}")
    value = getattr(import_module(module), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(_API))
