"""flowtrack shrink: delta debugging of a failing scenario, the --until condition, bad input."""

from __future__ import annotations

import json
import tomllib
from pathlib import Path

import pytest

from flowtrack.sim.run.loop import run_scenario
from flowtrack.sim.run.results import Metrics
from flowtrack.sim.scenario.loader import load_scenario
from flowtrack.sim.search.shrink import ddmin
from flowtrack.sim.search.until import UntilError, parse_until
from flowtrack.sim.tools.cli import main

# A tower on the inbound path that fixed, weak coefficients without the turn guard fly into (the
# bundled turn-guard-tower with planner.turn_guard = false), among 20 spheres far off the path,
# in a light wind.
HEAD = """\
format = 1
name = "planted"
duration_s = {duration_s}
seed = 5

[uav]
model = "point-mass"
position_m = [-1000.0, 5.0, 100.0]
heading_deg = 90.0
speed_mps = 20.0

[target]
position_m = [500.0, 0.0, 0.0]
velocity_mps = [0.0, 0.0, 0.0]

[sensor]
rate_hz = 5.0
position_noise_m = 1.0

[planner]
standoff_radius_m = 150.0
standoff_height_m = 100.0
optimize = false
rho0 = 0.05
sigma0 = 0.0
turn_guard = {turn_guard}

[environment]
wind_mps = [2.0, 1.0, 0.0]
turbulence = "light"

[expect]
collisions = 0
"""
TOWER = '\n[[obstacles]]\nname = "tower"\nshape = "cylinder"\nbase_m = [-450.0, -104.0, 0.0]\nradius_m = 30.0\nheight_m = 300.0\n'


def planted(d: Path, turn_guard: bool = False, duration_s: float = 32.0) -> Path:
    text = HEAD.format(duration_s=duration_s, turn_guard=str(turn_guard).lower())
    for k in range(20):
        side = 1.0 if k < 10 else -1.0
        if k == 13:  # the cause sits among the distractors, not first
            text += TOWER
        text += (
            f'\n[[obstacles]]\nname = "distractor-{k}"\nshape = "sphere"\n'
            f"center_m = [{-1200.0 + 180.0 * (k % 10):.1f}, {side * 900.0 + 37.3 * (k % 10):.1f}, 60.0]\n"
            f"radius_m = 25.0\n"
        )
    path = d / "planted.toml"
    path.write_text(text)
    return path


def test_a_planted_failure_with_20_distractors_shrinks_to_the_one_obstacle_that_causes_it(tmp_path, capsys):
    src = planted(tmp_path)
    assert main(["shrink", str(src), "--until", "collisions > 0", "--out", str(tmp_path / "out")]) == 0
    minimal = tmp_path / "out" / "planted-min.toml"
    raw = tomllib.loads(minimal.read_text())
    assert [o["name"] for o in raw["obstacles"]] == ["tower"]
    assert raw["duration_s"] < 32.0 and raw["uav"]["model"] == "point-mass" and raw["seed"] == 5
    assert raw.get("environment", {}).get("turbulence", "none") == "none"  # light turbulence is not needed
    # The minimal file fails as the input did, flown alone.
    assert run_scenario(load_scenario(minimal)).metrics.collisions > 0
    steps = json.loads((tmp_path / "out" / "steps.json").read_text())
    assert steps[0]["action"] == "the input as given" and steps[0]["still_fails"]
    assert any(s["action"] == "obstacles: remove all 21" and not s["still_fails"] for s in steps)
    assert sum(1 for s in steps if s["action"].startswith("obstacles:")) <= 14  # delta debugging, not 21 one by one
    assert "| flight | pass | tried | still fails |" in (tmp_path / "out" / "steps.md").read_text()
    assert "obstacles 21 -> 1" in capsys.readouterr().out


def test_an_input_that_does_not_fail_is_exit_1_saying_so(tmp_path, capsys):
    src = planted(tmp_path, turn_guard=True)
    assert main(["shrink", str(src), "--until", "collisions > 0", "--out", str(tmp_path / "out")]) == 1
    err = capsys.readouterr().err.strip().splitlines()[-1]
    assert err == (
        f'flowtrack shrink: {src} does not fail: --until "collisions > 0" is false (collisions 0); nothing to shrink'
    )
    assert not (tmp_path / "out").exists()


@pytest.mark.parametrize(
    "until, message",
    [
        ("collisions >> 0", "cannot read 'collisions >> 0'"),
        ("speed > 3", "'speed' is not a metric"),
        ("", "empty"),
        ("collisions > 0 and", "cannot read"),
    ],
)
def test_an_until_that_does_not_parse_is_one_line_exit_2(tmp_path, capsys, until, message):
    src = planted(tmp_path)
    assert main(["shrink", str(src), "--until", until, "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("flowtrack shrink: error: --until") and message in err


def test_a_file_the_loader_refuses_is_exit_2(tmp_path, capsys):
    bad = tmp_path / "bad.toml"
    bad.write_text(planted(tmp_path).read_text().replace("speed_mps = 20.0", "speed_mps = -1.0"))
    assert main(["shrink", str(bad), "--until", "collisions > 0", "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "uav.speed_mps" in err


class _R:
    def __init__(self, passed: bool, **m):
        self.passed = passed
        base = dict(
            collisions=0,
            min_clearance_m=None,
            min_clearance_by_obstacle_m={},
            standoff_error_rms_m=None,
            standoff_error_max_m=None,
            height_error_rms_m=None,
            settle_time_s=None,
            path_length_m=0.0,
            target_estimate_rmse_m=None,
            planner_ms_mean=0.0,
            planner_ms_max=0.0,
            sim_time_s=0.0,
            wall_time_s=0.0,
            real_time_factor=1.0,
        )
        self.metrics = Metrics(**{**base, **m})


def test_until_reads_metrics_and_binds_and_tighter_than_or():
    u = parse_until("collisions > 0 or min_clearance_m < 5 and standoff_error_rms_m >= 10")
    assert u.holds(_R(True, collisions=1))
    assert u.holds(_R(True, min_clearance_m=4.0, standoff_error_rms_m=10.0))
    assert not u.holds(_R(True, min_clearance_m=4.0, standoff_error_rms_m=9.9))
    assert not u.holds(_R(True, min_clearance_m=None, standoff_error_rms_m=50.0))  # no value: does not show it
    assert parse_until("failed").holds(_R(False)) and not parse_until("failed").holds(_R(True))
    with pytest.raises(UntilError):
        parse_until("collisions > zero")


def test_ddmin_finds_a_one_minimal_subset():
    calls = []

    def fails(keep):
        calls.append(list(keep))
        return {3, 17} <= set(keep)

    assert ddmin(list(range(21)), fails) == [3, 17]
    assert len(calls) < 60
    assert ddmin(list(range(21)), lambda keep: 9 in keep) == [9]
