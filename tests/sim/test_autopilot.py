"""The autopilot: its blocks in isolation, then closed-loop in JSBSim with the aerosonde (and c172p)."""

from __future__ import annotations

import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from flowtrack.planner.types import GRAVITY_MPS2, wrap_pi
from flowtrack.sim.scenario.paths import AIRCRAFT_DIR
from flowtrack.sim.vehicles.aircraft_data import (
    AircraftDataError,
    PidGains,
    aircraft_limits,
    load_aircraft_data,
    parse_aircraft_data,
    read_aircraft_data,
)
from flowtrack.sim.vehicles.autopilot import Autopilot, Pid
from flowtrack.sim.vehicles.base import Environment, InitialCondition
from flowtrack.sim.vehicles.envelope import fly, hold, ramp
from flowtrack.sim.vehicles.jsbsim_fdm import JsbsimVehicle

SETTLE_BAND_RAD = math.radians(2.0)  # "settled": course within 2 deg of the command, for good
SETTLE_LIMIT_S = 12.0  # acceptance: a 90 deg change at 30 deg bank settles in <= 12 s
HEIGHT_BAND_M = 5.0  # acceptance: altitude within ±5 m through a 45 deg bank turn
AIRSPEED_BAND_MPS = 1.5  # acceptance: airspeed within ±1.5 m/s
BANK_OVERSHOOT_RAD = math.radians(3.0)  # the bank may exceed its limit briefly by this much
C172P_SETTLE_LIMIT_S = 20.0  # 90 deg at 6.5 deg/s takes 14 s at the turn-rate limit alone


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
    return Autopilot(
        gains,
        120,
        max_bank_rad=math.radians(45),
        max_pitch_rad=math.radians(30),
        max_climb_rad=math.radians(10),
        max_dive_rad=math.radians(10),
        trim_throttle=0.5,
        trim_alpha_rad=0.1,
    )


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
#
# Every rule of aircraft/<name>/autopilot.toml has a small bad file and the exact one-line message:
# the file, the dotted key and the problem.

AEROSONDE_TOML = (Path(__file__).resolve().parents[2] / "aircraft" / "aerosonde" / "autopilot.toml").read_text()


def aircraft_error(tmp_path: Path, text: str) -> tuple[Path, str]:
    """The message parse_aircraft_data gives for ``text`` (which must be refused), and the file it names."""
    source = tmp_path / "autopilot.toml"
    with pytest.raises(AircraftDataError) as err:
        parse_aircraft_data("x", text, source)
    assert str(err.value) == err.value.message and "\n" not in err.value.message
    return source, err.value.message


def edited(old: str, new: str) -> str:
    assert AEROSONDE_TOML.count(old) == 1, f"{old!r} is not once in the aerosonde file"
    return AEROSONDE_TOML.replace(old, new)


def test_shipped_aircraft_data_loads_with_defaults_for_absent_ki_kd():
    data = load_aircraft_data("aerosonde")
    assert data.gains.elevator_from_pitch == PidGains(3.0, 1.0, 0.9)
    assert data.gains.roll_from_course == PidGains(2.5, 0.1, 0.0)  # no kd in the file
    assert data.gains.outer_divisor == 4 and isinstance(data.gains.outer_divisor, int)
    assert data.envelope.max_bank_rad == pytest.approx(math.radians(45.0))
    assert load_aircraft_data("c172p").gains.yaw_damper_gain == 0.5


def test_a_misspelt_gain_is_refused_with_the_key_it_meant(tmp_path: Path):
    # kI instead of ki used to be ignored: an integral gain of 0 without a word.
    source, message = aircraft_error(
        tmp_path, edited("[elevator_from_pitch]\nkp = 3.0\nki = 1.0", "[elevator_from_pitch]\nkp = 3.0\nkI = 1.0")
    )
    assert message == f"{source}: elevator_from_pitch.kI: unknown key; did you mean 'ki'?"


def test_a_misspelt_kp_is_an_unknown_key_not_a_missing_one(tmp_path: Path):
    source, message = aircraft_error(tmp_path, edited("[roll_from_course]\nkp = 2.5", "[roll_from_course]\nKp = 2.5"))
    assert message == f"{source}: roll_from_course.Kp: unknown key; did you mean 'kp'?"


