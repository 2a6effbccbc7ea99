"""The planner's configuration (flowtrack.planner.config): its blocks and their metadata, the
scenario loader that validates from it, the generated docs table a test keeps equal to the code,
and the kernel records derived from it."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from conftest import ROOT

from flowtrack.planner import PlannerConfig
from flowtrack.planner.config import BLOCKS, PLANNER_KEYS, AvoidanceConfig, key_fields
from flowtrack.planner.config_table import BEGIN, END, replace_table, table
from flowtrack.planner.types import Avoidance, UavLimits
from flowtrack.sim.scenario.loader import load_scenario
from flowtrack.sim.scenario.spec import ScenarioError
from flowtrack.sim.tools.config_cli import config_command

FORMAT = ROOT / "docs" / "scenario-format.md"
LIMITS = UavLimits(20.0, math.radians(30.0), math.radians(15.0), math.radians(12.0), 20.0, 3000.0)

SCENARIO = """format = 1
name = "config"
duration_s = 10.0
[uav]
model = "point-mass"
position_m = [0.0, -300.0, 100.0]
heading_deg = 90.0
speed_mps = 20.0
[target]
position_m = [0.0, 0.0, 0.0]
velocity_mps = [0.0, 0.0, 0.0]
[planner]
standoff_radius_m = 150.0
standoff_height_m = 100.0
"""


@pytest.fixture
def scenario(tmp_path):
    path = tmp_path / "config.toml"
    path.write_text(SCENARIO, encoding="utf-8")
    return path


def error_of(path, **overrides) -> str:
    with pytest.raises(ScenarioError) as info:
        load_scenario(path, overrides=overrides)
    return str(info.value)


# ----------------------------------------------------------------------------------------------
# The blocks and their metadata


def test_every_field_is_in_one_block_with_its_metadata():
    assert [f.name for f in dataclasses.fields(PlannerConfig)] == list(BLOCKS)
    paths = [kf.path for kf in key_fields()]
    assert len(paths) == len(set(paths)) == sum(len(dataclasses.fields(c)) for c in BLOCKS.values())
    names = [kf.key.name for kf in key_fields() if kf.key.name]
    assert len(names) == len(set(names)) == len(PLANNER_KEYS)
    for kf in key_fields():
        k = kf.key
        assert k.doc and "|" not in k.doc and "\n" not in k.doc, kf.path
        assert k.kind in ("number", "integer", "boolean", "choice"), kf.path
        if k.kind == "integer":  # the loader's integer reader takes inclusive integer bounds only
            assert k.gt is None and k.lt is None and all(isinstance(b, int) for b in (k.ge, k.le)), kf.path
        if k.kind == "choice":
            assert isinstance(kf.default, k.choices), kf.path
        if k.name is None:
            assert k.source, kf.path
    required = {n for n, kf in PLANNER_KEYS.items() if kf.key.required}
    assert required == {"standoff_radius_m", "standoff_height_m"}


def test_blocks_are_frozen():
    cfg = PlannerConfig.from_keys(standoff_radius_m=150.0, standoff_height_m=100.0)
    with pytest.raises(dataclasses.FrozenInstanceError):
        cfg.avoidance.rho0 = 2.0
    with pytest.raises(AttributeError):  # slots: no stray attributes
        object.__setattr__(cfg.avoidance, "rho00", 2.0)


@pytest.mark.parametrize("name", list(PLANNER_KEYS))
def test_each_key_round_trips_through_its_field(name):
    kf = PLANNER_KEYS[name]
    base = PlannerConfig.from_keys(standoff_radius_m=150.0, standoff_height_m=100.0)
    value = kf.toml_default() if not kf.key.required else 7.5
    changed = base.with_keys({name: value})
    assert changed.key_value(name) == value
    assert getattr(getattr(changed, kf.block), kf.field) == kf.field_value(value)


def test_the_flat_fields_are_gone():
    cfg = PlannerConfig.from_keys(standoff_radius_m=150.0, standoff_height_m=100.0)
    for old in ("rho0", "optimize", "standoff_radius_m", "turn_guard", "horizon_step_s"):
        with pytest.raises(AttributeError):
            getattr(cfg, old)
    assert isinstance(cfg.avoidance, AvoidanceConfig)  # "avoidance" is a block, not the law


def test_degrees_keys_hold_radians():
    cfg = PlannerConfig.from_keys(standoff_radius_m=150.0, standoff_height_m=100.0, theta_deg=90.0)
    assert cfg.avoidance.theta_rad == math.radians(90.0) and cfg.key_value("theta_deg") == 90.0
    with pytest.raises(KeyError, match="'theta_rad' is not a planner key"):
        cfg.with_keys(theta_rad=1.0)


# ----------------------------------------------------------------------------------------------
# The loader validates from the metadata


def test_bundled_scenarios_load_unchanged():
    files = sorted((ROOT / "scenarios").glob("*.toml"))
    assert len(files) >= 10
    for path in files:
        assert isinstance(load_scenario(path).planner, PlannerConfig)


def test_defaults_are_the_metadata_defaults(scenario):
    cfg = load_scenario(scenario).planner
    for name, kf in PLANNER_KEYS.items():
        if not kf.key.required:
            assert getattr(getattr(cfg, kf.block), kf.field) == kf.default, name


def _outside(kf):
    """A value just outside each bound of a numeric key, with the loader's message for it."""
    k, is_int = kf.key, kf.key.kind == "integer"
    step = 1 if is_int else 0.5
    out = []
    if k.gt is not None:
        out.append((k.gt, f"must be > {k.gt:g}, got {k.gt:g}"))
    if k.ge is not None:
        v = k.ge - step
        out.append((v, f"must be >= {k.ge}, got {v}" if is_int else f"must be >= {k.ge:g}, got {v:g}"))
    if k.le is not None:
        v = k.le + step if is_int else k.le * 2.0
        out.append((v, f"must be <= {k.le}, got {v}" if is_int else f"must be <= {k.le:g}, got {v:g}"))
    return out


