"""flowtrack compare: pairing, statistics, verdicts and the exit status of the gate."""

from __future__ import annotations

import dataclasses
import json
import os
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from conftest import ROOT

from flowtrack.sim.batch import compare
from flowtrack.sim.batch.engines import run_batch
from flowtrack.sim.batch.plan import plan_batch
from flowtrack.sim.batch.rows import RESULTS_FILE, read_rows, result_columns, write_sorted
from flowtrack.sim.batch.verdicts import Verdict
from flowtrack.sim.run.results import Termination
from flowtrack.sim.tools.cli import main as flowtrack

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"
SEEDS = 6

#: A point-mass orbit (150 m around a parked target) that passes through a tower: without
#: avoidance the UAV flies through it on every seed, with IFDS it goes around.
ORBIT_THROUGH_TOWER = """\
format = 1
name = "{name}"
duration_s = 60.0
seed = {seed}

[uav]
model = "point-mass"
position_m = [-300.0, 0.0, 100.0]
heading_deg = 0.0
speed_mps = 22.0

[target]
position_m = [0.0, 0.0, 0.0]
velocity_mps = [0.0, 0.0, 0.0]

[[obstacles]]
name = "tower"
shape = "cylinder"
base_m = [{x}, {y}, 0.0]
radius_m = 25.0
height_m = 200.0

[planner]
standoff_radius_m = 150.0
standoff_height_m = 100.0
optimize = false
{planner_extra}
[expect]
collisions = 0
min_clearance_m = 5.0
"""


def write_orbit_scenarios(d: Path, planner_extra: str = "") -> None:
    d.mkdir(parents=True, exist_ok=True)
    for name, seed, x, y in (("north-tower", 3, 0.0, 150.0), ("east-tower", 8, 150.0, 0.0)):
        (d / f"{name}.toml").write_text(
            ORBIT_THROUGH_TOWER.format(name=name, seed=seed, x=x, y=y, planner_extra=planner_extra)
        )


@pytest.fixture(scope="module")
def batches(tmp_path_factory):
    """The same 12 runs (2 scenarios x 6 seeds) with IFDS and with ``planner.avoidance = none``."""
    d = tmp_path_factory.mktemp("compare")
    write_orbit_scenarios(d / "scen")
    for name, sets in (("ifds", []), ("none", [("planner.avoidance", "none")])):
        out = run_batch(plan_batch([d / "scen"], seeds=SEEDS, sets=sets), d / name, workers=2, progress=False)
        assert [r.error for r in out.rows] == [""] * 2 * SEEDS
    return d


def run_compare(capsys, *args) -> tuple[int, str]:
    code = flowtrack(["compare", *map(str, args)])
    return code, capsys.readouterr().out


def test_a_batch_against_itself_is_unchanged_everywhere(batches, capsys, tmp_path):
    code, out = run_compare(capsys, batches / "ifds", batches / "ifds", "--json", "--out", tmp_path)
    assert code == 0
    data = json.loads(out)
    assert data["passed"] is True and data["gate_failures"] == []
    assert [s["verdict"] for s in data["scenarios"]] == ["unchanged", "unchanged"]
    assert data["only_base"] == data["only_new"] == []
    for s in data["scenarios"]:
        assert s["pairs"] == SEEDS
        for m in s["metrics"]:
            assert m["mean_diff"] in (0.0, None)
            # "unchanged" only with pairs whose differences are all zero; no value at all is no evidence
            assert m["verdict"] == ("unchanged" if m["pairs"] else "inconclusive"), m
            assert m["p_value"] in (1.0, None)
    assert data["files"] == [str(tmp_path / "compare.md")]  # nothing regressed: no plot


def test_ifds_to_no_avoidance_fails_and_names_collisions_and_clearance(batches, capsys):
    code, out = run_compare(capsys, batches / "ifds", batches / "none")
    assert code == 1
    none_rows = read_rows(batches / "none" / RESULTS_FILE)
    assert all(r.collisions > 0 for r in none_rows)  # the scenarios do what they are for
    for r in none_rows:
        assert f"new collision: {r.run_id}" in out
    for scenario in ("north-tower", "east-tower"):
        assert re.search(rf"{scenario} \(point-mass, lgvf-ifds\)\s+regressed\s+6 pairs\s+6 paired runs collide", out), (
            out
        )
        assert re.search(
            rf"{scenario} \(point-mass, lgvf-ifds\): min_clearance_m regressed beyond 1 \(mean [\d.]+ -> -[\d.]+, "
            rf"p = 0\.0312\)",
            out,
        ), out
    md = batches / "none" / "compare.md"
    plot = batches / "none" / "compare-min_clearance_m.png"
    assert f"wrote {md}" in out and f"wrote {plot}" in out
    assert plot.read_bytes()[:8] == PNG_MAGIC
    text = md.read_text()
    assert "## Gate: FAILED" in text and "## New collisions" in text and "](compare-min_clearance_m.png)" in text


