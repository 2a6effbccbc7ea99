"""The point-mass model honours its limits: turn rate from max bank at V0, climb/dive angles,
the altitude band, constant speed."""

import math

import numpy as np
import pytest

from flowtrack.planner.types import GRAVITY_MPS2, Guidance, UavLimits
from flowtrack.sim.vehicles.base import InitialCondition
from flowtrack.sim.vehicles.pointmass import PointMassVehicle

LIMITS = UavLimits(
    speed_mps=20.0,
    max_bank_rad=math.radians(30.0),
    max_climb_rad=math.radians(15.0),
    max_dive_rad=math.radians(10.0),
    min_altitude_m=50.0,
    max_altitude_m=200.0,
)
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


def fly_in_wind(command, seconds, wind, start_course=0.0):
    v = PointMassVehicle(InitialCondition((0.0, 0.0, 100.0), start_course, 20.0), LIMITS, RATE_HZ, wind_mps=wind)
    v.command(command)
    states = []
    for _ in range(int(seconds * RATE_HZ)):
        v.step()
        states.append(v.state())
    return states


def test_steady_wind_is_flown_with_a_crab_angle():
    """A 5 m/s wind from the south (blowing north) across an eastbound course: the ground
    track holds the commanded course, the nose points into the wind by asin(5/20), the ground
    speed is √(20² − 5²) and the air speed stays 20."""
    wind = (0.0, 5.0, 0.0)
    states = fly_in_wind(guidance(course=0.0), 20.0, wind)
    s = states[-1]
    assert abs(s.course_rad) < 1e-6
    assert s.yaw_rad == pytest.approx(-math.asin(5.0 / 20.0), abs=1e-6)
    assert math.hypot(*s.velocity_mps[:2]) == pytest.approx(math.sqrt(20.0**2 - 5.0**2), rel=1e-9)
    assert s.airspeed_mps == 20.0
    # and it starts on course: the initial heading already crabs
    assert abs(states[0].course_rad) < 1e-6


def test_tailwind_and_vertical_wind_move_the_ground_track():
    s = fly_in_wind(guidance(course=0.0), 10.0, (4.0, 0.0, 0.0))[-1]
    assert s.position_m[0] == pytest.approx(24.0 * 10.0, rel=1e-3)
    up = fly_in_wind(guidance(course=0.0), 10.0, (0.0, 0.0, 1.0))
    assert up[-1].position_m[2] == pytest.approx(110.0, abs=1e-6)  # carried up at 1 m/s
    assert up[-1].climb_rad == pytest.approx(math.atan2(1.0, 20.0), abs=1e-9)


def test_altitude_band_holds_in_a_vertical_wind():
    down = fly_in_wind(guidance(climb=-math.radians(10.0)), 60.0, (0.0, 0.0, -2.0))
    assert min(s.position_m[2] for s in down) >= LIMITS.min_altitude_m - 1e-6


def test_turn_rate_in_wind_is_the_bank_limited_heading_rate():
    states = fly_in_wind(guidance(course=math.pi), 10.0, (3.0, 2.0, 0.0))
    headings = np.unwrap([s.yaw_rad for s in states])
    max_rate = GRAVITY_MPS2 * math.tan(LIMITS.max_bank_rad) / 20.0
    assert np.max(np.abs(np.diff(headings) * RATE_HZ)) <= max_rate + ANGLE_TOL


@pytest.mark.parametrize("wind", [(0.0, 0.0, 0.0), (4.0, -3.0, 0.5)])
def test_advance_is_the_tick_by_tick_model(wind):
    """advance(n) records and steps as state()/step() tick by tick (same arithmetic),
    also across the altitude band and with a commanded turn and climb."""
    cmds = [guidance(course=2.5, climb=0.3, rate=0.1), guidance(course=-1.0, climb=-0.2)]
    a = PointMassVehicle(InitialCondition((0.0, 0.0, 199.0), 0.3, 20.0), LIMITS, RATE_HZ, wind)
    b = PointMassVehicle(InitialCondition((0.0, 0.0, 199.0), 0.3, 20.0), LIMITS, RATE_HZ, wind)
    n, seg = 600, 37
    cols = [
        np.zeros((n + 1, 3)),
        np.zeros((n + 1, 3)),
        np.zeros(n + 1),
        np.zeros(n + 1),
        np.zeros(n + 1),
        np.zeros((n + 1, 3)),
    ]
    flags = []
    for k0 in range(0, n, seg):
        g = cmds[(k0 // seg) % 2]
        a.command(g)
        flags.append(a.advance(min(seg, n - k0) + 1, k0, *cols))
        b.command(g)
        for m in range(k0, min(k0 + seg, n)):
            s = b.state()
            assert cols[0][m].tolist() == list(s.position_m)
            assert cols[1][m].tolist() == list(s.velocity_mps)
            # In wind the recorded climb takes a hypot, which Python and the kernel round
            # differently in the last bit; the state itself is bit for bit.
            assert (cols[3][m], cols[4][m]) == pytest.approx((s.course_rad, s.climb_rad), rel=1e-14)
            assert cols[5][m].tolist() == [s.roll_rad, s.pitch_rad, s.yaw_rad]
            b.step()
            if m == k0:
                assert flags[-1] == (b.saturated_turn, b.saturated_altitude)
    assert a.state() == b.state()
    assert cols[0][:n, 2].max() == pytest.approx(LIMITS.max_altitude_m)  # the band clipped the climb
