"""The planner interface: what the closed loop, the oracle, optgap and the bench need of a planner.

A planner is built from the scenario's planner table (:class:`~flowtrack.planner.config.PlannerConfig`),
the UAV's flight envelope and the obstacles it is told about; each planning cycle it is fed the
new fixes and the UAV's own state, and returns a :class:`~flowtrack.planner.types.Guidance`
(whose ``diagnostics`` are optional).  :func:`build_planner` is the one place a planner is
constructed; LGVF-IFDS (:mod:`flowtrack.planner.lgvf_ifds`) is the first implementation.
"""

from __future__ import annotations

import importlib
from collections.abc import Mapping, Sequence
from typing import Protocol, runtime_checkable

from flowtrack.planner.config import PlannerConfig
from flowtrack.planner.types import Fix, Guidance, KnownObstacle, UavLimits, UavState


@runtime_checkable
class GuidancePlanner(Protocol):
    """One planner per run: fixes and the UAV's state in, guidance out.

    Attributes
    ----------
    config : the settings it was built from.
    limits : the UAV's flight envelope it respects.
    """

    config: PlannerConfig
    limits: UavLimits

    def update(self, time_s: float, uav: UavState, target_fix: Fix | None,
               obstacle_fixes: Mapping[str, Fix]) -> Guidance:
        """One planning cycle at ``time_s`` (s): the target's new fix (None when no fix arrived),
        the moving obstacles' fixes by obstacle name, and the UAV's own state."""
        ...


#: The planners flowtrack ships, by kind: "module:Class" (imported when first built).
PLANNER_KINDS: dict[str, str] = {
    "lgvf-ifds": "flowtrack.planner.lgvf_ifds:LgvfIfdsPlanner",
}
DEFAULT_KIND = "lgvf-ifds"


def planner_class(kind: str = DEFAULT_KIND) -> type:
    """The class of the planner ``kind`` (a key of :data:`PLANNER_KINDS`)."""
    try:
        target = PLANNER_KINDS[kind]
    except KeyError:
        raise ValueError(f"unknown planner kind {kind!r}; known: {', '.join(sorted(PLANNER_KINDS))}") from None
    module, _, name = target.partition(":")
    return getattr(importlib.import_module(module), name)


def build_planner(config: PlannerConfig, limits: UavLimits, obstacles: Sequence[KnownObstacle],
                  kind: str = DEFAULT_KIND) -> GuidancePlanner:
    """The planner ``kind`` built for one run (the closed loop, the oracle, optgap and the bench
    all build their planners here)."""
    return planner_class(kind)(config, limits, tuple(obstacles))
