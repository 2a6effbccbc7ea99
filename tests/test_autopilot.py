"""The autopilot: its blocks in isolation, then closed-loop in JSBSim with the aerosonde (and c172p)."""

from __future__ import annotations

import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from flowtrack.planner.types import GRAVITY_MPS2, wrap_pi
from flowtrack.sim.vehicles.aircraft_data import AircraftDataError, PidGains, load_aircraft_data, parse_aircraft_data
from flowtrack.sim.vehicles.autopilot import Autopilot, Pid
from flowtrack.sim.vehicles.envelope import fly, hold, ramp
from flowtrack.sim.vehicles.jsbsim_fdm import JsbsimVehicle, aircraft_limits
from flowtrack.sim.vehicles.base import Environment, InitialCondition

SETTLE_BAND_RAD = math.radians(2.0)       # "settled": course within 2 deg of the command, for good
SETTLE_LIMIT_S = 12.0                     # acceptance: a 90 deg change at 30 deg bank settles in <= 12 s
HEIGHT_BAND_M = 5.0                       # acceptance: altitude within ±5 m through a 45 deg bank turn
AIRSPEED_BAND_MPS = 1.5                   # acceptance: airspeed within ±1.5 m/s
BANK_OVERSHOOT_RAD = math.radians(3.0)    # the bank may exceed its limit briefly by this much
C172P_SETTLE_LIMIT_S = 20.0               # 90 deg at 6.5 deg/s takes 14 s at the turn-rate limit alone


def _aerosonde(bank_deg: float, course_rad: float = math.pi / 2, height_m: float = 300.0):
    limits = replace(aircraft_limits("aerosonde"), max_bank_rad=math.radians(bank_deg))
    initial = InitialCondition((0.0, 0.0, height_m), course_rad, limits.speed_mps)
    return JsbsimVehicle("aerosonde", initial, Environment(), 0, limits), limits


def _settle_time_s(flight, command_rad: float, start_s: float) -> float:
    error = np.abs([wrap_pi(c - command_rad) for c in flight.course_rad])
    outside = np.nonzero(error > SETTLE_BAND_RAD)[0]
    return (flight.time_s[outside[-1]] if len(outside) else flight.time_s[0]) - start_s


# --- blocks ---

def test_pid_conditional_integration_freezes_the_integral_while_saturated():
    pid = Pid(PidGains(kp=1.0, ki=1.0), lo=-0.5, hi=0.5, dt_s=0.1)
    for _ in range(50):
        assert pid.update(10.0) == 0.5
    assert pid.integral == 0.0, "the integral wound up while the output was saturated"
    # saturated high, an error that drives the output back down is still integrated
    pid.bias = 1.0
    assert pid.update(-0.1) == 0.5
    assert pid.integral == pytest.approx(-0.01)


def test_pid_is_p_plus_i_minus_d_inside_its_limits():
    pid = Pid(PidGains(kp=2.0, ki=0.5, kd=0.25), lo=-10.0, hi=10.0, dt_s=0.1, bias=1.0)
    assert pid.update(1.0, rate=2.0) == pytest.approx(1.0 + 2.0 - 0.5)
    assert pid.update(1.0) == pytest.approx(1.0 + 2.0 + 0.5 * 0.1)


def _bare_autopilot(**overrides) -> Autopilot:
    gains = load_aircraft_data("aerosonde").gains
    zero = PidGains(0.0)
    gains = replace(gains, roll_from_course=zero, **overrides)
    return Autopilot(gains, 120, max_bank_rad=math.radians(45), max_pitch_rad=math.radians(30),
                     max_climb_rad=math.radians(10), max_dive_rad=math.radians(10),
                     trim_throttle=0.5, trim_alpha_rad=0.1)


def test_course_rate_feed_forward_banks_left_for_a_left_turn():
    ap = _bare_autopilot()
    rate = 0.2  # rad/s, counter-clockwise = left
    ap.set_command(0.0, 0.0, rate, 23.0)
    ap.update_outer(23.0, 23.0, 0.0, 0.0)
    assert ap.bank_cmd_rad == pytest.approx(-math.atan(23.0 * rate / GRAVITY_MPS2))


