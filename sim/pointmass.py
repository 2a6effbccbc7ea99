"""The seed paper's kinematic UAV (method.md §5): constant speed V0, limited turn and climb.

Per tick of ``1/rate_hz`` s the vehicle turns toward the commanded course (extrapolated with
the commanded course rate between planner cycles) at no more than the turn rate that
``max_bank`` gives at V0, takes the commanded climb angle within the climb/dive limits, and
never leaves the altitude band.  Position is advanced with the mid-step course (second order),
which keeps the orbit's discretisation offset far below method.md pitfall 17's Euler figures.
"""

from __future__ import annotations

import math

from planner.types import GRAVITY_MPS2, Guidance, UavLimits, UavState, wrap_pi

from .vehicle import InitialCondition

COURSE_GAIN_PER_S = 2.0   # course error → turn rate; 0.5 s time constant, fast next to a 10 Hz planner
CLIMB_GAIN_PER_S = 2.0    # flight-path angle error → flight-path rate


class PointMassVehicle:
    def __init__(self, initial: InitialCondition, limits: UavLimits, rate_hz: int):
        self.rate_hz = rate_hz
        self.dt = 1.0 / rate_hz
        self.limits = limits
        self.speed = limits.speed_mps
        self.x, self.y, self.z = (float(v) for v in initial.position_m)
        self.course = initial.course_rad
        self.climb = 0.0
        self.course_rate = 0.0
        self.ticks = 0
        self.max_rate = limits.max_turn_rate_rad_s
        self._guidance: Guidance | None = None
        self.saturated_turn = False
        self.saturated_altitude = False

    def command(self, guidance: Guidance) -> None:
        self._guidance = guidance

    def state(self) -> UavState:
        cg = math.cos(self.climb)
        v = (self.speed * cg * math.cos(self.course), self.speed * cg * math.sin(self.course),
             self.speed * math.sin(self.climb))
        # A left (counter-clockwise, positive-rate) turn banks the left wing down: negative roll.
        roll = -math.atan(self.speed * self.course_rate / GRAVITY_MPS2)
        return UavState(self.ticks * self.dt, (self.x, self.y, self.z), v, self.speed,
                        self.course, self.climb, roll, self.climb, self.course)

    def step(self) -> None:
        g = self._guidance
        dt = self.dt
        lim = self.limits
        if g is not None:
            ahead = self.ticks * dt - g.time_s
            course_cmd = g.course_rad + g.course_rate_rad_s * ahead
            rate = g.course_rate_rad_s + COURSE_GAIN_PER_S * wrap_pi(course_cmd - self.course)
            self.saturated_turn = abs(rate) > self.max_rate
            self.course_rate = max(-self.max_rate, min(self.max_rate, rate))
            climb_cmd = max(-lim.max_dive_rad, min(lim.max_climb_rad, g.climb_rad))
            self.climb += max(-1.0, min(1.0, CLIMB_GAIN_PER_S * dt)) * (climb_cmd - self.climb)
        # Altitude band (method.md §5): never step out of [min, max].
        step_len = self.speed * dt
        climb = max(-lim.max_dive_rad, min(lim.max_climb_rad, self.climb))
        z_next = self.z + step_len * math.sin(climb)
        self.saturated_altitude = False
        if z_next < lim.min_altitude_m:
            climb = min(lim.max_climb_rad, math.asin(max(-1.0, min(1.0, (lim.min_altitude_m - self.z) / step_len))))
            self.saturated_altitude = True
        elif z_next > lim.max_altitude_m:
            climb = max(-lim.max_dive_rad, math.asin(max(-1.0, min(1.0, (lim.max_altitude_m - self.z) / step_len))))
            self.saturated_altitude = True
        self.climb = climb
        mid = self.course + 0.5 * self.course_rate * dt
        cg = math.cos(climb)
        self.x += step_len * cg * math.cos(mid)
        self.y += step_len * cg * math.sin(mid)
        self.z += step_len * math.sin(climb)
        self.course = wrap_pi(self.course + self.course_rate * dt)
        self.ticks += 1

    def telemetry(self) -> dict[str, float]:
        return {"turn_saturated": float(self.saturated_turn), "altitude_saturated": float(self.saturated_altitude)}
