"""What the baseline planners share: the EKFs of the target and the moving obstacles, each known
obstacle's surrogate placed where the planner believes it is, the radial distance to and the
outward normal of a surrogate, and the guidance record inside the UAV's limits."""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from flowtrack.planner.avoidance.surrogate import Surrogate, cached_surrogate
from flowtrack.planner.config import PlannerConfig
from flowtrack.planner.estimation.estimate import TargetEstimate
from flowtrack.planner.estimation.tracker import TargetTracker, warm_up_tracker
from flowtrack.planner.types import Fix, Guidance, KnownObstacle, MotionModel, UavLimits, UavState

#: Distance floor (m) of the repulsion and the look-ahead: inside the surrogate counts as this close.
MIN_DISTANCE_M = 1.0
#: Most Newton steps of the radial distance (quadratic near the root; 1e-13 in ln λ is met well before).
NEWTON_STEPS = 30


class Trackers:
    """The target's EKF (the scenario's model) and one constant-velocity EKF per moving obstacle,
    as LGVF-IFDS keeps them (flowtrack.planner.estimation.tracker)."""

    def __init__(self, config: PlannerConfig, obstacles: Sequence[KnownObstacle]):
        e = config.estimation
        self.target = TargetTracker(e.ekf_model, e.fix_noise_m, e.ekf_accel_noise_mps2)
        self.obstacles = {
            o.name: TargetTracker(MotionModel.CONSTANT_VELOCITY, e.fix_noise_m, e.ekf_accel_noise_mps2)
            for o in obstacles
            if o.moving
        }
        self._estimation = e

    def warm_up(self) -> None:
        """Compile (or load from numba's cache) the EKF's kernels, so no cycle pays for them."""
        e = self._estimation
        warm_up_tracker(e.ekf_model, e.fix_noise_m, e.ekf_accel_noise_mps2)

    def update(self, target_fix: Fix | None, obstacle_fixes: Mapping[str, Fix]) -> None:
        if target_fix is not None:
            self.target.update(target_fix)
        for name, fix in obstacle_fixes.items():
            if name in self.obstacles:
                self.obstacles[name].update(fix)

    def target_at(self, time_s: float) -> TargetEstimate | None:
        """The target's estimate at ``time_s`` (None before its first fix)."""
        return self.target.estimate_at(time_s) if self.target.initialized else None


@dataclass(frozen=True, slots=True)
class Placed:
    """One known obstacle's surrogate where the planner believes it is at this cycle."""

    name: str
    surrogate: Surrogate
    velocity_mps: np.ndarray


class Surrogates:
    """The surrogates of the known obstacles (inflated by ``safety_margin_m``), fitted once; each
    cycle :meth:`at` places them: static ones where they are, moving ones at their EKF's estimate
    (none before its first fix), pop-ups only while they are known."""

    def __init__(self, config: PlannerConfig, obstacles: Sequence[KnownObstacle]):
        margin = config.avoidance.safety_margin_m
        self.known = tuple(obstacles)
        self.fitted = {o.name: cached_surrogate(o.geometry, margin) for o in self.known}

    def at(self, time_s: float, trackers: Trackers) -> list[Placed]:
        out = []
        for o in self.known:
            if not o.known_at(time_s):
                continue
            s = self.fitted[o.name]
            if not o.moving:
                out.append(Placed(o.name, s, np.zeros(3)))
                continue
            tracker = trackers.obstacles[o.name]
            if not tracker.initialized:
                continue
            est = tracker.estimate_at(time_s)
            out.append(Placed(o.name, s.moved_to(est.position_m), np.asarray(est.velocity_mps)))
        return out


def body(s: Surrogate, p: np.ndarray) -> np.ndarray:
    """``p`` ((3,) or (N, 3)) in the surrogate's body frame, divided by its semi-axes."""
    d = np.asarray(p, float) - np.asarray(s.center_m)
    c, sn = math.cos(s.yaw_rad), math.sin(s.yaw_rad)
    x, y = d[..., 0], d[..., 1]
    return np.stack((c * x + sn * y, -sn * x + c * y, d[..., 2]), axis=-1) / np.asarray(s.semi_axes_m)