def test_climb_command_is_clipped_to_the_limits():
    ap = _bare_autopilot()
    ap.set_command(0.0, math.radians(40), 0.0, 23.0)
    assert ap.climb_cmd_rad == pytest.approx(math.radians(10))
    ap.set_command(0.0, -math.radians(40), 0.0, 23.0)
    assert ap.climb_cmd_rad == pytest.approx(-math.radians(10))


# --- aircraft data ---

def test_aircraft_data_names_file_and_missing_key(tmp_path: Path):
    good = (Path(__file__).resolve().parent.parent / "aircraft" / "aerosonde" / "autopilot.toml").read_text()
    bad = good.replace("kd = 0.9\n", "").replace("[elevator_from_pitch]\nkp = 3.0\n", "[elevator_from_pitch]\n")
    source = tmp_path / "autopilot.toml"
    with pytest.raises(AircraftDataError) as err:
        parse_aircraft_data("x", bad, source)
    assert str(err.value) == f"{source}: missing key 'elevator_from_pitch.kp'"


def test_aircraft_data_missing_table_and_wrong_type(tmp_path: Path):
    source = tmp_path / "autopilot.toml"
    with pytest.raises(AircraftDataError, match=r"missing table \[envelope\]"):
        parse_aircraft_data("x", "[loops]\nouter_divisor = 2\n", source)
    good = (Path(__file__).resolve().parent.parent / "aircraft" / "aerosonde" / "autopilot.toml").read_text()
    with pytest.raises(AircraftDataError) as err:
        parse_aircraft_data("x", good.replace("max_bank_deg = 45.0", 'max_bank_deg = "45"'), source)
    assert str(err.value) == f"{source}: key 'envelope.max_bank_deg' must be a number, got '45'"


def test_missing_autopilot_file_names_the_expected_path():
    with pytest.raises(AircraftDataError, match=r"no autopilot data for aircraft 'J3Cub': expected .*aircraft/J3Cub/autopilot.toml"):
        load_aircraft_data("J3Cub")


# --- closed loop in JSBSim ---

def test_course_change_90deg_settles_within_2deg_in_12s_at_30deg_bank():
    vehicle, limits = _aerosonde(30.0)
    target = 0.0  # from north to east: a right turn
    flight = fly(vehicle, hold(target, limits.speed_mps), 20.0)
    settle = _settle_time_s(flight, target, 0.0)
    assert settle <= SETTLE_LIMIT_S, f"90 deg course change settled in {settle:.1f} s (limit {SETTLE_LIMIT_S} s)"
    assert flight.attitude_rad[:, 0].max() <= limits.max_bank_rad + BANK_OVERSHOOT_RAD
    assert flight.attitude_rad[:, 0].max() >= limits.max_bank_rad - BANK_OVERSHOOT_RAD, "did not use the bank"


def test_height_and_airspeed_held_through_a_45deg_bank_turn():
    vehicle, limits = _aerosonde(45.0)
    rate = -limits.max_turn_rate_rad_s  # a right turn at the bank limit, one and a half circles
    seconds = 3 * math.pi / abs(rate)
    flight = fly(vehicle, ramp(math.pi / 2, rate, limits.speed_mps), seconds)
    height_error = np.abs(flight.position_m[:, 2] - 300.0).max()
    speed_error = np.abs(flight.airspeed_mps - limits.speed_mps).max()
    assert height_error <= HEIGHT_BAND_M, f"height left the ±{HEIGHT_BAND_M} m band by {height_error:.2f} m"
    assert speed_error <= AIRSPEED_BAND_MPS, f"airspeed left the ±{AIRSPEED_BAND_MPS} m/s band by {speed_error:.2f}"
    steady = flight.time_s > 5.0
    assert np.abs(flight.attitude_rad[steady, 0]).mean() == pytest.approx(math.radians(45.0), abs=math.radians(3.0))


def test_airspeed_step_settles_within_band():
    vehicle, limits = _aerosonde(30.0)
    flight = fly(vehicle, hold(math.pi / 2, 27.0), 40.0)
    late = flight.time_s > 25.0
    error = np.abs(flight.airspeed_mps[late] - 27.0).max()
    assert error <= AIRSPEED_BAND_MPS, f"airspeed {error:.2f} m/s off 27 m/s after 25 s"
    assert np.abs(flight.position_m[:, 2] - 300.0).max() <= HEIGHT_BAND_M