def test_unknown_table_is_refused_with_the_table_it_meant(tmp_path: Path):
    source, message = aircraft_error(tmp_path, edited("[yaw_damper]", "[yaw_dampr]"))
    assert message == f"{source}: yaw_dampr: unknown table; did you mean 'yaw_damper'?"


def test_unknown_table_without_a_close_name(tmp_path: Path):
    source, message = aircraft_error(tmp_path, AEROSONDE_TOML + "\n[landing_gear]\nkp = 1.0\n")
    assert message == f"{source}: landing_gear: unknown table"


def test_unknown_envelope_key(tmp_path: Path):
    source, message = aircraft_error(tmp_path, edited("max_bank_deg = 45.0", "max_bank = 45.0"))
    assert message == f"{source}: envelope.max_bank: unknown key; did you mean 'max_bank_deg'?"


def test_unknown_top_level_key(tmp_path: Path):
    source, message = aircraft_error(tmp_path, 'name = "aerosonde"\n' + AEROSONDE_TOML)
    assert message == f"{source}: name: unknown key"


def test_kp_is_required(tmp_path: Path):
    source, message = aircraft_error(tmp_path, edited("[elevator_from_pitch]\nkp = 3.0\n", "[elevator_from_pitch]\n"))
    assert message == f"{source}: elevator_from_pitch.kp: required key is missing"


@pytest.mark.parametrize("table", ["envelope", "loops", "airspeed_from_throttle", "yaw_damper"])
def test_every_table_is_required(tmp_path: Path, table: str):
    start = AEROSONDE_TOML.index(f"[{table}]")
    end = AEROSONDE_TOML.find("\n[", start + 1)
    text = AEROSONDE_TOML[:start] + (AEROSONDE_TOML[end + 1 :] if end >= 0 else "")
    source, message = aircraft_error(tmp_path, text)
    assert message == f"{source}: {table}: required key is missing"


@pytest.mark.parametrize(
    "old, new, key",
    [
        ("max_altitude_m = 3000.0\n", "", "envelope.max_altitude_m"),
        ("outer_divisor = 4", "", "loops.outer_divisor"),
        ("tau_s = 1.0", "", "yaw_damper.tau_s"),
    ],
)
def test_required_keys(tmp_path: Path, old: str, new: str, key: str):
    source, message = aircraft_error(tmp_path, edited(old, new))
    assert message == f"{source}: {key}: required key is missing"


def test_a_table_must_be_a_table(tmp_path: Path):
    source, message = aircraft_error(
        tmp_path,
        "loops = 4\n"
        + AEROSONDE_TOML.replace(
            "[loops]\nouter_divisor = 4          # course, flight path and airspeed loops at 120/4 = 30 Hz\n", ""
        ),
    )
    assert message == f"{source}: loops: must be a table, got an integer"


@pytest.mark.parametrize(
    "old, new, key, problem",
    [
        ("max_bank_deg = 45.0", 'max_bank_deg = "45"', "envelope.max_bank_deg", "must be a number, got a string"),
        ("kd = 0.9", "kd = true", "elevator_from_pitch.kd", "must be a number, got a boolean"),
        ("gain = 0.3", "gain = [0.3]", "yaw_damper.gain", "must be a number, got an array"),
        ("outer_divisor = 4 ", "outer_divisor = 4.0 ", "loops.outer_divisor", "must be an integer, got a number"),
        ("outer_divisor = 4 ", 'outer_divisor = "4" ', "loops.outer_divisor", "must be an integer, got a string"),
    ],
)
def test_wrong_types(tmp_path: Path, old: str, new: str, key: str, problem: str):
    source, message = aircraft_error(tmp_path, edited(old, new))
    assert message == f"{source}: {key}: {problem}"


