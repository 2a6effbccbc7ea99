"""``flowtrack optgap`` (planner/optimize/optgap.py, sim/tools/optgap.py): the optimiser's problem capture, the
offline solver on a planted problem and on the real cost, the attained fraction, the command."""

import csv
import dataclasses
import json
import math

import numpy as np
import pytest

from flowtrack.planner.optimize.optgap import (
    MIN_OFFLINE_EVALUATIONS,
    OFFLINE_FACTOR,
    attained_fraction,
    offline_budget,
    solve_offline,
    summarize,
)
from flowtrack.sim.run.loop import run_scenario
from flowtrack.sim.scenario.loader import load_scenario
from flowtrack.sim.scenario.paths import SCENARIOS_DIR
from flowtrack.sim.tools.cli import main

SHORT = ["--set", "duration_s=30"]  # tower-and-dome: the first full optimisations start near 20 s


@pytest.fixture(scope="module")
def flown():
    """tower-and-dome for 30 s, point-mass, recording problems; with every choose() result and
    how many records the call added."""
    scenario = load_scenario(SCENARIOS_DIR / "tower-and-dome.toml", model="point-mass", overrides={"duration_s": 30.0})
    kept = {}

    def record(planner):
        opt = planner.avoid.optimizer
        opt.problem_log = []
        kept["opt"] = opt
        choose = opt.choose
        calls = kept["calls"] = []

        def watched(time_s, uav, tracker, situation, active, coeffs, beside=None):
            before = len(opt.problem_log)
            choice = choose(time_s, uav, tracker, situation, active, coeffs, beside=beside)
            calls.append((choice, np.flatnonzero(active), len(opt.problem_log) - before))
            return choice

        opt.choose = watched

    run_scenario(scenario, on_planner=record)
    return kept["opt"], kept["calls"]


def test_one_record_per_full_optimisation_holding_what_choose_returned(flown):
    opt, calls = flown
    log = opt.problem_log
    assert len(log) == len(opt.stats.full) >= 5  # one every 1.5 s (optimizer_period_s) or set change
    assert sum(added for _, _, added in calls) == len(log)
    assert len(calls) > len(log)  # cycles that only re-scored the held choice add nothing
    records = iter(log)
    for choice, idx, added in calls:
        assert added in (0, 1)
        if not added:
            continue
        p = next(records)
        np.testing.assert_array_equal(p.active_idx, idx)
        assert p.n_steps == choice.horizon_steps and p.tpos.shape == (p.n_steps + 1, 3)
        np.testing.assert_array_equal(p.x_realtime, choice.coefficients[idx][p.opt_local].ravel())
        assert p.cost_realtime == choice.cost and p.cost_default == choice.default_cost
        assert p.evaluations == choice.evaluations
        if p.guard_rejected:  # the search's pick lost to the defaults on the full set
            assert p.cost_searched > p.cost_default == p.cost_realtime
        else:
            np.testing.assert_array_equal(p.x_searched, p.x_realtime)


def test_records_are_copies_and_the_offline_kernel_reproduces_their_costs(flown):
    opt, _ = flown
    p = opt.problem_log[0]
    g = solve_offline(p, seed=0, budget=MIN_OFFLINE_EVALUATIONS)
    # the same kernel on the same inputs: the costs the optimiser saw, to rounding
    assert g.cost_default == pytest.approx(p.cost_default, rel=1e-12, abs=1e-12)
    assert g.cost_realtime == pytest.approx(p.cost_realtime, rel=1e-12, abs=1e-12)
    assert g.cost_best <= min(g.cost_default, g.cost_realtime)
    assert g.evaluations_offline == MIN_OFFLINE_EVALUATIONS
    assert p.obstacles.vecs is not opt.problem_log[1].obstacles.vecs


def test_offline_solve_is_deterministic_and_beats_a_dense_grid_on_one_obstacle(flown):
    opt, _ = flown
    p = next(q for q in opt.problem_log if q.lower.shape[0] == 3)
    a, b = solve_offline(p, seed=4), solve_offline(p, seed=4)
    assert (a.cost_best, a.x_best) == (b.cost_best, b.x_best)
    assert a.evaluations_offline == offline_budget(p) == max(OFFLINE_FACTOR * p.evaluations, MIN_OFFLINE_EVALUATIONS)
    # An independent 30 x 30 x 36 grid (32 400 rollouts, ~10x the budget) finds nothing better.
    r = np.linspace(p.lower[0], p.upper[0], 30)
    s = np.linspace(p.lower[1], p.upper[1], 30)
    t = np.linspace(-math.pi, math.pi, 36, endpoint=False)
    grid = np.stack(np.meshgrid(r, s, t, indexing="ij"), axis=-1).reshape(-1, 3)
    grid_best = solve_offline(p, seed=0, budget=len(grid) + 3, cost=None, starts=grid).cost_best
    assert a.cost_best <= grid_best + 1e-9 * abs(grid_best)


def six_variables(p):
    """A recorded one-obstacle problem with two obstacles' worth of decision variables (for a
    planted cost only: the kernel is not called)."""
    return dataclasses.replace(
        p,
        opt_local=np.zeros(2, np.int64),
        lower=np.tile(p.lower, 2),
        upper=np.tile(p.upper, 2),
        periodic=np.tile(p.periodic, 2),
        x_realtime=np.tile(p.x_realtime, 2),
        x_searched=np.tile(p.x_searched, 2),
    )


