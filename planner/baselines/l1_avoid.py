"""``l1-avoid``: an L1 loiter follower with a "climb over, else turn away" look-ahead rule, as
autopilots fly it (ArduPilot's L1 loiter, PX4's NPFG; docs/method.md §12.2).

Loiter (around the EKF's target estimate, the circle of radius r_d, height h* above the target):
the reference point R is where the circle meets the sphere of radius L1 = ζ T V0 / π around the
UAV, on the orbit's side (outside beyond L1: the circle's tangent point; inside: the circle point
L1/r_d ahead).  The course command is R's bearing, its feed-forward the L1 law
ψ̇ = 2 V0 sin η / L1 (η: the angle from the UAV's course to R), the climb atan((h_ref − z)/L1).

Avoidance: each cycle the straight path ahead (``l1_lookahead_s`` at V0, sampled every
``LOOKAHEAD_SAMPLES``) is checked against every known obstacle's surrogate (inflated by
``safety_margin_m``; moving ones at their EKF estimate, moved with its velocity).  On a conflict
t_c s ahead: climb over at the full climb angle if the surrogate's top is below the altitude
ceiling and reachable in t_c (Δh ≤ V0 t_c tan γ_climb); else turn away at the full turn rate, to
the side away from the obstacle's centre, course commanded 90° off.  The manoeuvre holds until
the look-ahead is clear.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from flowtrack.planner.baselines.common import Placed, Surrogates, Trackers, beyond, gamma_of, guidance, level_guidance
from flowtrack.planner.config import PlannerConfig
from flowtrack.planner.config_keys import key
from flowtrack.planner.types import Fix, Guidance, KnownObstacle, UavLimits, UavState, wrap_pi

LOOKAHEAD_SAMPLES = 16
L1_DAMPING = 0.75  # ζ, ArduPilot's NAVL1_DAMPING default


def reference_point(p: np.ndarray, centre: np.ndarray, r: float, l1: float, sign: float) -> np.ndarray:
    """R of the module docstring (horizontal (2,) point) for the UAV at ``p`` (2,)."""
    d_vec = p - centre
    d = max(float(np.hypot(*d_vec)), 1e-9)
    u = d_vec / d
    if d > r + l1:  # beyond: the tangent point on the orbit's side
        alpha = math.acos(r / d)
    elif d < r - l1:  # inside: l1 ahead along the circle
        alpha = l1 / r
    else:  # the two circles meet: the meeting point ahead
        alpha = math.acos(max(-1.0, min(1.0, (d * d + r * r - l1 * l1) / (2.0 * d * r))))
    a = sign * alpha
    return centre + r * np.array((u[0] * math.cos(a) - u[1] * math.sin(a), u[0] * math.sin(a) + u[1] * math.cos(a)))


class L1AvoidPlanner:
    """L1 loiter follower with a climb-over / turn-away look-ahead rule (practitioner baseline)."""

    @dataclass(frozen=True, slots=True)
    class Options:
        period_s: float = key(
            "l1_period_s",
            17.0,
            unit="s",
            gt=0.0,
            le=1000.0,
            doc="T: the L1 period (ArduPilot's NAVL1_PERIOD); L1 = ζ T V0 / π with ζ = 0.75",
        )
        lookahead_s: float = key(
            "l1_lookahead_s",
            8.0,
            unit="s",
            gt=0.0,
            le=1000.0,
            doc="the straight path this far ahead is checked against the known obstacles",
        )

    def __init__(
        self,
        config: PlannerConfig,
        limits: UavLimits,
        obstacles: Sequence[KnownObstacle],
        options: "L1AvoidPlanner.Options",
    ):
        self.config, self.limits, self.options = config, limits, options
        self.trackers = Trackers(config, obstacles)
        self.surrogates = Surrogates(config, obstacles)
        self.l1_m = L1_DAMPING * options.period_s * limits.speed_mps / math.pi

    def warm_up(self) -> None:
        """Compile (or load) the EKF's kernels (flowtrack.planner.interface.build_planner calls it)."""
        self.trackers.warm_up()

    def conflict(self, time_s: float, uav: UavState) -> tuple[float, Placed] | None:
        """(t_c, placed obstacle) of the first sample of the straight path ahead inside a surrogate."""
        p = np.asarray(uav.position_m, float)
        v = np.asarray(uav.velocity_mps, float)
        speed = float(np.linalg.norm(v))
        v = (
            v / speed * self.limits.speed_mps
            if speed > 1e-9
            else np.array([math.cos(uav.course_rad), math.sin(uav.course_rad), 0.0]) * self.limits.speed_mps
        )
        times = self.options.lookahead_s * np.arange(1, LOOKAHEAD_SAMPLES + 1) / LOOKAHEAD_SAMPLES
        first = None
        for ob in self.surrogates.at(time_s, self.trackers):
            relative = v - ob.velocity_mps
            if beyond(ob.surrogate, p, float(np.linalg.norm(relative)) * times[-1]):
                continue
            inside = np.flatnonzero(gamma_of(ob.surrogate, p + relative * times[:, None]) < 1.0)
            if inside.size and (first is None or times[inside[0]] < first[0]):
                first = (float(times[inside[0]]), ob)
        return first

    def update(
        self, time_s: float, uav: UavState, target_fix: Fix | None, obstacle_fixes: Mapping[str, Fix]
    ) -> Guidance:
        self.trackers.update(target_fix, obstacle_fixes)
        est = self.trackers.target_at(time_s)
        lim, track = self.limits, self.config.tracking
        if est is None:
            return level_guidance(time_s, uav, lim)
        p = np.asarray(uav.position_m, float)
        ref = reference_point(
            p[:2], np.asarray(est.position_m[:2]), track.standoff_radius_m, self.l1_m, track.orbit.sign
        )
        course = math.atan2(ref[1] - p[1], ref[0] - p[0])
        eta = wrap_pi(course - uav.course_rad)
        rate = 2.0 * lim.speed_mps * math.sin(eta) / self.l1_m
        climb = math.atan2(est.position_m[2] + track.standoff_height_m - p[2], self.l1_m)
        hit = self.conflict(time_s, uav)
        if hit is not None:
            t_c, ob = hit
            s = ob.surrogate
            top = s.center_m[2] + s.semi_axes_m[2]
            if top < lim.max_altitude_m and top - p[2] <= lim.speed_mps * t_c * math.tan(lim.max_climb_rad):
                climb = lim.max_climb_rad  # climb over, course kept
            else:  # turn away from the obstacle's centre
                bearing = math.atan2(s.center_m[1] - p[1], s.center_m[0] - p[0])
                side = -1.0 if wrap_pi(bearing - uav.course_rad) > 0.0 else 1.0
                course = wrap_pi(uav.course_rad + side * math.pi / 2.0)
                rate = side * lim.max_turn_rate_rad_s
        return guidance(time_s, uav, lim, course, climb, rate)