@pytest.mark.parametrize(
    "old, new, key, shown",
    [
        ("kd = 0.9", "kd = inf", "elevator_from_pitch.kd", "inf"),
        (
            "[airspeed_from_throttle]\nkp = 0.08",
            "[airspeed_from_throttle]\nkp = nan",
            "airspeed_from_throttle.kp",
            "nan",
        ),
        ("gain = 0.3", "gain = -inf", "yaw_damper.gain", "-inf"),
        ("cruise_speed_mps = 23.0", "cruise_speed_mps = inf", "envelope.cruise_speed_mps", "inf"),
    ],
)
def test_gains_and_envelope_must_be_finite(tmp_path: Path, old: str, new: str, key: str, shown: str):
    source, message = aircraft_error(tmp_path, edited(old, new))
    assert message == f"{source}: {key}: must be finite, got {shown}"


@pytest.mark.parametrize(
    "old, new, key, problem",
    [
        (
            "[rudder_from_sideslip]\nkp = 1.0",
            "[rudder_from_sideslip]\nkp = -1.0",
            "rudder_from_sideslip.kp",
            "must be >= 0, got -1",
        ),
        ("kd = 0.9", "kd = -0.9", "elevator_from_pitch.kd", "must be >= 0, got -0.9"),
        ("gain = 0.3", "gain = -0.3", "yaw_damper.gain", "must be >= 0, got -0.3"),
        ("tau_s = 1.0", "tau_s = 0.0", "yaw_damper.tau_s", "must be > 0, got 0"),
        ("outer_divisor = 4 ", "outer_divisor = 0 ", "loops.outer_divisor", "must be >= 1, got 0"),
        ("stall_speed_mps = 15.4", "stall_speed_mps = 0.0", "envelope.stall_speed_mps", "must be > 0, got 0"),
        ("max_bank_deg = 45.0", "max_bank_deg = 90.0", "envelope.max_bank_deg", "must be < 90, got 90"),
        ("max_dive_deg = 12.0", "max_dive_deg = -12.0", "envelope.max_dive_deg", "must be > 0, got -12"),
        ("stall_alpha_deg = 24.0", "stall_alpha_deg = 0.0", "envelope.stall_alpha_deg", "must be > 0, got 0"),
        ("min_altitude_m = 20.0", "min_altitude_m = -5.0", "envelope.min_altitude_m", "must be >= 0, got -5"),
    ],
)
def test_values_out_of_range(tmp_path: Path, old: str, new: str, key: str, problem: str):
    source, message = aircraft_error(tmp_path, edited(old, new))
    assert message == f"{source}: {key}: {problem}"


@pytest.mark.parametrize(
    "old, new, key, problem",
    [
        (
            "min_speed_mps = 18.0",
            "min_speed_mps = 15.4",
            "envelope.min_speed_mps",
            "must be > stall_speed_mps (15.4), got 15.4",
        ),
        (
            "cruise_speed_mps = 23.0",
            "cruise_speed_mps = 17.0",
            "envelope.cruise_speed_mps",
            "must be >= min_speed_mps (18), got 17",
        ),
        (
            "max_speed_mps = 30.0",
            "max_speed_mps = 22.0",
            "envelope.max_speed_mps",
            "must be >= cruise_speed_mps (23), got 22",
        ),
        (
            "max_altitude_m = 3000.0",
            "max_altitude_m = 20.0",
            "envelope.max_altitude_m",
            "must be > min_altitude_m (20), got 20",
        ),
    ],
)
def test_envelope_out_of_order(tmp_path: Path, old: str, new: str, key: str, problem: str):
    source, message = aircraft_error(tmp_path, edited(old, new))
    assert message == f"{source}: {key}: {problem}"


def test_envelope_edges_that_are_allowed(tmp_path: Path):
    text = edited("cruise_speed_mps = 23.0", "cruise_speed_mps = 18.0").replace(
        "max_speed_mps = 30.0", "max_speed_mps = 18.0"
    )
    env = parse_aircraft_data("x", text, tmp_path / "autopilot.toml").envelope
    assert env.min_speed_mps == env.cruise_speed_mps == env.max_speed_mps == 18.0


def test_invalid_toml(tmp_path: Path):
    source, message = aircraft_error(tmp_path, "[envelope\n")
    assert message == f"{source}: not valid TOML: Expected ']' at the end of a table declaration (at line 1, column 10)"


