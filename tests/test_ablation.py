"""The ablation table is computed from batch rows correctly (hand-made rows, known answers)."""

import itertools
import math

import pytest

from flowtrack.sim.batch.ablation import MODES, markdown_table, obstacle_scenarios, summarise
from flowtrack.sim.batch.rows import ResultRow
from flowtrack.sim.results import Termination

_index = itertools.count()


def row(scenario, collisions, clearance, standoff, settle, ms=1.0, error=""):
    """A hand-made results row; ``None`` is a metric the run did not report."""
    i = next(_index)
    return ResultRow(
        index=i, run_id=f"{scenario}/seed={i}/point-mass", scenario=scenario, scenario_path=f"/s/{scenario}.toml",
        seed_index=0, seed=i, model="point-mass", termination=Termination.ERROR if error else Termination.COMPLETED,
        passed=not error, error=error, collisions=collisions, min_clearance_m=clearance, standoff_error_rms_m=standoff,
        settle_time_s=settle, planner_ms_mean=None if error else ms, planner_ms_max=None if error else ms * 3,
    )


def test_summary_counts_collisions_and_averages_over_seeds():
    rows = {"lgvf": [row("a", 2, -5.0, 10.0, 50.0), row("a", 0, 4.0, 20.0, None), row("a", 1, -1.0, 30.0, 70.0)],
            "ifds-fixed": [row("a", 0, 12.0, 40.0, 80.0), row("a", 0, 8.0, 60.0, 100.0, error="")]}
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
    rows = {"lgvf": [row("a", 0, 5.0, 10.0, 1.0), row("a", None, None, None, None, error="boom")]}
    (r,) = summarise(rows)
    assert r.runs == 2 and r.errors == 1 and r.standoff_error_rms_m == 10.0


def test_four_modes_and_every_obstacle_scenario():
    assert list(MODES) == ["lgvf", "ifds-flow", "ifds-fixed", "ifds-optimised"]
    assert ("planner.turn_guard", False) in MODES["ifds-flow"]
    names = {p.stem for p in obstacle_scenarios()}
    assert {"circle-cutter", "obstacle-field", "moving-threat", "popup-road"} <= names
    assert "track-stationary" not in names


def test_standoff_over_oracle_column(tmp_path):
    """The planner's score: mean settled standoff RMS ÷ the oracle's, per scenario, in the table."""
    rows = {"ifds-fixed": [row("a", 0, 40.0, 30.0, 10.0), row("a", 0, 41.0, 50.0, 12.0)]}
    table = summarise(rows, {"a": 8.0})
    assert table[0].standoff_over_oracle == pytest.approx(40.0 / 8.0)
    md = markdown_table(table)
    assert "standoff RMS ÷ oracle" in md.splitlines()[0] and "| 5.0 |" in md
    assert math.isnan(summarise(rows)[0].standoff_over_oracle)  # no oracle: no ratio
