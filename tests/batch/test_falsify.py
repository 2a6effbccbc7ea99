"""flowtrack falsify: the family's cube, the search against a weak planner, resume, bad input."""

from __future__ import annotations

import csv
import json
import math
import tomllib
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from flowtrack.sim.run.results import Metrics, RunResult, Termination
from flowtrack.sim.scenario.fairness import broken_rule
from flowtrack.sim.scenario.loader import load_scenario
from flowtrack.sim.search import falsify as F
from flowtrack.sim.search.ledger import CANDIDATES_FILE
from flowtrack.sim.search.space import dimension, encounter, layout
from flowtrack.sim.tools.cli import main

#: A weak planner: fixed default coefficients, no turn guard; short point-mass flights.
WEAK = {"duration_s": 60, "planner.turn_guard": False, "planner.optimize": False}


# ----------------------------------------------------------------------------------------------
# The cube
# ----------------------------------------------------------------------------------------------
def test_a_point_of_the_cube_is_an_encounter_of_the_family_and_always_the_same():
    u = np.random.default_rng(4).uniform(size=dimension("straight-road"))
    a = encounter("straight-road", u, "x", 3)
    assert a == encounter("straight-road", u, "x", 3)
    assert a["target"]["velocity_mps"] != [0.0, 0.0, 0.0]  # the family's own target motion
    assert 1 <= len(a["obstacles"]) <= 4  # and its own obstacle count
    speed = math.hypot(*a["target"]["velocity_mps"][:2])
    assert 3.0 - 1e-9 <= speed <= 10.0 + 1e-9  # 0.3 to 1 of half the UAV speed


def test_an_obstacles_coordinates_do_not_move_when_an_earlier_obstacle_changes_shape():
    """Each coordinate is one parameter: obstacle 1 keeps its place when obstacle 0's shape changes."""
    fam = "parked-clutter"
    slots = layout(fam)
    shape0 = min(
        (k for k in slots if len(k[0]) == 2 and k[0][1][0] == "_shape" and k[0][0][2] == 0), key=lambda k: k[0][1][1]
    )  # the first request of the first _shape call: its shape
    u = np.random.default_rng(0).uniform(size=len(slots))
    shapes, anchors = set(), set()
    for value in (0.05, 0.25, 0.45, 0.65, 0.85):
        u[slots[shape0]] = value
        raw = encounter(fam, u, "x", 0)
        if len(raw["obstacles"]) < 2:
            pytest.skip("this point draws one obstacle")
        shapes.add(raw["obstacles"][0]["shape"])
        o1 = raw["obstacles"][1]
        anchors.add(tuple(o1.get("center_m", o1.get("base_m"))[:2]))
    assert len(shapes) >= 4 and len(anchors) == 1


def test_falsify_finds_a_collision_that_random_draws_with_the_same_budget_miss(tmp_path):
    """Against fixed coefficients without the turn guard, 16 point-mass candidates of gusty (60 s
    flights): CMA-ES (a random design of 8, then one generation from the worst) finds a collision;
    the family's first 16 random draws keep more than 50 m."""
    found = {}
    for search in ("cma", "random"):
        req = F.Request(
            "gusty",
            16,
            1,
            "min_clearance",
            tmp_path / search,
            search=search,
            popsize=8,
            sigma0=0.1,
            confirm=0,
            overrides=WEAK,
            workers=0,
        )
        out = F.falsify(req, log=lambda *a, **k: None)
        rows = list(out.ledger.rows.values())
        assert len(rows) == 16 and len({r.id for r in rows}) == 16
        for r in rows:  # every candidate is a fair encounter of the family, flown point-mass
            assert broken_rule(load_scenario(r.file)) is None and r.model == "point-mass"
            assert tomllib.loads(Path(r.file).read_text())["planner"]["turn_guard"] is False
        found[search] = min(r.min_clearance_m for r in rows if r.min_clearance_m is not None)
        collided = [r for r in rows if (r.collisions or 0) > 0]
        assert (len(collided) > 0) == (search == "cma"), (search, found[search])
    assert found["cma"] < 0.0 and found["random"] > 50.0


# ----------------------------------------------------------------------------------------------
# Resume: a stand-in simulator (clearance from the encounter's geometry, no flight)
# ----------------------------------------------------------------------------------------------
CALLS: list[str] = []


def geometry_runner(scenario_path: str, overrides: dict, model: str | None, seed: int):
    raw = tomllib.loads(Path(scenario_path).read_text())
    CALLS.append(raw["name"])
    if len(CALLS) == INTERRUPT_AT[0]:
        raise KeyboardInterrupt
    start = np.array(raw["uav"]["position_m"][:2])
    gaps = [np.linalg.norm(np.array(o.get("center_m", o.get("base_m"))[:2]) - start) for o in raw["obstacles"]]
    clearance = float(min(gaps)) - 300.0 if gaps else None
    metrics = Metrics(
        collisions=int(clearance is not None and clearance < 0),
        min_clearance_m=clearance,
        min_clearance_by_obstacle_m={},
        standoff_error_rms_m=1.0,
        standoff_error_max_m=2.0,
        height_error_rms_m=1.0,
        settle_time_s=10.0,
        path_length_m=1.0,
        target_estimate_rmse_m=1.0,
        planner_ms_mean=0.1,
        planner_ms_max=0.1,
        sim_time_s=1.0,
        wall_time_s=0.01,
        real_time_factor=100.0,
    )
    return RunResult(raw["name"], model or "aerosonde", seed, Termination.COMPLETED, "", metrics, (), None, None)


