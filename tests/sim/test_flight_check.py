"""Before a flight: a key that cannot be seen is quoted in the error, and a loiter circle tighter
than the UAV can turn is a one-line warning of run, check and batch naming both radii."""

from __future__ import annotations

import math
from argparse import Namespace

import pytest
from conftest import ROOT

from flowtrack.sim.batch import cli as batch_cli
from flowtrack.sim.scenario.flight_check import min_turn_radius_m, scenario_warnings
from flowtrack.sim.scenario.loader import load_scenario
from flowtrack.sim.scenario.spec import ScenarioError
from flowtrack.sim.tools.cli import main as flowtrack

TOWER = ROOT / "scenarios" / "tower-and-dome.toml"


def _file(tmp_path, text: str):
    p = tmp_path / "f.toml"
    p.write_text(text)
    return p


@pytest.mark.parametrize(
    "key, shown",
    [
        ('" "', '" "'),
        ('""', '""'),
        ('"a.b"', '"a.b"'),
        ('"tab\\there"', '"tab\\there"'),
        ('"h\\u00f6he"', '"h\\u00f6he"'),
        ("plain_key-2", "plain_key-2"),
    ],
)
def test_an_unknown_key_is_quoted_when_it_is_no_bare_key(tmp_path, key, shown):
    text = TOWER.read_text().replace("seed = 3\n", f"seed = 3\n{key} = 1\n", 1)
    with pytest.raises(ScenarioError) as e:
        load_scenario(_file(tmp_path, text))
    assert e.value.message == f"{tmp_path / 'f.toml'}: {shown}: unknown key"


def test_a_nested_odd_key_is_quoted_in_its_path(tmp_path):
    text = TOWER.read_text().replace("[planner]\n", '[planner]\n" " = 2\n', 1)
    with pytest.raises(ScenarioError) as e:
        load_scenario(_file(tmp_path, text))
    assert e.value.message == (
        f'{tmp_path / "f.toml"}: planner." ": not a key of planner kind "lgvf-ifds" '
        "(its own keys: none; and flowtrack's [planner] keys, docs/scenario-format.md)"
    )


def test_the_turn_radius_of_the_issue():
    """c172p at 45 m/s and its 45° bank limit: 45**2 / g = 206 m, above the 150 m circle."""
    assert min_turn_radius_m(45.0, math.radians(45.0)) == pytest.approx(45.0**2 / 9.80665)
    scenario = load_scenario(TOWER, overrides={"uav.speed_mps": 45.0}, model="c172p")
    (w,) = scenario_warnings(scenario)
    assert w == (
        f"{TOWER}: planner.standoff_radius_m 150 m is below the minimum turn radius 206 m of c172p at "
        "uav.speed_mps 45 and its 45° bank limit: the circle cannot be flown as asked"
    )
    assert scenario_warnings(load_scenario(TOWER, model="c172p")) == ()  # 22 m/s: 49 m


def test_run_check_and_batch_warn_in_one_line(tmp_path, capsys):
    """Point-mass (30° bank) at 45 m/s needs 358 m; the file's circle is 150 m."""
    fast = (
        TOWER.read_text()
        .replace('model = "aerosonde"', 'model = "point-mass"')
        .replace("speed_mps = 22.0", "speed_mps = 45.0")
        .replace("duration_s = 240.0", "duration_s = 1.0", 1)
    )
    path = tmp_path / "fast.toml"
    path.write_text(fast)
    expected = (
        f"{path}: planner.standoff_radius_m 150 m is below the minimum turn radius 358 m of point-mass at "
        "uav.speed_mps 45 and its 30° bank limit: the circle cannot be flown as asked"
    )
    flowtrack(["run", str(path), "--no-rrd", "--out", str(tmp_path / "run")])
    assert [x for x in capsys.readouterr().err.splitlines() if "turn radius" in x] == [
        f"flowtrack run: warning: {expected}"
    ]
    flowtrack(["check", str(path)])
    assert [x for x in capsys.readouterr().err.splitlines() if "turn radius" in x] == [
        f"flowtrack check: warning: {expected}"
    ]
    batch_cli.batch_handler(
        Namespace(
            scenarios=[str(path)],
            seeds=2,
            set=None,
            grid=None,
            model=None,
            workers=0,
            dask=None,
            out=str(tmp_path / "b"),
            resume=False,
            runner="test_batch:fake_runner",
            no_progress=True,
        )
    )
    assert [x for x in capsys.readouterr().err.splitlines() if "turn radius" in x] == [
        f"flowtrack batch: warning: {expected}"
    ]
    # At the file's own 22 m/s (86 m) nothing is said.
    flowtrack(
        ["run", str(TOWER), "--model", "point-mass", "--set", "duration_s=1", "--no-rrd", "--out", str(tmp_path / "ok")]
    )
    assert "turn radius" not in capsys.readouterr().err