def test_no_avoidance_to_ifds_is_an_improvement(batches, capsys, tmp_path):
    code, out = run_compare(capsys, batches / "none", batches / "ifds", "--json", "--out", tmp_path)
    assert code == 0
    data = json.loads(out)
    for s in data["scenarios"]:
        assert s["verdict"] == "improved", s["reasons"]
        assert len(s["removed_collisions"]) == SEEDS
        clearance = next(m for m in s["metrics"] if m["metric"] == "min_clearance_m")
        assert clearance["verdict"] == "improved" and clearance["mean_diff"] > 1.0
        assert clearance["ci_low"] <= clearance["mean_diff"] <= clearance["ci_high"]
        # tracking errors: every pair has a base collision, so none is compared (and counted so)
        standoff = next(m for m in s["metrics"] if m["metric"] == "standoff_error_rms_m")
        assert (standoff["pairs"], standoff["excluded_for_collision"]) == (0, SEEDS)


def _subset(src: Path, dst: Path, keep) -> Path:
    rows = [r for r in read_rows(src / RESULTS_FILE) if keep(r)]
    dst.mkdir(parents=True, exist_ok=True)
    write_sorted(dst / RESULTS_FILE, result_columns(()), rows)
    return dst


def test_unpaired_rows_are_listed(batches, capsys, tmp_path):
    dropped = read_rows(batches / "ifds" / RESULTS_FILE)[4]
    new = _subset(batches / "ifds", tmp_path / "new", lambda r: r.run_id != dropped.run_id)
    code, out = run_compare(capsys, batches / "ifds", new)
    assert code == 0
    assert f"unpaired (only in base): {dropped.run_id}" in out
    assert dropped.run_id in (new / "compare.md").read_text()


def test_with_few_pairs_a_consistent_loss_is_inconclusive_and_still_fails(batches, capsys, tmp_path):
    few = lambda r: r.scenario == "north-tower" and r.seed_index < 3
    base = _subset(batches / "ifds", tmp_path / "base", few)
    new = _subset(batches / "none", tmp_path / "new", few)
    code, out = run_compare(capsys, base, new, "--json")
    assert code == 1
    (s,) = json.loads(out)["scenarios"]
    clearance = next(m for m in s["metrics"] if m["metric"] == "min_clearance_m")
    assert clearance["pairs"] == 3 and clearance["p_value"] == pytest.approx(0.25)  # 2 / 2**3
    assert clearance["verdict"] == "inconclusive" and clearance["every_pair_worse"]
    assert clearance["why"].startswith("3 pairs: Wilcoxon cannot reach α = 0.05 below 6 pairs; every pair is worse")
    assert len(s["new_collisions"]) == 3 and s["verdict"] == "regressed"
    assert any(
        "min_clearance_m worse by more than 1 on every one of 3 pairs" in g for g in json.loads(out)["gate_failures"]
    )


def test_a_run_that_no_longer_completes_fails_the_gate(batches, capsys, tmp_path):
    rows = read_rows(batches / "ifds" / RESULTS_FILE)
    broken = dataclasses.replace(
        rows[0],
        termination=Termination.ERROR,
        passed=False,
        error="RuntimeError: boom",
        **{
            name: None
            for name in (
                "collisions",
                "min_clearance_m",
                "standoff_error_rms_m",
                "standoff_error_max_m",
                "height_error_rms_m",
                "settle_time_s",
            )
        },
    )
    (tmp_path / "new").mkdir()
    write_sorted(tmp_path / "new" / RESULTS_FILE, result_columns(()), [broken, *rows[1:]])
    c = compare.compare_batches(batches / "ifds", tmp_path / "new")
    assert not c.passed
    assert c.gate_failures == (f"{rows[0].scenario} (point-mass, lgvf-ifds): {rows[0].run_id} no longer completes",)
    sc = next(s for s in c.scenarios if s.scenario == rows[0].scenario)
    clearance = next(m for m in sc.metrics if m.metric == "min_clearance_m")
    assert (clearance.pairs, clearance.missing_new, clearance.missing_base) == (SEEDS - 1, 1, 0)