INTERRUPT_AT = [0]


def _request(out: Path, search: str = "cma") -> F.Request:
    return F.Request(
        "crossing-threats",
        12,
        3,
        "min_clearance",
        out,
        search=search,
        popsize=4,
        confirm=2,
        workers=0,
        runner=geometry_runner,
    )


def _ledger(out: Path) -> list[tuple[str, float]]:
    with open(out / CANDIDATES_FILE, newline="") as fh:
        return [(r["id"], float(r["score"])) for r in csv.DictReader(fh)]


@pytest.mark.parametrize("stop_at", [3, 6, 9, 13])
def test_an_interrupted_falsification_resumes_with_no_candidate_lost_or_counted_twice(tmp_path, stop_at):
    CALLS.clear()
    INTERRUPT_AT[0] = 0
    F.falsify(_request(tmp_path / "whole"), log=lambda *a, **k: None)
    whole = _ledger(tmp_path / "whole")
    assert len(CALLS) == 12 + 2 and len(whole) == 12  # 12 screened, 2 confirmed

    CALLS.clear()
    INTERRUPT_AT[0] = stop_at  # the stop_at-th flight is interrupted (Ctrl-C, SIGTERM)
    with pytest.raises(KeyboardInterrupt):
        F.falsify(_request(tmp_path / "cut"), log=lambda *a, **k: None)
    flown_before = CALLS[: stop_at - 1]
    CALLS.clear()
    INTERRUPT_AT[0] = 0
    out = F.falsify(_request(tmp_path / "cut"), log=lambda *a, **k: None)
    assert _ledger(tmp_path / "cut") == whole  # the same candidates, the same scores
    assert not set(CALLS[:-2]) & set(flown_before)  # nothing screened twice
    assert sorted(CALLS[:-2] + flown_before) == sorted(i for i, _ in whole)  # and none lost
    assert [c.id for c, _ in out.confirmed] == [i for i, _ in sorted(whole, key=lambda r: r[1])[:2]]


def test_a_torn_ledger_row_is_dropped_and_taken_from_the_batch_file(tmp_path, capsys):
    CALLS.clear()
    INTERRUPT_AT[0] = 0
    F.falsify(_request(tmp_path / "r", "random"), log=lambda *a, **k: None)
    whole = _ledger(tmp_path / "r")
    path = tmp_path / "r" / CANDIDATES_FILE
    lines = path.read_text().splitlines()
    path.write_text("\n".join(lines[:-3]) + "\n" + lines[-3][:25])  # the last rows lost, one torn
    CALLS.clear()
    F.falsify(_request(tmp_path / "r", "random"), log=lambda *a, **k: None)
    assert _ledger(tmp_path / "r") == whole
    assert CALLS == []  # the lost rows came from screen/g*/results.csv, the confirmation was done
    assert "dropped 1 row(s)" in capsys.readouterr().err


def test_worst_files_carry_the_familys_bounds_and_both_fidelities_values(tmp_path):
    CALLS.clear()
    INTERRUPT_AT[0] = 0
    out = F.falsify(_request(tmp_path / "w"), log=lambda *a, **k: None)
    summary = json.loads((tmp_path / "w" / "summary.json").read_text())
    assert [c["id"] for c in summary["confirmed"]] == [c.id for c, _ in out.confirmed]
    for c in summary["confirmed"]:
        text = Path(c["worst_file"]).read_text()
        assert text.startswith("# flowtrack falsify crossing-threats") and "# aerosonde: min_clearance_m" in text
        assert load_scenario(c["worst_file"]).expect.collisions == 0
        assert c["screen"]["model"] == "point-mass" and c["confirm"]["model"] == "aerosonde"


# ----------------------------------------------------------------------------------------------
# Bad input: one line, exit 2
# ----------------------------------------------------------------------------------------------
@pytest.mark.parametrize(
    "args, message",
    [
        (["nope", "--budget", "5"], "unknown family 'nope'; `flowtrack generate --list` names them"),
        (["gusty", "--budget", "0"], "--budget must be >= 1, got 0"),
        (
            ["gusty", "--budget", "4", "--objective", "speed"],
            "--objective 'speed': not a metric falsify can search; give one of min_clearance, standoff",
        ),
        (["gusty", "--budget", "4", "--set", "planner.rho0"], "bad override 'planner.rho0': expected KEY=VALUE"),
        (["gusty", "--budget", "4", "--resume"], "nothing to resume (no falsify.json)"),
    ],
)
def test_bad_requests_are_one_line_errors_with_exit_2(tmp_path, capsys, args, message):
    out = tmp_path / "f"
    assert main(["falsify", *args, "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("flowtrack falsify: error: ") and message in err
    assert not (out / "falsify.json").exists()


def test_another_request_in_the_same_folder_is_refused(tmp_path, capsys):
    CALLS.clear()
    INTERRUPT_AT[0] = 0
    F.falsify(_request(tmp_path / "a"), log=lambda *a, **k: None)
    with pytest.raises(F.FalsifyError, match="differs in: budget"):
        F.falsify(replace(_request(tmp_path / "a"), budget=8), log=lambda *a, **k: None)
