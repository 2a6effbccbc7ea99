"""flowtrack batch --triage K: everything point-mass, the K worst again in 6-DOF, how they agree."""

from __future__ import annotations

import json
import tomllib
from pathlib import Path

import numpy as np
import pytest
from scipy.stats import spearmanr
from test_batch import write_scenario

from flowtrack.sim.run.results import ExpectationResult, Metrics, RunResult, Termination
from flowtrack.sim.tools.cli import main

#: Stand-in minimum clearance (m) of scenario s<i> point-mass and in 6-DOF; its bound is 5 m.
POINT_MASS = [-2.0, 3.0, 8.0, 1.0, 12.0, 20.0]
SIX_DOF = [4.0, 6.0, 9.0, 1.0, 11.0, 30.0]


def fidelity_runner(scenario_path: str, overrides: dict, model: str | None, seed: int):
    raw = tomllib.loads(Path(scenario_path).read_text())
    i = int(raw["name"][1:])
    clearance = (POINT_MASS if model == "point-mass" else SIX_DOF)[i]
    standoff = 10.0 + (i if model == "point-mass" else (5 - i) * 0.5 + i)
    metrics = Metrics(
        collisions=int(clearance < 0),
        min_clearance_m=clearance,
        min_clearance_by_obstacle_m={},
        standoff_error_rms_m=standoff,
        standoff_error_max_m=standoff,
        height_error_rms_m=1.0,
        settle_time_s=10.0,
        path_length_m=1.0,
        target_estimate_rmse_m=1.0,
        planner_ms_mean=0.1,
        planner_ms_max=0.1,
        sim_time_s=8.0,
        wall_time_s=0.01,
        real_time_factor=100.0,
    )
    bound = float(raw["expect"]["min_clearance_m"])
    expect = (
        ExpectationResult("collisions", 0.0, float(metrics.collisions), metrics.collisions == 0),
        ExpectationResult("min_clearance_m", bound, clearance, clearance >= bound),
    )
    return RunResult(raw["name"], model, seed, Termination.COMPLETED, "", metrics, expect, None, None)


@pytest.fixture()
def folder(tmp_path):
    d = tmp_path / "scen"
    d.mkdir()
    for i in range(len(POINT_MASS)):
        write_scenario(d, f"s{i}", seed=10 + i)
    return d


def test_triage_flies_the_k_worst_in_6dof_and_reports_rank_agreement_and_disagreements(folder, tmp_path, capsys):
    out = tmp_path / "tri"
    code = main(
        [
            "batch",
            str(folder),
            "--triage",
            "4",
            "--runner",
            "test_triage:fidelity_runner",
            "--workers",
            "0",
            "--out",
            str(out),
            "--no-progress",
        ]
    )
    assert code == 1  # runs fail their bounds
    data = json.loads((out / "triage.json").read_text())
    assert data["runs"] == 6 and data["confirmed"] == 4 and data["model"] == "aerosonde"
    worst = [0, 3, 1, 2]  # by point-mass clearance (the report's worst-first order)
    rows = (out / "6dof" / "results.csv").read_text().splitlines()[1:]
    assert sorted(r.split(",")[2] for r in rows) == sorted(f"s{i}" for i in worst)
    agreement = {a["metric"]: a for a in data["agreement"]}
    rho = spearmanr([POINT_MASS[i] for i in worst], [SIX_DOF[i] for i in worst]).statistic
    assert agreement["min_clearance_m"]["pairs"] == 4
    assert agreement["min_clearance_m"]["rho"] == pytest.approx(rho)
    sto_pm = [10.0 + i for i in worst]
    sto_6 = [10.0 + (5 - i) * 0.5 + i for i in worst]
    assert agreement["standoff_error_rms_m"]["rho"] == pytest.approx(spearmanr(sto_pm, sto_6).statistic)
    # s1: 3 m point-mass (fails the 5 m bound), 6 m in 6-DOF (passes): the one disagreement.
    assert [d["run"] for d in data["disagree"]] == ["s1/seed=11/point-mass"]
    assert data["disagree"][0]["point_mass"] == "fail: min_clearance_m" and data["disagree"][0]["six_dof"] == "pass"
    md = (out / "triage.md").read_text()
    assert "| min_clearance_m | 4 |" in md and "- s1/seed=11: point-mass fail: min_clearance_m, aerosonde pass" in md
    assert "1 of 4 confirmed runs disagree about pass/fail" in capsys.readouterr().out


@pytest.mark.parametrize(
    "extra, message",
    [
        (["--triage", "0"], "--triage must be >= 1, got 0"),
        (
            ["--triage", "2", "--model", "aerosonde"],
            "--triage flies point-mass and then --triage-model: give no --model",
        ),
        (["--triage", "2", "--triage-model", "point-mass"], "the confirmation is the 6-DOF fidelity"),
    ],
)
def test_bad_triage_requests_are_one_line_exit_2(folder, tmp_path, capsys, extra, message):
    code = main(
        [
            "batch",
            str(folder),
            *extra,
            "--runner",
            "test_triage:fidelity_runner",
            "--workers",
            "0",
            "--out",
            str(tmp_path / "t"),
            "--no-progress",
        ]
    )
    err = capsys.readouterr().err
    assert code == 2 and err.count("\n") == 1 and message in err


def test_spearman_needs_three_pairs_and_two_values():
    from flowtrack.sim.search.triage import spearman

    assert spearman(np.array([1.0, 2.0]), np.array([2.0, 1.0])) == (2, None, None)
    assert spearman(np.array([1.0, 2.0, 3.0, np.nan]), np.array([3.0, 3.0, 3.0, 1.0]))[1] is None
    n, rho, _ = spearman(np.array([1.0, 2.0, 3.0, 4.0]), np.array([10.0, 30.0, 20.0, 40.0]))
    assert n == 4 and rho == pytest.approx(0.8)
