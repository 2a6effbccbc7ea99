"""The 2-D LGVF mode reaches every user of the field: packed kernel parameters, the turn guard's
rollouts, the planner and a flown scenario (planner key ``lgvf_mode``)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from flowtrack.planner.avoidance.guard import TurnGuard
from flowtrack.planner.avoidance.surrogate import pack, surrogate_from_geometry
from flowtrack.planner.config import PlannerConfig
from flowtrack.planner.guidance.field import lgvf_velocity
from flowtrack.planner.guidance.lgvf import MODE_2D, MODE_3D
from flowtrack.planner.lgvf_ifds import LgvfIfdsPlanner
from flowtrack.planner.optimize.packed import rollout_params, unpack_params
from flowtrack.planner.types import (
    CostWeights,
    Fix,
    Fluid,
    LgvfMode,
    LgvfParams,
    ObstacleGeometry,
    Shape,
    StepLimits,
    UavLimits,
    UavState,
)
from flowtrack.sim.run.loop import run_scenario
from flowtrack.sim.scenario.loader import load_scenario
from flowtrack.sim.scenario.overrides import parse_override
from flowtrack.sim.scenario.paths import SCENARIOS_DIR

LIMITS = UavLimits(20.0, math.radians(30.0), math.radians(15.0), math.radians(15.0), -1e9, 1e9)


def test_mode_codes_are_the_kernel_constants():
    assert (LgvfMode.THREE_D.code, LgvfMode.TWO_D.code) == (MODE_3D, MODE_2D)
    # the file's words select the kernel's codes ("2d" is the planar field, "3d" the default)
    assert (LgvfMode("3d").code, LgvfMode("2d").code) == (MODE_3D, MODE_2D)
    assert PlannerConfig.from_keys(standoff_radius_m=1.0, standoff_height_m=1.0).tracking.lgvf_mode is LgvfMode.THREE_D


@pytest.mark.parametrize("mode", [MODE_3D, MODE_2D])
def test_packed_parameters_keep_the_mode(mode):
    lim = StepLimits(20.0, 0.5, 0.1, 0.26, 0.26, 20.0, 3000.0)
    lg = LgvfParams(150.0, 100.0, 40.0, 0.27, -1.0, mode)
    w = CostWeights(10.0, 10.0, 10.0, 0.1, 0.52)
    lim2, lg2, w2 = unpack_params(rollout_params(lim, lg, w))
    assert (tuple(lim2), tuple(lg2), tuple(w2)) == (tuple(lim), tuple(lg), tuple(w))
    assert isinstance(lg2.mode, int)


def test_guard_rollout_flies_the_mode():
    """Below h* the two modes climb differently, so the guard's flow rollout past a dome ahead
    and above ends at a different margin."""
    dome = surrogate_from_geometry(ObstacleGeometry(Shape.SPHERE, (0.0, 120.0, 140.0), radius_m=50.0), 10.0)
    pk = pack([dome])
    guard = TurnGuard(LIMITS, 10.0)
    n = guard.n_steps + 1
    tpos = np.zeros((n, 3))
    tvel = np.zeros((n, 3))
    p = np.array([150.0, 0.0, 60.0])  # on the circle, 40 m below h* = 100 m
    margins = {}
    for mode in LgvfMode:
        lg = (150.0, 100.0, 40.0, math.tan(LIMITS.max_climb_rad), 1.0, mode.code)
        d = guard.check(
            p, math.pi / 2, 0.0, Fluid.LGVF, tpos, tvel, lg, pk, np.array([[2.0, 2.0, 0.0]]), np.ones(1, bool)
        )
        margins[mode] = d.flow_margin
    assert all(math.isfinite(m) for m in margins.values())
    assert margins[LgvfMode.TWO_D] != pytest.approx(margins[LgvfMode.THREE_D], abs=1e-3)


def test_planner_without_obstacles_commands_the_2d_field():
    cfg = PlannerConfig.from_keys(standoff_radius_m=150.0, standoff_height_m=100.0, lgvf_mode="2d", optimize=False)
    planner = LgvfIfdsPlanner(cfg, LIMITS, [])
    uav = UavState(0.0, (400.0, 0.0, 50.0), (0.0, 20.0, 0.0), 20.0, math.pi / 2, 0.0)
    g = planner.update(0.0, uav, Fix(0.0, (0.0, 0.0, 0.0)), {})
    u = lgvf_velocity(
        (400.0, 0.0, 50.0),
        g.diagnostics.target_position_m,
        g.diagnostics.target_velocity_mps,
        150.0,
        100.0,
        40.0,
        LIMITS.max_climb_rad,
        20.0,
        cfg.tracking.orbit,
        LgvfMode.TWO_D,
    )
    assert np.allclose(g.diagnostics.lgvf_velocity_mps, u, atol=1e-9)
    # 50 m below h*: the altitude law saturates at the climb limit (the 3-D field would not)
    assert g.climb_rad == pytest.approx(LIMITS.max_climb_rad, abs=1e-9)


def test_scenario_flown_in_2d_differs_from_3d():
    path = SCENARIOS_DIR / "track-road.toml"
    runs = {}
    for mode in ("3d", "2d"):
        # the value as `--set planner.lgvf_mode=2d` gives it (unquoted)
        overrides = dict([parse_override(f"planner.lgvf_mode={mode}"), ("duration_s", 40.0)])
        sc = load_scenario(path, overrides=overrides)
        assert sc.planner.tracking.lgvf_mode is LgvfMode(mode)
        runs[mode] = run_scenario(sc)
    z3 = runs["3d"].vehicle.uav_position_m[:, 2]
    z2 = runs["2d"].vehicle.uav_position_m[:, 2]
    assert z3.shape == z2.shape
    assert np.max(np.abs(z3 - z2)) > 1.0