def test_statistics_helpers():
    assert compare.wilcoxon_p(np.zeros(8)) == 1.0
    d = np.array([1.0, 2.0, 3.0, 4.0, 5.0, 6.0])
    assert compare.wilcoxon_p(d) == pytest.approx(2.0 / 2**6)
    assert compare.wilcoxon_p(d[:5]) == pytest.approx(2.0 / 2**5)  # < 6 pairs cannot reach 0.05
    lo, hi = compare.bootstrap_ci(d)
    assert (lo, hi) == compare.bootstrap_ci(d)  # seeded: the same interval every time
    assert lo < d.mean() < hi and 1.0 <= lo and hi <= 6.0


def test_a_directory_without_results_is_a_usage_error(batches, tmp_path, capsys):
    assert flowtrack(["compare", str(batches / "ifds"), str(tmp_path)]) == 2
    assert "no results" in capsys.readouterr().err


def _snippet() -> str:
    text = (ROOT / "docs" / "batch.md").read_text()
    match = re.search(r"<!-- compare-gate -->\n```bash\n(.*?)```", text, re.S)
    assert match, "docs/batch.md lost its compare-gate snippet"
    return match.group(1)


@pytest.mark.parametrize(
    "change, gate",
    [('avoidance = "none"\n', 1), ("rho0 = 1.0\n", 0)],
    ids=["avoidance-off-fails", "same-flight-passes"],
)
def test_the_documented_gate_snippet_works_as_written(tmp_path, change, gate):
    """The docs' bash snippet in a git checkout: main flies IFDS; the change edits the scenarios."""
    repo = tmp_path / "repo"
    write_orbit_scenarios(repo / "scenarios")
    for f in (repo / "scenarios").glob("*.toml"):  # one scenario keeps the test short
        if f.stem != "north-tower":
            f.unlink()
    env = dict(
        os.environ,
        PATH=os.pathsep.join([str(Path(sys.executable).parent), os.environ.get("PATH", "")]),
        GIT_AUTHOR_NAME="t",
        GIT_AUTHOR_EMAIL="t@example.org",
        GIT_COMMITTER_NAME="t",
        GIT_COMMITTER_EMAIL="t@example.org",
    )
    git = lambda *a: subprocess.run(["git", *a], cwd=repo, env=env, check=True, capture_output=True)
    (repo / ".gitignore").write_text("runs/\n")
    git("init", "-q", "-b", "main")
    git("add", ".")
    git("commit", "-qm", "baseline")
    git("switch", "-qc", "change")
    write_orbit_scenarios(repo / "scenarios", planner_extra=change)
    (repo / "scenarios" / "east-tower.toml").unlink()
    git("commit", "-qam", "the change")
    out = subprocess.run(["bash", "-c", _snippet()], cwd=repo, env=env, capture_output=True, text=True, timeout=300)
    assert out.returncode == gate, out.stdout + out.stderr
    assert (
        subprocess.run(["git", "branch", "--show-current"], cwd=repo, capture_output=True, text=True).stdout
        == "change\n"
    )
    assert "north-tower (point-mass, lgvf-ifds)" in out.stdout
    assert ("gate FAILED" if gate else "gate passed") in out.stdout
    verdict = "regressed" if gate else "unchanged"  # rho0 = 1.0 is the default: the same flight
    assert re.search(rf"north-tower \(point-mass, lgvf-ifds\)\s+{verdict}\s+6 pairs", out.stdout), out.stdout
    assert (repo / "runs" / "gate" / "new" / "compare.md").exists()


def test_a_metric_no_run_measured_says_not_measured():
    """A metric NaN in every run of both batches (the settle time of runs that never settled)."""

    class _Row:
        collisions = 0

        def __init__(self, **values):
            self.values = values

        def value(self, name):
            return self.values.get(name, float("nan"))

    rule = next(r for r in compare.METRICS if r.name == "settle_time_s")
    pairs = [compare.Pair(_Row(collisions=0.0), _Row(collisions=0.0)) for _ in range(3)]
    c = compare.compare_metric(rule, "s", "point-mass", pairs, alpha=0.05)
    assert c.pairs == 0 and c.verdict is Verdict.INCONCLUSIVE
    assert c.why == "0 pairs: not measured: settle_time_s has no value in any run of either batch"
