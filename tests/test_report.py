"""flowtrack report: summary numbers, plots, worst runs and their re-run commands."""

from __future__ import annotations

import json
import shlex
from argparse import Namespace

import numpy as np
import pytest

from flowtrack.sim.batch import report
from flowtrack.sim.batch.engines import run_batch
from flowtrack.sim.batch.plan import plan_batch
from flowtrack.sim.batch.rows import read_rows
from flowtrack.sim.overrides import parse_grid, parse_override
from flowtrack.sim.results import Termination
from test_batch import fake_runner, write_scenario

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


@pytest.fixture(scope="module")
def batch_dir(tmp_path_factory):
    d = tmp_path_factory.mktemp("report")
    scen = d / "scen"
    scen.mkdir()
    write_scenario(scen, "alpha", seed=3)
    write_scenario(scen, "beta", seed=7, min_clearance_m=9.0)
    write_scenario(scen, "boom", seed=1)
    plan = plan_batch(
        [scen], seeds=4, sets=[("planner.orbit", "cw")],
        grid=[parse_grid("planner.rho0=0.5,2.0"), parse_grid("planner.optimize=true,false")],
    )
    run_batch(plan, d / "out", workers=0, runner=fake_runner, progress=False)
    return d / "out"


def test_report_files_and_plots(batch_dir):
    assert report.report_handler(Namespace(dir=str(batch_dir), no_html=False)) == 0
    for name in ("clearance.png", "standoff_error.png", "grid-planner.rho0.png", "grid-planner.optimize.png"):
        assert (batch_dir / name).read_bytes()[:8] == PNG_MAGIC, name
    md = (batch_dir / "report.md").read_text()
    for name in ("clearance.png", "standoff_error.png", "grid-planner.rho0.png"):
        assert f"]({name})" in md
    assert "<table>" in (batch_dir / "report.html").read_text()


def test_pass_rates_and_percentiles_match_the_csv(batch_dir):
    report.build_report(batch_dir)
    md = (batch_dir / "report.md").read_text()
    rows = read_rows(batch_dir / "results.csv")
    n_pass = sum(r.passed for r in rows)
    assert f"{len(rows)} of {len(rows)} runs done; {n_pass} passed" in md
    alpha = [r for r in rows if r.scenario == "alpha"]
    a_pass = sum(r.passed for r in alpha)
    assert f"| alpha | point-mass | {len(alpha)} | {a_pass} | {100 * a_pass / len(alpha):.1f} % |" in md
    clear = np.array([r.min_clearance_m for r in alpha])
    expected = report.percentile_row(clear)
    assert expected[2] == f"{np.percentile(clear, 5):.4g}"
    assert "| min_clearance_m | " + " | ".join(expected) + " |" in md
    assert "| boom | point-mass | 16 | 0 | 0.0 % | 16 |" in md  # every boom run raised


def test_worst_runs_come_first_with_commands_that_rerun_them(batch_dir):
    rows = read_rows(batch_dir / "results.csv")
    worst = sorted(rows, key=report.badness)
    assert worst[0].termination is Termination.ERROR  # errors rank first
    completed = [r for r in worst if r.completed]
    failing = [r for r in completed if r.expect_failed]
    assert completed[: len(failing)] == failing  # then failed bounds
    passing = completed[len(failing):]
    clear = [r.min_clearance_m for r in passing]
    assert clear == sorted(clear)  # then least clearance

    row = next(r for r in rows if r.grid_value("planner.optimize") == "false" and r.seed_index == 2)
    argv = shlex.split(report.rerun_command(row, "/tmp/x y"))
    assert argv[:3] == ["flowtrack", "run", row.scenario_path]
    assert argv[argv.index("--seed") + 1] == str(row.seed)
    assert argv[argv.index("--model") + 1] == "point-mass"
    assert argv[argv.index("--out") + 1] == "/tmp/x y"
    sets = dict(parse_override(argv[i + 1]) for i, a in enumerate(argv) if a == "--set")
    assert sets == json.loads(row.to_cells()["overrides"]) == row.overrides == {
        "planner.orbit": "cw", "planner.rho0": 2.0 if row.grid_value("planner.rho0") == "2.0" else 0.5,
        "planner.optimize": False,
    }

    report.build_report(batch_dir)
    md = (batch_dir / "report.md").read_text()
    assert "flowtrack view " + str(batch_dir / "worst" / str(worst[0].index)) in md
    assert f"#{worst[0].index} {worst[0].run_id}" in md


def test_report_of_an_empty_directory_is_an_error(tmp_path, capsys):
    assert report.report_handler(Namespace(dir=str(tmp_path), no_html=True)) == 2
    assert "no results" in capsys.readouterr().err
