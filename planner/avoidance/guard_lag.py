"""The turn guard's roll lag: a course rate that ramps instead of jumping (docs/method.md §6.7).

The rollout vehicle of §6.4 turns at any rate up to ω_max the moment the flow asks: a point
mass.  A fixed-wing aircraft turns by banking, and its bank takes time: the aerosonde model
needs about a second to roll from wings level to its 45° limit (docs/method.md §11.1, the 2.78 m
pass of circle-cutter's mast with a 5 m avoidance shell).  A guard that rolls the UAV out as a
point mass then judges a late, sharp bend of the flow flyable when the aircraft overruns it.

With ``planner.turn_guard_roll_s`` = T_roll > 0 the guard's rollouts give the course rate ψ̇
a ramp: ψ̇ changes by at most α·dt per step, α = ω_max / T_roll (the rate of change of a full
roll), from the UAV's own rate now (−g tan φ / V0 from its roll φ).  Towards the flow the rate
aims at the fastest course change that can still stop on the flow's course,
``sign(e)·min(ω_max, √(2 α |e|), |e|/dt)`` for the course error e (a time-optimal approach under
the ramp; the discrete steps overshoot a 90° turn by 1.4° at T_roll = 1 s, tests/planner/
test_guard_lag.py); an escape aims at ±ω_max.  T_roll = 0 keeps the point mass (the kernel does not call
this module), so the paper's guard flies the same bits.
"""

from __future__ import annotations

import math

from numba import njit

from flowtrack.planner.optimize.cost import wrap_angle
from flowtrack.planner.optimize.rollout import STALL_SPEED_FRACTION
from flowtrack.planner.types import GRAVITY_MPS2, UavLimits

NO_TURN = 5e-324
"""The turn fraction handed to vehicle_step for a course rate of exactly zero: its 0 would mean
'turn towards ū'; this smallest positive float turns by (numerically) nothing."""


def turn_accel(max_turn_rate_rad_s: float, roll_s: float) -> float:
    """α = ω_max / T_roll (rad/s²): how fast the guard's rollout may change its course rate;
    +inf for ``roll_s`` = 0 (no lag: the point-mass rollout)."""
    return math.inf if roll_s <= 0.0 else float(max_turn_rate_rad_s) / float(roll_s)


def course_rate_of_roll(roll_rad: float, limits: UavLimits) -> float:
    """The course rate (rad/s, CCW +) of a coordinated level turn at roll ``roll_rad`` (right wing
    down +, so a right, clockwise turn) and the UAV's speed, within ±ω_max."""
    w_max = limits.max_turn_rate_rad_s
    rate = -GRAVITY_MPS2 * math.tan(float(roll_rad)) / limits.speed_mps
    return min(max(rate, -w_max), w_max)


@njit(cache=True)
def lagged_turn(psi, bx, by, bz, sign, rate, accel, lim):
    """The next step's turn of a rollout whose course rate ramps (module docstring).

    ``psi`` the course now (rad), ū = (``bx``, ``by``, ``bz``) the flow (m/s), ``sign`` ±1 an
    escape turn or 0 follow ū, ``rate`` the course rate now (rad/s, CCW +), ``accel`` α
    (rad/s², finite), ``lim`` the StepLimits.  Returns (turn, rate): ``turn`` the fraction of
    ``lim.dpsi_max`` to pass to :func:`flowtrack.planner.optimize.rollout.vehicle_step` (never 0),
    ``rate`` the course rate of this step.
    """
    dt = lim.dt
    w_max = lim.dpsi_max / dt
    if sign != 0.0:
        target = sign * w_max
    else:
        nrm = math.sqrt(bx * bx + by * by + bz * bz)
        e = 0.0
        if nrm >= STALL_SPEED_FRACTION * lim.V0 and nrm == nrm:
            e = wrap_angle(math.atan2(by, bx) - psi)
        target = math.copysign(min(w_max, math.sqrt(2.0 * accel * abs(e)), abs(e) / dt), e)
    dv = accel * dt
    rate = rate + min(max(target - rate, -dv), dv)
    rate = min(max(rate, -w_max), w_max)
    turn = rate / w_max
    if turn == 0.0:
        turn = NO_TURN
    return turn, rate
