"""Planners by name (flowtrack.planner.registry): ``[planner] kind``, the ``flowtrack.planners``
entry points, ``"package.module:Class"``, a kind's own keys, and a planner that fails mid-run.

The user planner package lives in tests/support/user_planner (a ``flowtrack_pursuit`` module and its
dist-info with the entry points ``pursuit`` and ``pursuit-missing``); each test puts that folder
on the Python path.  Messages are compared whole.
"""

from __future__ import annotations

import csv
from pathlib import Path

import pytest

from flowtrack.sim.run.loop import run_scenario
from flowtrack.sim.run.results import Termination
from flowtrack.sim.scenario.loader import load_scenario
from flowtrack.sim.scenario.spec import ScenarioError
from flowtrack.sim.tools.cli import main

USER = Path(__file__).resolve().parents[1] / "support" / "user_planner"
BROKEN = "flowtrack_pursuit.broken"
TOML = """format = 1
duration_s = 3.0
[uav]
model = "point-mass"
position_m = [0.0, -500.0, 100.0]
heading_deg = 0.0
speed_mps = 20.0
[target]
position_m = [0.0, 0.0, 0.0]
velocity_mps = [1.0, 0.0, 0.0]
[planner]
standoff_radius_m = 150.0
standoff_height_m = 100.0
"""


@pytest.fixture
def user_path(monkeypatch):
    monkeypatch.syspath_prepend(str(USER))
    monkeypatch.setenv("PYTHONPATH", str(USER))


@pytest.fixture
def case(tmp_path: Path, user_path) -> Path:
    path = tmp_path / "case.toml"
    path.write_text(TOML)
    return path


def _error(path: Path, **sets) -> str:
    with pytest.raises(ScenarioError) as info:
        load_scenario(path, overrides=sets)
    return str(info.value)


def test_default_kind_is_lgvf_ifds(case):
    s = load_scenario(case)
    assert (s.planner_kind, s.planner_options) == ("lgvf-ifds", None)


def test_entry_point_kind_and_its_own_key(case):
    s = load_scenario(case, overrides={"planner.kind": "pursuit", "planner.pursuit_lead_m": 40.0})
    assert s.planner_kind == "pursuit" and s.planner_options.lead_m == 40.0
    assert load_scenario(case, overrides={"planner.kind": "pursuit"}).planner_options.lead_m == 80.0


@pytest.mark.parametrize(
    "sets, message",
    [
        (
            {"planner.kind": "pursiut"},
            'planner.kind: unknown planner kind "pursiut"; did you mean "pursuit"? (installed: lgvf-ifds, lgvf-apf, '
            'l1-avoid, pursuit, pursuit-missing; or give "package.module:Class")',
        ),
        (
            {"planner.kind": "pursuit-missing"},
            'planner.kind: planner kind "pursuit-missing" (entry point flowtrack_pursuit_missing:Planner): cannot load: '
            "ModuleNotFoundError: No module named 'flowtrack_pursuit_missing'",
        ),
        (
            {"planner.kind": "no_such_pkg.mod:Planner"},
            'planner.kind: planner kind "no_such_pkg.mod:Planner": cannot import no_such_pkg.mod: '
            "ModuleNotFoundError: No module named 'no_such_pkg'",
        ),
        (
            {"planner.kind": f"{BROKEN}:Missing"},
            f"planner.kind: planner kind \"{BROKEN}:Missing\": module {BROKEN} has no attribute 'Missing'",
        ),
        (
            {"planner.kind": f"{BROKEN}:NoUpdate"},
            f'planner.kind: planner kind "{BROKEN}:NoUpdate": {BROKEN}.NoUpdate does not satisfy GuidancePlanner: '
            "it has no update(time_s, uav, target_fix, obstacle_fixes) method",
        ),
        (
            {"planner.kind": "math:sqrt"},
            'planner.kind: planner kind "math:sqrt": sqrt is a builtin_function_or_method, not a class',
        ),
        (
            {"planner.pursuit_lead_m": 10.0},
            'planner.pursuit_lead_m: not a key of planner kind "lgvf-ifds" (its own keys: none; and flowtrack\'s '
            "[planner] keys, docs/scenario-format.md)",
        ),
        ({"planner.kind": "pursuit", "planner.pursuit_lead_m": -1.0}, "planner.pursuit_lead_m: must be >= 0, got -1"),
    ],
)
def test_bad_kinds_and_keys(case, sets, message):
    assert _error(case, **sets) == f"{case}: {message}"