NUMERIC = [
    (name, v, msg)
    for name, kf in PLANNER_KEYS.items()
    if kf.key.kind in ("number", "integer")
    for v, msg in _outside(kf)
]


def test_every_numeric_key_has_a_range():
    assert {n for n, _, _ in NUMERIC} == {n for n, kf in PLANNER_KEYS.items() if kf.key.kind in ("number", "integer")}


@pytest.mark.parametrize("name, value, message", NUMERIC)
def test_out_of_range_is_one_line_naming_the_key(scenario, name, value, message):
    assert error_of(scenario, **{f"planner.{name}": value}) == f"{scenario}: planner.{name}: {message}"


@pytest.mark.parametrize("name", [n for n, kf in PLANNER_KEYS.items() if kf.key.kind == "choice"])
def test_a_choice_names_its_values(scenario, name):
    allowed = ", ".join(repr(m.value) for m in PLANNER_KEYS[name].key.choices)
    assert (
        error_of(scenario, **{f"planner.{name}": "nope"})
        == f'{scenario}: planner.{name}: must be one of {allowed}, got "nope"'
    )


@pytest.mark.parametrize("name", [n for n, kf in PLANNER_KEYS.items() if kf.key.kind in ("boolean", "integer")])
def test_types_are_checked(scenario, name):
    kind = PLANNER_KEYS[name].key.kind
    want = "must be true or false, got a string" if kind == "boolean" else "must be an integer, got a number"
    value = "yes" if kind == "boolean" else 2.5
    assert error_of(scenario, **{f"planner.{name}": value}) == f"{scenario}: planner.{name}: {want}"


def test_a_key_below_the_key_it_must_reach(scenario):
    assert (
        error_of(scenario, **{"planner.horizon_min_steps": 40})
        == f"{scenario}: planner.horizon_max_steps: must be >= horizon_min_steps (40), got 30"
    )


def test_set_reaches_the_field(scenario):
    s = load_scenario(
        scenario,
        overrides={
            "planner.rho0": 2.5,
            "planner.theta_deg": -90,
            "planner.avoidance": "none",
            "planner.optimize": False,
        },
    )
    assert s.planner.avoidance.rho0 == 2.5 and s.planner.avoidance.theta_rad == math.radians(-90.0)
    assert s.planner.avoidance.law is Avoidance.NONE and s.planner.optimiser.enabled is False


def test_a_grid_over_a_key_loads_each_value(scenario):
    from flowtrack.sim.batch.plan import plan_batch
    from flowtrack.sim.scenario.overrides import parse_grid

    plan = plan_batch([scenario], seeds=1, sets=[], grid=[parse_grid("planner.optimizer_screen_seeds=0,4,8")])
    seeds = [load_scenario(scenario, overrides=dict(s.overrides)).planner.optimiser.screen_seeds for s in plan.specs]
    assert seeds == [0, 4, 8]
    bad = plan_batch([scenario], seeds=1, sets=[], grid=[parse_grid("planner.optimizer_screen_seeds=-1")])
    assert (
        error_of(scenario, **dict(bad.specs[0].overrides))
        == f"{scenario}: planner.optimizer_screen_seeds: must be >= 0, got -1"
    )