def gamma_of(s: Surrogate, p: np.ndarray) -> np.ndarray | float:
    """Γ(p) = Σ_k |x_k|^(2 e_k) of the surrogate (Γ < 1 inside), at one point or (N, 3) points."""
    return np.sum(np.abs(body(s, p)) ** (2.0 * np.asarray(s.exponents)), axis=-1)


def beyond(s: Surrogate, p: np.ndarray, distance_m: float) -> bool:
    """Whether ``p`` is surely farther than ``distance_m`` from the surrogate: it lies inside the box
    |x_k| ≤ a_k (every power ≥ 1), so inside the ball of radius ‖a‖ about its centre."""
    return float(np.linalg.norm(p - np.asarray(s.center_m))) - float(np.linalg.norm(s.semi_axes_m)) > distance_m


def radial_distance(s: Surrogate, p: np.ndarray) -> float:
    """ρ: the distance from ``p`` to the surrogate's surface along the ray from its centre
    (Γ(c + λ(p − c)) = 1 solved for λ; ρ = (1 − λ)‖p − c‖, negative inside).  ρ is at least the
    Euclidean distance to the surface, and equal to it on a sphere.

    With t = ln λ, g(t) = ln Σ_k |x_k|^(e_k) e^(e_k t) is convex and increasing; Newton's method
    from t0 = −ln max_k |x_k| (at or right of the root, as Σ ≥ its largest term) converges
    monotonically."""
    x = np.abs(body(s, p))
    r = float(np.linalg.norm(p - np.asarray(s.center_m)))
    terms = [(float(e), math.log(float(xk))) for e, xk in zip(2.0 * np.asarray(s.exponents), x) if xk > 0.0]
    if r == 0.0 or not terms:
        return -float(min(s.semi_axes_m))
    t = -max(lx for _, lx in terms)
    for _ in range(NEWTON_STEPS):
        w = [math.exp(e * (t + lx)) for e, lx in terms]
        total = sum(w)
        g = math.log(total)
        if abs(g) < 1e-13:
            break
        t -= g * total / sum(e * wk for (e, _), wk in zip(terms, w))
    return (1.0 - math.exp(t)) * r


def outward_normal(s: Surrogate, p: np.ndarray) -> np.ndarray:
    """n̂ = ∇Γ/‖∇Γ‖ at ``p`` (world frame); the radial direction where the gradient vanishes."""
    x = body(s, p)
    e = 2.0 * np.asarray(s.exponents)
    g_body = e * np.sign(x) * np.abs(x) ** (e - 1.0) / np.asarray(s.semi_axes_m)
    c, sn = math.cos(s.yaw_rad), math.sin(s.yaw_rad)
    g = np.array((c * g_body[0] - sn * g_body[1], sn * g_body[0] + c * g_body[1], g_body[2]))
    n = float(np.linalg.norm(g))
    if not math.isfinite(n) or n < 1e-12:
        g = p - np.asarray(s.center_m)
        n = float(np.linalg.norm(g)) or 1.0
    return g / n


def level_guidance(time_s: float, uav: UavState, limits: UavLimits) -> Guidance:
    """Hold course, level (before the first fix)."""
    return guidance(time_s, uav, limits, uav.course_rad, 0.0, 0.0)


def guidance(
    time_s: float, uav: UavState, limits: UavLimits, course: float, climb: float, course_rate: float
) -> Guidance:
    """The Guidance of a course and climb at the UAV's speed: climb inside [-dive, climb] and
    never out of the altitude band, course rate inside ± the turn rate."""
    climb = max(-limits.max_dive_rad, min(limits.max_climb_rad, climb))
    if uav.position_m[2] <= limits.min_altitude_m:
        climb = max(climb, 0.0)
    if uav.position_m[2] >= limits.max_altitude_m:
        climb = min(climb, 0.0)
    rate_max = limits.max_turn_rate_rad_s
    course_rate = max(-rate_max, min(rate_max, course_rate))
    v = limits.speed_mps
    cg = math.cos(climb)
    return Guidance(
        time_s,
        (v * cg * math.cos(course), v * cg * math.sin(course), v * math.sin(climb)),
        course,
        climb,
        course_rate,
        v,
    )
