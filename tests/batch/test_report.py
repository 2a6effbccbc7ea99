"""flowtrack report: summary numbers, plots, worst runs and their re-run commands."""

from __future__ import annotations

import dataclasses
import json
import shlex
from argparse import Namespace
from pathlib import Path

import numpy as np
import pytest
from test_batch import fake_runner, write_scenario

from flowtrack.sim.batch import report
from flowtrack.sim.batch.engines import run_batch
from flowtrack.sim.batch.plan import plan_batch
from flowtrack.sim.batch.rows import read_rows
from flowtrack.sim.run.results import Termination
from flowtrack.sim.scenario.overrides import parse_grid, parse_override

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
        [scen],
        seeds=4,
        sets=[("planner.orbit", "cw")],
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
    assert f"| alpha | point-mass | lgvf-ifds | {len(alpha)} | {a_pass} | {100 * a_pass / len(alpha):.1f} % |" in md
    clear = np.array([r.min_clearance_m for r in alpha])
    expected = report.percentile_row(clear)
    assert expected[2] == f"{np.percentile(clear, 5):.4g}"
    assert "| min_clearance_m | " + " | ".join(expected) + " |" in md
    assert "| boom | point-mass | lgvf-ifds | 16 | 0 | 0.0 % | 16 |" in md  # every boom run raised


def test_worst_runs_come_first_with_commands_that_rerun_them(batch_dir):
    rows = read_rows(batch_dir / "results.csv")
    worst = sorted(rows, key=report.badness)
    assert worst[0].termination is Termination.ERROR  # errors rank first
    completed = [r for r in worst if r.completed]
    failing = [r for r in completed if r.expect_failed]
    assert completed[: len(failing)] == failing  # then failed bounds
    passing = completed[len(failing) :]
    clear = [r.min_clearance_m for r in passing]
    assert clear == sorted(clear)  # then least clearance

    row = next(r for r in rows if r.grid_value("planner.optimize") == "false" and r.seed_index == 2)
    argv = shlex.split(report.rerun_command(row, "/tmp/x y"))
    assert argv[:3] == ["flowtrack", "run", row.scenario_path]
    assert argv[argv.index("--seed") + 1] == str(row.seed)
    assert argv[argv.index("--model") + 1] == "point-mass"
    assert argv[argv.index("--out") + 1] == "/tmp/x y"
    sets = dict(parse_override(argv[i + 1]) for i, a in enumerate(argv) if a == "--set")
    assert (
        sets
        == json.loads(row.to_cells()["overrides"])
        == row.overrides
        == {
            "planner.orbit": "cw",
            "planner.rho0": 2.0 if row.grid_value("planner.rho0") == "2.0" else 0.5,
            "planner.optimize": False,
        }
    )

    report.build_report(batch_dir)
    md = (batch_dir / "report.md").read_text()
    assert "flowtrack view " + str(batch_dir / "worst" / str(worst[0].index)) in md
    assert f"#{worst[0].index} {worst[0].run_id}" in md


def test_report_of_an_empty_directory_is_an_error(tmp_path, capsys):
    assert report.report_handler(Namespace(dir=str(tmp_path), no_html=True)) == 2
    assert "no results" in capsys.readouterr().err


def test_failures_name_bound_and_value(tmp_path):
    scen = tmp_path / "scen"
    scen.mkdir()
    write_scenario(scen, "beta", seed=7, min_clearance_m=9.0)
    batch_dir = tmp_path / "out"
    run_batch(plan_batch([scen], seeds=6), batch_dir, workers=0, runner=fake_runner, progress=False)
    rep = report.build_report(batch_dir, html_too=False)
    md = (batch_dir / "report.md").read_text()
    rows = read_rows(batch_dir / "results.csv")
    failed = [r for r in rows if "min_clearance_m" in r.expect_failed]
    assert failed, "the fixture batch has runs that miss their clearance bound"
    # every listed failure says value and bound, never just the key
    assert "failed: min_clearance_m " in md and "(bound >= " in md
    assert "failed: min_clearance_m;" not in md and not md.rstrip().endswith("failed: min_clearance_m")
    assert rep.files[0] == batch_dir / "report.md" and all(p.is_file() for p in rep.files)


