"""The fairness rules of a generated encounter (``flowtrack generate``, the falsifier's search
space): :func:`broken_rule` names the first one a scenario breaks.

Fairness rules (every family; R_turn = V²/(g·tan 30°), the point-mass turn radius at the UAV
speed, the larger of the two vehicle models' turn radii; m = the planner's safety margin):

1. ``start``: the UAV starts at least m + 2·R_turn from every obstacle present at t = 0 (it can
   turn away from anything it starts facing);
2. ``gaps``: the horizontal gap between two static obstacles' footprints is either at least
   2·(R_turn + m) (the aircraft can turn through it) or they overlap by construction of no
   draw (overlapping footprints are rejected: their wedge is a trap no fixed-wing can leave);
3. ``circle``: at every 5 s over the run, no point of the loiter circle (r_d around the true
   target at h* above it, 72 points) lies within m + 25 m of a static obstacle or pop-up present
   then, and at most a quarter of it within m of a moving threat: a settled orbit always exists
   (obstacles "on the circle" stand below it or beside it), and a threat blocks only part of it
   while it crosses;
4. ``target``: the target never drives into or under an obstacle (its position stays farther
   than 5 m from every obstacle present, at every 5 s);
5. ``popup``: a pop-up appears when the UAV, flying its initial course straight, would still be
   at least 4·R_turn + m beyond the pop-up's extent, and not before t = 10 s;
6. ``threat``: a moving threat flies at most half the UAV speed, and never enters the start zone
   of rule 1 before t = 30 s.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np

from flowtrack.planner.types import GRAVITY_MPS2
from flowtrack.sim.world.clearance import signed_distance

UAV_SPEED_MPS = 20.0


TURN_RADIUS_M = UAV_SPEED_MPS**2 / (GRAVITY_MPS2 * math.tan(math.radians(30.0)))


CHECK_EVERY_S = 5.0


CIRCLE_POINTS = 72


CIRCLE_CLEARANCE_M = 25.0


MAX_THREAT_BLOCKED_FRACTION = 0.25


TARGET_CLEARANCE_M = 5.0


# ----------------------------------------------------------------------------------------------
# Fairness rules
# ----------------------------------------------------------------------------------------------
def extent_xy(geometry) -> float:
    """Radius of a vertical cylinder about the anchor that holds the footprint (m)."""
    if geometry.radius_m is not None:
        return float(geometry.radius_m)
    if geometry.size_m is not None:
        return 0.5 * math.hypot(geometry.size_m[0], geometry.size_m[1])
    return float(max(geometry.semi_axes_m[0], geometry.semi_axes_m[1]))


def broken_rule(scenario) -> str | None:
    """The first fairness rule (above) the scenario breaks, or None."""
    from flowtrack.sim.world.truth import ObstacleTruth, TargetTruth

    m = scenario.planner.avoidance.safety_margin_m
    start = np.asarray(scenario.uav.position_m, float)[None, :]
    truths = [ObstacleTruth(o) for o in scenario.obstacles]
    times = np.arange(0.0, scenario.duration_s + 1e-9, CHECK_EVERY_S)

    def geometry_at(o, t):
        return replace(o.spec.geometry, anchor_m=tuple(float(v) for v in o.anchor(t)))

    for o in truths:
        if o.present(0.0) and signed_distance(o.spec.geometry, start)[0] < m + 2.0 * TURN_RADIUS_M:
            return "start"
    static = [o for o in truths if not o.spec.moving and o.spec.appear_s is None]
    for i, a in enumerate(static):
        for b in static[i + 1 :]:
            centre = math.dist(a.spec.geometry.anchor_m[:2], b.spec.geometry.anchor_m[:2])
            gap = centre - extent_xy(a.spec.geometry) - extent_xy(b.spec.geometry)
            if gap < 2.0 * (TURN_RADIUS_M + m):
                return "gaps"
    target = TargetTruth(scenario.target, scenario.path)
    ring = np.linspace(0.0, 2.0 * math.pi, CIRCLE_POINTS, endpoint=False)
    r_d, h = scenario.planner.tracking.standoff_radius_m, scenario.planner.tracking.standoff_height_m
    tps = np.array([target.state(float(t))[0] for t in times], float)  # (T, 3)
    circles = np.stack(
        [
            tps[:, 0, None] + r_d * np.cos(ring),
            tps[:, 1, None] + r_d * np.sin(ring),
            np.repeat(tps[:, 2, None] + h, ring.size, axis=1),
        ],
        axis=-1,
    )  # (T, P, 3)
    blocked = np.zeros(circles.shape[:2], bool)  # by moving threats
    near = np.zeros(circles.shape[:2], bool)  # by static obstacles and pop-ups
    lifted = tps + np.array([0.0, 0.0, 1.0])
    for o in truths:
        present = o.presence(times)
        if not present.any():
            continue
        if o.spec.moving:  # one geometry per time
            d_circle = np.stack([signed_distance(geometry_at(o, float(t)), circles[k]) for k, t in enumerate(times)])
            d_target = np.array(
                [signed_distance(geometry_at(o, float(t)), lifted[k : k + 1])[0] for k, t in enumerate(times)]
            )
        else:  # one geometry: every time in one call
            d_circle = signed_distance(o.spec.geometry, circles.reshape(-1, 3)).reshape(circles.shape[:2])
            d_target = signed_distance(o.spec.geometry, lifted)
        if np.any(present & (d_target < TARGET_CLEARANCE_M)):
            return "target"
        if o.spec.moving:
            blocked |= present[:, None] & (d_circle < m)
        else:
            near |= present[:, None] & (d_circle < m + CIRCLE_CLEARANCE_M)
    if near.any() or np.any(blocked.mean(axis=1) > MAX_THREAT_BLOCKED_FRACTION):
        return "circle"
    course = math.radians(90.0 - scenario.uav.heading_deg)
    for o in truths:
        if o.spec.appear_s is not None:
            t = o.spec.appear_s
            nominal = start[0, :2] + UAV_SPEED_MPS * t * np.array([math.cos(course), math.sin(course)])
            ahead = math.dist(nominal, o.spec.geometry.anchor_m[:2]) - extent_xy(o.spec.geometry)
            if t < 10.0 or ahead < 4.0 * TURN_RADIUS_M + m:
                return "popup"
        if o.spec.moving:
            if o.spec.speed_mps > 0.5 * UAV_SPEED_MPS:
                return "threat"
            for t in times[times < 30.0]:
                if signed_distance(geometry_at(o, float(t)), start)[0] < m + 2.0 * TURN_RADIUS_M:
                    return "threat"
    return None
