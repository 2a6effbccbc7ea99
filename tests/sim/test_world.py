"""World truth (sim/world/truth.py): the target and obstacle trajectories are exact at any time.

Oracles: straight-line kinematics, the closed-form circle of a constant turn, and a fine
numerical integration of the leg ODE  dv/dt = ω ẑ × v + a v/‖v‖  (speed stops at zero).
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from flowtrack.planner.types import ObstacleGeometry, Shape
from flowtrack.sim.scenario.spec import ObstacleSpec, ScenarioError, TargetLeg, TargetMotion, TargetSpec
from flowtrack.sim.world.truth import ObstacleTruth, PolylinePath, TargetTruth

# Closed forms evaluated in float64: errors are rounding of numbers of size ~1e3 m.
EXACT_TOL_M = 1e-9
EXACT_TOL_MPS = 1e-9
# DOP853 at rtol 1e-12 over ~100 s of motion: the integrator, not the closed form, limits this.
ODE_TOL_M = 1e-6
ODE_TOL_MPS = 1e-8
ODE_RTOL = 1e-12
ODE_ATOL = 1e-10
FILE = Path("scenarios/example.toml")


def legs_target(position, velocity, *legs: TargetLeg) -> TargetTruth:
    return TargetTruth(TargetSpec(TargetMotion.LEGS, position, velocity_mps=velocity, legs=tuple(legs)), FILE)


def waypoint_target(position, waypoints, speed, loop=False) -> TargetTruth:
    return TargetTruth(TargetSpec(TargetMotion.WAYPOINTS, position, tuple(waypoints), speed, loop), FILE)


def leg_ode(p0, v0, omega, accel, duration):
    """Integrate one leg numerically; returns a function t -> (p, v) on [0, duration]."""
    s0 = float(np.linalg.norm(v0))
    t_stop = s0 / -accel if accel < 0 else math.inf

    def rhs(_t, y):
        v = y[3:]
        speed = np.linalg.norm(v)
        turn = omega * np.array([-v[1], v[0], 0.0])
        return np.concatenate([v, turn + accel * v / speed])

    t_end = min(duration, t_stop)
    sol = solve_ivp(
        rhs, (0.0, t_end), np.concatenate([p0, v0]), method="DOP853", rtol=ODE_RTOL, atol=ODE_ATOL, dense_output=True
    )
    assert sol.success

    def at(t):
        if t >= t_end:
            y = sol.sol(t_end)
            return y[:3], (np.zeros(3) if t_stop <= duration else y[3:])
        y = sol.sol(t)
        return y[:3], y[3:]

    return at


# ----------------------------------------------------------------------------------------------
# Legs form


@pytest.mark.parametrize("t", [0.0, 0.5, 17.25, 1000.0, 12345.6])
def test_constant_velocity(t):
    p0, v0 = np.array([10.0, -20.0, 1.0]), np.array([6.0, -2.0, 0.5])
    p, v = legs_target(tuple(p0), tuple(v0)).state(t)
    np.testing.assert_allclose(p, p0 + v0 * t, rtol=0, atol=EXACT_TOL_M * max(1.0, t))
    np.testing.assert_allclose(v, v0, rtol=0, atol=EXACT_TOL_MPS)


def test_stationary_target_never_moves():
    truth = legs_target(
        (5.0, 6.0, 0.0), (0.0, 0.0, 0.0), TargetLeg(10.0, turn_rate_rad_s=0.1), TargetLeg(10.0, accel_mps2=-1.0)
    )
    for t in (0.0, 3.0, 10.0, 15.0, 500.0):
        p, v = truth.state(t)
        assert p.tolist() == [5.0, 6.0, 0.0] and v.tolist() == [0.0, 0.0, 0.0]


@pytest.mark.parametrize("omega_deg_s", [3.0, -3.0, 12.0])
def test_turn_is_the_closed_form_circle(omega_deg_s):
    omega = math.radians(omega_deg_s)
    p0, v0 = np.array([100.0, 50.0, 0.0]), np.array([4.0, 3.0, 0.0])
    speed = 5.0
    period = 2 * math.pi / abs(omega)
    truth = legs_target(tuple(p0), tuple(v0), TargetLeg(3 * period, turn_rate_rad_s=omega))
    radius = speed / abs(omega)
    left = np.array([-v0[1], v0[0], 0.0]) / speed  # unit normal to the left of the heading
    centre = p0 + math.copysign(1.0, omega) * radius * left  # left for ω > 0 (CCW), right for ω < 0
    for t in np.linspace(0.0, 3 * period, 37):
        p, v = truth.state(float(t))
        assert abs(np.linalg.norm(p - centre) - radius) < EXACT_TOL_M * radius
        assert abs(np.linalg.norm(v) - speed) < EXACT_TOL_MPS
        # Heading rotates at ω: the velocity is v0 turned by ω t.
        c, s = math.cos(omega * t), math.sin(omega * t)
        np.testing.assert_allclose(v[:2], [c * v0[0] - s * v0[1], s * v0[0] + c * v0[1]], atol=EXACT_TOL_MPS)
    # A whole number of turns brings the target back to where it started.
    np.testing.assert_allclose(truth.state(period)[0], p0, atol=EXACT_TOL_M * radius)


@pytest.mark.parametrize(
    "omega_deg_s, accel, v0",
    [
        (3.0, 0.0, (5.0, 0.0, 0.0)),
        (3.0, 0.2, (5.0, 1.0, 0.0)),
        (-7.0, 0.1, (0.0, -4.0, 0.3)),  # turning right while climbing and speeding up
        (5.0, -0.05, (6.0, 2.0, -0.2)),  # decelerating turn that does not stop within the leg
    ],
)
def test_leg_matches_a_fine_numerical_integration(omega_deg_s, accel, v0):
    omega, duration = math.radians(omega_deg_s), 60.0
    p0 = np.array([-30.0, 20.0, 2.0])
    truth = legs_target(tuple(p0), v0, TargetLeg(duration, turn_rate_rad_s=omega, accel_mps2=accel))
    oracle = leg_ode(p0, np.array(v0, float), omega, accel, duration)
    for t in np.linspace(0.0, duration, 25):
        p, v = truth.state(float(t))
        p_ref, v_ref = oracle(float(t))
        np.testing.assert_allclose(p, p_ref, atol=ODE_TOL_M)
        np.testing.assert_allclose(v, v_ref, atol=ODE_TOL_MPS)


def test_acceleration_along_the_velocity():
    v0 = np.array([3.0, 4.0, 0.0])  # 5 m/s along (0.6, 0.8)
    accel = 0.5
    truth = legs_target((0.0, 0.0, 0.0), tuple(v0), TargetLeg(20.0, accel_mps2=accel))
    direction = v0 / 5.0
    for t in (0.0, 1.0, 7.5, 20.0):
        p, v = truth.state(t)
        np.testing.assert_allclose(p, direction * (5.0 * t + 0.5 * accel * t * t), atol=EXACT_TOL_M)
        np.testing.assert_allclose(v, direction * (5.0 + accel * t), atol=EXACT_TOL_MPS)
    # After the leg the speed reached (15 m/s) is kept.
    p20, v20 = truth.state(20.0)
    p, v = truth.state(30.0)
    np.testing.assert_allclose(v, direction * 15.0, atol=EXACT_TOL_MPS)
    np.testing.assert_allclose(p, p20 + 10.0 * v20, atol=EXACT_TOL_M)


def test_velocity_set_at_a_leg_start():
    truth = legs_target(
        (0.0, 0.0, 0.0), (2.0, 0.0, 0.0), TargetLeg(10.0), TargetLeg(5.0, velocity_mps=(0.0, -3.0, 0.0))
    )
    p, v = truth.state(10.0)  # the leg's velocity applies from its start
    np.testing.assert_allclose(p, [20.0, 0.0, 0.0], atol=EXACT_TOL_M)
    np.testing.assert_allclose(v, [0.0, -3.0, 0.0], atol=EXACT_TOL_MPS)
    p, v = truth.state(10.0 - 1e-9)
    np.testing.assert_allclose(v, [2.0, 0.0, 0.0], atol=EXACT_TOL_MPS)
    p, v = truth.state(14.0)
    np.testing.assert_allclose(p, [20.0, -12.0, 0.0], atol=EXACT_TOL_M)
    # After the last leg the new velocity is kept.
    p, v = truth.state(25.0)
    np.testing.assert_allclose(p, [20.0, -45.0, 0.0], atol=EXACT_TOL_M)
    np.testing.assert_allclose(v, [0.0, -3.0, 0.0], atol=EXACT_TOL_MPS)


def test_velocity_set_at_a_leg_start_with_a_turn_and_acceleration():
    leg = TargetLeg(30.0, turn_rate_rad_s=math.radians(4.0), accel_mps2=0.1, velocity_mps=(0.0, 5.0, 0.0))
    truth = legs_target((0.0, 0.0, 0.0), (1.0, 0.0, 0.0), TargetLeg(10.0), leg)
    oracle = leg_ode(np.array([10.0, 0.0, 0.0]), np.array([0.0, 5.0, 0.0]), leg.turn_rate_rad_s, 0.1, 30.0)
    for tau in (0.0, 12.0, 30.0):
        p, v = truth.state(10.0 + tau)
        p_ref, v_ref = oracle(tau)
        np.testing.assert_allclose(p, p_ref, atol=ODE_TOL_M)
        np.testing.assert_allclose(v, v_ref, atol=ODE_TOL_MPS)


def test_decelerating_leg_stops_and_stays_stopped():
    # 4 m/s braking at 1 m/s²: stops after 4 s and 8 m, half-way through a 10 s leg.
    truth = legs_target(
        (0.0, 0.0, 0.0), (0.0, 4.0, 0.0), TargetLeg(10.0, accel_mps2=-1.0), TargetLeg(5.0, turn_rate_rad_s=0.2)
    )
    p, v = truth.state(2.0)
    np.testing.assert_allclose(p, [0.0, 6.0, 0.0], atol=EXACT_TOL_M)
    np.testing.assert_allclose(v, [0.0, 2.0, 0.0], atol=EXACT_TOL_MPS)
    for t in (4.0, 4.5, 10.0, 12.0, 100.0):  # stopped: during the leg, the next leg and after
        p, v = truth.state(t)
        np.testing.assert_allclose(p, [0.0, 8.0, 0.0], atol=EXACT_TOL_M)
        assert np.all(v == 0.0)


def test_decelerating_turn_stops_where_the_integration_stops():
    omega, accel, v0 = math.radians(6.0), -0.25, np.array([3.0, -4.0, 0.0])  # stops after 20 s
    p0 = np.array([1.0, 2.0, 0.0])
    truth = legs_target(tuple(p0), tuple(v0), TargetLeg(50.0, turn_rate_rad_s=omega, accel_mps2=accel))
    oracle = leg_ode(p0, v0, omega, accel, 50.0)
    for t in (5.0, 19.0, 20.0, 35.0, 50.0, 80.0):
        p, v = truth.state(t)
        p_ref, v_ref = oracle(min(t, 50.0))
        np.testing.assert_allclose(p, p_ref, atol=ODE_TOL_M)
        np.testing.assert_allclose(v, v_ref, atol=ODE_TOL_MPS)


def test_after_the_last_leg_the_velocity_is_kept():
    omega = math.radians(9.0)  # 10 s of turning: 90 degrees left
    truth = legs_target((0.0, 0.0, 0.0), (5.0, 0.0, 0.0), TargetLeg(10.0, turn_rate_rad_s=omega))
    p_end, v_end = truth.state(10.0)
    np.testing.assert_allclose(v_end, [0.0, 5.0, 0.0], atol=EXACT_TOL_MPS)
    radius = 5.0 / omega
    np.testing.assert_allclose(p_end, [radius, radius, 0.0], atol=EXACT_TOL_M * radius)
    for dt in (0.1, 10.0, 300.0):
        p, v = truth.state(10.0 + dt)
        np.testing.assert_allclose(v, v_end, atol=EXACT_TOL_MPS)
        np.testing.assert_allclose(p, p_end + v_end * dt, atol=EXACT_TOL_M * (1 + dt))


def test_state_is_continuous_across_leg_boundaries():
    truth = legs_target(
        (0.0, 0.0, 0.0),
        (5.0, 1.0, 0.0),
        TargetLeg(7.0, turn_rate_rad_s=0.05),
        TargetLeg(3.0, accel_mps2=0.4),
        TargetLeg(6.0, turn_rate_rad_s=-0.1, accel_mps2=-0.2),
    )
    eps = 1e-7
    for boundary in (7.0, 10.0, 16.0):
        p_before, v_before = truth.state(boundary - eps)
        p_after, v_after = truth.state(boundary + eps)
        # Both sides move by at most speed · eps; the velocity changes only by turn/accel over 2 eps.
        assert np.linalg.norm(p_after - p_before) < 20.0 * 2 * eps
        assert np.linalg.norm(v_after - v_before) < 1e-6


def test_accelerating_a_stopped_target_names_the_leg():
    spec = TargetSpec(
        TargetMotion.LEGS,
        (0.0, 0.0, 0.0),
        velocity_mps=(0.0, 0.0, 0.0),
        legs=(TargetLeg(5.0), TargetLeg(5.0, accel_mps2=1.0)),
    )
    with pytest.raises(ScenarioError) as exc:
        TargetTruth(spec, FILE)
    assert exc.value.message == (
        f"{FILE}: target.legs[1].accel_mps2: the target is stopped at the start of this leg, so "
        "acceleration along its velocity has no direction; set target.legs[1].velocity_mps"
    )


def test_accelerating_after_braking_to_a_stop_names_the_leg():
    spec = TargetSpec(
        TargetMotion.LEGS,
        (0.0, 0.0, 0.0),
        velocity_mps=(2.0, 0.0, 0.0),
        legs=(TargetLeg(5.0, accel_mps2=-1.0), TargetLeg(5.0), TargetLeg(5.0, accel_mps2=0.3)),
    )
    with pytest.raises(ScenarioError) as exc:
        TargetTruth(spec, FILE)
    assert exc.value.message.startswith(f"{FILE}: target.legs[2].accel_mps2: the target is stopped")


def test_accelerating_a_stopped_target_is_fine_with_a_new_velocity():
    truth = legs_target((0.0, 0.0, 0.0), (0.0, 0.0, 0.0), TargetLeg(4.0, accel_mps2=1.0, velocity_mps=(1.0, 0.0, 0.0)))
    p, v = truth.state(4.0)
    np.testing.assert_allclose(p, [12.0, 0.0, 0.0], atol=EXACT_TOL_M)
    np.testing.assert_allclose(v, [5.0, 0.0, 0.0], atol=EXACT_TOL_MPS)


# ----------------------------------------------------------------------------------------------
# Waypoints form


SQUARE = [(100.0, 0.0, 0.0), (100.0, 50.0, 0.0)]  # 100 m east, then 50 m north


def test_waypoints_without_loop():
    truth = waypoint_target((0.0, 0.0, 0.0), SQUARE, 5.0)
    cases = [
        (0.0, [0.0, 0.0, 0.0], [5.0, 0.0, 0.0]),
        (10.0, [50.0, 0.0, 0.0], [5.0, 0.0, 0.0]),
        (20.0, [100.0, 0.0, 0.0], [0.0, 5.0, 0.0]),  # at a corner it already heads for the next point
        (25.0, [100.0, 25.0, 0.0], [0.0, 5.0, 0.0]),
        (30.0, [100.0, 50.0, 0.0], [0.0, 0.0, 0.0]),  # stops at the last waypoint
        (1e4, [100.0, 50.0, 0.0], [0.0, 0.0, 0.0]),
    ]
    for t, p_ref, v_ref in cases:
        p, v = truth.state(t)
        np.testing.assert_allclose(p, p_ref, atol=EXACT_TOL_M)
        np.testing.assert_allclose(v, v_ref, atol=EXACT_TOL_MPS)


def test_waypoints_with_loop_return_to_the_start_and_repeat():
    truth = waypoint_target((0.0, 0.0, 0.0), SQUARE, 5.0, loop=True)
    back = math.hypot(100.0, 50.0)
    period = (100.0 + 50.0 + back) / 5.0
    # Half-way along the closing leg, heading from (100, 50) back to the origin.
    t_mid = 30.0 + back / 2 / 5.0
    p, v = truth.state(t_mid)
    np.testing.assert_allclose(p, [50.0, 25.0, 0.0], atol=EXACT_TOL_M)
    np.testing.assert_allclose(v, np.array([-100.0, -50.0, 0.0]) / back * 5.0, atol=EXACT_TOL_MPS)
    for t in (1.0, 7.0, 26.0, t_mid):  # off the corners, where the velocity switches
        for k in (1, 2, 5):
            p_k, v_k = truth.state(t + k * period)
            p_0, v_0 = truth.state(t)
            np.testing.assert_allclose(p_k, p_0, atol=EXACT_TOL_M * 100 * k)
            np.testing.assert_allclose(v_k, v_0, atol=EXACT_TOL_MPS)
    np.testing.assert_allclose(truth.state(period)[0], [0.0, 0.0, 0.0], atol=1e-9 * 100)
    # It never stops.
    assert np.linalg.norm(truth.state(10 * period + 3.0)[1]) == pytest.approx(5.0, abs=EXACT_TOL_MPS)


def test_waypoints_in_3d_and_repeated_points():
    # A repeated waypoint is a zero-length segment: skipped, no NaN.
    truth = waypoint_target((0.0, 0.0, 0.0), [(0.0, 0.0, 30.0), (0.0, 0.0, 30.0), (0.0, 40.0, 30.0)], 10.0)
    p, v = truth.state(3.0)
    np.testing.assert_allclose(p, [0.0, 0.0, 30.0], atol=EXACT_TOL_M)
    np.testing.assert_allclose(v, [0.0, 10.0, 0.0], atol=EXACT_TOL_MPS)
    p, v = truth.state(1.5)
    np.testing.assert_allclose(p, [0.0, 0.0, 15.0], atol=EXACT_TOL_M)
    np.testing.assert_allclose(v, [0.0, 0.0, 10.0], atol=EXACT_TOL_MPS)
    p, v = truth.state(5.0)
    np.testing.assert_allclose(p, [0.0, 20.0, 30.0], atol=EXACT_TOL_M)


def test_a_path_of_zero_length_stays_put():
    path = PolylinePath((1.0, 2.0, 3.0), ((1.0, 2.0, 3.0),), 5.0, loop=True)
    p, v = path.state(12.0)
    assert p.tolist() == [1.0, 2.0, 3.0] and v.tolist() == [0.0, 0.0, 0.0]


# ----------------------------------------------------------------------------------------------
# Obstacles


def sphere_spec(**kwargs) -> ObstacleSpec:
    return ObstacleSpec("dome", ObstacleGeometry(Shape.SPHERE, (300.0, 0.0, 0.0), radius_m=50.0), **kwargs)


def test_static_obstacle_stays():
    truth = ObstacleTruth(sphere_spec())
    assert truth.anchor(50.0).tolist() == [300.0, 0.0, 0.0]
    np.testing.assert_array_equal(truth.anchors(np.array([0.0, 1.0, 99.0])), [[300.0, 0.0, 0.0]] * 3)
    assert truth.present(0.0) and truth.presence(np.array([0.0, 1e6])).all()


def test_obstacle_at_constant_velocity():
    truth = ObstacleTruth(sphere_spec(velocity_mps=(-2.0, 1.0, 0.0)))
    times = np.array([0.0, 2.5, 40.0, 333.0])
    expected = np.array([300.0, 0.0, 0.0]) + times[:, None] * np.array([-2.0, 1.0, 0.0])
    np.testing.assert_allclose(truth.anchors(times), expected, atol=EXACT_TOL_M)
    for t, e in zip(times, expected):
        np.testing.assert_allclose(truth.anchor(float(t)), e, atol=EXACT_TOL_M)


@pytest.mark.parametrize("loop", [False, True])
def test_obstacle_on_waypoints(loop):
    spec = ObstacleSpec(
        "patrol",
        ObstacleGeometry(Shape.CYLINDER, (0.0, 0.0, 0.0), radius_m=10.0, height_m=50.0),
        waypoints_m=((0.0, 60.0, 0.0),),
        speed_mps=3.0,
        loop=loop,
    )
    truth = ObstacleTruth(spec)
    times = np.array([0.0, 10.0, 20.0, 30.0, 45.0])
    # Out for 20 s, then back (loop) or parked at the last waypoint.
    y = [0.0, 30.0, 60.0, 30.0 if loop else 60.0, 15.0 if loop else 60.0]
    expected = np.array([[0.0, yy, 0.0] for yy in y])
    np.testing.assert_allclose(truth.anchors(times), expected, atol=EXACT_TOL_M)
    for t, e in zip(times, expected):
        np.testing.assert_allclose(truth.anchor(float(t)), e, atol=EXACT_TOL_M)


@pytest.mark.parametrize(
    "appear, disappear, present_at",
    [
        (10.0, None, {0.0: False, 9.999: False, 10.0: True, 1e5: True}),
        (None, 20.0, {0.0: True, 19.999: True, 20.0: False, 50.0: False}),
        (10.0, 20.0, {0.0: False, 10.0: True, 15.0: True, 19.999: True, 20.0: False, 30.0: False}),
        (None, None, {0.0: True, 1e5: True}),
    ],
)
def test_popup_presence_window(appear, disappear, present_at):
    truth = ObstacleTruth(sphere_spec(appear_s=appear, disappear_s=disappear))
    times = np.array(list(present_at))
    expected = list(present_at.values())
    assert [truth.present(float(t)) for t in times] == expected
    assert truth.presence(times).tolist() == expected
    # The planner's view of the window is the same one.
    assert [truth.spec.known().known_at(float(t)) for t in times] == expected


def test_moving_popup_moves_from_time_zero():
    # Positions in the file are at t = 0; a moving pop-up has been moving before it appears.
    truth = ObstacleTruth(sphere_spec(velocity_mps=(1.0, 0.0, 0.0), appear_s=30.0))
    assert not truth.present(29.0)
    np.testing.assert_allclose(truth.anchor(30.0), [330.0, 0.0, 0.0], atol=EXACT_TOL_M)


@pytest.mark.parametrize("loop", [True, False])
def test_states_at_many_times_equal_state_one_by_one(loop):
    """The closed form for all ticks at once is :meth:`state` element by element (bit for bit)."""
    spec = TargetSpec(
        TargetMotion.WAYPOINTS,
        (0.0, 0.0, 0.0),
        speed_mps=5.0,
        waypoints_m=((700.0, 0.0, 0.0), (700.0, 500.0, 0.0), (0.0, 500.0, 3.0)),
        loop=loop,
    )
    truth = TargetTruth(spec)
    t = np.arange(0, 120 * 700) / 120.0
    pos, vel = truth.states(t)
    for k in range(0, t.size, 997):
        p, v = truth.state(float(t[k]))
        assert pos[k].tolist() == p.tolist() and vel[k].tolist() == v.tolist()
    assert np.all(np.isfinite(pos))


def test_many_times_at_once_equal_one_at_a_time():
    """states() (vectorised per leg) equals state() tick by tick: turns, a decelerating stop,
    a stationary leg and the open tail, to rounding."""
    target = legs_target(
        (0.0, 0.0, 0.0),
        (10.0, 2.0, 0.5),
        TargetLeg(20.0, turn_rate_rad_s=0.1),
        TargetLeg(15.0, accel_mps2=-2.0),
        TargetLeg(10.0, velocity_mps=(0.0, 0.0, 0.0)),
        TargetLeg(30.0, velocity_mps=(5.0, -3.0, 0.0), turn_rate_rad_s=-0.05, accel_mps2=0.3),
    )
    t = np.concatenate([np.arange(0.0, 90.0, 1.0 / 12.0), [20.0, 35.0, 45.0, 75.0, 500.0]])
    pos, vel = target.states(t)
    for k, tk in enumerate(t):
        p, v = target.state(float(tk))
        np.testing.assert_allclose(pos[k], p, rtol=0, atol=EXACT_TOL_M)
        np.testing.assert_allclose(vel[k], v, rtol=0, atol=EXACT_TOL_MPS)