def test_plots_have_titles_bounds_and_integer_count_axes(batch_dir, monkeypatch):
    import matplotlib.axes

    seen = {}
    original = matplotlib.axes.Axes.axvline

    def spy(self, x, *a, **k):
        seen.setdefault(self.get_title() or "untitled", []).append(x)
        return original(self, x, *a, **k)

    monkeypatch.setattr(matplotlib.axes.Axes, "axvline", spy)
    groups = report.groups_of(read_rows(batch_dir / "results.csv"))
    facts = report.scenario_facts([r for rs in groups.values() for r in rs])
    drawn, notes = report.plot_distribution(groups, "min_clearance_m", "m", batch_dir / "c.png", "Clearance", facts)
    assert drawn
    # alpha's bound is 5 m, beta's 9 m; boom has no values and gets a note
    assert any(abs(x - 5.0) < 1e-12 for xs in seen.values() for x in xs)
    assert any(abs(x - 9.0) < 1e-12 for xs in seen.values() for x in xs)
    assert any("boom" in n and "not in this plot" in n for n in notes)


def test_report_warns_when_the_run_ends_before_settle(tmp_path, capsys):
    scen = tmp_path / "scen"
    scen.mkdir()
    p = write_scenario(scen, "short", seed=3, duration_s=8.0)
    p.write_text(p.read_text() + "settle_s = 10.0\n")  # appended to [expect]
    run_batch(plan_batch([scen], seeds=2), tmp_path / "out", workers=0, runner=fake_runner, progress=False)
    assert report.report_handler(Namespace(dir=str(tmp_path / "out"), no_html=True)) == 0
    err = capsys.readouterr().err
    assert "warning: short (point-mass): duration_s 8 s <= [expect] settle_s 10 s" in err
    assert "Warning: short (point-mass): duration_s 8 s" in (tmp_path / "out" / "report.md").read_text()


def test_family_table_for_generated_encounters(tmp_path):
    from flowtrack.sim.batch.report_numbers import family_table, inside_margin, safety_margin_of

    scen = tmp_path / "scen"
    scen.mkdir()
    for name in ("turning-s0-0000", "turning-s0-0001", "popups-s0-0000", "alpha"):
        write_scenario(scen, name, seed=3)
    run_batch(plan_batch([scen], seeds=2), tmp_path / "out", workers=0, runner=fake_runner, progress=False)
    rows = read_rows(tmp_path / "out" / "results.csv")
    table = family_table(rows)
    assert [r[0] for r in table.rows] == ["popups", "turning"]  # alpha is no generated family
    turning = [r for r in rows if r.scenario.startswith("turning")]
    row = dict(zip(table.header, table.rows[1]))
    assert row["runs"] == str(len(turning)) == "4"
    assert row["collisions"] == str(sum(r.collisions for r in turning))
    settled = sum(r.settle_time_s is not None for r in turning)
    assert row["settle rate"] == f"{100.0 * settled / 4:.1f} %" and row["never settled"] == str(4 - settled)
    # Runs inside the margin: below the generator's 10 m, or below a margin the run overrode.
    inside = sum(r.min_clearance_m < 10.0 for r in turning)
    assert row["runs inside safety margin"] == str(inside)
    for margin, expected in ((1e6, 4), (-1e6, 0)):
        moved = [dataclasses.replace(r, overrides={**r.overrides, "planner.safety_margin_m": margin}) for r in turning]
        assert safety_margin_of(moved[0]) == margin and inside_margin(moved) == expected
        assert dict(zip(table.header, family_table(moved).rows[0]))["runs inside safety margin"] == str(expected)
    md = (report.build_report(tmp_path / "out", html_too=False).files[0]).read_text()
    assert "## Per family (generated encounters)" in md and "Worst turning run" in md


def test_a_campaign_report_summarises_by_family(tmp_path):
    """Only generated encounters: no row per encounter (a 1000-file campaign would list 1000), but
    the encounters with a failed run, and percentiles per family instead of per encounter."""
    scen = tmp_path / "scen"
    scen.mkdir()
    names = ("turning-s0-0000", "turning-s0-0001", "turning-s0-0002", "popups-s0-0000")
    for name in names:  # one with a clearance bound that its run misses
        write_scenario(scen, name, seed=3, min_clearance_m=1e6 if name == "turning-s0-0001" else -1e6)
    run_batch(plan_batch([scen], seeds=1), tmp_path / "out", workers=0, runner=fake_runner, progress=False)
    rows = read_rows(tmp_path / "out" / "results.csv")
    failed = {r.scenario for r in rows if not r.passed}
    assert failed == {"turning-s0-0001"}
    md = (report.build_report(tmp_path / "out", html_too=False).files[0]).read_text()
    listed = md.split("## Encounters with a failed run")[1].split("## Per family")[0]
    assert "4 generated encounters, 1 with a failed run" in listed and "## Per scenario" not in md
    assert {n for n in names if f"| {n} |" in listed} == failed
    assert "### turning (point-mass, lgvf-ifds): metric percentiles over 3 runs" in md
    assert not any(f"### {n} (" in md for n in names)
    # The same encounters over several seeds are a study of each: the per-scenario report.
    run_batch(plan_batch([scen], seeds=2), tmp_path / "seeds", workers=0, runner=fake_runner, progress=False)
    md = (report.build_report(tmp_path / "seeds", html_too=False).files[0]).read_text()
    assert "## Per scenario" in md and all(f"### {n} (" in md for n in names)


