"""``flowtrack ablate``: its statistics (bootstrap intervals, paired Wilcoxon tests), its table from
hand-made rows with known answers, the settled-standoff metric, and one tiny real ablation."""

import csv
import itertools
import json
import math

import numpy as np
import pytest
from conftest import ROOT

from flowtrack.planner.config import PLANNER_KEYS
from flowtrack.sim.batch import ablation
from flowtrack.sim.batch.ablation import (
    COMPARISONS,
    DEFAULT_MODES,
    MODES,
    compare_modes,
    plan_modes,
    select_modes,
    summarise,
)
from flowtrack.sim.batch.ablation_stats import POOLED, estimate, paired_test
from flowtrack.sim.batch.ablation_tables import markdown_table
from flowtrack.sim.batch.engines import run_from_file
from flowtrack.sim.batch.plan import BatchError
from flowtrack.sim.batch.rows import ResultRow, read_rows
from flowtrack.sim.run.metrics import compute_metrics
from flowtrack.sim.run.results import PlannerHistory, Termination, VehicleHistory
from flowtrack.sim.scenario.loader import obstacle_scenarios
from flowtrack.sim.tools.cli import main

_index = itertools.count()
TINY = [str(ROOT / "scenarios" / "tower-and-dome.toml"), str(ROOT / "scenarios" / "turn-guard-tower.toml")]


def row(scenario, seed, collisions=0, clearance=10.0, settled=None, settle=None, ms=1.0, error="", rms=5.0):
    """A hand-made results row; ``None`` is a metric the run did not report."""
    i = next(_index)
    return ResultRow(
        index=i,
        run_id=f"{scenario}/seed={seed}/point-mass",
        scenario=scenario,
        scenario_path=f"/s/{scenario}.toml",
        seed_index=seed,
        seed=seed,
        model="point-mass",
        termination=Termination.ERROR if error else Termination.COMPLETED,
        passed=not error,
        error=error,
        collisions=None if error else collisions,
        min_clearance_m=None if error else clearance,
        standoff_error_rms_m=None if error else rms,
        standoff_error_rms_settled_m=settled,
        settle_time_s=settle,
        planner_ms_mean=None if error else ms,
        planner_ms_max=None if error else ms * 3,
    )


# ----------------------------------------------------------------------------------------------
# Statistics
# ----------------------------------------------------------------------------------------------
def test_bootstrap_interval_contains_the_mean_and_shrinks_with_n():
    rng = np.random.default_rng(5)
    data = rng.normal(3.0, 2.0, size=400)
    widths = []
    for n in (10, 40, 160, 400):
        e = estimate(data[:n])
        assert e.n == n and e.lo < e.mean < e.hi
        assert e.mean == pytest.approx(data[:n].mean())
        widths.append(e.hi - e.lo)
    assert all(a > b for a, b in zip(widths, widths[1:])), widths
    # Roughly the normal-theory width 2 * 1.96 * s / sqrt(n) at n = 400.
    assert widths[-1] == pytest.approx(2 * 1.96 * data.std(ddof=1) / 20.0, rel=0.15)
    assert estimate(data[:40]) == estimate(data[:40])  # seeded: the same interval every time


def test_bootstrap_of_nothing_and_of_one_value():
    assert estimate(np.array([math.nan])).n == 0 and math.isnan(estimate(np.array([])).mean)
    one = estimate(np.array([2.5, math.nan]))
    assert (one.n, one.mean, one.lo, one.hi) == (1, 2.5, 2.5, 2.5)


def test_wilcoxon_finds_a_planted_shift_and_not_identical_data():
    rng = np.random.default_rng(11)
    base = rng.normal(20.0, 5.0, size=20)
    shifted = base - 2.0 + rng.normal(0.0, 0.5, size=20)
    t = paired_test("s", "optimised", "fixed", "m", shifted, base)
    assert t.pairs == 20 and t.p < 0.05 and not t.all_zero
    assert t.diff.hi < 0.0 and t.diff.mean == pytest.approx(float(np.mean(shifted - base)))
    same = paired_test("s", "optimised", "fixed", "m", base, base.copy())
    assert same.p == 1.0 and same.all_zero and same.pairs == 20
    noise = paired_test("s", "optimised", "fixed", "m", base + rng.normal(0.0, 1.0, size=20), base)
    assert noise.p > 0.05


