"""flowtrack's planner: the method of Yao, Wang & Su (2015) as blocks, pure numerics.

- :mod:`~flowtrack.planner.estimation`: the target and threat EKF, its kernels;
- :mod:`~flowtrack.planner.guidance`: the 3-D Lyapunov guidance vector field (LGVF);
- :mod:`~flowtrack.planner.avoidance`: obstacle surrogates, the IFDS modulation, the turn guard;
- :mod:`~flowtrack.planner.optimize`: the varying receding-horizon optimisation (rollouts,
  search, horizon, seeding, the optimality gap);
- :mod:`~flowtrack.planner.lgvf_ifds`: the planner that puts them together, one cycle per update.

The public API is what this module names; the planner never imports the simulator.
"""

from flowtrack.planner import jit_cache as _jit_cache

_jit_cache.configure()  # before any kernel decorates: numba's cache folder keyed on the kernel sources

from flowtrack.planner.config import PlannerConfig
from flowtrack.planner.interface import GuidancePlanner, build_planner, planner_class
from flowtrack.planner.registry import PLANNER_KINDS
from flowtrack.planner.types import (
    Fix,
    Guidance,
    KnownObstacle,
    ObstacleGeometry,
    PlannerDiagnostics,
    Shape,
    UavLimits,
    UavState,
)

__all__ = [
    "PLANNER_KINDS",
    "Fix",
    "Guidance",
    "GuidancePlanner",
    "KnownObstacle",
    "ObstacleGeometry",
    "PlannerConfig",
    "PlannerDiagnostics",
    "Shape",
    "UavLimits",
    "UavState",
    "build_planner",
    "planner_class",
]
