"""The clutter town (sim/scenario/clutter.py): deterministic, fair to fly, and a flight over the
whole town is the same bits as over its buildings near the target (the local set of
planner/avoidance/nearby.py selects exactly the obstacles a scan of the map would)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from flowtrack.sim.run.loop import run_scenario
from flowtrack.sim.scenario.clutter import NEAR_ROAD_M, ROAD_CLEAR_M, buildings, clutter_table
from flowtrack.sim.scenario.loader import parse_scenario


def _parse(raw):
    return parse_scenario(json.loads(json.dumps(raw)), Path(f"{raw['name']}.toml"))


def test_the_town_is_deterministic_and_its_footprints_keep_off_the_road_and_apart():
    town = buildings(7, 2000)
    assert town == buildings(7, 2000) and town != buildings(8, 2000)
    assert len(town) == 2000 and len({b["name"] for b in town}) == 2000
    xy = np.array([b["base_m"][:2] for b in town])
    half = 0.5 * np.hypot(*np.array([b["size_m"][:2] for b in town]).T)
    assert np.all(np.abs(xy[:, 1]) - half >= ROAD_CLEAR_M - 0.1)
    heights = np.array([b["size_m"][2] for b in town])
    assert np.all(heights[np.abs(xy[:, 1]) < NEAR_ROAD_M] <= 40.0)
    # Circumcircles apart: no two footprints meet (checked on the nearest neighbours).
    d = np.hypot(*(xy[:, None, :] - xy[None, :, :]).transpose(2, 0, 1))
    np.fill_diagonal(d, np.inf)
    assert np.all(d >= half[:, None] + half[None, :] - 0.2)


@pytest.mark.slow
def test_a_flight_over_the_town_is_the_flight_over_its_buildings_near_the_road():
    full = _parse(clutter_table(3, 3000, duration_s=25.0))
    near = _parse(clutter_table(3, 3000, within_m=1000.0, duration_s=25.0))
    assert 0 < len(near.obstacles) < len(full.obstacles)
    planners = []
    a = run_scenario(full, on_planner=planners.append)
    b = run_scenario(near)
    assert planners[0].avoid._local.rebuilds >= 2
    assert np.isfinite(b.planner.coefficients).any(), "no building was ever active: nothing was tested"
    assert np.array_equal(a.vehicle.uav_position_m, b.vehicle.uav_position_m)
    assert np.array_equal(a.planner.guidance_velocity_mps, b.planner.guidance_velocity_mps)
    assert a.metrics.collisions == 0


def test_generate_clutter_writes_a_town_that_loads(tmp_path):
    from flowtrack.sim.scenario.loader import load_scenario
    from flowtrack.sim.tools.cli import main

    assert main(["generate", "clutter", "--seed", "5", "--buildings", "300", "--out", str(tmp_path)]) == 0
    assert (
        main(["generate", "clutter", "--seed", "5", "--buildings", "300", "--within", "1000", "--out", str(tmp_path)])
        == 0
    )
    full = load_scenario(tmp_path / "clutter-s5-300.toml")
    near = load_scenario(tmp_path / "clutter-s5-300-within-1000m.toml")
    assert len(full.obstacles) == 300 and 0 < len(near.obstacles) < 300
    assert {o.name for o in near.obstacles} <= {o.name for o in full.obstacles}
    assert main(["generate", "clutter", "--buildings", "0", "--out", str(tmp_path)]) == 2


def test_the_bench_set_up_catalogue_gives_every_shape():
    # private on purpose: the bench's set-up catalogue, checked without a bench run
    from flowtrack.sim.tools.bench_clutter import SHAPE_SIZES, _table, shape_obstacles

    for shape in SHAPE_SIZES:
        scn = _parse(_table(shape_obstacles(shape, 30)))
        assert {o.geometry.shape.value for o in scn.obstacles} == {shape}


def test_the_truth_of_a_fixed_obstacle_is_the_general_form_bit_for_bit():
    """histories.obstacle_tracks skips the frame shift and the presence masks for obstacles that
    never move and are always there (a town's buildings): the same clearances as the general form."""
    from flowtrack.sim.scenario.loader import load_scenario
    from flowtrack.sim.scenario.paths import SCENARIOS_DIR
    from flowtrack.sim.world.clearance import signed_distance

    scn = load_scenario(SCENARIOS_DIR / "obstacle-shapes.toml", model="point-mass", overrides={"duration_s": 30.0})
    result = run_scenario(scn)
    pos = result.vehicle.uav_position_m
    fixed = [t for t in result.obstacles if not t.moving and t.present.all()]
    assert len(fixed) >= 4 and len({t.geometry.shape for t in fixed}) >= 4
    for track in fixed:
        rel = pos - (track.anchor_m - np.asarray(track.geometry.anchor_m))
        assert np.array_equal(track.clearance_m, signed_distance(track.geometry, rel)), track.name


def test_a_town_needs_a_building():
    with pytest.raises(ValueError, match=r"^a town needs at least one building, got 0$"):
        buildings(seed=1, count=0)
