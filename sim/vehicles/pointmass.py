"""The seed paper's kinematic UAV (docs/method.md §5): constant speed V0, limited turn and climb.

Per tick of ``1/rate_hz`` s the vehicle turns toward the commanded course (extrapolated with
the commanded course rate between planner cycles) at no more than the turn rate that
``max_bank`` gives at V0, takes the commanded climb angle within the climb/dive limits, and
never leaves the altitude band.  Position is advanced with the mid-step heading (second
order), which keeps the orbit's discretisation offset far below that of explicit Euler steps
(an Euler orbit settles outside r_d by an offset that grows with the step).

Steady wind (the scenario's ``environment.wind_mps``; turbulence is JSBSim's only) is flown as
a kinematic air mass: V0 and the flight-path angle γ are relative to the air, the heading ψ is
the direction of the air velocity, and the ground velocity is V0 [cos γ cos ψ, cos γ sin ψ,
sin γ] + w.  To hold the commanded ground course χ_c the vehicle steers for the crab heading
ψ_c = χ_c − asin(w⊥ / (V0 cos γ)), w⊥ = −w_x sin χ_c + w_y cos χ_c the crosswind (clipped at
±90° when the wind is faster than the air speed across the course).  The bank limit bounds ψ̇.
In still air ψ = χ and the model is exactly the still-air one.
"""

from __future__ import annotations

import math
from typing import NamedTuple

from numba import njit

from flowtrack.planner.types import GRAVITY_MPS2, Guidance, UavLimits, UavState, wrap_pi
from flowtrack.sim.vehicles.base import InitialCondition, Limit

COURSE_GAIN_PER_S = 2.0  # course error → turn rate; 0.5 s time constant, fast next to a 10 Hz planner
CLIMB_GAIN_PER_S = 2.0  # flight-path angle error → flight-path rate


