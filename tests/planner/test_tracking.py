"""The walking skeleton's acceptance numbers: point-mass, stationary target."""

import pytest
from conftest import SCENARIOS

from flowtrack.sim.run.loop import run_scenario
from flowtrack.sim.scenario.loader import load_scenario

R_D = 150.0
NOISELESS_STANDOFF_FRACTION = 0.02  # issue 2: <= 2 % of r_d without fix noise
NOISY_STANDOFF_FRACTION = 0.05  # ... and <= 5 % with 5 m fix noise
HEIGHT_RMS_M = 1.0  # noiseless height error RMS bound
STARTS = {"outside": [-700.0, -300.0, 80.0], "inside": [20.0, 10.0, 160.0], "over-target": [0.0, 0.0, 100.0]}


def fly(start, noise):
    scenario = load_scenario(
        SCENARIOS / "track-stationary.toml", overrides={"uav.position_m": start, "sensor.position_noise_m": noise}
    )
    return run_scenario(scenario).metrics


@pytest.mark.parametrize("start", STARTS, ids=list(STARTS))
def test_noiseless_converges_to_circle_and_height(start):
    m = fly(STARTS[start], 0.0)
    assert m.standoff_error_rms_m <= NOISELESS_STANDOFF_FRACTION * R_D, m.standoff_error_rms_m
    assert m.height_error_rms_m <= HEIGHT_RMS_M, m.height_error_rms_m


@pytest.mark.parametrize("start", ["outside", "inside"])
def test_noisy_fixes_stay_within_five_percent(start):
    m = fly(STARTS[start], 5.0)
    assert m.standoff_error_rms_m <= NOISY_STANDOFF_FRACTION * R_D, m.standoff_error_rms_m


def test_same_seed_same_metrics_and_seed_matters():
    path = SCENARIOS / "track-road.toml"
    a = run_scenario(load_scenario(path, seed=7)).metrics
    b = run_scenario(load_scenario(path, seed=7)).metrics
    c = run_scenario(load_scenario(path, seed=8)).metrics
    keys = ["standoff_error_rms_m", "height_error_rms_m", "target_estimate_rmse_m", "path_length_m"]
    assert [getattr(a, k) for k in keys] == [getattr(b, k) for k in keys]
    assert a.target_estimate_rmse_m != c.target_estimate_rmse_m


@pytest.mark.parametrize("enabled", [True, False])
def test_the_collector_is_off_in_flight_and_restored_after(enabled):
    """run_scenario switches automatic garbage collection off for the flight (its passes landed
    inside planner cycles) and leaves the collector as it found it."""
    import gc

    path = SCENARIOS / "track-stationary.toml"
    seen = []

    def look(planner):
        update = planner.update

        def spy(*args):
            seen.append(gc.isenabled())
            return update(*args)

        planner.update = spy

    (gc.enable if enabled else gc.disable)()
    try:
        run_scenario(load_scenario(path, overrides={"duration_s": 3.0}), on_planner=look)
        assert gc.isenabled() is enabled
    finally:
        gc.enable()
    assert seen and not any(seen)
