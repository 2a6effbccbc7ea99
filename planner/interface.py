"""The planner interface: what the closed loop, the oracle, optgap and the bench need of a planner.

A planner is built from the scenario's planner table (:class:`~flowtrack.planner.config.PlannerConfig`),
the UAV's flight envelope and the obstacles it is told about; each planning cycle it is fed the
new fixes and the UAV's own state, and returns a :class:`~flowtrack.planner.types.Guidance`
(whose ``diagnostics`` are optional).  :func:`build_planner` is the one place a planner is
constructed; LGVF-IFDS (:mod:`flowtrack.planner.lgvf_ifds`) is the first implementation.
"""

from __future__ import annotations

import math
import numbers
from collections.abc import Mapping, Sequence
from typing import Any, Protocol, runtime_checkable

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

    def update(
        self, time_s: float, uav: UavState, target_fix: Fix | None, obstacle_fixes: Mapping[str, Fix]
    ) -> Guidance:
        """One planning cycle at ``time_s`` (s): the target's new fix (None when no fix arrived),
        the moving obstacles' fixes by obstacle name, and the UAV's own state."""
        ...


#: The planners flowtrack ships, by kind (kept in flowtrack.planner.registry, which resolves kinds).
from flowtrack.planner.registry import DEFAULT_KIND, resolve  # noqa: E402


def planner_class(kind: str = DEFAULT_KIND) -> type:
    """The class of the planner ``kind``: a key of :data:`PLANNER_KINDS`, an installed
    ``flowtrack.planners`` entry point or ``"package.module:Class"``
    (:func:`flowtrack.planner.registry.resolve`; PlannerKindError, a ValueError, otherwise)."""
    return resolve(kind).cls


def build_planner(
    config: PlannerConfig,
    limits: UavLimits,
    obstacles: Sequence[KnownObstacle],
    kind: str = DEFAULT_KIND,
    options: Any = None,
    warm: bool = True,
) -> GuidancePlanner:
    """The planner ``kind`` built for one run (the closed loop, the oracle, optgap and the bench
    all build their planners here); ``options`` its own keys' settings (its ``Options``; None: the
    defaults of a planner that declares some); ``warm`` False leaves its kernels to the caller
    (flowtrack.sim.tools.warmup_split runs its warm-up steps)."""
    cls = planner_class(kind)
    options_class = getattr(cls, "Options", None)
    if options_class is None:
        planner = cls(config, limits, tuple(obstacles))
    else:
        planner = cls(config, limits, tuple(obstacles), options=options if options is not None else options_class())
    # The one place kernels are compiled (or loaded from numba's cache) before a flight: a
    # planner's optional ``warm_up()``, so its first cycle costs what the others do.
    warm_up = getattr(planner, "warm_up", None)
    if warm and callable(warm_up):
        warm_up()
    return planner


#: Guidance fields that must be finite numbers.
_SCALARS = ("time_s", "course_rad", "climb_rad", "course_rate_rad_s", "speed_mps")


def guidance_problem(guidance: Any) -> str | None:
    """Why ``guidance`` cannot be flown (not a Guidance, a non-finite or malformed field), or None."""
    if not isinstance(guidance, Guidance):
        return f"returned {type(guidance).__name__}, not a Guidance"
    v = guidance.velocity_mps
    # Three finite floats in a tuple (the planners' own form) pass without the general checks.
    fast = type(v) is tuple and len(v) == 3 and type(v[0]) is float and type(v[1]) is float and type(v[2]) is float
    if not (fast and math.isfinite(v[0]) and math.isfinite(v[1]) and math.isfinite(v[2])):
        problem = _velocity_problem(v)
        if problem is not None:
            return problem
    for name in _SCALARS:
        x = getattr(guidance, name)
        # A float skips the abstract-class check (about 1 µs each; this runs every cycle).
        if type(x) is float or (not isinstance(x, bool) and isinstance(x, numbers.Real)):
            if math.isfinite(x):
                continue
        return f"Guidance.{name} is {x!r}, not a finite number"
    return None


def _velocity_problem(v: Any) -> str | None:
    """Why ``v`` is not a finite ENU velocity of three numbers, or None."""
    try:
        values = [float(x) for x in v]
    except (TypeError, ValueError):
        return f"Guidance.velocity_mps is {v!r}, not three numbers"
    if len(values) != 3:
        return f"Guidance.velocity_mps has {len(values)} components, not 3"
    if not (math.isfinite(values[0]) and math.isfinite(values[1]) and math.isfinite(values[2])):
        return f"Guidance.velocity_mps is not finite: {tuple(values)}"
    return None
