"""The flowtrack pytest plugin: scenario files as test items, run the way a user runs pytest."""

from __future__ import annotations

import os
import re
import shlex
import subprocess
import sys
from pathlib import Path

import pytest
from test_batch import write_scenario

from flowtrack.sim.batch.plan import derive_seed
from flowtrack.sim.scenario.loader import load_scenario
from flowtrack.sim.scenario.spec import ScenarioError

BIN = Path(sys.executable).parent
TIMEOUT_S = 180


def pytest_in(cwd: Path, *args: str) -> subprocess.CompletedProcess:
    """A fresh ``python -m pytest`` in ``cwd`` (the plugin comes in through its entry point)."""
    env = {k: v for k, v in os.environ.items() if not k.startswith("PYTEST_")}
    env["PATH"] = os.pathsep.join([str(BIN), env.get("PATH", "")])
    return subprocess.run(
        [sys.executable, "-m", "pytest", "-p", "no:cacheprovider", *args],
        cwd=cwd,
        env=env,
        capture_output=True,
        text=True,
        timeout=TIMEOUT_S,
    )


@pytest.fixture()
def folder(tmp_path):
    """Two scenarios that meet their bounds, one that cannot (1 km of clearance), one unrelated TOML."""
    d = tmp_path / "regress"
    d.mkdir()
    write_scenario(d, "alpha", seed=3)
    write_scenario(d, "beta", seed=7)
    write_scenario(d, "gamma", seed=11, min_clearance_m=1000.0)
    (d / "settings.toml").write_text('[tool.something]\nformat = "not a scenario"\n')
    return d


def test_a_folder_of_scenarios_gives_one_item_each_and_names_the_failed_bound(folder):
    out = pytest_in(folder.parent, "regress", "-q")
    text = out.stdout + out.stderr
    assert out.returncode == 1, text
    assert re.search(r"\b1 failed, 2 passed\b", text), text
    # the failure: metric, bound and value, and the command that re-runs it
    line = next(ln for ln in text.splitlines() if ln.strip().startswith("min_clearance_m:"))
    value = float(re.search(r"min_clearance_m: (\S+) \(bound >= 1000\) FAILED", line).group(1))
    assert value < 1000.0
    rerun = next(ln for ln in text.splitlines() if ln.startswith("re-run: ")).removeprefix("re-run: ")
    assert rerun == "flowtrack run regress/gamma.toml --seed 11"
    assert "settings.toml" not in text
    # the command reproduces the failure: exit 1, the same value
    env = dict(os.environ, PATH=os.pathsep.join([str(BIN), os.environ.get("PATH", "")]))
    again = subprocess.run(
        shlex.split(rerun) + ["--no-rrd", "--out", str(folder / "rerun")],
        cwd=folder.parent,
        env=env,
        capture_output=True,
        text=True,
        timeout=TIMEOUT_S,
    )
    assert again.returncode == 1, again.stderr
    assert line.strip() in again.stdout


def test_seeds_and_models_options(folder):
    out = pytest_in(
        folder, "--collect-only", "-q", "--flowtrack-seeds", "3", "--flowtrack-models", "point-mass", "alpha.toml"
    )
    items = [ln for ln in out.stdout.splitlines() if "::" in ln]
    assert items == [f"alpha.toml::alpha[point-mass-seed={derive_seed(3, k)}]" for k in range(3)], out.stdout
    # a failing item with --flowtrack-models re-runs with --model
    run = pytest_in(folder, "-q", "--flowtrack-models", "point-mass", "gamma.toml")
    assert "re-run: flowtrack run gamma.toml --seed 11 --model point-mass" in run.stdout, run.stdout
    bad = pytest_in(folder, "--collect-only", "-q", "--flowtrack-models", "no-such-plane", "alpha.toml")
    assert bad.returncode != 0 and "no-such-plane" in bad.stdout + bad.stderr


def test_a_bad_scenario_is_a_collection_error_with_the_loaders_message(folder):
    bad = folder / "broken.toml"
    bad.write_text((folder / "alpha.toml").read_text().replace("speed_mps = 22.0", "speed_mps = -5.0"))
    with pytest.raises(ScenarioError) as info:
        load_scenario(bad)
    out = pytest_in(folder.parent, "regress", "-q")
    text = out.stdout + out.stderr
    assert out.returncode == 2, text  # collection errors stop the session
    assert "ERROR collecting regress/broken.toml" in text
    assert info.value.message in text
    assert "Traceback" not in text