def test_report_scores_the_planner_against_the_oracle(batch_dir, monkeypatch):
    from flowtrack.sim.oracle import command

    monkeypatch.setattr(command, "oracle_standoff_rms", lambda path, seed=None, cache=None: 2.0)
    md = report.build_report(batch_dir, html_too=False, oracle=True).files[0].read_text()
    assert "## The planner's score against the oracle" in md
    alpha = [r.standoff_error_rms_m for r in read_rows(batch_dir / "results.csv") if r.scenario == "alpha"]
    med = float(np.median(alpha))
    assert f"| alpha | point-mass | lgvf-ifds | {med:.4g} | 2 | {med / 2.0:.1f} |" in md


def test_grid_points_get_compares_verdicts_against_the_first(batch_dir):
    """The stand-in runner's clearance is 10 rho0 plus a draw of the seed: rho0 = 2 keeps exactly
    15 m more on each of the 4 seeds (too few pairs to show it: inconclusive, with why); the
    optimize key changes nothing in it (unchanged, every difference 0)."""
    report.build_report(batch_dir)
    md = (batch_dir / "report.md").read_text()
    assert "## Grid points against the first, run by run" in md
    assert (
        "| alpha | point-mass | planner.rho0=2.0, planner.optimize=true | min_clearance_m | 4 | 15 | inconclusive | "
        "4 pairs: Wilcoxon cannot reach α = 0.05 below 6 pairs; every pair is better by more than the tolerance"
    ) in md
    assert (
        "| alpha | point-mass | planner.rho0=0.5, planner.optimize=false | min_clearance_m | 4 | 0 | unchanged | "
        "all 4 differences are exactly 0 |"
    ) in md


def test_the_report_labels_rows_by_planner_kind(tmp_path):
    scen = tmp_path / "scen"
    scen.mkdir()
    write_scenario(scen, "alpha", seed=3)
    plan = plan_batch([scen], seeds=2, grid=[parse_grid("planner.kind=lgvf-ifds,lgvf-apf")])
    run_batch(plan, tmp_path / "out", workers=0, runner=fake_runner, progress=False)
    md = report.build_report(tmp_path / "out", html_too=False).files[0].read_text()
    assert "| scenario | model | planner | runs |" in md
    for kind in ("lgvf-ifds", "lgvf-apf"):
        assert f"| alpha | point-mass | {kind} | 2 |" in md
        assert f"### alpha (point-mass, {kind}): metric percentiles over 2 runs" in md


def test_a_campaign_report_scores_each_familys_worst_and_median_run_against_the_oracle(tmp_path, monkeypatch):
    """Only two oracle solves per family (its worst and its median run), none per encounter."""
    from flowtrack.sim.batch.report_oracle import family_picks
    from flowtrack.sim.oracle import command

    scen = tmp_path / "scen"
    scen.mkdir()
    for name in ("turning-s0-0000", "turning-s0-0001", "turning-s0-0002", "alpha"):
        write_scenario(scen, name, seed=3)
    run_batch(plan_batch([scen], seeds=1), tmp_path / "out", workers=0, runner=fake_runner, progress=False)
    solved = []

    def oracle(path, seed=None, cache=None):
        solved.append((Path(path).stem, seed))
        return 2.0

    monkeypatch.setattr(command, "oracle_standoff_rms", oracle)
    md = report.build_report(tmp_path / "out", html_too=False, oracle=True).files[0].read_text()
    rows = read_rows(tmp_path / "out" / "results.csv")
    turning = [r for r in rows if r.scenario.startswith("turning")]
    picks = dict(family_picks(turning))
    rms = sorted(r.standoff_error_rms_m for r in turning)
    assert picks["median"].standoff_error_rms_m == rms[1]
    assert sorted(solved) == sorted(
        [("alpha", None)] + [(picks[w].scenario, picks[w].seed) for w in ("worst", "median")]
    )  # the bundled-style file once, the family twice
    for which in ("worst", "median"):
        r = picks[which]
        line = (
            f"| turning | point-mass | lgvf-ifds | {which} | #{r.index} {r.run_id} | {r.standoff_error_rms_m:.4g} | 2 |"
        )
        assert line in md