def planted(problem, x_star, decoy):
    """A cost with its global minimum 0 at ``x_star`` (θ periodic), a decoy basin of depth 0.3
    around ``decoy``."""
    per = problem.periodic

    def dist2(X, c):
        d = X - c
        d[:, per] = 2.0 * np.sin(0.5 * d[:, per])  # chord: smooth and 2π-periodic
        return (d * d).sum(axis=1)

    return lambda X: np.minimum(dist2(X, x_star), 0.3 + 0.5 * dist2(X, decoy))


def test_offline_solver_finds_the_planted_minimum_across_the_theta_seam(flown):
    opt, _ = flown
    p = six_variables(opt.problem_log[0])
    x_star = np.array([0.4, 2.2, math.pi - 0.01, 2.6, 0.3, -math.pi + 0.02])
    cost = planted(p, x_star, decoy=p.x_default + 0.05)
    # a fixed budget: the default one follows the recorded cycle's real-time evaluations
    g = solve_offline(p, seed=1, cost=cost, budget=3000)
    assert g.cost_best < 1e-8
    d = np.asarray(g.x_best) - x_star
    d[p.periodic] = (d[p.periodic] + math.pi) % (2 * math.pi) - math.pi
    assert np.max(np.abs(d)) < 1e-3
    assert np.all(np.asarray(g.x_best) >= p.lower) and np.all(np.asarray(g.x_best) <= p.upper)


def test_attained_fraction_is_1_at_the_best_and_0_at_the_default(flown):
    opt, _ = flown
    p = six_variables(opt.problem_log[0])
    x_star = np.array([0.4, 2.2, 1.0, 2.6, 0.3, -2.0])
    cost = planted(p, x_star, decoy=x_star + 1.0)
    at_best = solve_offline(
        dataclasses.replace(p, x_realtime=x_star.copy(), x_searched=x_star.copy()), seed=2, cost=cost
    )
    assert at_best.attained_fraction == 1.0 and at_best.cost_best == 0.0
    assert at_best.x_realtime == tuple(x_star)  # the record carries the real-time choice
    at_default = solve_offline(
        dataclasses.replace(p, x_realtime=p.x_default.copy(), x_searched=p.x_default.copy()), seed=2, cost=cost
    )
    assert at_default.cost_realtime == at_default.cost_default > at_default.cost_best
    assert at_default.attained_fraction == 0.0


def test_attained_fraction_rules_and_the_clipped_summary():
    assert attained_fraction(10.0, 6.0, 2.0) == 0.5
    assert attained_fraction(10.0, 10.0, 10.0) == 1.0  # the defaults already best
    assert attained_fraction(10.0, 10.0, 10.0 - 1e-12) == 1.0  # within the tolerance
    assert attained_fraction(10.0, 12.0, 8.0) == -1.0  # raw: worse than the defaults
    assert summarize([]).cycles == 0 and summarize([]).attained_fraction_median is None


def test_cli_json_keys_ranges_and_csv(tmp_path, capsys):
    out = tmp_path / "gap.csv"
    assert main(["optgap", "tower-and-dome", *SHORT, "--json", "--out", str(out)]) == 0
    res = json.loads(capsys.readouterr().out)
    for key in (
        "cycles",
        "attained_fraction_median",
        "attained_fraction_p10",
        "share_attained_ge_0_9",
        "realtime_evaluations",
        "offline_evaluations",
        "mean_cost_default",
        "mean_cost_realtime",
        "mean_cost_best",
        "offline_solve_wall_s",
    ):
        assert key in res, key
    assert res["cycles"] >= 5 and res["model"] == "point-mass" and res["seed"] == 3
    assert 0.0 <= res["attained_fraction_p10"] <= res["attained_fraction_median"] <= 1.0
    assert 0.0 <= res["share_attained_ge_0_9"] <= 1.0
    assert res["offline_evaluations"] >= OFFLINE_FACTOR * res["realtime_evaluations"]
    assert res["mean_cost_best"] <= res["mean_cost_realtime"] <= res["mean_cost_default"]
    assert res["offline_solve_wall_s"] > 0.0
    rows = list(csv.DictReader(out.open()))
    assert len(rows) == res["cycles"]
    assert all(float(r["cost_best"]) <= float(r["cost_realtime"]) for r in rows)
    for r in rows:  # (ρ0, σ0, θ) of every optimised obstacle, for the best point and the choice
        for key in ("x_best", "x_realtime"):
            x = np.array(r[key].split(), float)
            assert x.size == int(r["n_variables"]) and x.size % 3 == 0, key
            assert np.all(np.abs(x[2::3]) <= math.pi + 1e-9), key


def test_cli_scenario_without_obstacles_is_0_cycles_exit_0(capsys):
    assert main(["optgap", "track-road", "--json"]) == 0
    res = json.loads(capsys.readouterr().out)
    assert res["cycles"] == 0 and res["attained_fraction_median"] is None
    assert res["note"] == "no obstacles: the optimiser never runs"


def test_cli_errors_are_one_line(capsys, tmp_path):
    assert main(["optgap", "no-such-scenario"]) == 2
    assert capsys.readouterr().err == "flowtrack: error: no-such-scenario: no such scenario file\n"
    assert main(["optgap", "tower-and-dome", "--set", "planner.rho0"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("flowtrack: error: --set: ") and err.count("\n") == 1
    assert main(["optgap", "tower-and-dome", "--out", str(tmp_path)]) == 2
    assert capsys.readouterr().err == f"flowtrack: error: --out {tmp_path}: is a folder, not a file\n"
