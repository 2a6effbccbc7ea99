"""flowtrack bench's cycle budget (flowtrack.sim.tools.bench_budget): the layers it flies are the
ones it names, and its ratios are the keys in bare JSBSim steps."""

import math

import pytest

from flowtrack.planner.config import Avoidance
from flowtrack.sim.scenario.loader import load_scenario
from flowtrack.sim.tools import bench
from flowtrack.sim.tools.bench_budget import budget_ratios, layer_overrides, optimizer_split
from flowtrack.sim.tools.bench_kernels import CLUTTERED_SCENARIO


def test_each_layer_switches_off_the_layers_above_it_and_keeps_the_users_sets():
    layers = dict(layer_overrides({"planner.profile": "tight", "planner.optimize": True}))
    assert list(layers) == ["planner_ms_mean_lgvf_only", "planner_ms_mean_without_optimizer"]
    lgvf = load_scenario(CLUTTERED_SCENARIO, model="point-mass", overrides=layers["planner_ms_mean_lgvf_only"])
    flow = load_scenario(CLUTTERED_SCENARIO, model="point-mass", overrides=layers["planner_ms_mean_without_optimizer"])
    assert lgvf.planner.avoidance.law is Avoidance.NONE
    # the layer's own key wins over a --set of the same key; the user's other keys stay
    assert flow.planner.avoidance.law is Avoidance.IFDS
    assert flow.planner.optimiser.enabled is False
    assert layers["planner_ms_mean_without_optimizer"]["planner.profile"] == "tight"
    full = load_scenario(CLUTTERED_SCENARIO, model="point-mass", overrides={"planner.optimize": True})
    assert full.planner.optimiser.enabled is True


def test_the_optimisers_time_splits_into_kernels_and_python():
    split = optimizer_split(240.0, 0.75)
    assert split == {"optimizer_kernel_us_per_cycle": 180.0, "optimizer_python_us_per_cycle": 60.0}
    assert optimizer_split(0.0, 0.0) == {"optimizer_kernel_us_per_cycle": 0.0, "optimizer_python_us_per_cycle": 0.0}


def test_the_budget_in_bare_steps_is_each_measured_layer_scaled_like_the_whole_cycle():
    r = {
        "planner_ms_mean": 0.32,
        "point_mass_rtf": 250.0,
        "jsbsim_bare_steps_per_s": 160000.0,
        "planner_ms_mean_lgvf_only": 0.045,
        "planner_ms_mean_without_optimizer": 0.117,
        "optimizer_kernel_us_per_cycle": 175.0,
        "optimizer_python_us_per_cycle": 62.0,
    }
    out = bench._ratios(r)
    assert out["planner_cycle_bare_steps"] == pytest.approx(0.32 * 160.0)
    assert out["planner_cycle_bare_steps_lgvf_only"] == pytest.approx(0.045 * 160.0)
    assert out["planner_cycle_bare_steps_without_optimizer"] == pytest.approx(0.117 * 160.0)
    assert out["optimizer_kernel_bare_steps"] == pytest.approx(175.0 * 0.16)
    assert out["optimizer_python_bare_steps"] == pytest.approx(62.0 * 0.16)
    # the same scale as the whole cycle's: a layer in ms and the cycle in ms give the same ratio
    assert out["planner_cycle_bare_steps_lgvf_only"] / out["planner_cycle_bare_steps"] == pytest.approx(0.045 / 0.32)
    # a budget key not measured (a --load run) gives no ratio
    del r["planner_ms_mean_lgvf_only"]
    assert "planner_cycle_bare_steps_lgvf_only" not in budget_ratios(r, 160000.0)
    assert all(math.isfinite(v) for v in budget_ratios(r, 160000.0).values())
