"""The turn guard's roll lag (planner/avoidance/guard_lag.py, key ``turn_guard_roll_s``)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from test_guard import CLIMB_79, COURSE_79, FIELD_79, GOAL_79, LIMITS, START_79, _field

from flowtrack.planner.avoidance.guard import TurnGuard
from flowtrack.planner.avoidance.guard_kernel import FLUID_SINK, GuardCycle, guard_choose, guard_scratch
from flowtrack.planner.avoidance.guard_lag import NO_TURN, course_rate_of_roll, lagged_turn, turn_accel
from flowtrack.planner.avoidance.obstacles import obstacle_set
from flowtrack.planner.types import LgvfParams, StepLimits

W = LIMITS.max_turn_rate_rad_s  # 0.283 rad/s at 20 m/s, 30° bank
STEP = StepLimits(20.0, 0.2, W * 0.2, 0.3, 0.3, -1e9, 1e9)
SINK = LgvfParams(0.0, 0.0, 1.0, 0.0, 1.0, 0)


def test_no_roll_time_is_the_point_mass():
    assert turn_accel(W, 0.0) == math.inf
    assert TurnGuard(LIMITS).turn_accel == math.inf  # the paper's guard: the kernel's old step
    assert turn_accel(W, 2.0) == pytest.approx(W / 2.0)


def test_the_rate_ramps_to_the_turn_rate_and_stops_on_the_course():
    """From wings level towards a course 90° to the left: the rate grows by α·dt a step up to
    ω_max, then comes down in time to stop on the course (1.4° past it at most, from the
    discrete steps; a rate held to the end would swing the course by 8°)."""
    accel = turn_accel(W, 1.0)
    psi, rate, rates, overshoot = 0.0, 0.0, [], 0.0
    for _ in range(100):
        turn, rate = lagged_turn(psi, 0.0, 20.0, 0.0, 0.0, rate, accel, STEP)
        assert turn == pytest.approx(rate / W)
        psi += turn * STEP.dpsi_max
        rates.append(rate)
        overshoot = max(overshoot, psi - math.pi / 2)
    assert rates[0] == pytest.approx(accel * 0.2) and rates[1] == pytest.approx(2 * accel * 0.2)
    assert max(rates) == pytest.approx(W)
    assert max(np.diff(rates)) <= accel * 0.2 + 1e-12
    assert overshoot < math.radians(2.0)
    assert psi == pytest.approx(math.pi / 2, abs=1e-3) and abs(rates[-1]) < 1e-3


def test_an_escape_reverses_a_turn_at_the_ramp():
    accel = turn_accel(W, 1.0)
    turn, rate = lagged_turn(0.0, 20.0, 0.0, 0.0, 1.0, -W, accel, STEP)
    assert rate == pytest.approx(-W + accel * 0.2)  # still turning right, a little less
    turn, rate = lagged_turn(0.0, 20.0, 0.0, 0.0, 0.0, 0.0, accel, STEP)
    assert (turn, rate) == (NO_TURN, 0.0)  # on course: vehicle_step must not read 0 as "towards ū"


def test_the_rate_of_a_roll():
    """Right wing down (+) is a right, clockwise turn: a negative course rate; clipped to ω_max."""
    assert course_rate_of_roll(LIMITS.max_bank_rad, LIMITS) == pytest.approx(-W)
    assert course_rate_of_roll(-0.1, LIMITS) == pytest.approx(9.80665 * math.tan(0.1) / 20.0, rel=1e-3)
    assert course_rate_of_roll(1.4, LIMITS) == -W


def _decide(guard: TurnGuard, rate: float = 0.0):
    pk, C, A = _field(FIELD_79)
    tpos = GOAL_79[None, :]
    obs = obstacle_set(pk.centers, pk.axes, pk.exps, pk.yaw, pk.velocities, active=A)
    cycle = GuardCycle.of(
        START_79, COURSE_79, CLIMB_79, 0, guard.n_steps, FLUID_SINK, guard.tolerance_m, rate, guard.turn_accel
    )
    return guard_choose(cycle, tpos, tpos, guard.step_limits, SINK, obs, guard_scratch(C), guard.escape_steps)


def test_a_lagged_rollout_sees_the_overrun_the_point_mass_calls_a_graze():
    """tests/planner/test_guard.py's shallow graze: the point mass overruns the wall's bend by
    0.3 m, less than the tolerance (2.5 m), and follows the flow.  The longer the roll, the
    deeper the rollout overruns the bend; with a 3 s roll the guard escapes in the same state."""
    decided = {r: _decide(TurnGuard(LIMITS, 10.0, roll_s=r)) for r in (0.0, 0.5, 1.0, 2.0, 3.0)}
    flows = [d[2] for d in decided.values()]
    assert all(a > b for a, b in zip(flows, flows[1:]))
    assert -2.5 < flows[0] < 0.0 and decided[0.0][0] == 0
    assert flows[2] < flows[0] - 0.5  # a 1 s roll: about 0.7 m deeper
    sign, steps, flow, chosen = decided[3.0]
    assert flow < -2.5 and sign != 0 and steps > 0 and chosen > flow


def test_the_lagged_rollout_starts_from_the_uavs_own_turn():
    """Already turning away from the bend (right, negative rate), the aircraft first has to roll
    through wings level: its rollout overruns deeper than one already turning into it.  The
    point mass ignores the rate."""
    lag = TurnGuard(LIMITS, 10.0, roll_s=1.0)
    away, into = _decide(lag, -W)[2], _decide(lag, W)[2]
    assert away < _decide(lag, 0.0)[2] < into
    point = TurnGuard(LIMITS, 10.0)
    assert _decide(point, -W) == _decide(point, W) == _decide(point, 0.0)
