"""The JSBSim adapter: loading, trim, frames, wind, turbulence seeding, divergence."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from flowtrack.sim.run.results import Termination
from flowtrack.sim.scenario.paths import AIRCRAFT_DIR
from flowtrack.sim.vehicles.aircraft_data import aircraft_limits
from flowtrack.sim.vehicles.base import Environment, InitialCondition, Turbulence, VehicleDiverged
from flowtrack.sim.vehicles.envelope import fly, hold
from flowtrack.sim.vehicles.jsbsim_fdm import STOCK_ROOT, JsbsimModelError, JsbsimVehicle, known_model

TRIM_HEIGHT_DRIFT_M = 0.5  # a good trim barely moves in 10 s of hands-off flight
TRIM_SPEED_DRIFT_MPS = 0.2
TRACK_TOLERANCE_M = 1.0  # flat-earth local frame vs distance flown, over 10 s
WIND_TOLERANCE_MPS = 0.05  # the first tick: ground velocity = air velocity + wind
CRAB_TOLERANCE_RAD = math.radians(0.5)


def _vehicle(
    course_rad=math.pi / 2,
    height_m=300.0,
    environment=Environment(),
    seed=0,
    model="aerosonde",
    position_xy=(0.0, 0.0),
    **limit_changes,
):
    limits = replace(aircraft_limits(model), **limit_changes)
    initial = InitialCondition((*position_xy, height_m), course_rad, limits.speed_mps)
    return JsbsimVehicle(model, initial, environment, seed, limits), limits


def test_aerosonde_loads_trims_and_flies_hands_off_level():
    vehicle, limits = _vehicle()
    start = vehicle.state()
    assert start.airspeed_mps == pytest.approx(limits.speed_mps, abs=0.01)
    assert start.position_m == pytest.approx((0.0, 0.0, 300.0), abs=1e-6)
    # no command change: the autopilot holds the trim it started in
    for _ in range(10 * vehicle.rate_hz):
        vehicle.step()
    end = vehicle.state()
    assert abs(end.position_m[2] - 300.0) <= TRIM_HEIGHT_DRIFT_M
    assert abs(end.airspeed_mps - limits.speed_mps) <= TRIM_SPEED_DRIFT_MPS
    assert 0.0 < vehicle.autopilot.throttle_norm < 1.0
    assert end.time_s == pytest.approx(10.0)


def test_missing_model_gives_a_clear_error():
    limits = aircraft_limits("aerosonde")
    initial = InitialCondition((0.0, 0.0, 300.0), 0.0, limits.speed_mps)
    with pytest.raises(JsbsimModelError) as err:
        JsbsimVehicle("no_such_plane", initial, Environment(), 0, limits)
    assert str(err.value) == (
        f"JSBSim model 'no_such_plane' not found: looked for {AIRCRAFT_DIR}/no_such_plane/no_such_plane.xml "
        f"and {STOCK_ROOT}/aircraft/no_such_plane/no_such_plane.xml"
    )


def test_broken_model_file_names_jsbsim_complaint(tmp_path, monkeypatch):
    import flowtrack.sim.vehicles.jsbsim_fdm as fdm_module

    (tmp_path / "broken").mkdir()
    (tmp_path / "broken" / "broken.xml").write_text('<?xml version="1.0"?>\n<fdm_config name="other"></fdm_config>\n')
    monkeypatch.setattr(fdm_module, "AIRCRAFT_DIR", tmp_path)
    with pytest.raises(JsbsimModelError, match=r"JSBSim could not load model 'broken' from .*broken/broken.xml"):
        fdm_module._load_fdm("broken", 120)  # private on purpose: the loader's message, without a trim


def test_known_model():
    assert known_model("aerosonde") and known_model("c172p")
    assert not known_model("no_such_plane")
    assert not known_model("../aircraft")


@pytest.mark.parametrize("course_rad, axis", [(math.pi / 2, 1), (0.0, 0)], ids=["north->+y", "east->+x"])
def test_state_frame_horizontal(course_rad, axis):
    vehicle, limits = _vehicle(course_rad=course_rad, position_xy=(100.0, -50.0))
    flight = fly(vehicle, hold(course_rad, limits.speed_mps), 10.0)
    moved = flight.position_m[-1] - np.array([100.0, -50.0, 300.0])
    distance = (
        np.trapezoid(np.linalg.norm(flight.velocity_mps[:, :2], axis=1), flight.time_s)
        + np.linalg.norm(flight.velocity_mps[0, :2]) / vehicle.rate_hz
    )
    assert moved[axis] == pytest.approx(distance, abs=TRACK_TOLERANCE_M)
    assert abs(moved[1 - axis]) <= TRACK_TOLERANCE_M
    assert flight.velocity_mps[-1, axis] == pytest.approx(limits.speed_mps, abs=0.2)
    assert flight.course_rad[-1] == pytest.approx(course_rad, abs=math.radians(0.5))
    assert flight.attitude_rad[-1, 2] == pytest.approx(course_rad, abs=math.radians(1.0))  # yaw, ENU


def test_state_frame_climb_is_plus_z():
    vehicle, limits = _vehicle()
    flight = fly(vehicle, hold(math.pi / 2, limits.speed_mps, math.radians(5.0)), 15.0)
    assert flight.position_m[-1, 2] - 300.0 > 15.0
    assert flight.velocity_mps[-1, 2] == pytest.approx(limits.speed_mps * math.sin(math.radians(5.0)), abs=0.3)
    assert flight.climb_rad[-1] > 0.0


def test_wind_adds_to_the_air_velocity():
    wind = (3.0, -2.0, 0.0)  # air moving east and south
    vehicle, limits = _vehicle(environment=Environment(wind_mps=wind))
    s = vehicle.state()
    # trimmed, pointing north at the airspeed: the ground velocity is that plus the wind
    assert s.velocity_mps == pytest.approx((wind[0], limits.speed_mps + wind[1], 0.0), abs=WIND_TOLERANCE_MPS)
    assert s.airspeed_mps == pytest.approx(limits.speed_mps, abs=WIND_TOLERANCE_MPS)
    # holding a northward ground course in an eastward wind, the nose crabs west (yaw > course)
    flight = fly(vehicle, hold(math.pi / 2, limits.speed_mps), 30.0)
    air_north = math.sqrt(limits.speed_mps**2 - wind[0] ** 2)
    assert flight.course_rad[-1] == pytest.approx(math.pi / 2, abs=math.radians(1.0))
    assert flight.attitude_rad[-1, 2] - math.pi / 2 == pytest.approx(
        math.asin(wind[0] / limits.speed_mps), abs=CRAB_TOLERANCE_RAD + math.radians(1.0)
    )
    assert flight.velocity_mps[-1, 1] == pytest.approx(air_north + wind[1], abs=0.3)


def _turbulent_track(seed: int) -> np.ndarray:
    vehicle, limits = _vehicle(environment=Environment(turbulence=Turbulence.MODERATE), seed=seed)
    return fly(vehicle, hold(math.pi / 2, limits.speed_mps), 10.0).position_m


def test_turbulence_same_seed_same_trajectory_other_seed_differs():
    a, b, c = _turbulent_track(7), _turbulent_track(7), _turbulent_track(8)
    assert np.array_equal(a, b)
    assert np.abs(a - c).max() > 0.1, "turbulence had no effect or ignored the seed"
    calm, limits = _vehicle()
    still = fly(calm, hold(math.pi / 2, limits.speed_mps), 10.0).position_m
    assert np.abs(a[:, 2] - still[:, 2]).max() > 0.1


def test_ground_impact_raises():
    vehicle, limits = _vehicle(height_m=15.0)
    with pytest.raises(VehicleDiverged) as err:
        fly(vehicle, hold(math.pi / 2, limits.speed_mps, -limits.max_dive_rad), 20.0)
    assert err.value.termination is Termination.GROUND_IMPACT
    assert "aerosonde: hit the ground" in err.value.message


def test_stall_raises():
    vehicle, limits = _vehicle()
    ap = vehicle.autopilot
    original = ap.update_outer

    def pull_up_power_off(*args):
        original(*args)
        ap.pitch_cmd_rad, ap.throttle_norm = math.radians(45.0), 0.0

    ap.update_outer = pull_up_power_off
    with pytest.raises(VehicleDiverged) as err:
        fly(vehicle, hold(math.pi / 2, limits.speed_mps), 30.0)
    assert err.value.termination is Termination.STALL


def test_departure_raises():
    vehicle, limits = _vehicle()
    ap = vehicle.autopilot
    original = ap.update_outer

    def roll_over(*args):
        original(*args)
        ap.bank_cmd_rad = math.radians(120.0)

    ap.update_outer = roll_over
    with pytest.raises(VehicleDiverged) as err:
        fly(vehicle, hold(math.pi / 2, limits.speed_mps), 30.0)
    assert err.value.termination is Termination.DEPARTURE
    assert "departed controlled flight" in err.value.message


def test_nan_state_raises():
    vehicle, limits = _vehicle()
    vehicle.autopilot.throttle_norm = float("nan")
    vehicle.autopilot.airspeed_from_throttle.bias = float("nan")
    with pytest.raises(VehicleDiverged) as err:
        fly(vehicle, hold(math.pi / 2, limits.speed_mps), 5.0)
    assert err.value.termination is Termination.DIVERGED_NAN


def test_c172p_loads_by_name_with_its_own_limits():
    vehicle, limits = _vehicle(model="c172p", height_m=500.0)
    assert limits.speed_mps == pytest.approx(50.0)
    assert vehicle.state().airspeed_mps == pytest.approx(50.0, abs=0.05)


def test_a_property_jsbsim_does_not_have_is_named():
    from flowtrack.sim.vehicles import jsbsim_fdm

    # private on purpose: the node lookup the vehicle builds its getters with (JSBSim returns None)
    fdm = jsbsim_fdm._load_fdm("aerosonde", 120)
    with pytest.raises(RuntimeError, match=r"^JSBSim has no property 'no/such-property'$"):
        jsbsim_fdm._node(fdm.get_property_manager(), "no/such-property")