class PointMassVehicle:
    """Kinematic UAV; ``wind_mps`` the steady wind (velocity of the air, ENU, m/s)."""

    def __init__(self, initial: InitialCondition, limits: UavLimits, rate_hz: int, wind_mps=(0.0, 0.0, 0.0)):
        self.rate_hz = rate_hz
        self.dt = 1.0 / rate_hz
        self.limits = limits
        self.speed = limits.speed_mps
        self.x, self.y, self.z = (float(v) for v in initial.position_m)
        self.wind = tuple(float(v) for v in wind_mps)
        self.calm = self.wind == (0.0, 0.0, 0.0)
        # Heading ψ (air velocity direction); the start course is the start ground course.
        self.heading = self._crab_heading(initial.course_rad, 0.0)
        self.climb = 0.0
        self.course_rate = 0.0  # heading rate ψ̇, rad/s
        self.ticks = 0
        self.max_rate = limits.max_turn_rate_rad_s
        self._guidance: Guidance | None = None
        self.saturated_turn = False
        self.saturated_altitude = False
        w = self.wind
        self._constants = tuple(
            PmConstants(
                self.dt,
                self.speed,
                self.max_rate,
                limits.max_climb_rad,
                limits.max_dive_rad,
                limits.min_altitude_m,
                limits.max_altitude_m,
                w[0],
                w[1],
                w[2],
                self.calm,
            )
        )

    def command(self, guidance: Guidance) -> None:
        self._guidance = guidance

    def _crab_heading(self, course: float, climb: float) -> float:
        """Heading whose air velocity plus the wind points along ``course`` (ψ = χ in calm)."""
        if self.calm:
            return course
        w_perp = -self.wind[0] * math.sin(course) + self.wind[1] * math.cos(course)
        v_h = self.speed * math.cos(climb)
        return wrap_pi(course - math.asin(max(-1.0, min(1.0, w_perp / v_h))))

    def state(self) -> UavState:
        cg = math.cos(self.climb)
        v = (
            self.speed * cg * math.cos(self.heading) + self.wind[0],
            self.speed * cg * math.sin(self.heading) + self.wind[1],
            self.speed * math.sin(self.climb) + self.wind[2],
        )
        if self.calm:
            course, climb = self.heading, self.climb
        else:
            course = math.atan2(v[1], v[0])
            climb = math.atan2(v[2], math.hypot(v[0], v[1]))
        # A left (counter-clockwise, positive-rate) turn banks the left wing down: negative roll.
        roll = -math.atan(self.speed * self.course_rate / GRAVITY_MPS2)
        return UavState(
            self.ticks * self.dt, (self.x, self.y, self.z), v, self.speed, course, climb, roll, self.climb, self.heading
        )

    def step(self) -> None:
        g = self._guidance
        dt = self.dt
        lim = self.limits
        if g is not None:
            ahead = self.ticks * dt - g.time_s
            course_cmd = g.course_rad + g.course_rate_rad_s * ahead
            heading_cmd = self._crab_heading(course_cmd, self.climb)
            rate = g.course_rate_rad_s + COURSE_GAIN_PER_S * wrap_pi(heading_cmd - self.heading)
            self.saturated_turn = abs(rate) > self.max_rate
            self.course_rate = max(-self.max_rate, min(self.max_rate, rate))
            climb_cmd = max(-lim.max_dive_rad, min(lim.max_climb_rad, g.climb_rad))
            self.climb += max(-1.0, min(1.0, CLIMB_GAIN_PER_S * dt)) * (climb_cmd - self.climb)
        # Altitude band (docs/method.md §5): never step out of [min, max].
        step_len = self.speed * dt
        wx, wy, wz = self.wind
        climb = max(-lim.max_dive_rad, min(lim.max_climb_rad, self.climb))
        z_next = self.z + step_len * math.sin(climb) + wz * dt
        self.saturated_altitude = False
        if z_next < lim.min_altitude_m:
            climb = min(
                lim.max_climb_rad, math.asin(max(-1.0, min(1.0, (lim.min_altitude_m - self.z - wz * dt) / step_len)))
            )
            self.saturated_altitude = True
        elif z_next > lim.max_altitude_m:
            climb = max(
                -lim.max_dive_rad, math.asin(max(-1.0, min(1.0, (lim.max_altitude_m - self.z - wz * dt) / step_len)))
            )
            self.saturated_altitude = True
        self.climb = climb
        mid = self.heading + 0.5 * self.course_rate * dt
        cg = math.cos(climb)
        self.x += step_len * cg * math.cos(mid) + wx * dt
        self.y += step_len * cg * math.sin(mid) + wy * dt
        self.z += step_len * math.sin(climb) + wz * dt
        self.heading = wrap_pi(self.heading + self.course_rate * dt)
        self.ticks += 1

    def advance(self, n: int, k0: int, pos, vel, airspeed, course, climb, att) -> tuple[bool, bool]:
        """Record the state of ticks k0..k0+n−1 into the history columns (rows k0..) and step
        after each but the last: ``n`` − 1 steps under the current guidance, in one kernel,
        the same arithmetic as :meth:`state` and :meth:`step` tick by tick.  Returns the
        saturation flags (turn, altitude) after the first step (or the current ones if n = 1).
        """
        g = self._guidance
        # Plain tuples in _advance's order: numba types a named tuple from Python field by
        # field, a plain tuple of scalars in C.
        cmd = (
            (True, g.time_s, g.course_rad, g.course_rate_rad_s, g.climb_rad)
            if g is not None
            else (False, 0.0, 0.0, 0.0, 0.0)
        )
        state = (
            self.ticks,
            self.x,
            self.y,
            self.z,
            self.heading,
            self.climb,
            self.course_rate,
            self.saturated_turn,
            self.saturated_altitude,
        )
        out, first_turn, first_alt = _advance(
            n, k0, self._constants, state, cmd, (pos, vel, airspeed, course, climb, att)
        )
        (
            _,
            self.x,
            self.y,
            self.z,
            self.heading,
            self.climb,
            self.course_rate,
            self.saturated_turn,
            self.saturated_altitude,
        ) = out
        self.ticks += n - 1
        return first_turn, first_alt

    def saturated_limits(self) -> tuple[Limit, ...]:
        return ((Limit.TURN,) if self.saturated_turn else ()) + ((Limit.ALTITUDE,) if self.saturated_altitude else ())


@njit(cache=True)
def _wrap(a):
    return (a + math.pi) % (2.0 * math.pi) - math.pi


@njit(cache=True)
def _crab(course, climb, speed, wx, wy, calm):
    if calm:
        return course
    w_perp = -wx * math.sin(course) + wy * math.cos(course)
    v_h = speed * math.cos(climb)
    return _wrap(course - math.asin(max(-1.0, min(1.0, w_perp / v_h))))


