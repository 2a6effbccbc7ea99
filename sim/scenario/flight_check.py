"""What a loaded scenario can be told before it flies: warnings that `run`, `check` and `batch` print.

- the settle warning (the run ends before ``[expect] settle_s``: no settled samples);
- the turn-radius warning: the loiter circle is tighter than the UAV can turn.  A level
  coordinated turn at speed V and bank φ has radius ``V**2 / (g tan φ)``; with the bank limit of
  the scenario (or of its model) that is the tightest circle the UAV can hold, so a
  ``standoff_radius_m`` below it cannot be tracked as asked (the standoff error stays large).
"""

from __future__ import annotations

import math

from flowtrack.planner.types import GRAVITY_MPS2
from flowtrack.sim.scenario.spec import Scenario


def min_turn_radius_m(speed_mps: float, max_bank_rad: float) -> float:
    """Radius of a level coordinated turn at ``speed_mps`` and bank ``max_bank_rad`` (m)."""
    return speed_mps**2 / (GRAVITY_MPS2 * math.tan(max_bank_rad))


def _standoff_radius_m(scenario: Scenario) -> float:
    planner = scenario.planner
    return float(planner.tracking.standoff_radius_m)


def turn_radius_warning(scenario: Scenario) -> str | None:
    """One line when ``standoff_radius_m`` is below the minimum turn radius, else None."""
    from flowtrack.sim.scenario.sections import uav_limits

    limits = uav_limits(scenario.uav)
    turn = min_turn_radius_m(scenario.uav.speed_mps, limits.max_bank_rad)
    standoff = _standoff_radius_m(scenario)
    if standoff >= turn:
        return None
    return (
        f"{scenario.path}: planner.standoff_radius_m {standoff:g} m is below the minimum turn radius "
        f"{turn:.0f} m of {scenario.uav.model} at uav.speed_mps {scenario.uav.speed_mps:g} and its "
        f"{math.degrees(limits.max_bank_rad):g}° bank limit: the circle cannot be flown as asked"
    )


def scenario_warnings(scenario: Scenario) -> tuple[str, ...]:
    """Every warning about ``scenario`` before it flies, one line each."""
    return tuple(w for w in (scenario.settle_warning, turn_radius_warning(scenario)) if w)