def test_pairs_are_only_where_both_have_the_metric():
    a = np.array([1.0, math.nan, 3.0, 4.0])
    b = np.array([0.0, 1.0, math.nan, 2.0])
    t = paired_test("s", "x", "y", "m", a, b)
    assert t.pairs == 2 and t.diff.mean == pytest.approx(1.5)
    assert paired_test("s", "x", "y", "m", a[[1]], b[[2]]).pairs == 0


# ----------------------------------------------------------------------------------------------
# The table from hand-made rows
# ----------------------------------------------------------------------------------------------
def _hand_rows():
    return {
        "fixed": [
            row("a", 0, settled=4.0, settle=50.0),
            row("a", 1, settled=None, settle=None, collisions=2, clearance=-3.0),
            row("a", 2, settled=6.0, settle=70.0),
            row("a", 3, error="RuntimeError: boom"),
        ],
        "optimised": [
            row("a", 0, settled=3.0, settle=40.0),
            row("a", 1, settled=2.0, settle=45.0),
            row("a", 2, settled=None, settle=None),
            row("a", 3, settled=1.0, settle=30.0),
        ],
    }


def test_table_counts_unsettled_runs_and_says_over_how_many():
    out = {r.mode: r for r in summarise(_hand_rows())}
    fx = out["fixed"]
    assert (fx.runs, fx.errors, fx.measured, fx.unsettled, fx.runs_with_collision) == (4, 1, 3, 1, 1)
    assert fx.estimates["standoff_error_rms_settled_m"].n == 2
    assert fx.estimates["standoff_error_rms_settled_m"].mean == 5.0
    assert fx.estimates["settle_time_s"].mean == 60.0
    assert fx.estimates["min_clearance_m"].n == 3 and fx.worst_min_clearance_m == -3.0
    assert fx.estimates["collisions"].mean == pytest.approx(2.0 / 3.0)
    md = markdown_table(summarise(_hand_rows()), compare_modes(_hand_rows()))
    line = next(x for x in md.splitlines() if x.startswith("| a | fixed |"))
    cells = [c.strip() for c in line.strip("|").split("|")]
    assert cells[2:5] == ["4 (1 raised)", "1/3", "5.00 [4.00, 6.00] (n = 2)"]
    opt = next(x for x in md.splitlines() if x.startswith("| a | optimised |"))
    assert "| 1/4 | 2.00 [1.00, 3.00] (n = 3) |" in opt


def test_settled_rms_wilcoxon_uses_pairs_where_both_settled():
    tests = {(t.first, t.second, t.metric): t for t in compare_modes(_hand_rows())}
    t = tests[("optimised", "fixed", "standoff_error_rms_settled_m")]
    assert t.pairs == 1 and t.diff.mean == -1.0  # only seed 0 settled in both (seed 3 raised in fixed)
    clear = tests[("optimised", "fixed", "min_clearance_m")]
    assert clear.pairs == 3 and clear.all_zero is False
    coll = tests[("optimised", "fixed", "collisions")]
    assert coll.pairs == 3
    md = markdown_table(summarise(_hand_rows()), list(tests.values()))
    assert "(1 pairs)" in md


def test_all_zero_differences_say_so():
    rows = {
        "fixed": [row("a", s, settled=2.0, settle=10.0) for s in range(5)],
        "optimised": [row("a", s, settled=2.0, settle=10.0) for s in range(5)],
    }
    md = markdown_table(summarise(rows), compare_modes(rows))
    assert "Δ 0, p = 1 (all 5 differences zero): unchanged" in md