def test_an_unknown_key_suggests_the_known_one(scenario):
    assert (
        error_of(scenario, **{"planner.optimizer_perod_s": 1.0})
        == f"{scenario}: planner.optimizer_perod_s: unknown key; did you mean 'optimizer_period_s'?"
    )


# ----------------------------------------------------------------------------------------------
# The generated table


def test_the_docs_table_is_the_codes():
    text = FORMAT.read_text(encoding="utf-8")
    assert BEGIN in text and END in text
    assert replace_table(text, table()) == text
    assert config_command(check=str(FORMAT)) == 0


def test_the_check_fails_on_a_planted_difference(tmp_path, capsys):
    text = FORMAT.read_text(encoding="utf-8")
    row = next(line for line in text.splitlines() if line.startswith("| `rho0` |"))
    planted = tmp_path / "planted.md"
    planted.write_text(text.replace(row, row.replace("| `1` |", "| `2` |")), encoding="utf-8")
    assert config_command(check=str(planted)) == 1
    assert "line" in capsys.readouterr().err
    assert config_command(write=str(planted)) == 0 and planted.read_text(encoding="utf-8") == text
    planted.write_text("no markers here\n", encoding="utf-8")
    assert config_command(check=str(planted)) == 2


def test_the_check_fails_when_the_code_changes(monkeypatch):
    text = FORMAT.read_text(encoding="utf-8")
    kf = PLANNER_KEYS["sigma0"]
    monkeypatch.setitem(PLANNER_KEYS, "sigma0", dataclasses.replace(kf, default=2.0))
    assert replace_table(text, table()) != text


def test_every_key_is_a_row_of_the_table():
    from flowtrack.planner.registry import builtin_kinds, resolve

    lines = table().splitlines()
    first = lines[2 : lines.index("")]  # the [planner] table: kind, then every block's keys
    assert [r.split(" | ")[0].strip("| `") for r in first] == ["kind", *PLANNER_KEYS]
    own = [r.split(" | ")[0].strip("| `") for r in lines[lines.index("") :] if r.startswith("| `")]
    assert own == [name for kind in builtin_kinds() for name in resolve(kind).keys]


# ----------------------------------------------------------------------------------------------
# Kernel records


def test_records_are_what_the_kernels_take():
    cfg = PlannerConfig.from_keys(
        standoff_radius_m=150.0,
        standoff_height_m=90.0,
        orbit="cw",
        lgvf_mode="2d",
        horizon_step_s=0.25,
        weight_smooth=0.5,
    )
    r = cfg.records(LIMITS)
    assert r.gamma_c == math.radians(12.0) and r.tan_gc == math.tan(math.radians(12.0))
    assert r.orbit_sign == -1.0
    assert r.lgvf == (150.0, 90.0, 40.0, r.tan_gc, -1.0, 1)
    assert r.step == (
        20.0,
        0.25,
        LIMITS.max_turn_rate_rad_s * 0.25,
        math.radians(15.0),
        math.radians(12.0),
        20.0,
        3000.0,
    )
    assert r.weights == (10.0, 10.0, 10.0, 0.5, math.radians(15.0) + math.radians(12.0))


# ----------------------------------------------------------------------------------------------
# The tunables that became keys are read from the configuration, not from the module constants


def _course_rate(cfg, monkeypatch=None):
    from flowtrack.planner.lgvf_ifds import LgvfIfdsPlanner
    from flowtrack.planner.types import Fix, UavState

    planner = LgvfIfdsPlanner(cfg, LIMITS, [])
    uav = UavState(0.0, (300.0, 40.0, 100.0), (0.0, 20.0, 0.0), 20.0, math.pi / 2, 0.0)
    planner.update(0.0, uav, Fix(0.0, (0.0, 0.0, 0.0)), {})
    return planner.update(0.5, uav, Fix(0.5, (1.0, 0.0, 0.0)), {}).course_rate_rad_s


