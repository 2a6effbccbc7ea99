"""``lgvf-apf``: the LGVF of LGVF-IFDS plus an artificial-potential-field repulsion from each known
obstacle (docs/method.md §12.1), the family the paper's introduction compares against.

Per cycle: the target EKF is updated and predicted to the cycle time; u is the LGVF velocity
(flowtrack.planner.guidance.lgvf's kernel, ‖u‖ = V0); each known obstacle i whose surrogate
(inflated by ``safety_margin_m``) is within ``apf_influence_m`` = ρ0 adds the repulsion

    v_i = k V0 (ρ0/ρ_i − 1) n̂_i,     ρ_i = max(radial distance to the surrogate, 1 m),

the negative gradient of the potential U_i = k V0 [ρ0 ln(ρ0/ρ_i) − (ρ0 − ρ_i)]; the UAV flies
v = u + Σ v_i at V0 (its direction; climb and course rate clipped to the UAV's limits).  The
course rate is fed forward as the forward difference of v's course over ``feedforward_step_s``.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from flowtrack.planner.baselines.common import (
    MIN_DISTANCE_M,
    Surrogates,
    Trackers,
    beyond,
    guidance,
    level_guidance,
    outward_normal,
    radial_distance,
)
from flowtrack.planner.config import PlannerConfig
from flowtrack.planner.config_keys import key
from flowtrack.planner.guidance.lgvf import LgvfField, lgvf_kernel, orbit_sign_of
from flowtrack.planner.types import Fix, Guidance, KnownObstacle, UavLimits, UavState, wrap_pi

#: ‖v‖ below this × V0 (a local minimum of the potential): keep the last direction.
STALL_FRACTION = 1e-3


class LgvfApfPlanner:
    """LGVF with artificial-potential-field repulsion from the known obstacles' surrogates (baseline)."""

    @dataclass(frozen=True, slots=True)
    class Options:
        gain: float = key(
            "apf_gain",
            1.0,
            ge=0.0,
            le=100.0,
            doc="k: the repulsion at distance ρ is k V0 (ρ0/ρ − 1) along the outward normal",
        )
        influence_m: float = key(
            "apf_influence_m",
            150.0,
            unit="m",
            gt=0.0,
            le=1e5,
            doc="ρ0: obstacles farther than this (to their inflated surrogate) do not repel; "
            "about twice the 71 m turn radius at 20 m/s and 30° bank",
        )

    def __init__(
        self,
        config: PlannerConfig,
        limits: UavLimits,
        obstacles: Sequence[KnownObstacle],
        options: "LgvfApfPlanner.Options",
    ):
        self.config, self.limits, self.options = config, limits, options
        self.trackers = Trackers(config, obstacles)
        self.surrogates = Surrogates(config, obstacles)
        t = config.tracking
        gamma_c = min(limits.max_climb_rad, limits.max_dive_rad)
        self._field = LgvfField(
            float(t.standoff_radius_m),
            float(t.standoff_height_m),
            float(t.height_scale_m),
            math.tan(gamma_c),
            float(limits.speed_mps),
            orbit_sign_of(t.orbit),
            t.lgvf_mode.code,
        )
        self._last: np.ndarray | None = None

    def warm_up(self) -> None:
        """Compile (or load) the EKF's kernels (flowtrack.planner.interface.build_planner calls it)."""
        self.trackers.warm_up()

    def _lgvf(self, p: np.ndarray, tp, tv) -> np.ndarray:
        target = (float(tp[0]), float(tp[1]), float(tp[2]), float(tv[0]), float(tv[1]), float(tv[2]))
        return np.array(lgvf_kernel(float(p[0]), float(p[1]), float(p[2]), target, self._field))

    def velocity(self, time_s: float, p: np.ndarray, tp, tv, placed) -> np.ndarray:
        """v = u + Σ v_i at ``p`` for the target at (tp, tv) (module docstring)."""
        v = self._lgvf(p, tp, tv)
        o, v0 = self.options, self.limits.speed_mps
        for ob in placed:
            if beyond(ob.surrogate, p, o.influence_m):
                continue
            rho = radial_distance(ob.surrogate, p)
            if rho >= o.influence_m:
                continue
            rho = max(rho, MIN_DISTANCE_M)
            v = v + o.gain * v0 * (o.influence_m / rho - 1.0) * outward_normal(ob.surrogate, p)
        return v

    def update(
        self, time_s: float, uav: UavState, target_fix: Fix | None, obstacle_fixes: Mapping[str, Fix]
    ) -> Guidance:
        self.trackers.update(target_fix, obstacle_fixes)
        est = self.trackers.target_at(time_s)
        if est is None:
            return level_guidance(time_s, uav, self.limits)
        p = np.asarray(uav.position_m, float)
        tp, tv = np.asarray(est.position_m), np.asarray(est.velocity_mps)
        placed = self.surrogates.at(time_s, self.trackers)
        v = self.velocity(time_s, p, tp, tv, placed)
        norm = float(np.linalg.norm(v))
        if norm < STALL_FRACTION * self.limits.speed_mps or not math.isfinite(norm):
            v = (
                self._last
                if self._last is not None
                else np.array([math.cos(uav.course_rad), math.sin(uav.course_rad), 0.0])
            )
        else:
            v = v / norm
        self._last = v
        step = self.config.tracking.feedforward_step_s
        ahead = self.velocity(time_s + step, p + v * self.limits.speed_mps * step, tp + tv * step, tv, placed)
        course = math.atan2(v[1], v[0])
        rate = 0.0
        if math.hypot(ahead[0], ahead[1]) > 1e-9 and math.hypot(v[0], v[1]) > 1e-9:
            rate = wrap_pi(math.atan2(ahead[1], ahead[0]) - course) / step
        climb = math.atan2(v[2], math.hypot(v[0], v[1]))
        return guidance(time_s, uav, self.limits, course, climb, rate)
