"""A user's planner: straight-line pursuit of the standoff circle (docs/planners.md)."""

import math
from dataclasses import dataclass

from flowtrack.planner import Guidance
from flowtrack.planner.config_keys import key


class PursuitPlanner:
    """Straight-line pursuit of the standoff circle: fly at the point lead_m ahead on the circle."""

    @dataclass(frozen=True)
    class Options:
        lead_m: float = key(
            "pursuit_lead_m", 80.0, unit="m", ge=0.0, le=1e4, doc="how far ahead along the circle the aim point is"
        )

    def __init__(self, config, limits, obstacles, options):
        self.config, self.limits, self.options = config, limits, options
        self.target = None  # the last fix: no filter, no obstacles

    def update(self, time_s, uav, target_fix, obstacle_fixes):
        lim, track = self.limits, self.config.tracking
        if target_fix is not None:
            self.target = target_fix.position_m
        if self.target is None:  # no fix yet: hold course, level
            course, climb = uav.course_rad, 0.0
        else:
            dx, dy = uav.position_m[0] - self.target[0], uav.position_m[1] - self.target[1]
            d = max(math.hypot(dx, dy), 1e-6)
            s = track.orbit.sign  # +1 counter-clockwise
            aim_x = self.target[0] + track.standoff_radius_m * dx / d - s * self.options.lead_m * dy / d
            aim_y = self.target[1] + track.standoff_radius_m * dy / d + s * self.options.lead_m * dx / d
            aim_z = self.target[2] + track.standoff_height_m
            ax, ay, az = aim_x - uav.position_m[0], aim_y - uav.position_m[1], aim_z - uav.position_m[2]
            course = math.atan2(ay, ax)
            climb = max(-lim.max_dive_rad, min(lim.max_climb_rad, math.atan2(az, math.hypot(ax, ay))))
        v = lim.speed_mps
        velocity = (v * math.cos(climb) * math.cos(course), v * math.cos(climb) * math.sin(course), v * math.sin(climb))
        return Guidance(time_s, velocity, course, climb, 0.0, v)