def test_the_feedforward_step_is_the_keys(monkeypatch):
    from flowtrack.planner import lgvf_ifds

    base = PlannerConfig.from_keys(standoff_radius_m=150.0, standoff_height_m=100.0)
    default = _course_rate(base)
    assert _course_rate(base.with_keys(feedforward_step_s=0.5)) == default
    assert _course_rate(base.with_keys(feedforward_step_s=3.0)) != default
    monkeypatch.setattr(lgvf_ifds, "FEEDFORWARD_STEP_S", 3.0)  # the module's copy of the default is not read
    assert _course_rate(base) == default


def test_the_escape_lead_is_the_keys(monkeypatch):
    from flowtrack.planner import lgvf_ifds
    from flowtrack.planner.lgvf_ifds import LgvfIfdsPlanner
    from flowtrack.planner.types import EscapeTurn, UavState

    monkeypatch.setattr(lgvf_ifds, "ESCAPE_LEAD_RAD", 1.0)
    uav = UavState(0.0, (300.0, 40.0, 100.0), (0.0, 20.0, 0.0), 20.0, 0.25, 0.0)
    for lead_deg in (45.0, 30.0):
        cfg = PlannerConfig.from_keys(standoff_radius_m=150.0, standoff_height_m=100.0, escape_lead_deg=lead_deg)
        g = LgvfIfdsPlanner(cfg, LIMITS, [])._guidance(
            0.0, uav, np.array([20.0, 0.0, 0.0]), 0.0, None, EscapeTurn.RIGHT
        )
        assert g.course_rad == pytest.approx(0.25 - math.radians(lead_deg), abs=1e-12)


def test_the_screen_rule_reads_the_optimiser_keys(monkeypatch):
    from flowtrack.planner.optimize import search

    def fits(cfg, budget_rollouts):
        return search.fixed_points_fit(1, budget_rollouts, 16, cfg.optimiser)

    base = PlannerConfig.from_keys(standoff_radius_m=150.0, standoff_height_m=100.0)
    # 2 + 32 screened + 32 fixed points + 16 x (2 + 1) swarm + 10 compass directions = 124 rollouts
    assert fits(base, 83) and not fits(base, 82)  # 124 <= 1.5 x 83
    strict = base.with_keys(optimizer_fixed_points_fit=1.0)
    assert fits(strict, 124) and not fits(strict, 123)
    lean = base.with_keys(optimizer_screen_samples=0, pso_min_iterations=1)  # 76 rollouts
    assert fits(lean, 51) and not fits(lean, 50)
    for name in ("SCREEN_SAMPLES", "MIN_PSO_ITERATIONS", "FIXED_POINTS_FIT"):
        monkeypatch.setattr(search, name, 10**6)  # the module's copies of the defaults are not read
    assert fits(base, 83) and not fits(base, 82)


def test_records_are_what_the_optimiser_builds():
    from flowtrack.planner.optimize.optimizer import RecedingHorizonOptimizer

    cfg = PlannerConfig.from_keys(
        standoff_radius_m=150.0,
        standoff_height_m=90.0,
        orbit="cw",
        lgvf_mode="2d",
        horizon_step_s=0.25,
        weight_smooth=0.5,
    )
    opt, r = RecedingHorizonOptimizer(cfg, LIMITS), cfg.records(LIMITS)
    assert (opt.lgvf, opt.step_limits, opt.weights) == (r.lgvf, r.step, r.weights)


@pytest.mark.parametrize(
    "path, flat",
    [
        ("planner.avoidance.rho0", "planner.rho0"),
        ("planner.optimiser.period_s", "planner.optimizer_period_s"),
        ("planner.guard.enabled", "planner.turn_guard"),
    ],
)
def test_a_block_path_names_the_flat_key(scenario, path, flat):
    block = path.split(".")[1]
    assert error_of(scenario, **{path: 1.0}) == (
        f"{scenario}: {path}: the [planner] keys are flat ({block} is a "
        f"block of the code, not of the file): write {flat}"
    )


def test_a_block_table_in_the_file_names_the_flat_key(tmp_path):
    path = tmp_path / "blocks.toml"
    path.write_text(SCENARIO + '\n[planner.tracking]\norbit = "cw"\n', encoding="utf-8")
    assert error_of(path) == (
        f"{path}: planner.tracking.orbit: the [planner] keys are flat (tracking is a block "
        f"of the code, not of the file): write planner.orbit"
    )


def test_a_choice_key_without_its_choices_cannot_be_tabled():
    from flowtrack.planner.config_keys import Key
    from flowtrack.planner.config_table import type_text

    with pytest.raises(ValueError, match=r"^key orbit: a choice without its Enum of choices$"):
        type_text(Key("orbit", "choice", "", "the loiter's direction"))
