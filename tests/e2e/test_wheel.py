"""The built wheel flies anywhere: from a new virtual environment outside the checkout, with only
the wheel installed, `flowtrack run` flies the bundled demo (aerosonde) and `flowtrack batch` of a
copied scenario flies aerosonde on a Dask LocalCluster; the wheel installs no top-level import
name but ``flowtrack``.

The new environment gets the wheel with ``--no-deps``; its third-party dependencies are this test
run's installed packages, linked into its site-packages (all but this checkout's editable
flowtrack and its ``.pth`` hook).  What is tested is the wheel: its code and package data, not the
checkout.
"""

from __future__ import annotations

import csv
import json
import os
import subprocess
import sys
import sysconfig
import venv
from pathlib import Path

import pytest
from conftest import ROOT

#: Building, installing and the first numba compile in the new environment take about a minute.
TIMEOUT_S = 600


@pytest.fixture(scope="module")
def wheel_env(tmp_path_factory):
    base = tmp_path_factory.mktemp("wheel")
    dist = base / "dist"
    subprocess.run(
        [sys.executable, "-m", "pip", "wheel", "--no-deps", "-q", "-w", str(dist), str(ROOT)],
        check=True,
        capture_output=True,
        timeout=TIMEOUT_S,
    )
    wheel = next(dist.glob("flowtrack-*.whl"))
    env_dir = base / "venv"
    venv.EnvBuilder(with_pip=False).create(env_dir)
    py = env_dir / "bin" / "python"
    site = Path(
        subprocess.run(
            [py, "-c", "import sysconfig; print(sysconfig.get_path('purelib'))"],
            check=True,
            capture_output=True,
            text=True,
        ).stdout.strip()
    )
    for entry in Path(sysconfig.get_path("purelib")).iterdir():
        # the dependencies as installed here, linked in; not this checkout's editable flowtrack
        if not entry.name.startswith(("flowtrack", "__editable__", "_flowtrack")) and entry.suffix != ".pth":
            (site / entry.name).symlink_to(entry)
    subprocess.run(
        [sys.executable, "-m", "pip", "--python", str(py), "install", "--no-deps", "-q", str(wheel)],
        check=True,
        capture_output=True,
        timeout=TIMEOUT_S,
    )
    work = base / "elsewhere"
    work.mkdir()
    return py, env_dir / "bin" / "flowtrack", work, wheel


def _env():
    env = {k: v for k, v in os.environ.items() if not k.startswith("FLOWTRACK_")}
    env.pop("PYTHONPATH", None)
    return env


def test_the_wheel_imports_its_own_code_and_data(wheel_env):
    py, _, work, _ = wheel_env
    code = (
        "import flowtrack.sim.scenario.paths as p, flowtrack.sim, importlib.metadata as m; "
        "print(flowtrack.sim.__file__); print(p.DEFAULT_SCENARIO.is_file(), (p.AIRCRAFT_DIR / 'aerosonde' / 'aerosonde.xml').is_file()); "
        "print(sorted({n for n, ds in m.packages_distributions().items() if 'flowtrack' in ds}))"
    )
    out = subprocess.run(
        [py, "-c", code], cwd=work, env=_env(), check=True, capture_output=True, text=True
    ).stdout.split("\n")
    assert not out[0].startswith(str(ROOT)) and "site-packages" in out[0], out[0]
    assert out[1] == "True True"
    assert out[2] == "['flowtrack']", "the wheel installs a top-level import name other than flowtrack"


def test_run_flies_the_bundled_demo_from_anywhere(wheel_env):
    _, flowtrack, work, _ = wheel_env
    proc = subprocess.run(
        [flowtrack, "run", "--set", "duration_s=20", "--out", "demo-out", "--no-rrd"],
        cwd=work,
        env=_env(),
        capture_output=True,
        text=True,
        timeout=TIMEOUT_S,
    )
    assert proc.returncode in (0, 1), proc.stderr  # 1: the demo's bounds are for 300 s, not 20
    payload = json.loads((work / "demo-out" / "metrics.json").read_text())
    assert payload["model"] == "aerosonde" and payload["termination"] == "completed"
    assert payload["metrics"]["sim_time_s"] == pytest.approx(20.0, abs=0.01)


def test_batch_on_a_local_dask_cluster_flies_aerosonde(wheel_env):
    _, flowtrack, work, _ = wheel_env
    scenario = work / "copied.toml"
    scenario.write_text((ROOT / "scenarios" / "tower-and-dome.toml").read_text())
    proc = subprocess.run(
        [
            flowtrack,
            "batch",
            str(scenario),
            "--dask",
            "local",
            "--workers",
            "1",
            "--set",
            "duration_s=15",
            "--out",
            "b",
            "--no-progress",
        ],
        cwd=work,
        env=_env(),
        capture_output=True,
        text=True,
        timeout=TIMEOUT_S,
    )
    assert proc.returncode in (0, 1), proc.stderr
    rows = list(csv.DictReader((work / "b" / "results.csv").open()))
    assert len(rows) == 1 and rows[0]["model"] == "aerosonde" and rows[0]["termination"] == "completed", rows