def test_under_xdist_the_same_items_pass_and_fail(folder):
    out = pytest_in(folder.parent, "regress", "-q", "-n", "2")
    text = out.stdout + out.stderr
    assert out.returncode == 1, text
    assert re.search(r"\b1 failed, 2 passed\b", text), text
    assert "re-run: flowtrack run regress/gamma.toml --seed 11" in text


def test_toml_files_are_collected_only_when_asked(folder):
    project = folder.parent
    (project / "test_plain.py").write_text("def test_one():\n    assert 1 + 1 == 2\n")
    # no ini option, no path given: pytest walks the folder but the plugin leaves the TOML alone
    plain = pytest_in(project, "--collect-only", "-q")
    assert [ln for ln in plain.stdout.splitlines() if "::" in ln] == ["test_plain.py::test_one"], plain.stdout
    # the ini option adds the scenarios to a run without paths, once each even when also a testpath
    (project / "pytest.ini").write_text("[pytest]\ntestpaths = test_plain.py regress\nflowtrack_scenarios = regress\n")
    ini = pytest_in(project, "--collect-only", "-q")
    items = [ln for ln in ini.stdout.splitlines() if "::" in ln]
    assert sorted(items) == sorted(
        [
            "test_plain.py::test_one",
            "regress/alpha.toml::alpha[point-mass-seed=3]",
            "regress/beta.toml::beta[point-mass-seed=7]",
            "regress/gamma.toml::gamma[point-mass-seed=11]",
        ]
    ), ini.stdout
    # paths given: only those, the ini option does not add the others
    given = pytest_in(project, "--collect-only", "-q", "test_plain.py")
    assert [ln for ln in given.stdout.splitlines() if "::" in ln] == ["test_plain.py::test_one"], given.stdout


def test_a_baseline_batch_gives_compares_verdicts_and_its_gate(folder, tmp_path):
    """--flowtrack-baseline: the same flights are unchanged (exit 0); against a baseline that kept
    10 m more clearance on the one pair of alpha, every pair is worse by more than the 1 m
    tolerance, so the gate fails the session although every item met its bounds."""
    import dataclasses

    from flowtrack.sim.batch.engines import run_batch
    from flowtrack.sim.batch.plan import plan_batch
    from flowtrack.sim.batch.rows import RESULTS_FILE, read_rows, result_columns, write_sorted

    (folder / "gamma.toml").unlink()
    base = tmp_path / "base"
    run_batch(plan_batch([folder / "alpha.toml", folder / "beta.toml"], seeds=1), base, workers=0, progress=False)
    out = pytest_in(folder.parent, "regress", "-q", "--flowtrack-baseline", str(base))
    text = out.stdout + out.stderr
    assert out.returncode == 0, text
    assert "flowtrack verdicts against the baseline" in text and "gate passed" in text
    assert re.search(r"alpha \(point-mass, lgvf-ifds\)\s+unchanged\s+1 pairs", text), text
    better = tmp_path / "better"
    better.mkdir()
    rows = [
        dataclasses.replace(r, min_clearance_m=r.min_clearance_m + 10.0) if r.scenario == "alpha" else r
        for r in read_rows(base / RESULTS_FILE)
    ]
    write_sorted(better / RESULTS_FILE, result_columns(()), rows)
    out = pytest_in(folder.parent, "regress", "-q", "-n", "2", "--flowtrack-baseline", str(better))
    text = out.stdout + out.stderr
    assert out.returncode == 1, text
    assert re.search(r"\b2 passed\b", text) and "gate FAILED" in text, text
    assert (
        "min_clearance_m: inconclusive: 1 pairs: Wilcoxon cannot reach α = 0.05 below 6 pairs; every pair is "
        "worse by more than the tolerance"
    ) in text
    assert "alpha (point-mass, lgvf-ifds): min_clearance_m worse by more than 1 on every one of 1 pairs" in text