def test_paired_cells_carry_the_four_verdicts_with_evidence():
    """optimised keeps 3 m more clearance on 20 seeds (improved), tracks within 0.01 m of fixed
    (equivalent), and on 3 seeds of scenario b keeps 5 m less (inconclusive, with why)."""
    rng = np.random.default_rng(3)
    jitter = rng.normal(0.0, 0.01, size=20).tolist()
    rows = {
        "fixed": [row("a", k, clearance=20.0, rms=10.0) for k in range(20)]
        + [row("b", k, clearance=20.0) for k in range(3)],
        "optimised": [row("a", k, clearance=23.0 + jitter[k], rms=10.0 + jitter[k]) for k in range(20)]
        + [row("b", k, clearance=15.0 + 0.1 * k) for k in range(3)],
    }
    tests = {(t.scenario, t.metric): t for t in compare_modes(rows)}
    assert tests[("a", "min_clearance_m")].judgement.verdict.value == "improved"
    assert tests[("a", "standoff_error_rms_m")].judgement.verdict.value == "equivalent"
    b = tests[("b", "min_clearance_m")].judgement
    assert b.verdict.value == "inconclusive" and b.every_pair_worse
    md = markdown_table(summarise(rows), list(tests.values()))
    assert "(20 pairs): improved" in md and "(20 pairs): equivalent" in md and "(3 pairs): inconclusive" in md
    assert (
        "- b, optimised − fixed, min clearance m: **inconclusive**: 3 pairs: Wilcoxon cannot reach "
        "α = 0.05 below 6 pairs; every pair is worse by more than the tolerance"
    ) in md


def test_pooled_rows_and_tests_pair_by_scenario_and_seed():
    rows = {
        "fixed": [row(s, k, settled=5.0 + k, settle=10.0) for s in ("a", "b") for k in range(4)],
        "optimised": [row(s, k, settled=4.0 + k, settle=10.0) for s in ("b", "a") for k in range(4)],
    }
    pooled = {r.mode: r for r in summarise(rows) if r.scenario == POOLED}
    assert pooled["fixed"].runs == 8 and pooled["fixed"].estimates["standoff_error_rms_settled_m"].mean == 6.5
    t = next(t for t in compare_modes(rows) if t.scenario == POOLED and t.metric == "standoff_error_rms_settled_m")
    assert t.pairs == 8 and t.diff.mean == -1.0 and t.all_zero is False


def test_standoff_over_oracle_column():
    """The planner's score: mean standoff RMS after settle_s ÷ the oracle's, per scenario."""
    rows = {"fixed": [row("a", 0, rms=30.0), row("a", 1, rms=50.0)]}
    table = summarise(rows, {"a": 8.0})
    assert table[0].standoff_over_oracle == pytest.approx(40.0 / 8.0)
    md = markdown_table(table)
    assert "standoff RMS after settle_s ÷ oracle" in md.splitlines()[0] and md.splitlines()[2].endswith("| 5.0 |")
    assert math.isnan(summarise(rows)[0].standoff_over_oracle)  # no oracle: no ratio


# ----------------------------------------------------------------------------------------------
# Modes
# ----------------------------------------------------------------------------------------------
def test_modes_and_every_obstacle_scenario():
    assert DEFAULT_MODES == ("none", "fixed", "optimised", "fixed-horizon", "2d-lgvf")
    assert MODES["none"].sets == (("planner.avoidance", "none"),)
    assert ("planner.optimize", False) in MODES["fixed"].sets and ("planner.optimize", True) in MODES["optimised"].sets
    assert ("planner.horizon_mode", "fixed") in MODES["fixed-horizon"].sets
    assert ("planner.lgvf_mode", "2d") in MODES["2d-lgvf"].sets
    assert ("planner.turn_guard", False) in MODES["ifds-flow"].sets
    assert ("optimised", "fixed") == COMPARISONS[0]
    names = {p.stem for p in obstacle_scenarios()}
    assert {"circle-cutter", "obstacle-field", "moving-threat", "popup-road"} <= names
    assert "track-stationary" not in names


def test_unknown_mode_is_an_error_listing_the_known_ones():
    assert select_modes("fixed, optimised,fixed") == ("fixed", "optimised")
    with pytest.raises(BatchError, match=r"unknown mode 'lgvf' \(known: none, fixed, optimised, fixed-horizon"):
        select_modes("lgvf,fixed")
    with pytest.raises(BatchError, match="names no mode"):
        select_modes(" , ")


