"""Where flowtrack finds scenarios and aircraft: bundled data, the user's folders first, and
the batch refusals of a model list that names nothing and a negative worker count."""

import shutil

import pytest

from flowtrack.sim.scenario import paths
from flowtrack.sim.tools.cli import main
from flowtrack.sim.vehicles import aircraft_data


def test_a_bundled_scenario_is_found_by_name(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)  # not the checkout: names resolve to the package data
    assert paths.resolve_scenario("tower-and-dome") == paths.SCENARIOS_DIR / "tower-and-dome.toml"
    assert paths.resolve_scenario("tower-and-dome.toml") == paths.SCENARIOS_DIR / "tower-and-dome.toml"
    assert paths.resolve_scenario("no-such-scenario") == paths.Path("no-such-scenario")  # the loader says so


def test_the_users_scenario_folder_comes_first(tmp_path, monkeypatch):
    mine = tmp_path / "mine"
    mine.mkdir()
    shutil.copy(paths.SCENARIOS_DIR / "track-road.toml", mine / "tower-and-dome.toml")
    monkeypatch.setenv(paths.SCENARIO_PATH_ENV, str(mine))
    assert paths.resolve_scenario("tower-and-dome") == mine / "tower-and-dome.toml"


def test_the_users_aircraft_folder_comes_first(tmp_path, monkeypatch):
    mine = tmp_path / "planes" / "aerosonde"
    mine.mkdir(parents=True)
    (mine / "autopilot.toml").write_text((paths.AIRCRAFT_DIR / "aerosonde" / "autopilot.toml").read_text())
    monkeypatch.setenv(paths.AIRCRAFT_PATH_ENV, str(tmp_path / "planes"))
    assert aircraft_data.autopilot_file("aerosonde") == mine / "autopilot.toml"
    assert aircraft_data.autopilot_file("c172p") == paths.AIRCRAFT_DIR / "c172p" / "autopilot.toml"  # falls back


def test_the_cli_path_options_set_the_environment(tmp_path, monkeypatch, capsys):
    monkeypatch.delenv(paths.SCENARIO_PATH_ENV, raising=False)
    mine = tmp_path / "mine"
    mine.mkdir()
    (mine / "bad.toml").write_text("format = 1\n")
    assert main(["--scenario-path", str(mine), "check", "bad"]) == 2
    assert f"{mine / 'bad.toml'}: duration_s: required key is missing" in capsys.readouterr().err


@pytest.mark.parametrize(
    "args, message",
    [
        (["--model", ","], "flowtrack batch: error: --model ',': names no model (give M or M1,M2,...)"),
        (
            ["--workers", "-1"],
            "flowtrack batch: error: --workers must be >= 0 (0 runs serially in this process), got -1",
        ),
    ],
)
def test_batch_refuses_before_any_run(tmp_path, capsys, args, message):
    out = tmp_path / "out"
    assert main(["batch", str(paths.SCENARIOS_DIR / "track-road.toml"), "--out", str(out), *args]) == 2
    assert message in capsys.readouterr().err
    assert not out.exists()
