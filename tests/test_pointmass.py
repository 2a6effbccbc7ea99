"""The point-mass model honours its limits: turn rate from max bank at V0, climb/dive angles,
the altitude band, constant speed."""

import math

import numpy as np

from planner.types import GRAVITY_MPS2, Guidance, UavLimits
from sim.pointmass import PointMassVehicle
from sim.vehicle import InitialCondition

LIMITS = UavLimits(speed_mps=20.0, max_bank_rad=math.radians(30.0), max_climb_rad=math.radians(15.0),
                   max_dive_rad=math.radians(10.0), min_altitude_m=50.0, max_altitude_m=200.0)
RATE_HZ = 120
ANGLE_TOL = 1e-9


def fly(command, seconds, start_z=100.0):
    v = PointMassVehicle(InitialCondition((0.0, 0.0, start_z), 0.0, 20.0), LIMITS, RATE_HZ)
    v.command(command)
    states = []
    for _ in range(int(seconds * RATE_HZ)):
        v.step()
        states.append(v.state())
    return states


def guidance(course=0.0, climb=0.0, rate=0.0):
    return Guidance(0.0, (0.0, 0.0, 0.0), course, climb, rate, 20.0)


def test_turn_rate_never_exceeds_bank_limit():
    states = fly(guidance(course=math.pi), 10.0)
    courses = np.unwrap([s.course_rad for s in states])
    rates = np.diff(courses) * RATE_HZ
    max_rate = GRAVITY_MPS2 * math.tan(LIMITS.max_bank_rad) / 20.0
    assert np.max(np.abs(rates)) <= max_rate + ANGLE_TOL
    assert np.max(np.abs(rates)) >= 0.99 * max_rate  # it does use the full rate for a 180° turn


def test_climb_and_dive_angles_are_clipped_and_speed_is_constant():
    up = fly(guidance(climb=math.radians(40.0)), 3.0)
    assert max(s.climb_rad for s in up) <= LIMITS.max_climb_rad + ANGLE_TOL
    down = fly(guidance(climb=-math.radians(40.0)), 3.0)
    assert min(s.climb_rad for s in down) >= -LIMITS.max_dive_rad - ANGLE_TOL
    for s in up + down:
        assert math.isclose(math.dist((0, 0, 0), s.velocity_mps), 20.0, rel_tol=1e-12)


def test_altitude_band_is_never_left():
    up = fly(guidance(climb=math.radians(15.0)), 60.0)
    down = fly(guidance(climb=-math.radians(10.0)), 60.0)
    assert max(s.position_m[2] for s in up) <= LIMITS.max_altitude_m + 1e-6
    assert min(s.position_m[2] for s in down) >= LIMITS.min_altitude_m - 1e-6
    assert up[-1].position_m[2] > LIMITS.max_altitude_m - 1.0  # and it does reach the band edge


def test_time_comes_from_the_tick_count():
    states = fly(guidance(), 100.0)
    assert states[-1].time_s == 100.0 * RATE_HZ / RATE_HZ