def test_a_set_of_a_key_the_modes_set_is_refused():
    with pytest.raises(BatchError, match="--set planner.optimize: set by the modes themselves"):
        plan_modes([TINY[0]], ("fixed",), seeds=1, sets=[("planner.optimize", True)], model="point-mass")


def test_every_mode_flies_the_same_seeds():
    plans = plan_modes(TINY, ("none", "fixed", "optimised"), seeds=4, sets=[("duration_s", 5.0)], model="point-mass")
    seeds = {name: [(s.scenario_name, s.seed) for s in p.specs] for name, p in plans.items()}
    assert seeds["none"] == seeds["fixed"] == seeds["optimised"] and len(set(seeds["none"])) == 8


@pytest.mark.parametrize("mode, key", [("fixed-horizon", "horizon_mode"), ("2d-lgvf", "lgvf_mode")])
def test_new_planner_modes_load(mode, key):
    (plan,) = plan_modes([TINY[0]], (mode,), seeds=1, sets=[], model="point-mass").values()
    assert dict(plan.specs[0].overrides)[f"planner.{key}"] == dict(MODES[mode].sets)[f"planner.{key}"]


def test_every_mode_sets_only_planner_keys_that_exist():
    assert all(set(m.planner_keys) <= set(PLANNER_KEYS) for m in MODES.values())


# ----------------------------------------------------------------------------------------------
# The metric
# ----------------------------------------------------------------------------------------------
def _circle(n: int, radius: np.ndarray) -> VehicleHistory:
    t = np.arange(n) * 1.0
    pos = np.column_stack([radius * np.cos(t / 10), radius * np.sin(t / 10), np.full(n, 100.0)])
    z3 = np.zeros((n, 3))
    return VehicleHistory(t, pos, z3, np.full(n, 20.0), np.zeros(n), np.zeros(n), z3, z3, z3, z3)


def _no_planner() -> PlannerHistory:
    e = np.zeros((0, 3))
    return PlannerHistory(
        np.zeros(0),
        e,
        np.zeros(0),
        np.zeros(0),
        np.zeros(0),
        e,
        np.zeros((0, 3, 3)),
        np.zeros(0),
        np.zeros(0, int),
        np.zeros((0, 0, 3)),
        (),
        [],
        [],
    )


def test_settled_standoff_rms_is_from_the_runs_own_settle_time():
    # 100 m off the circle for 30 s, then 4 m off (inside the 10 % band of r_d = 150 m) to the end.
    radius = np.where(np.arange(100) < 30, 250.0, 154.0)
    m = compute_metrics(
        _circle(100, radius),
        _no_planner(),
        (),
        standoff_radius_m=150.0,
        standoff_height_m=100.0,
        settle_s=10.0,
        collisions=0,
        wall_time_s=1.0,
    )
    assert m.settle_time_s == 30.0
    assert m.standoff_error_rms_settled_m == pytest.approx(4.0)
    assert m.standoff_error_rms_m == pytest.approx(
        math.sqrt((20 * 100.0**2 + 70 * 4.0**2) / 90)
    )  # the contract's RMS from settle_s = 10 s still sees the transient
    never = compute_metrics(
        _circle(50, np.full(50, 250.0)),
        _no_planner(),
        (),
        standoff_radius_m=150.0,
        standoff_height_m=100.0,
        settle_s=None,
        collisions=0,
        wall_time_s=1.0,
    )
    assert never.settle_time_s is None and never.standoff_error_rms_settled_m is None


# ----------------------------------------------------------------------------------------------
# A tiny real ablation
# ----------------------------------------------------------------------------------------------
def failing_runner(scenario_path, overrides, model, seed):
    """Flies like the simulator, but the turn-guard-tower run of one seed raises."""
    if "turn-guard-tower" in scenario_path and seed == _FAIL_SEED[0] and not overrides.get("planner.optimize"):
        raise RuntimeError("planted failure")
    return run_from_file(scenario_path, overrides, model, seed)


