"""The planner: fixes in, guidance out (docs/method.md §7, one planning cycle per ``update``).

Per cycle:

1. update the target EKF (and one EKF per moving obstacle) with the new fixes;
2. predict the target to the cycle time; compute the LGVF velocity u (the original fluid);
3. if avoidance is on and obstacles are known at this time, deform u with IFDS (coefficients
   fixed or chosen by the receding-horizon optimiser);
4. turn the resulting direction into course, climb angle (inside the UAV's limits) and a
   feed-forward course rate (a forward difference of the course along the planned flow).

The planner sees only fixes, the UAV's own state and the obstacles it was told about.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence

import numpy as np

from flowtrack.planner.config import PlannerConfig
from flowtrack.planner.estimation.tracker import TargetTracker, warm_up_tracker
from flowtrack.planner.guidance.lgvf import LgvfField, lgvf_at, orbit_sign_of
from flowtrack.planner.types import (
    Avoidance,
    EscapeTurn,
    Fix,
    Guidance,
    KnownObstacle,
    MotionModel,
    ObstacleCoefficients,
    PlannerDiagnostics,
    UavLimits,
    UavState,
    Vec3,
    wrap_pi,
)

# An escape turn commands the course this far ahead of the UAV's, on the turn's side: enough
# to saturate the course loops at the full turn rate for a whole planner cycle.
ESCAPE_LEAD_RAD = PlannerConfig.key_default("escape_lead_deg")  # rad: the planner key's default
STALL_SPEED_FRACTION = (
    1e-3  # ‖ū‖ below this × V0: keep the previous direction (near a stagnation point the flow's direction is noise)
)
FEEDFORWARD_STEP_S = PlannerConfig.key_default(
    "feedforward_step_s"
)  # the planner key's default: look-ahead of the course-rate forward difference
PREDICTION_STEPS = 10  # target path shown in diagnostics: 10 × horizon_step_s ahead


def _norm(v: np.ndarray) -> float:
    """np.linalg.norm of a (3,) float array (the same sqrt(v·v)) without its Python overhead."""
    return math.sqrt(float(v.dot(v)))


def _vec(v) -> Vec3:
    return (float(v[0]), float(v[1]), float(v[2]))


class LgvfIfdsPlanner:
    """LGVF-IFDS, the paper's method: EKF, 3-D LGVF, IFDS with receding-horizon coefficients, turn guard.

    Parameters
    ----------
    config : the scenario's planner settings.
    limits : the UAV's flight envelope.
    obstacles : what the planner is told about each obstacle (not its motion).
    """

    def __init__(self, config: PlannerConfig, limits: UavLimits, obstacles: Sequence[KnownObstacle]):
        self.config = config
        self.limits = limits
        self.obstacles = tuple(obstacles)
        self.tracker = TargetTracker(
            config.estimation.ekf_model, config.estimation.fix_noise_m, config.estimation.ekf_accel_noise_mps2
        )
        self.obstacle_trackers = {
            o.name: TargetTracker(
                MotionModel.CONSTANT_VELOCITY, config.estimation.fix_noise_m, config.estimation.ekf_accel_noise_mps2
            )
            for o in self.obstacles
            if o.moving
        }
        self.gamma_c = min(limits.max_climb_rad, limits.max_dive_rad)
        self.avoid = None
        if config.avoidance.law is Avoidance.IFDS and self.obstacles:
            from flowtrack.planner.avoidance.avoider import Avoider

            self.avoid = Avoider(config, limits, self.obstacles)
        self._last_direction: np.ndarray | tuple[float, float, float] | None = None
        # lgvf_velocity's constant arguments, as it converts them (it is called twice a cycle).
        # The field's settings as its kernel takes them, converted once.
        self._lgvf_field = LgvfField(
            float(config.tracking.standoff_radius_m),
            float(config.tracking.standoff_height_m),
            float(config.tracking.height_scale_m),
            math.tan(self.gamma_c),
            float(limits.speed_mps),
            orbit_sign_of(config.tracking.orbit),
            config.tracking.lgvf_mode.code,
        )
        # The same values as a plain tuple, of the types the kernels are compiled for (a named
        # tuple is typed field by field at every call), and the cycle's other constants.
        f = self._lgvf_field
        self._field_values = (*(float(x) for x in f[:6]), int(f.mode))
        self._feedforward_s = float(config.tracking.feedforward_step_s)
        self._max_turn_rate = limits.max_turn_rate_rad_s  # a property of the limits: computed once
        self._escape_lead_rad = config.guard.escape_lead_rad
        self._prediction_step_s = config.optimiser.horizon_step_s

    def warm_up(self) -> None:
        """Compile (or load from numba's cache) every kernel a flight calls, so no cycle pays for
        it: the field, the EKF's (a throwaway tracker of the same model through every call), and
        avoidance's with the turn guard's and the optimiser's.  flowtrack.planner.interface.
        build_planner calls it once, after building the planner."""
        for _, step in self.warm_up_steps():
            step()

    def warm_up_steps(self) -> list[tuple[str, Callable[[], None]]]:
        """:meth:`warm_up` as named steps, in its order.  Each compiles its own kernels and keeps
        the planner's state, so they may run in any order, or be shared out between processes
        that fill one numba cache (flowtrack.sim.tools.warmup_split)."""
        e = self.config.estimation

        def field() -> None:
            self._field(np.array([1.0, 0.0, 0.0]), np.zeros(3), np.zeros(3))

        def tracker() -> None:
            warm_up_tracker(e.ekf_model, e.fix_noise_m, e.ekf_accel_noise_mps2)

        steps: list[tuple[str, Callable[[], None]]] = [("field", field), ("tracker", tracker)]
        avoid = self.avoid
        if avoid is not None:

            def flow_ahead() -> None:
                avoid.velocity_ahead(
                    np.zeros(3),
                    np.array([1.0, 0.0, 0.0]),
                    1.0,
                    np.ones(3),
                    np.zeros(3),
                    self.config.tracking.feedforward_step_s,
                    self._lgvf_field,
                )

            steps.append(("flow-ahead", flow_ahead))
            steps += avoid.warm_up_steps()
        return steps

    def _field(self, position: np.ndarray, target_p: np.ndarray, target_v: np.ndarray) -> np.ndarray:
        """flowtrack.planner.guidance.lgvf.lgvf_velocity with this planner's settings (the same call of
        its kernel, the settings converted once: flowtrack.planner.guidance.lgvf.lgvf_at)."""
        return lgvf_at(position, target_p, target_v, self._field_values)

    def update(
        self, time_s: float, uav: UavState, target_fix: Fix | None, obstacle_fixes: Mapping[str, Fix]
    ) -> Guidance:
        c = self.config
        if target_fix is not None:
            self.tracker.update(target_fix)
        for name, fix in obstacle_fixes.items():
            tracker = self.obstacle_trackers.get(name)
            if tracker is not None:
                tracker.update(fix)
        position = np.asarray(uav.position_m, float)
        v0 = self.limits.speed_mps
        if not self.tracker.initialized:
            # No fix yet: hold course and height.
            direction = np.array([math.cos(uav.course_rad), math.sin(uav.course_rad), 0.0])
            return self._guidance(time_s, uav, direction * v0, 0.0, None)

        est = self.tracker.estimate_at(time_s)
        tp = np.asarray(est.position_m)
        tv = np.asarray(est.velocity_mps)
        u = self._field(position, tp, tv)
        coefficients: tuple[ObstacleCoefficients, ...] = ()
        planned = np.zeros((0, 3))
        horizon = 0
        obstacle_estimates: tuple = ()
        escape = EscapeTurn.NONE
        guard_margins = (math.nan, math.nan)
        ahead: np.ndarray | Vec3 | None
        ubar: np.ndarray | list[float]
        speed = None
        if self.avoid is not None:
            # ū and ū a feed-forward step ahead in one kernel call (Avoider.plan's ``ahead``).
            plan = self.avoid.plan(
                time_s,
                uav,
                self.tracker,
                tp,
                self.obstacle_trackers,
                u,
                (tv, self._feedforward_s, self._field_values),
            )
            # ū's components as Python floats (the same values, cheaper to read than the array's)
            ubar, ahead, speed = plan.velocity_mps.tolist(), plan.velocity_ahead_mps, plan.speed_mps
            assert ahead is not None  # asked for above
            coefficients, planned, horizon = plan.coefficients, plan.planned_path_m, plan.horizon_steps
            obstacle_estimates = plan.obstacle_estimates_m
            escape = plan.escape_turn
            guard_margins = plan.guard_margins_m
        else:
            ubar = u
            unit = u / v0
            ahead = self._field(
                position + unit * v0 * c.tracking.feedforward_step_s, tp + tv * c.tracking.feedforward_step_s, tv
            )
        course_rate = self._course_rate(ubar, ahead)
        predicted, _ = self.tracker.predict_path(time_s, PREDICTION_STEPS, self._prediction_step_s)
        diagnostics = PlannerDiagnostics(
            target_position_m=est.position_m,
            target_velocity_mps=est.velocity_mps,
            target_position_cov_m2=est.position_cov_m2,
            predicted_target_m=predicted,
            planned_path_m=planned,
            lgvf_velocity_mps=_vec(u),
            coefficients=coefficients,
            horizon_steps=horizon,
            obstacle_estimates_m=obstacle_estimates,
            escape_turn=escape,
            guard_flow_margin_m=guard_margins[0],
            guard_margin_m=guard_margins[1],
        )
        return self._guidance(time_s, uav, ubar, course_rate, diagnostics, escape, speed)

    def _course_rate(self, now: np.ndarray | Sequence[float], ahead: np.ndarray | Sequence[float]) -> float:
        """Forward difference of the course along the flow, limited to the UAV's turn rate."""
        if math.hypot(now[0], now[1]) < 1e-9 or math.hypot(ahead[0], ahead[1]) < 1e-9:
            return 0.0
        rate = wrap_pi(math.atan2(ahead[1], ahead[0]) - math.atan2(now[1], now[0])) / self._feedforward_s
        limit = self._max_turn_rate
        return max(-limit, min(limit, rate))

    def _guidance(
        self,
        time_s: float,
        uav: UavState,
        velocity: np.ndarray | Sequence[float],
        course_rate: float,
        diagnostics: PlannerDiagnostics | None,
        escape: EscapeTurn = EscapeTurn.NONE,
        norm: float | None = None,
    ) -> Guidance:
        """Guidance along ``velocity``; ``escape`` (the turn guard) other than NONE commands a full-rate
        turn to the left/right instead: the course ESCAPE_LEAD_RAD ahead of the UAV's own on
        that side, fed forward at the full turn rate, with the climb of ``velocity``; ``norm``
        its norm when known (the same bits as ``_norm``)."""
        v0 = self.limits.speed_mps
        if norm is None:
            norm = _norm(np.asarray(velocity, float))
        if norm < STALL_SPEED_FRACTION * v0 or not math.isfinite(norm):
            direction = (
                self._last_direction
                if self._last_direction is not None
                else np.array([math.cos(uav.course_rad), math.sin(uav.course_rad), 0.0])
            )
        else:
            # velocity / norm, each component as numpy divides it (the same IEEE quotient)
            direction = (float(velocity[0]) / norm, float(velocity[1]) / norm, float(velocity[2]) / norm)
        self._last_direction = direction
        course = math.atan2(direction[1], direction[0])
        climb = math.atan2(direction[2], math.hypot(direction[0], direction[1]))
        lim = self.limits
        if escape is not EscapeTurn.NONE:
            course = wrap_pi(uav.course_rad + escape * self._escape_lead_rad)
            course_rate = escape * self._max_turn_rate
        climb = max(-lim.max_dive_rad, min(lim.max_climb_rad, climb))
        # Altitude band (docs/method.md §5): never command flight out of [min, max].
        if uav.position_m[2] <= lim.min_altitude_m:
            climb = max(climb, 0.0)
        if uav.position_m[2] >= lim.max_altitude_m:
            climb = min(climb, 0.0)
        cg = math.cos(climb)
        out = (v0 * cg * math.cos(course), v0 * cg * math.sin(course), v0 * math.sin(climb))
        return Guidance(time_s, out, course, climb, course_rate, v0, diagnostics)
