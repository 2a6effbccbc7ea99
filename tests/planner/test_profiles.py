"""The planner profiles (planner/profiles.py, key ``profile``): "paper" is the defaults, "tight"
moves its keys' defaults, a key written in the file wins, and an unknown name is refused."""

from __future__ import annotations

import pytest

from flowtrack.planner.config import PLANNER_KEYS, PlannerConfig, profile_defaults
from flowtrack.planner.profiles import PROFILE_KEYS, Profile, profile_doc, profile_of, toml_text
from flowtrack.sim.batch.ablation import MODES
from flowtrack.sim.scenario.loader import load_scenario
from flowtrack.sim.scenario.spec import ScenarioError

FILE = "format = 1\nduration_s = 60.0\n" + (
    '[uav]\nmodel = "point-mass"\nposition_m = [0.0, -500.0, 100.0]\nheading_deg = 0.0\nspeed_mps = 20.0\n'
    "[target]\nposition_m = [0.0, 0.0, 0.0]\nvelocity_mps = [1.0, 0.0, 0.0]\n"
    "[planner]\nstandoff_radius_m = 150.0\nstandoff_height_m = 100.0\n"
)
CIRCLE = {"standoff_radius_m": 150.0, "standoff_height_m": 100.0}


def _load(tmp_path, extra: str = "", **overrides):
    path = tmp_path / "case.toml"
    path.write_text(FILE + extra, encoding="utf-8")
    return path, load_scenario(path, overrides=overrides or None)


def test_paper_is_every_default(tmp_path):
    assert PROFILE_KEYS[Profile.PAPER] == {}
    _, plain = _load(tmp_path)
    _, paper = _load(tmp_path, 'profile = "paper"\n')
    assert plain.planner == paper.planner and plain.planner.tracking.profile is Profile.PAPER
    assert PlannerConfig.from_keys(CIRCLE, profile="paper") == PlannerConfig.from_keys(CIRCLE)


def test_tight_sets_its_keys_in_the_file_and_by_set(tmp_path):
    keys = PROFILE_KEYS[Profile.TIGHT]
    assert keys and set(keys) <= set(PLANNER_KEYS)
    _, in_file = _load(tmp_path, 'profile = "tight"\n')
    _, by_set = _load(tmp_path, **{"planner.profile": "tight"})
    assert in_file.planner == by_set.planner
    for name, value in keys.items():
        assert in_file.planner.key_value(name) == value
        assert value != PLANNER_KEYS[name].toml_default()  # a profile key that moves nothing is a mistake
    assert in_file.planner == PlannerConfig.from_keys(CIRCLE, profile="tight", fix_noise_m=5.0)


def test_a_key_in_the_file_wins_over_its_profile(tmp_path):
    _, s = _load(tmp_path, 'profile = "tight"\navoid_shell_m = 7.5\n')
    assert s.planner.optimiser.avoid_shell_m == 7.5
    assert s.planner.guard.roll_s == PROFILE_KEYS[Profile.TIGHT]["turn_guard_roll_s"]
    _, s = _load(tmp_path, **{"planner.profile": "tight", "planner.turn_guard_roll_s": 0.0})
    assert s.planner.guard.roll_s == 0.0
    assert s.planner.optimiser.avoid_shell_m == PROFILE_KEYS[Profile.TIGHT]["avoid_shell_m"]


def test_with_keys_of_a_profile_resets_the_others_keys():
    tight = PlannerConfig.from_keys(CIRCLE, profile="tight")
    assert tight.with_keys(profile="paper") == PlannerConfig.from_keys(CIRCLE)
    assert profile_defaults("paper") == {k: PLANNER_KEYS[k].toml_default() for k in PROFILE_KEYS[Profile.TIGHT]}


def test_an_unknown_profile_names_the_file_and_the_key(tmp_path):
    path = tmp_path / "case.toml"
    with pytest.raises(ScenarioError) as exc:
        _load(tmp_path, 'profile = "tite"\n')
    assert exc.value.message == f"{path}: planner.profile: must be one of 'paper', 'tight', got \"tite\""
    with pytest.raises(ScenarioError, match="planner.profile: must be one of"):
        _load(tmp_path, **{"planner.profile": 3})
    with pytest.raises(ValueError, match=r"unknown planner profile 'tite' \(known: 'paper', 'tight'\)"):
        profile_of("tite")


def test_every_profile_value_is_a_valid_key_value(tmp_path):
    """Written into the file, each profile's values pass the loader's range rules (a profile's own
    values are defaults, which the loader does not check again)."""
    for keys in PROFILE_KEYS.values():
        _, s = _load(tmp_path, "".join(f"{k} = {toml_text(v)}\n" for k, v in keys.items()))
        assert all(s.planner.key_value(k) == v for k, v in keys.items())


def test_the_doc_and_the_ablation_name_the_profile():
    doc = profile_doc()
    for name, value in PROFILE_KEYS[Profile.TIGHT].items():
        assert f"`{name} = {toml_text(value)}`" in doc
    assert ("planner.profile", "tight") in MODES["tight"].sets
