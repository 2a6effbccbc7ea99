"""``flowtrack optgap --save`` / ``--replay`` (planner/optimize/replay.py, sim/tools/optgap_replay.py):
the search run again on recorded full optimisations gives back the recorded choices bit for bit,
a changed search key changes the search, and bad input is one clear line."""

import dataclasses
import json
import pickle

import numpy as np
import pytest

from flowtrack.planner.optimize.optgap import solve_offline
from flowtrack.planner.optimize.replay import replay_search
from flowtrack.sim.run.loop import run_scenario
from flowtrack.sim.scenario.loader import load_scenario
from flowtrack.sim.scenario.paths import SCENARIOS_DIR
from flowtrack.sim.tools.cli import main
from flowtrack.sim.tools.optgap_replay import write_problems

OVERRIDES = {"duration_s": 30.0}  # tower-and-dome: the first full optimisations start near 20 s


@pytest.fixture(scope="module")
def recorded(tmp_path_factory):
    """tower-and-dome for 30 s, point-mass, its problems recorded and solved offline on a small
    budget, written as --save writes them; (optimiser, problems, gaps, file)."""
    scenario = load_scenario(SCENARIOS_DIR / "tower-and-dome.toml", model="point-mass", overrides=OVERRIDES)
    kept = {}

    def record(planner):
        kept["opt"] = planner.avoid.optimizer
        kept["opt"].problem_log = []

    run_scenario(scenario, on_planner=record)
    opt = kept["opt"]
    gaps = [solve_offline(p, seed=scenario.seed, budget=400) for p in opt.problem_log]
    path = tmp_path_factory.mktemp("replay") / "problems.pkl"
    write_problems(path, scenario, OVERRIDES, opt.problem_log, gaps)
    return opt, opt.problem_log, gaps, path


def test_replay_at_the_recorded_settings_gives_back_every_recorded_choice_bit_for_bit(recorded):
    opt, problems, _, _ = recorded
    assert len(problems) >= 5
    for p in problems:
        r = replay_search(p, opt.config.optimiser)
        np.testing.assert_array_equal(r.x, p.x_realtime)
        assert r.cost == p.cost_realtime and r.rejected == p.guard_rejected
        assert 0 < r.evaluations < p.evaluations  # the cycle adds its default, warm and confirming rollouts


def test_a_weaker_search_spends_less_and_chooses_worse(recorded):
    opt, problems, _, _ = recorded
    weak = dataclasses.replace(opt.config.optimiser, screen_samples=0, pso_iterations=1, refine_iterations=0)
    replays = [replay_search(p, weak) for p in problems]
    assert sum(r.evaluations for r in replays) < 0.2 * sum(p.evaluations for p in problems)
    costs = np.array([r.cost for r in replays])
    recorded_costs = np.array([p.cost_realtime for p in problems])
    assert np.all(costs <= np.array([p.cost_default for p in problems]))  # still never worse than the defaults
    assert costs.mean() > recorded_costs.mean()  # a swarm of 16 points alone finds less


def test_cli_replay_reproduces_the_recorded_summary_and_a_search_key_moves_it(recorded, capsys, tmp_path):
    _, problems, gaps, path = recorded
    out = tmp_path / "replay.csv"
    assert main(["optgap", "--replay", str(path), "--json", "--out", str(out)]) == 0
    res = json.loads(capsys.readouterr().out)
    assert res["scenario"] == "tower-and-dome" and res["cycles"] == len(problems)
    assert res["share_attained_ge_0_9"] == res["recorded_share_attained_ge_0_9"]
    assert res["mean_cost_realtime"] == pytest.approx(np.mean([g.cost_realtime for g in gaps]), rel=1e-12)
    assert res["realtime_evaluations"] < res["recorded_realtime_evaluations"]
    assert len(out.read_text().splitlines()) == len(problems) + 1
    assert res["offline_solve_cpu_s"] == pytest.approx(sum(g.solve_cpu_s for g in gaps))  # the recorded solve's
    assert main(["optgap", "--replay", str(path)]) == 0  # the table: the note, then the cycles
    table = capsys.readouterr().out.splitlines()
    assert table[1].startswith("  replay: the search run again") and not table[1].endswith("0 cycles")
    assert table[2].split() == ["cycles", str(len(problems))]
    assert main(["optgap", "--replay", str(path), "--json", "--set", "planner.optimizer_screen_samples=64"]) == 0
    more = json.loads(capsys.readouterr().out)
    assert more["realtime_evaluations"] > res["realtime_evaluations"]
    assert more["mean_cost_best"] <= res["mean_cost_best"]  # the recorded best, lowered where the replay beat it


def test_cli_replay_errors_are_one_line(recorded, capsys, tmp_path):
    _, _, _, path = recorded
    assert main(["optgap", "--replay", str(path), "--set", "planner.weight_track=5"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("flowtrack: error: --set planner.weight_track: a replay runs the search again")
    assert err.count("\n") == 1 and "planner.pso_min_iterations" in err
    assert main(["optgap", "--replay", str(path), "--set", "planner.pso_particles=0"]) == 2
    scenario = SCENARIOS_DIR / "tower-and-dome.toml"  # the scenario loader checks the value
    assert capsys.readouterr().err == f"flowtrack: error: {scenario}: planner.pso_particles: must be >= 2, got 0\n"
    assert main(["optgap", "--replay", str(tmp_path / "none.pkl")]) == 2
    assert capsys.readouterr().err == f"flowtrack: error: --replay {tmp_path / 'none.pkl'}: no such file\n"
    junk = tmp_path / "junk.pkl"
    junk.write_text("not a pickle")
    assert main(["optgap", "--replay", str(junk)]) == 2
    assert capsys.readouterr().err.startswith(
        f"flowtrack: error: --replay {junk}: not a file written by optgap --save ("
    )
    assert main(["optgap", "tower-and-dome", "--replay", str(path)]) == 2
    assert capsys.readouterr().err == (
        "flowtrack: error: --replay FILE: the scenario, model, seed and problems are the file's "
        "(no SCENARIO, --model, --seed or --save)\n"
    )
    data = pickle.loads(path.read_bytes())  # a save whose scenario file now gives another planner
    data["planner"] = data["planner"].with_keys(weight_track=7.0)
    moved = tmp_path / "moved.pkl"
    moved.write_bytes(pickle.dumps(data))
    assert main(["optgap", "--replay", str(moved)]) == 2
    assert capsys.readouterr().err == (
        f"flowtrack: error: --replay {moved}: {scenario} now gives planner.weight_track = 10.0, not the recorded 7.0\n"
    )
    assert main(["optgap", "tower-and-dome", "--save", str(tmp_path)]) == 2  # checked before flying
    assert capsys.readouterr().err == f"flowtrack: error: --save {tmp_path}: is a folder, not a file\n"
    assert main(["optgap"]) == 2
    assert capsys.readouterr().err == "flowtrack: error: optgap: give a SCENARIO (or --replay FILE)\n"
