"""Scenario families: generated files load, draws are reproducible, and the fairness rules hold."""

import json
import math

import numpy as np
import pytest

from flowtrack.sim.scenario.fairness import TURN_RADIUS_M, broken_rule
from flowtrack.sim.scenario.generate import FAMILIES, SAFETY_MARGIN_M, generate, generate_one
from flowtrack.sim.scenario.loader import load_scenario, parse_scenario
from flowtrack.sim.scenario.toml_writer import to_toml
from flowtrack.sim.tools.cli import main
from flowtrack.sim.world.clearance import signed_distance

#: Draws per family checked by the fairness test (kept small: each draw runs the rules).
DRAWS_PER_FAMILY = 20


@pytest.fixture(scope="module")
def generated(tmp_path_factory):
    out = tmp_path_factory.mktemp("gen")
    files = {f: generate(f, DRAWS_PER_FAMILY, 3, out).files for f in FAMILIES}
    return out, files


def test_every_family_writes_files_that_the_loader_accepts(generated):
    out, files = generated
    for family, paths in files.items():
        assert len(paths) == DRAWS_PER_FAMILY
        for p in paths:
            s = load_scenario(p)
            assert s.name == p.stem and s.name.startswith(family)
            assert s.expect.collisions == 0 and s.uav.model == "aerosonde"
    summary = json.loads((out / "generate.json").read_text())
    assert set(summary) == set(FAMILIES)
    for fam, entry in summary.items():
        assert entry["drawn"] >= DRAWS_PER_FAMILY and 0.0 <= entry["rejected_share"] < 1.0


def test_same_family_seed_index_gives_the_same_file(tmp_path):
    a, _, _ = generate_one("popups", 5, 2)
    b, _, _ = generate_one("popups", 5, 2)
    c, _, _ = generate_one("popups", 5, 3)
    assert to_toml(a) == to_toml(b) and to_toml(a) != to_toml(c)
    # and independently of what else was generated before it
    generate("popups", 2, 5, tmp_path)
    assert (tmp_path / "popups-s5-0001.toml").read_text() != ""
    assert to_toml(generate_one("popups", 5, 1)[0]) == (tmp_path / "popups-s5-0001.toml").read_text()


def test_fairness_rules_hold_on_the_written_files(generated):
    """Re-checked from the files on disk, and two rules measured again independently."""
    _, files = generated
    for paths in files.values():
        for p in paths:
            s = load_scenario(p)
            assert broken_rule(s) is None, p.name
            start = np.asarray(s.uav.position_m, float)[None, :]
            for o in s.obstacles:
                if o.appear_s is None and not o.moving:
                    assert signed_distance(o.geometry, start)[0] >= SAFETY_MARGIN_M + 2 * TURN_RADIUS_M
            for o in s.obstacles:
                if o.appear_s is not None:
                    assert o.appear_s >= 10.0
                if o.moving:
                    assert o.speed_mps <= 0.5 * s.uav.speed_mps


def _raw(obstacles, **uav):
    return {
        "format": 1,
        "name": "x",
        "duration_s": 60.0,
        "uav": {
            "model": "point-mass",
            "position_m": [-800.0, 0.0, 100.0],
            "heading_deg": 90.0,
            "speed_mps": 20.0,
            **uav,
        },
        "target": {"position_m": [0.0, 0.0, 0.0], "velocity_mps": [0.0, 0.0, 0.0]},
        "obstacles": obstacles,
        "planner": {"standoff_radius_m": 150.0, "standoff_height_m": 100.0},
    }


@pytest.mark.parametrize(
    "obstacles, rule",
    [
        ([{"name": "a", "shape": "sphere", "center_m": [-760.0, 0.0, 100.0], "radius_m": 20.0}], "start"),
        (
            [
                {"name": "a", "shape": "cylinder", "base_m": [300.0, 300.0, 0.0], "radius_m": 30.0, "height_m": 100.0},
                {"name": "b", "shape": "cylinder", "base_m": [380.0, 300.0, 0.0], "radius_m": 30.0, "height_m": 100.0},
            ],
            "gaps",
        ),
        (
            [{"name": "a", "shape": "cylinder", "base_m": [0.0, 0.0, 0.0], "radius_m": 200.0, "height_m": 300.0}],
            "target",
        ),
        (
            [
                {"name": "a", "shape": "box", "base_m": [150.0, 0.0, 0.0], "size_m": [80.0, 400.0, 300.0]},
                {"name": "b", "shape": "box", "base_m": [-150.0, 0.0, 0.0], "size_m": [80.0, 400.0, 300.0]},
            ],
            "circle",
        ),
        (
            [{"name": "a", "shape": "sphere", "center_m": [-400.0, 0.0, 100.0], "radius_m": 40.0, "appear_s": 15.0}],
            "popup",
        ),
        (
            [
                {
                    "name": "a",
                    "shape": "sphere",
                    "center_m": [400.0, 400.0, 100.0],
                    "radius_m": 20.0,
                    "waypoints_m": [[-400.0, -400.0, 100.0]],
                    "speed_mps": 15.0,
                }
            ],
            "threat",
        ),
    ],
)
def test_each_rule_catches_an_unfair_draw(tmp_path, obstacles, rule):
    s = parse_scenario(_raw(obstacles), tmp_path / "x.toml")
    assert broken_rule(s) == rule


def test_a_fair_draw_passes(tmp_path):
    s = parse_scenario(
        _raw([{"name": "a", "shape": "cylinder", "base_m": [400.0, 300.0, 0.0], "radius_m": 30.0, "height_m": 100.0}]),
        tmp_path / "x.toml",
    )
    assert broken_rule(s) is None


def test_cli_lists_families_and_refuses_unknown(capsys, tmp_path):
    assert main(["generate", "--list"]) == 0
    lines = capsys.readouterr().out.strip().splitlines()
    assert [line.split(":")[0] for line in lines] == list(FAMILIES)
    assert main(["generate", "nope", "--out", str(tmp_path)]) == 2
    assert "unknown family" in capsys.readouterr().err
    assert main(["generate", "turning", "--count", "2", "--seed", "1", "--out", str(tmp_path)]) == 0
    assert sorted(p.name for p in tmp_path.glob("turning-*.toml")) == ["turning-s1-0000.toml", "turning-s1-0001.toml"]
    assert not math.isnan(load_scenario(tmp_path / "turning-s1-0001.toml").duration_s)
