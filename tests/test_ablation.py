"""The ablation table is computed from batch rows correctly (hand-made rows, known answers)."""

import math

from flowtrack.sim.batch.ablation import MODES, markdown_table, obstacle_scenarios, summarise


def row(scenario, collisions, clearance, standoff, settle, ms=1.0, error=""):
    return {"scenario": scenario, "collisions": str(collisions), "min_clearance_m": str(clearance),
            "standoff_error_rms_m": str(standoff), "settle_time_s": settle, "planner_ms_mean": str(ms),
            "planner_ms_max": str(ms * 3), "error": error}


def test_summary_counts_collisions_and_averages_over_seeds():
    rows = {"lgvf": [row("a", 2, -5.0, 10.0, "50"), row("a", 0, 4.0, 20.0, ""), row("a", 1, -1.0, 30.0, "70")],
            "ifds-fixed": [row("a", 0, 12.0, 40.0, "80"), row("a", 0, 8.0, 60.0, "100", error="")]}
    out = {r.mode: r for r in summarise(rows)}
    lg = out["lgvf"]
    assert (lg.runs, lg.runs_with_collision, lg.collisions) == (3, 2, 3)
    assert lg.min_clearance_m == -5.0 and math.isclose(lg.mean_min_clearance_m, -2.0 / 3.0)
    assert lg.standoff_error_rms_m == 20.0
    assert lg.settle_time_s == 60.0 and lg.unsettled == 1
    fx = out["ifds-fixed"]
    assert (fx.runs_with_collision, fx.min_clearance_m, fx.standoff_error_rms_m) == (0, 8.0, 50.0)
    table = markdown_table(summarise(rows))
    assert "| a | lgvf | 3 | 2 | 3 | -5.0 |" in table


def test_error_rows_are_counted_not_averaged():
    rows = {"lgvf": [row("a", 0, 5.0, 10.0, "1"), row("a", "", "", "", "", error="boom")]}
    (r,) = summarise(rows)
    assert r.runs == 2 and r.errors == 1 and r.standoff_error_rms_m == 10.0


def test_four_modes_and_every_obstacle_scenario():
    assert list(MODES) == ["lgvf", "ifds-flow", "ifds-fixed", "ifds-optimised"]
    assert ("planner.turn_guard", False) in MODES["ifds-flow"]
    names = {p.stem for p in obstacle_scenarios()}
    assert {"circle-cutter", "obstacle-field", "moving-threat", "popup-road"} <= names
    assert "track-stationary" not in names
