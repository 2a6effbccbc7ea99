"""What the planner knows of obstacles, and the IFDS deformation of the LGVF flow (docs/method.md §4).

- Static obstacles: their geometry, inflated by ``safety_margin_m`` into an enclosing IFDS
  surrogate (flowtrack.planner.avoidance.surrogate), once.
- Moving obstacles: the shape is known, the placement is not: each cycle the surrogate is put
  at the EKF estimate of the anchor, moving with the estimated velocity (docs/method.md §4.6).  Until the
  first fix arrives the obstacle is unknown to the planner.  Their surrogates are inflated by
  ``moving_margin_m`` more, for the error of that estimate (docs/method.md §11.3).
- Pop-ups: ignored before ``appear_s`` and from ``disappear_s`` on.

An obstacle takes part in a cycle (is *active*) when it is known at that time and its
surrogate lies within ``sensing_range_m`` of the UAV.  A cycle looks only at the obstacles of
its local set (flowtrack.planner.avoidance.nearby: those near the UAV, found through a grid),
which holds every obstacle that can be active, in obstacle order.  The coefficients (ρ0, σ0, θ) of up to
``max_active_obstacles`` active obstacles, those with the largest influence on the flow along
the default rollout (docs/method.md §6.2), are chosen by the receding-horizon optimiser when
``optimize`` is on; all others use the fixed coefficients of the scenario.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass

import numpy as np
from numba import njit

from flowtrack.planner.avoidance.flow_step import flow_ahead, flow_now_and_ahead
from flowtrack.planner.avoidance.guard import TurnGuard
from flowtrack.planner.avoidance.guard_lag import course_rate_of_roll
from flowtrack.planner.avoidance.ifds import modulated_velocity
from flowtrack.planner.avoidance.nearby import LocalSet
from flowtrack.planner.avoidance.obstacles import PackedObstacles, obstacle_set
from flowtrack.planner.avoidance.surrogate import ObstaclePack, cached_surrogate, pack, turn_radius_extra_m
from flowtrack.planner.config import PlannerConfig
from flowtrack.planner.estimation.prediction import target_path
from flowtrack.planner.guidance.lgvf import orbit_sign_of
from flowtrack.planner.types import (
    EscapeTurn,
    Fluid,
    KnownObstacle,
    ObstacleCoefficients,
    UavLimits,
    UavState,
    Vec3,
)


@njit(cache=True)
def within_range(centers, x, y, z, extent, range_m, out):
    """out[i] = ‖centers[i] − (x, y, z)‖ − extent[i] ≤ range_m: the obstacles within sensing
    range of the UAV, their surface measured by their largest semi-axis (the sum of squares
    left to right, as numpy reduces a row of three)."""
    for i in range(centers.shape[0]):
        dx = centers[i, 0] - x
        dy = centers[i, 1] - y
        dz = centers[i, 2] - z
        out[i] = math.sqrt(dx * dx + dy * dy + dz * dz) - extent[i] <= range_m


@dataclass(frozen=True, slots=True, eq=False)
class AvoidancePlan:
    """One cycle's avoidance decision.

    ``velocity_mps`` (3,) ū; ``planned_path_m`` (M, 3) the rollout of the chosen coefficients
    (empty when nothing was optimised); ``active`` (L,) bool over the local set's obstacles
    ``obstacle_ids`` (their indices in the planner's obstacle list, in order);
    ``escape_turn`` the turn-feasibility guard's decision (flowtrack.planner.avoidance.guard)
    and ``guard_margins_m`` its look-ahead margins (flow, chosen manoeuvre; m, +inf with nothing
    in reach, NaN without a guard: :class:`~flowtrack.planner.avoidance.guard.GuardDecision`);
    with :meth:`Avoider.plan`'s ``ahead``, ``velocity_ahead_mps`` (3,) ū a step ahead and
    ``speed_mps`` ‖ū‖ (:func:`flow_now_and_ahead`), else None.
    """

    velocity_mps: np.ndarray
    coefficients: tuple[ObstacleCoefficients, ...]
    planned_path_m: np.ndarray
    horizon_steps: int
    obstacle_estimates_m: tuple[tuple[str, Vec3], ...]
    active: np.ndarray
    escape_turn: EscapeTurn = EscapeTurn.NONE
    obstacle_ids: np.ndarray | None = None
    velocity_ahead_mps: Vec3 | None = None
    speed_mps: float | None = None
    guard_margins_m: tuple[float, float] = (math.nan, math.nan)


_NO_PATH = np.zeros((0, 3))  # the planned path of a cycle that optimised nothing (empty: nothing to write)
_NO_PATH.flags.writeable = False

# The obstacles that stand for the local set before the first cycle (the kernels' warm-up).
WARM_UP_OBSTACLES = 4


class Avoider:
    def __init__(self, config: PlannerConfig, limits: UavLimits, obstacles: Sequence[KnownObstacle]):
        self.config = config
        self.limits = limits
        self.obstacles = tuple(obstacles)
        a = config.avoidance
        turn_radius = limits.speed_mps / limits.max_turn_rate_rad_s
        # Beyond safety_margin_m: a moving obstacle's room for its estimate, a static round body's
        # room for the turn (turn_radius_margin_m; 0.0 for every other static obstacle).
        self.surrogates = [
            cached_surrogate(
                o.geometry,
                a.safety_margin_m
                + (
                    a.moving_margin_m
                    if o.moving
                    else turn_radius_extra_m(o.geometry, a.safety_margin_m, turn_radius, a.turn_radius_margin_m)
                ),
            )
            for o in self.obstacles
        ]
        base = pack(self.surrogates)
        self._all_pack = base
        # The same surrogates as the flight's IFDS kernel takes them (the per-obstacle constants
        # once; moving obstacles get their centres and velocities per cycle).
        self._all_packed = PackedObstacles.of(
            obstacle_set(base.centers, base.axes, base.exps, base.yaw, base.velocities)
        )
        # Size of each surrogate, to measure range to its surface rather than to its centre.
        self._all_extent_m = np.max(base.axes, axis=1)
        self.default_coeffs = np.array([config.avoidance.rho0, config.avoidance.sigma0, config.avoidance.theta_rad])
        self._range_m = float(config.avoidance.sensing_range_m)
        self._chosen_key: bytes | None = None
        self._chosen: tuple = ()
        # Obstacles whose knowledge changes in time (moving, pop-ups): the rest are always known.
        dynamic = np.array(
            [o.moving or o.appear_s is not None or o.disappear_s is not None for o in self.obstacles], bool
        ).reshape(-1)
        self._local = LocalSet(base.centers, self._all_extent_m, dynamic, config.avoidance.sensing_range_m)
        # The optimiser's last choice for every obstacle, kept here across local sets (its rebase).
        self._last_all = np.tile(self.default_coeffs, (len(self.obstacles), 1))
        self.optimizer = None
        if config.optimiser.enabled:
            from flowtrack.planner.optimize.optimizer import RecedingHorizonOptimizer

            self.optimizer = RecedingHorizonOptimizer(config, limits)
        self.guard = (
            TurnGuard(limits, config.avoidance.safety_margin_m, config.guard.roll_s) if config.guard.enabled else None
        )
        self._hold_in_escape = config.guard.holds_coefficients
        self._planned, self._horizon = _NO_PATH, 0  # the optimiser's last choice: path, horizon
        self._planned_ids: np.ndarray | None = None  # ... and the local set it was for
        self._lgvf = (
            config.tracking.standoff_radius_m,
            config.tracking.standoff_height_m,
            config.tracking.height_scale_m,
            math.tan(min(limits.max_climb_rad, limits.max_dive_rad)),
            orbit_sign_of(config.tracking.orbit),
            config.tracking.lgvf_mode.code,
        )
        # Until the first cycle, the first few obstacles stand for the local set (warm-up).
        self._use(np.arange(min(len(self.obstacles), WARM_UP_OBSTACLES), dtype=np.int64))

    def _use(self, ids: np.ndarray) -> None:
        """Work on the obstacles ``ids`` (sorted) from now on: their packs, names and tables."""
        self.ids = ids
        a = self._all_pack
        self._static_pack = ObstaclePack(a.centers[ids], a.axes[ids], a.exps[ids], a.yaw[ids], a.velocities[ids])
        self._static_packed = self._all_packed.subset(ids)
        self._packed = self._static_packed
        self._extent_m = np.ascontiguousarray(self._all_extent_m[ids])
        self.names = tuple(self.obstacles[i].name for i in ids.tolist())
        self.coeffs = np.tile(self.default_coeffs, (ids.size, 1))
        self._default_table = self.coeffs.copy()  # copied per cycle, never handed out
        self._dynamic = [
            j
            for j, i in enumerate(ids.tolist())
            if (o := self.obstacles[i]).moving or o.appear_s is not None or o.disappear_s is not None
        ]
        self._active = np.zeros(ids.size, bool)
        self._chosen_key = None

    def _relocate(self, position_m) -> None:
        """Rebuild the local set around the UAV when it has moved far enough; the optimiser's
        per-obstacle memory follows the obstacles (RecedingHorizonOptimizer.rebase)."""
        old = self.ids
        if not self._local.update(position_m):
            return
        new = self._local.ids
        assert new is not None
        if self.optimizer is not None:
            self.optimizer.rebase(old, new, self._last_all, self.default_coeffs)
        self._use(new)

    def warm_up(self) -> None:
        """Compile (or load from numba's cache) the kernels of avoidance, the turn guard's and
        the optimiser's, so no cycle pays for them (LgvfIfdsPlanner.warm_up calls it)."""
        for _, step in self.warm_up_steps():
            step()

    def warm_up_steps(self) -> list[tuple[str, Callable[[], None]]]:
        """:meth:`warm_up` as named steps in its order (LgvfIfdsPlanner.warm_up_steps): each keeps
        the state of what it warms."""
        base = self._static_pack

        def surrogates() -> None:
            within_range(base.centers, 0.0, 0.0, 0.0, self._extent_m, 1.0, self._active.copy())
            sp = self._static_packed
            modulated_velocity(
                np.zeros(3), np.array([1.0, 0.0, 0.0]), np.ones(3), sp.vecs, sp.ipow, sp.scal, self._active, self.coeffs
            )
            field = (100.0, 50.0, 40.0, 0.2, 20.0, 1.0, 0)  # a plain LgvfField of the kernel's types
            flow_now_and_ahead(
                np.zeros(3),
                np.array([1.0, 0.0, 0.0]),
                np.ones(3),
                np.zeros(3),
                0.5,
                field,
                sp.vecs,
                sp.ipow,
                sp.scal,
                self._active,
                self.coeffs,
            )

        steps: list[tuple[str, Callable[[], None]]] = [("surrogates", surrogates)]
        optimizer, guard = self.optimizer, self.guard
        if optimizer is not None:
            steps.append(("optimiser", optimizer.warm_up))
        if guard is not None:
            steps.append(("guard", lambda: guard.warm_up(base, self.coeffs)))
            if optimizer is not None:
                steps.append(("guard-beside", lambda: optimizer.warm_up_beside(guard.warm_up_job(base))))
        return steps

    def _situation(
        self, time_s: float, uav: UavState, trackers: Mapping
    ) -> tuple[ObstaclePack, PackedObstacles, np.ndarray, tuple]:
        """The local set's surrogates placed where the planner believes the obstacles are, and
        the active mask over them."""
        self._relocate(uav.position_m)
        if not self._dynamic:
            # Nothing moves or pops up: the static pack is the situation (nobody writes to it).
            active = np.empty(self.ids.size, np.bool_)
            p = uav.position_m
            within_range(
                self._static_pack.centers,
                float(p[0]),
                float(p[1]),
                float(p[2]),
                self._extent_m,
                self._range_m,
                active,
            )
            return self._static_pack, self._static_packed, active, ()
        centers = self._static_pack.centers.copy()
        velocities = self._static_pack.velocities.copy()
        known = np.ones(self.ids.size, bool)
        estimates = []
        for i in self._dynamic:
            o = self.obstacles[int(self.ids[i])]
            known[i] = False
            if not o.known_at(time_s):
                continue
            if o.moving:
                tracker = trackers.get(o.name)
                if tracker is None or not tracker.initialized:
                    continue
                est = tracker.estimate_at(time_s)
                centers[i] = est.position_m
                velocities[i] = est.velocity_mps
                estimates.append((o.name, est.position_m))
            known[i] = True
        p = uav.position_m
        active = np.empty(self.ids.size, np.bool_)
        within_range(
            centers,
            float(p[0]),
            float(p[1]),
            float(p[2]),
            self._extent_m,
            self._range_m,
            active,
        )
        active &= known
        situation = self._static_pack.moved(centers, velocities)
        return situation, self._static_packed.moved(centers, velocities), active, tuple(estimates)

    def plan(
        self,
        time_s: float,
        uav: UavState,
        target_tracker,
        target_position_m: np.ndarray,
        obstacle_trackers: Mapping,
        u: np.ndarray,
        ahead: tuple | None = None,
    ) -> AvoidancePlan:
        """This cycle's ū (and, with ``ahead`` = (target velocity (3,), dt s, the LgvfField's
        values as a plain tuple), ū a step ahead as :meth:`velocity_ahead` gives it, in the
        same kernel call: :func:`flow_now_and_ahead`)."""
        situation, packed, active, estimates = self._situation(time_s, uav, obstacle_trackers)
        coeffs = self._default_table.copy()
        planned = _NO_PATH
        horizon = 0
        any_active = active.tobytes() != bytes(active.size)  # active.any(), without its Python layers
        job = None
        g = self.guard
        if g is not None and any_active:
            # The guard's problem is known before the coefficients: the optimiser may decide it
            # beside its last rollout (RecedingHorizonOptimizer.choose).
            tpos, tvel = target_path(target_tracker.estimate_at(time_s), g.n_steps, g.dt)
            rate = course_rate_of_roll(uav.roll_rad, self.limits) if g.turn_accel < math.inf else 0.0
            job = g.prepare(
                uav.position_m,
                uav.course_rad,
                uav.climb_rad,
                Fluid.LGVF,
                tpos,
                tvel,
                self._lgvf,
                situation,
                active,
                rate,
            )
        if self.optimizer is not None and any_active:
            if self._hold_in_escape and g is not None and g.escaping and self._planned_ids is self.ids:
                # mid-escape: the coefficients the escape was chosen against (GuardConfig.holds_coefficients)
                coeffs, planned, horizon = self.coeffs, self._planned, self._horizon
            else:
                choice = self.optimizer.choose(time_s, uav, target_tracker, situation, active, coeffs, beside=job)
                coeffs, planned, horizon = choice.coefficients, choice.planned_path_m, choice.horizon_steps
                self._planned, self._horizon, self._planned_ids = planned, horizon, self.ids
        self._packed, self._active, self.coeffs = packed, active, coeffs
        position = np.asarray(uav.position_m, float)
        v_ahead = speed = None
        if ahead is None:
            ubar = modulated_velocity(
                position, u, target_position_m, packed.vecs, packed.ipow, packed.scal, active, coeffs
            )
        else:
            tv, dt_s, field = ahead
            both = flow_now_and_ahead(
                position, u, target_position_m, tv, dt_s, field, packed.vecs, packed.ipow, packed.scal, active, coeffs
            )
            values = both.tolist()
            ubar, v_ahead, speed = both[:3], (values[3], values[4], values[5]), values[6]
        escape = EscapeTurn.NONE
        margins = (math.nan, math.nan)
        if g is not None and job is not None:
            decision = g.decide(job, coeffs)
            escape, margins = decision.turn, (decision.flow_margin, decision.margin)
        elif g is not None:
            g.escaping = False  # nothing in reach: no escape is being flown
            margins = (math.inf, math.inf)
        # The coefficients in force, as immutable records; held cycles repeat the last ones.
        key = coeffs.tobytes() + active.tobytes()
        if key != self._chosen_key:
            rows = coeffs.tolist()
            names = self.names
            on = active.tolist()
            self._chosen = tuple(
                [ObstacleCoefficients(names[i], r[0], r[1], r[2]) for i, r in enumerate(rows) if on[i]]
            )
            self._chosen_key = key
        return AvoidancePlan(
            ubar, self._chosen, planned, horizon, estimates, active, escape, self.ids, v_ahead, speed, margins
        )

    def velocity_ahead(
        self,
        position: np.ndarray,
        ubar: np.ndarray,
        scale: float,
        target_p: np.ndarray,
        target_v: np.ndarray,
        dt_s: float,
        field,
    ) -> tuple[float, float, float]:
        """ū a little ahead (for the course-rate feed-forward): at position + ū/scale·V0·dt_s,
        the target advanced by dt_s at its velocity, the moving obstacles by dt_s at their
        estimated velocity, this cycle's coefficients (:func:`flow_ahead`, one kernel call).
        ``field`` the LGVF's LgvfField."""
        s = self._packed
        return flow_ahead(
            position,
            ubar,
            float(scale),
            target_p,
            target_v,
            float(dt_s),
            field,
            s.vecs,
            s.ipow,
            s.scal,
            self._active,
            self.coeffs,
        )
