"""Measurements about a JSBSim aircraft: its envelope (trim walks, bisection), steady turns
(circle fits), and the speed of the adapter against bare JSBSim.

These are tools about an aircraft, not part of flying one: they use the adapter
(:mod:`flowtrack.sim.vehicles.jsbsim_fdm`) like any client and never touch ``jsbsim`` themselves.
One command reproduces the measured figures of docs/aircraft.md and the speed ratio::

    .venv/bin/python -m flowtrack.sim.vehicles.envelope envelope aerosonde
    .venv/bin/python -m flowtrack.sim.vehicles.envelope bench aerosonde
"""

from __future__ import annotations

import math
import sys
import time
from dataclasses import dataclass

import numpy as np

from flowtrack.planner.types import GRAVITY_MPS2, Guidance, UavLimits, wrap_pi
from flowtrack.sim.vehicles.aircraft_data import aircraft_limits, load_aircraft_data
from flowtrack.sim.vehicles.base import Environment, InitialCondition
from flowtrack.sim.vehicles.jsbsim_fdm import JsbsimModelError, JsbsimVehicle, bare_stepper, trim_level

STALL_ALPHA_JUMP_DEG = 2.0  # measure_envelope: a trim alpha leap this big for 0.1 m/s is the stall


def _straight_and_level(
    model: str, speed_mps: float | None = None, height_m: float = 300.0
) -> tuple[InitialCondition, Guidance]:
    speed = load_aircraft_data(model).envelope.cruise_speed_mps if speed_mps is None else speed_mps
    initial = InitialCondition(position_m=(0.0, 0.0, height_m), course_rad=0.0, speed_mps=speed)
    guidance = Guidance(
        time_s=0.0,
        velocity_mps=(speed, 0.0, 0.0),
        course_rad=0.0,
        climb_rad=0.0,
        course_rate_rad_s=0.0,
        speed_mps=speed,
    )
    return initial, guidance


def bench_bare_steps_per_s(model: str = "aerosonde", seconds: float = 20.0, rate_hz: int = 120) -> float:
    """FDM steps per wall-clock second of the trimmed aircraft with no autopilot or planner,
    flying ``seconds`` of simulated time."""
    initial, _ = _straight_and_level(model)
    run = bare_stepper(model, initial, rate_hz)
    n = int(seconds * rate_hz)
    t0 = time.perf_counter()
    for _ in range(n):
        run()
    return n / (time.perf_counter() - t0)


def bench_closed_loop_steps_per_s(model: str = "aerosonde", seconds: float = 20.0, rate_hz: int = 120) -> float:
    """Steps per wall-clock second of :class:`JsbsimVehicle` (autopilot inside), commanded at
    10 Hz with a course ramp at a quarter of the turn-rate limit (a gentle continuous turn)."""
    initial, guidance = _straight_and_level(model)
    limits = aircraft_limits(model, initial.speed_mps)
    vehicle = JsbsimVehicle(model, initial, Environment(), 0, limits, rate_hz)
    rate = 0.25 * limits.max_turn_rate_rad_s
    n = int(seconds * rate_hz)
    per_command = rate_hz // 10
    step, command = vehicle.step, vehicle.command
    t0 = time.perf_counter()
    for i in range(n):
        if i % per_command == 0:
            t = i / rate_hz
            command(Guidance(t, guidance.velocity_mps, wrap_pi(rate * t), 0.0, rate, guidance.speed_mps))
        step()
    return n / (time.perf_counter() - t0)


def closed_loop_share_of_bare(model: str = "aerosonde", seconds: float = 20.0, repeats: int = 3) -> float:
    """Closed-loop steps/s over bare FDM steps/s (best of ``repeats`` each, to damp machine noise)."""
    bare = max(bench_bare_steps_per_s(model, seconds) for _ in range(repeats))
    closed = max(bench_closed_loop_steps_per_s(model, seconds) for _ in range(repeats))
    return closed / bare


@dataclass(frozen=True, slots=True)
class TurnMeasurement:
    bank_cmd_deg: float
    speed_mps: float
    radius_m: float
    bank_flown_deg: float
    height_change_m: float


@dataclass(frozen=True, slots=True)
class MeasuredEnvelope:
    """Envelope of a JSBSim aircraft as measured by :func:`measure_envelope` (SI)."""

    model: str
    stall_speed_mps: float
    stall_alpha_deg: float
    cruise_speed_mps: float
    cruise_throttle: float
    cruise_alpha_deg: float
    max_level_speed_mps: float
    turns: tuple[TurnMeasurement, ...]


