"""A planner written by a user (docs/planners.md), installed as an entry point by the tiny test
package tests/support/user_planner (``flowtrack_pursuit`` and its dist-info), flown through ``run``,
``batch``, the pytest plugin and ``compare`` against lgvf-ifds."""

from __future__ import annotations

import csv
import json
import os
import re
from pathlib import Path

import pytest
from test_planner_kinds import USER
from test_pytest_plugin import pytest_in

from flowtrack.sim.tools.cli import main

DOC = Path(__file__).resolve().parents[2] / "docs" / "planners.md"
CHASE = """format = 1
name = "chase"
duration_s = 60.0
seed = 5
[uav]
model = "point-mass"
position_m = [0.0, -400.0, 100.0]
heading_deg = 0.0
speed_mps = 20.0
[target]
position_m = [0.0, 0.0, 0.0]
velocity_mps = [2.0, 0.0, 0.0]
[planner]
{kind}standoff_radius_m = 150.0
standoff_height_m = 100.0
[expect]
settle_s = 30.0
collisions = 0
standoff_error_rms_m = 40.0
"""


@pytest.fixture
def chase(tmp_path, monkeypatch) -> Path:
    monkeypatch.syspath_prepend(str(USER))
    monkeypatch.setenv("PYTHONPATH", str(USER))
    path = tmp_path / "chase.toml"
    path.write_text(CHASE.format(kind=""))
    return path


def test_the_docs_example_is_the_test_package():
    block = re.search(r"```python\n(.*?)```", DOC.read_text(encoding="utf-8"), re.S).group(1)
    assert block == (USER / "flowtrack_pursuit" / "__init__.py").read_text(encoding="utf-8")
    assert len(block.splitlines()) <= 45


def test_run_flies_the_entry_point(chase, tmp_path, capsys):
    out = tmp_path / "run"
    code = main(["run", str(chase), "--set", "planner.kind=pursuit", "--no-rrd", "--out", str(out)])
    metrics = json.loads((out / "metrics.json").read_text())
    assert code == 0, capsys.readouterr()
    assert metrics["termination"] == "completed"
    assert 0.0 < metrics["metrics"]["standoff_error_rms_m"] < 40.0


def test_batch_and_compare_against_lgvf_ifds(chase, tmp_path, capsys):
    dirs = {}
    for kind in ("lgvf-ifds", "pursuit"):
        dirs[kind] = tmp_path / kind
        assert (
            main(
                [
                    "batch",
                    str(chase),
                    "--seeds",
                    "3",
                    "--set",
                    f"planner.kind={kind}",
                    "--workers",
                    "0",
                    "--out",
                    str(dirs[kind]),
                    "--no-progress",
                ]
            )
            == 0
        )
    rows = list(csv.DictReader((dirs["pursuit"] / "results.csv").open()))
    assert [json.loads(r["overrides"])["planner.kind"] for r in rows] == ["pursuit"] * 3
    capsys.readouterr()
    # The pursuit flies straight at a point ahead on the circle, with no filter: its standoff error
    # is larger than LGVF-IFDS's on every seed, and compare's gate says so.
    code = main(["compare", str(dirs["lgvf-ifds"]), str(dirs["pursuit"])])
    text = capsys.readouterr().out
    assert code == 1
    assert "chase (point-mass, lgvf-ifds -> pursuit): standoff_error_rms_m worse by more than" in text
    assert "on every one of 3 pairs" in text


def test_the_pytest_plugin_flies_a_scenario_of_that_kind(tmp_path, monkeypatch):
    folder = tmp_path / "regress"
    folder.mkdir()
    (folder / "chase.toml").write_text(CHASE.format(kind='kind = "pursuit"\n'))
    (folder / "typo.toml").write_text(CHASE.format(kind='kind = "pursiut"\n'))
    monkeypatch.setenv("PYTHONPATH", os.pathsep.join([str(USER), os.environ.get("PYTHONPATH", "")]))
    out = pytest_in(tmp_path, "regress", "-q", "--continue-on-collection-errors")
    text = out.stdout + out.stderr
    assert re.search(r"\b1 passed\b", text) and re.search(r"\b1 error\b", text), text
    assert 'planner.kind: unknown planner kind "pursiut"; did you mean "pursuit"?' in text