def test_climb_command_is_flown_then_levelled():
    vehicle, limits = _aerosonde(30.0)
    climb = math.radians(5.0)
    flight = fly(vehicle, hold(math.pi / 2, limits.speed_mps, climb), 30.0)
    late = flight.time_s > 10.0
    assert np.mean(flight.climb_rad[late]) == pytest.approx(climb, abs=math.radians(0.5))
    assert np.abs(flight.airspeed_mps[late] - limits.speed_mps).max() <= AIRSPEED_BAND_MPS


def test_c172p_flies_a_course_change():
    limits = replace(aircraft_limits("c172p"), max_bank_rad=math.radians(30.0))
    initial = InitialCondition((0.0, 0.0, 500.0), math.pi / 2, limits.speed_mps)
    vehicle = JsbsimVehicle("c172p", initial, Environment(), 0, limits)
    flight = fly(vehicle, hold(0.0, limits.speed_mps), 30.0)
    settle = _settle_time_s(flight, 0.0, 0.0)
    assert settle <= C172P_SETTLE_LIMIT_S, f"c172p settled in {settle:.1f} s"
    assert np.abs(flight.position_m[:, 2] - 500.0).max() <= 2 * HEIGHT_BAND_M
    assert np.abs(flight.airspeed_mps - limits.speed_mps).max() <= 2 * AIRSPEED_BAND_MPS


def test_alpha_limiter_pushes_the_nose_down_beyond_the_limit():
    """The limiter that stopped the 6-DOF popup-road stall (regression: scenarios/popup-road.toml
    flies aerosonde): beyond max_alpha the elevator moves nose-down (δe > 0) by the limiter's gain."""
    data = load_aircraft_data("aerosonde")
    kwargs = dict(max_bank_rad=math.radians(45.0), max_pitch_rad=math.radians(30.0), max_climb_rad=0.2,
                  max_dive_rad=0.2, trim_throttle=0.7, trim_alpha_rad=0.1)
    limited = Autopilot(data.gains, 120.0, max_alpha_rad=math.radians(16.0), **kwargs)
    free = Autopilot(data.gains, 120.0, **kwargs)
    for ap in (limited, free):
        ap.pitch_cmd_rad = math.radians(25.0)  # the pitch loop pulls hard (nose-up: δe < 0)
        ap.update_inner(0.0, 0.0, 0.0, 0.0, 0.0, 0.0, alpha_rad=math.radians(26.0))
    from flowtrack.sim.vehicles.autopilot import ALPHA_LIMIT_GAIN
    assert free.elevator_norm < 0.0
    assert limited.elevator_norm == pytest.approx(
        min(1.0, free.elevator_norm + ALPHA_LIMIT_GAIN * math.radians(10.0)))
    below = Autopilot(data.gains, 120.0, max_alpha_rad=math.radians(16.0), **kwargs)
    below.pitch_cmd_rad = math.radians(25.0)
    below.update_inner(0.0, 0.0, 0.0, 0.0, 0.0, 0.0, alpha_rad=math.radians(10.0))
    assert below.elevator_norm == pytest.approx(free.elevator_norm)


def test_speed_priority_gives_up_climb_when_slow():
    data = load_aircraft_data("aerosonde")
    ap = Autopilot(data.gains, 120.0, max_bank_rad=0.8, max_pitch_rad=0.5, max_climb_rad=0.2, max_dive_rad=0.2,
                   trim_throttle=0.7, trim_alpha_rad=0.1)
    ap.set_command(0.0, 0.2, 0.0, 23.0)
    ap.update_outer(23.0, 23.0, 0.0, 0.2)   # on speed, on climb: pitch command = bias
    on_speed = ap.pitch_cmd_rad
    slow = Autopilot(data.gains, 120.0, max_bank_rad=0.8, max_pitch_rad=0.5, max_climb_rad=0.2, max_dive_rad=0.2,
                     trim_throttle=0.7, trim_alpha_rad=0.1)
    slow.set_command(0.0, 0.2, 0.0, 23.0)
    slow.update_outer(17.0, 17.0, 0.0, 0.2)  # 6 m/s slow: 4 m/s beyond the deadband
    assert slow.pitch_cmd_rad < on_speed - 0.15  # 0.05 rad per m/s × 4, through the pitch loop