def _trims_level(
    model: str, speed_mps: float, height_m: float, alpha_guess_deg: float = 0.0
) -> tuple[float, float] | None:
    """(throttle, alpha_deg) of a 1-g level trim at ``speed_mps``, or None if it does not trim
    with the throttle and elevator inside their travel.  The trim starts from ``alpha_guess_deg``."""
    initial, _ = _straight_and_level(model, speed_mps, height_m)
    return trim_level(model, initial, alpha_guess_deg)


def _stall_speed(
    model: str, cruise_mps: float, cruise_alpha_deg: float, height_m: float, step_mps: float = 0.1
) -> tuple[float, float]:
    """(speed, alpha_deg) of the slowest 1-g level trim on the attached-flow branch.

    Walks down from cruise, each trim started from the previous alpha; past the lift peak
    there is no attached-flow trim, and the trimmer either fails or jumps to the post-stall
    branch (alpha leaps by degrees for a 0.1 m/s step), which ends the walk.
    """
    speed, alpha = cruise_mps, cruise_alpha_deg
    while speed - step_mps > 0.0:
        trim = _trims_level(model, speed - step_mps, height_m, alpha)
        if trim is None or trim[1] - alpha > STALL_ALPHA_JUMP_DEG or trim[1] < alpha:
            return speed, alpha
        speed, alpha = speed - step_mps, trim[1]
    return speed, alpha


def _bisect_speed(model: str, trims_at: float, lo: float, hi: float, height_m: float, tol_mps: float = 0.05) -> float:
    """Boundary between a speed that trims (``trims_at``) and one that does not."""
    good, bad = trims_at, (hi if trims_at == lo else lo)
    while abs(bad - good) > tol_mps:
        mid = 0.5 * (good + bad)
        if _trims_level(model, mid, height_m) is not None:
            good = mid
        else:
            bad = mid
    return good


@dataclass(frozen=True, slots=True, eq=False)
class Flight:
    """Samples of a flight at every vehicle tick (after the step): arrays (N,) or (N, 3), SI/ENU.

    ``attitude_rad`` columns are (roll, pitch, yaw), yaw in the ENU convention.
    """

    time_s: np.ndarray
    position_m: np.ndarray
    velocity_mps: np.ndarray
    airspeed_mps: np.ndarray
    course_rad: np.ndarray
    climb_rad: np.ndarray
    attitude_rad: np.ndarray
    bank_cmd_rad: np.ndarray