def test_non_utf8_file_is_one_line(tmp_path: Path):
    source = tmp_path / "autopilot.toml"
    source.write_bytes(AEROSONDE_TOML.encode("utf-8").replace(b"# Autopilot", b"# \xe9 Autopilot"))
    with pytest.raises(AircraftDataError) as err:
        read_aircraft_data("x", source)
    assert err.value.message == f"{source}: not UTF-8 text: invalid continuation byte at byte 2"


def test_unreadable_file_is_one_line(tmp_path: Path):
    source = tmp_path / "autopilot.toml"
    source.mkdir()
    with pytest.raises(AircraftDataError) as err:
        read_aircraft_data("x", source)
    assert err.value.message == f"{source}: cannot read: Is a directory"


def test_read_aircraft_data_reads_a_good_file(tmp_path: Path):
    source = tmp_path / "autopilot.toml"
    source.write_text(AEROSONDE_TOML, encoding="utf-8")
    assert read_aircraft_data("aerosonde", source).gains == load_aircraft_data("aerosonde").gains


def test_missing_autopilot_file_names_the_expected_path():
    with pytest.raises(AircraftDataError) as err:
        load_aircraft_data("J3Cub")
    assert err.value.message == (
        f"no autopilot data for aircraft 'J3Cub': expected {AIRCRAFT_DIR / 'J3Cub' / 'autopilot.toml'} "
        f"(every JSBSim model flown needs gains and an envelope there)"
    )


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
    kwargs = dict(
        max_bank_rad=math.radians(45.0),
        max_pitch_rad=math.radians(30.0),
        max_climb_rad=0.2,
        max_dive_rad=0.2,
        trim_throttle=0.7,
        trim_alpha_rad=0.1,
    )
    limited = Autopilot(data.gains, 120.0, max_alpha_rad=math.radians(16.0), **kwargs)
    free = Autopilot(data.gains, 120.0, **kwargs)
    for ap in (limited, free):
        ap.pitch_cmd_rad = math.radians(25.0)  # the pitch loop pulls hard (nose-up: δe < 0)
        ap.update_inner(0.0, 0.0, 0.0, 0.0, 0.0, 0.0, alpha_rad=math.radians(26.0))
    from flowtrack.sim.vehicles.autopilot import ALPHA_LIMIT_GAIN

    assert free.elevator_norm < 0.0
    assert limited.elevator_norm == pytest.approx(min(1.0, free.elevator_norm + ALPHA_LIMIT_GAIN * math.radians(10.0)))
    below = Autopilot(data.gains, 120.0, max_alpha_rad=math.radians(16.0), **kwargs)
    below.pitch_cmd_rad = math.radians(25.0)
    below.update_inner(0.0, 0.0, 0.0, 0.0, 0.0, 0.0, alpha_rad=math.radians(10.0))
    assert below.elevator_norm == pytest.approx(free.elevator_norm)


def test_speed_priority_gives_up_climb_when_slow():
    data = load_aircraft_data("aerosonde")
    ap = Autopilot(
        data.gains,
        120.0,
        max_bank_rad=0.8,
        max_pitch_rad=0.5,
        max_climb_rad=0.2,
        max_dive_rad=0.2,
        trim_throttle=0.7,
        trim_alpha_rad=0.1,
    )
    ap.set_command(0.0, 0.2, 0.0, 23.0)
    ap.update_outer(23.0, 23.0, 0.0, 0.2)  # on speed, on climb: pitch command = bias
    on_speed = ap.pitch_cmd_rad
    slow = Autopilot(
        data.gains,
        120.0,
        max_bank_rad=0.8,
        max_pitch_rad=0.5,
        max_climb_rad=0.2,
        max_dive_rad=0.2,
        trim_throttle=0.7,
        trim_alpha_rad=0.1,
    )
    slow.set_command(0.0, 0.2, 0.0, 23.0)
    slow.update_outer(17.0, 17.0, 0.0, 0.2)  # 6 m/s slow: 4 m/s beyond the deadband
    assert slow.pitch_cmd_rad < on_speed - 0.15  # 0.05 rad per m/s × 4, through the pitch loop