_FAIL_SEED = [None]


def test_end_to_end_two_tiny_scenarios(tmp_path, capsys):
    out = tmp_path / "abl"
    argv = [
        "ablate",
        *TINY,
        "--modes",
        "none,fixed,optimised",
        "--seeds",
        "3",
        "--set",
        "duration_s=12",
        "--set",
        "expect.settle_s=0",
        "--workers",
        "0",
        "--no-progress",
        "--out",
        str(out),
    ]
    assert main(argv) == 0
    md = (out / "ablation.md").read_text()
    head = md.splitlines()[0]
    assert head.startswith("Made by `flowtrack ablate ") and "--seeds 3 --model point-mass" in head
    assert "--modes none,fixed,optimised" in head and " at commit `" in head
    lines = [x for x in md.splitlines() if x.startswith("| ")]
    mode_rows = [x for x in lines if x.split("|")[2].strip() in ("none", "fixed", "optimised")]
    assert len(mode_rows) == 3 * 3  # 2 scenarios and the pooled rows, 3 modes each
    assert all(x.split("|")[3].strip() == ("6" if POOLED in x else "3") for x in mode_rows)
    paired = [x for x in lines if "optimised − fixed" in x]
    assert len(paired) == 3
    with open(out / "ablation.csv", newline="") as fh:
        records = list(csv.DictReader(fh))
    counts = {(r["scenario"], r["mode"]): int(r["value"]) for r in records if r["metric"] == "runs"}
    assert counts[("tower-and-dome", "fixed")] == 3 and counts[(POOLED, "optimised")] == 6
    means = [r for r in records if r["kind"] == "mean" and r["metric"] == "min_clearance_m"]
    rows = {m: read_rows(out / m / "results.csv") for m in ("none", "fixed", "optimised")}
    for r in means:
        if r["scenario"] != POOLED:
            mine = [x.min_clearance_m for x in rows[r["mode"]] if x.scenario == r["scenario"]]
            assert float(r["value"]) == pytest.approx(np.mean(mine))
    doc = json.loads((out / "ablation.json").read_text())
    cmp = doc["comparisons"]["optimised vs fixed"]
    assert set(cmp["min_clearance_m"]) == {"tower-and-dome", "turn-guard-tower", POOLED}
    assert cmp["min_clearance_m"][POOLED]["pairs"] == 6
    assert all(0.0 <= v["p"] <= 1.0 for v in cmp["min_clearance_m"].values())
    assert doc["commit"] in head and doc["modes"] == ["none", "fixed", "optimised"]
    # --resume flies nothing again and gives the same numbers (planner times are read, not re-measured).
    before = (out / "ablation.csv").read_text()
    capsys.readouterr()
    assert main(argv + ["--resume"]) == 0
    assert (out / "ablation.csv").read_text() == before
    # Without --resume an existing ablation is not overwritten.
    assert main(argv) == 2
    assert "already holds" in capsys.readouterr().err


def test_a_failing_run_is_reported_and_the_others_go_on(tmp_path):
    from flowtrack.sim.batch.plan import derive_seed
    from flowtrack.sim.scenario.loader import load_scenario

    _FAIL_SEED[0] = derive_seed(load_scenario(TINY[1]).seed, 1)
    outcome = ablation.run_ablation(
        tmp_path,
        TINY,
        seeds=2,
        modes=("fixed", "optimised"),
        sets=[("duration_s", 8.0)],
        workers=0,
        progress=False,
        runner=failing_runner,
        commit="test",
    )
    assert [(m, r.seed) for m, r in outcome.failed] == [("fixed", _FAIL_SEED[0])]
    fx = next(r for r in outcome.rows if r.scenario == "turn-guard-tower" and r.mode == "fixed")
    assert (fx.runs, fx.errors, fx.measured) == (2, 1, 1)
    t = next(t for t in outcome.tests if t.scenario == "turn-guard-tower" and t.metric == "min_clearance_m")
    assert t.pairs == 1
    assert "| turn-guard-tower | fixed | 2 (1 raised) |" in (tmp_path / "ablation.md").read_text()