def fly(vehicle: JsbsimVehicle, guidance_at, seconds: float, command_hz: int = 10) -> Flight:
    """Fly ``vehicle`` for ``seconds``, commanding ``guidance_at(t_s) -> Guidance`` at
    ``command_hz`` (the planner rate), and record every tick.  For tests and measurements."""
    per_command = max(1, vehicle.rate_hz // command_hz)
    n = int(round(seconds * vehicle.rate_hz))
    rows = np.empty((n, 14))
    t0 = vehicle.state().time_s
    for i in range(n):
        if i % per_command == 0:
            vehicle.command(guidance_at(t0 + i / vehicle.rate_hz))
        vehicle.step()
        s = vehicle.state()
        rows[i, 0] = s.time_s
        rows[i, 1:4] = s.position_m
        rows[i, 4:7] = s.velocity_mps
        rows[i, 7:14] = (
            s.airspeed_mps,
            s.course_rad,
            s.climb_rad,
            s.roll_rad,
            s.pitch_rad,
            s.yaw_rad,
            vehicle.autopilot.bank_cmd_rad,
        )
    return Flight(
        rows[:, 0], rows[:, 1:4], rows[:, 4:7], rows[:, 7], rows[:, 8], rows[:, 9], rows[:, 10:13], rows[:, 13]
    )


def hold(course_rad: float, speed_mps: float, climb_rad: float = 0.0, course_rate_rad_s: float = 0.0):
    """A guidance function for :func:`fly` that holds one command."""
    velocity = (speed_mps * math.cos(course_rad), speed_mps * math.sin(course_rad), 0.0)
    return lambda t: Guidance(t, velocity, course_rad, climb_rad, course_rate_rad_s, speed_mps)


def ramp(course0_rad: float, rate_rad_s: float, speed_mps: float):
    """A guidance function for :func:`fly`: course advancing at ``rate_rad_s`` (CCW +), with
    that rate as feed-forward."""

    def guidance(t: float) -> Guidance:
        chi = wrap_pi(course0_rad + rate_rad_s * t)
        return Guidance(t, (speed_mps * math.cos(chi), speed_mps * math.sin(chi), 0.0), chi, 0.0, rate_rad_s, speed_mps)

    return guidance


def fit_circle(xy_m: np.ndarray) -> tuple[float, float, float]:
    """Least-squares circle (centre x, centre y, radius) through points ``xy_m`` (N, 2)."""
    a = np.column_stack([xy_m[:, 0], xy_m[:, 1], np.ones(len(xy_m))])
    d, e, f = np.linalg.lstsq(a, -(xy_m**2).sum(axis=1), rcond=None)[0]
    return -d / 2.0, -e / 2.0, math.sqrt(d * d / 4.0 + e * e / 4.0 - f)


def measure_turn(
    model: str, bank_deg: float, speed_mps: float | None = None, seconds: float = 60.0, height_m: float = 300.0
) -> TurnMeasurement:
    """Fly a steady turn: course ramped at the rate of a level turn at ``bank_deg`` (guidance at
    10 Hz, with the feed-forward course rate), then fit a circle to the second half of the track."""
    initial, _ = _straight_and_level(model, speed_mps, height_m)
    base = aircraft_limits(model, initial.speed_mps)
    limits = UavLimits(
        initial.speed_mps,
        math.radians(bank_deg + 10.0),
        base.max_climb_rad,
        base.max_dive_rad,
        base.min_altitude_m,
        base.max_altitude_m,
    )
    vehicle = JsbsimVehicle(model, initial, Environment(), 0, limits)
    rate = GRAVITY_MPS2 * math.tan(math.radians(bank_deg)) / initial.speed_mps
    flight = fly(vehicle, ramp(initial.course_rad, rate, initial.speed_mps), seconds)
    half = len(flight.time_s) // 2
    radius = fit_circle(flight.position_m[half:, :2])[2]
    return TurnMeasurement(
        bank_deg,
        initial.speed_mps,
        radius,
        math.degrees(abs(float(np.mean(flight.attitude_rad[half:, 0])))),
        float(flight.position_m[-1, 2] - height_m),
    )


def measure_envelope(model: str = "aerosonde", height_m: float = 300.0) -> MeasuredEnvelope:
    """Stall speed (lowest 1-g level trim), max level speed (highest trim at full throttle or
    less), the trim at cruise, and turn radii at 30 and 45 deg bank, all flown in JSBSim."""
    cruise = load_aircraft_data(model).envelope.cruise_speed_mps
    cruise_trim = _trims_level(model, cruise, height_m)
    if cruise_trim is None:
        raise JsbsimModelError(f"{model} does not trim at its cruise speed {cruise} m/s")
    stall, stall_alpha = _stall_speed(model, cruise, cruise_trim[1], height_m)
    top = _bisect_speed(model, cruise, cruise, 4.0 * cruise, height_m)
    turns = tuple(measure_turn(model, bank, cruise, height_m=height_m) for bank in (30.0, 45.0))
    return MeasuredEnvelope(model, stall, stall_alpha, cruise, cruise_trim[0], cruise_trim[1], top, turns)


def _main(argv: list[str]) -> int:
    usage = "usage: python -m flowtrack.sim.vehicles.envelope envelope|bench [model]"
    if not argv or argv[0] not in ("envelope", "bench"):
        print(usage, file=sys.stderr)
        return 2
    model = argv[1] if len(argv) > 1 else "aerosonde"
    if argv[0] == "envelope":
        env = measure_envelope(model)
        print(
            f"{model}: stall {env.stall_speed_mps:.1f} m/s (alpha {env.stall_alpha_deg:.1f} deg), "
            f"cruise {env.cruise_speed_mps:.1f} m/s (throttle {env.cruise_throttle:.2f}, alpha {env.cruise_alpha_deg:.1f} deg), "
            f"max level {env.max_level_speed_mps:.1f} m/s"
        )
        for turn in env.turns:
            print(
                f"  turn at {turn.bank_cmd_deg:.0f} deg bank, {turn.speed_mps:.1f} m/s: radius {turn.radius_m:.1f} m "
                f"(bank flown {turn.bank_flown_deg:.1f} deg, ideal {turn.speed_mps**2 / (GRAVITY_MPS2 * math.tan(math.radians(turn.bank_cmd_deg))):.1f} m, "
                f"height change {turn.height_change_m:+.1f} m)"
            )
    else:
        bare = max(bench_bare_steps_per_s(model) for _ in range(3))
        closed = max(bench_closed_loop_steps_per_s(model) for _ in range(3))
        print(
            f"{model}: bare {bare:,.0f} steps/s, closed loop {closed:,.0f} steps/s, "
            f"closed_loop_share_of_bare {closed / bare:.2f}"
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(_main(sys.argv[1:]))