class PmConstants(NamedTuple):
    """What stays fixed over a flight: tick dt s, air speed m/s, turn-rate limit rad/s, climb and
    dive limits rad, altitude band m, steady wind (ENU, m/s), and whether the air is calm."""

    dt: float
    speed: float
    max_rate: float
    max_climb: float
    max_dive: float
    h_min: float
    h_max: float
    wx: float
    wy: float
    wz: float
    calm: bool


@njit(cache=True)
def _advance(n, k0, const, state, cmd, cols):
    """:meth:`PointMassVehicle.state` and :meth:`PointMassVehicle.step` for n ticks (see
    :meth:`PointMassVehicle.advance`): ``const`` a tuple in PmConstants' field order; ``state``
    (ticks, x, y, z m ENU, heading ψ rad, flight-path angle γ rad, heading rate rad/s, the
    saturation flags turn and altitude of the last step); ``cmd`` (whether guidance is in
    force, its time s, course rad, course rate rad/s, climb rad); ``cols`` the history columns
    (pos, vel, airspeed, course, climb, att).  Returns the state after the last step (in
    ``state``'s order) and the saturation flags after the first."""
    dt, speed, max_rate, max_climb, max_dive, h_min, h_max, wx, wy, wz, calm = const
    ticks, x, y, z, heading, climb_s, course_rate, sat_turn, sat_alt = state
    has_guidance, g_time, g_course, g_rate, g_climb = cmd
    pos, vel, airspeed, course, climb, att = cols
    first_turn = sat_turn
    first_alt = sat_alt
    for m in range(n):
        r = k0 + m
        cg = math.cos(climb_s)
        vx = speed * cg * math.cos(heading) + wx
        vy = speed * cg * math.sin(heading) + wy
        vz = speed * math.sin(climb_s) + wz
        if calm:
            crs, clb = heading, climb_s
        else:
            crs = math.atan2(vy, vx)
            clb = math.atan2(vz, math.hypot(vx, vy))
        pos[r, 0] = x
        pos[r, 1] = y
        pos[r, 2] = z
        vel[r, 0] = vx
        vel[r, 1] = vy
        vel[r, 2] = vz
        airspeed[r] = speed
        course[r] = crs
        climb[r] = clb
        att[r, 0] = -math.atan(speed * course_rate / GRAVITY_MPS2)
        att[r, 1] = climb_s
        att[r, 2] = heading
        if m == n - 1:
            break
        if has_guidance:
            ahead = ticks * dt - g_time
            course_cmd = g_course + g_rate * ahead
            heading_cmd = _crab(course_cmd, climb_s, speed, wx, wy, calm)
            rate = g_rate + COURSE_GAIN_PER_S * _wrap(heading_cmd - heading)
            sat_turn = abs(rate) > max_rate
            course_rate = max(-max_rate, min(max_rate, rate))
            climb_cmd = max(-max_dive, min(max_climb, g_climb))
            climb_s += max(-1.0, min(1.0, CLIMB_GAIN_PER_S * dt)) * (climb_cmd - climb_s)
        step_len = speed * dt
        c = max(-max_dive, min(max_climb, climb_s))
        z_next = z + step_len * math.sin(c) + wz * dt
        sat_alt = False
        if z_next < h_min:
            c = min(max_climb, math.asin(max(-1.0, min(1.0, (h_min - z - wz * dt) / step_len))))
            sat_alt = True
        elif z_next > h_max:
            c = max(-max_dive, math.asin(max(-1.0, min(1.0, (h_max - z - wz * dt) / step_len))))
            sat_alt = True
        climb_s = c
        mid = heading + 0.5 * course_rate * dt
        cg = math.cos(c)
        x += step_len * cg * math.cos(mid) + wx * dt
        y += step_len * cg * math.sin(mid) + wy * dt
        z += step_len * math.sin(c) + wz * dt
        heading = _wrap(heading + course_rate * dt)
        ticks += 1
        if m == 0:
            first_turn = sat_turn
            first_alt = sat_alt
    return (ticks, x, y, z, heading, climb_s, course_rate, sat_turn, sat_alt), first_turn, first_alt