def test_cli_refuses_a_bad_kind_before_any_run(case, tmp_path, capsys):
    code = main(["run", str(case), "--set", "planner.kind=lgvf-ifsd", "--no-rrd", "--out", str(tmp_path / "o")])
    err = capsys.readouterr().err.strip()
    assert code == 2 and not (tmp_path / "o").exists()
    assert err == (
        f'flowtrack: error: {case}: planner.kind: unknown planner kind "lgvf-ifsd"; did you mean '
        '"lgvf-ifds"? (installed: lgvf-ifds, lgvf-apf, l1-avoid, pursuit, pursuit-missing; or give '
        '"package.module:Class")'
    )


@pytest.mark.parametrize(
    "cls, message",
    [
        (
            "Raising",
            "planner flowtrack_pursuit.broken:Raising: raised RuntimeError: lost the target badly at t = 0.2 s",
        ),
        (
            "NotFinite",
            "planner flowtrack_pursuit.broken:NotFinite: Guidance.velocity_mps is not finite: "
            "(nan, 0.0, 0.0) at t = 1 s",
        ),
    ],
)
def test_a_failing_planner_ends_its_run(case, cls, message):
    result = run_scenario(load_scenario(case, overrides={"planner.kind": f"{BROKEN}:{cls}"}))
    assert result.termination is Termination.PLANNER_ERROR and result.termination_message == message
    assert not result.passed and result.vehicle.time_s[-1] == pytest.approx(float(message.split("t = ")[1][:-2]))


def test_batch_goes_on_past_a_failing_planner(case, tmp_path, capsys):
    out = tmp_path / "b"
    main(
        [
            "batch",
            str(case),
            "--grid",
            f"planner.kind={BROKEN}:Raising,pursuit",
            "--workers",
            "0",
            "--out",
            str(out),
            "--no-progress",
        ]
    )
    rows = list(csv.DictReader((out / "results.csv").open()))
    assert [(r["termination"], r["termination_message"]) for r in rows] == [
        ("planner-error", f"planner {BROKEN}:Raising: raised RuntimeError: lost the target badly at t = 0.2 s"),
        ("completed", ""),
    ]


def test_planners_list_names_every_kind(user_path, capsys):
    assert main(["planners", "--list"]) == 2  # the broken entry point is listed, with why
    lines = capsys.readouterr().out.splitlines()
    assert [line.split()[0] for line in lines] == ["lgvf-ifds", "lgvf-apf", "l1-avoid", "pursuit", "pursuit-missing"]
    assert lines[3].startswith("pursuit  (entry point: flowtrack_pursuit:PursuitPlanner; pursuit_lead_m=80.0)")
    assert "cannot be flown" in lines[4]


def test_ablate_accepts_planner_kinds(user_path):
    from flowtrack.sim.batch.ablation import mode_of, select_modes
    from flowtrack.sim.batch.plan import BatchError

    assert select_modes("optimised,pursuit") == ("optimised", "pursuit")
    assert mode_of("pursuit").sets == (("planner.kind", "pursuit"),)
    with pytest.raises(
        BatchError,
        match=r"unknown mode \'pursiut\' \(known: none, fixed, .*; or a planner kind: "
        'unknown planner kind "pursiut"; did you mean "pursuit"',
    ):
        select_modes("pursiut")
