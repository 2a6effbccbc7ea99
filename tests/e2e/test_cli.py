"""The command line: ``flowtrack.sim.tools.cli.main`` in this process, and each command once end to end
through the installed ``flowtrack`` console script, as a user runs it."""

import csv
import json
import os
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

import pytest
from conftest import ROOT

from flowtrack.sim.tools.cli import main

#: The console script ``pip install`` put beside this interpreter (.venv/bin/flowtrack).
FLOWTRACK = Path(sys.executable).parent / "flowtrack"
E2E_TIMEOUT_S = 300

CONTRACT_METRICS = {
    "collisions",
    "min_clearance_m",
    "min_clearance_by_obstacle_m",
    "standoff_error_rms_m",
    "standoff_error_max_m",
    "height_error_rms_m",
    "settle_time_s",
    "standoff_error_rms_settled_m",
    "path_length_m",
    "target_estimate_rmse_m",
    "planner_ms_mean",
    "planner_ms_max",
    "sim_time_s",
    "wall_time_s",
    "real_time_factor",
}

SHORT = """format = 1
name = "short"
duration_s = 20.0
[uav]
model = "point-mass"
position_m = [-300.0, 0.0, 100.0]
heading_deg = 90.0
speed_mps = 20.0
[target]
position_m = [0.0, 0.0, 0.0]
velocity_mps = [0.0, 0.0, 0.0]
[[obstacles]]
name = "post"
shape = "cylinder"
base_m = [400.0, 400.0, 0.0]
radius_m = 10.0
height_m = 50.0
[planner]
standoff_radius_m = 150.0
standoff_height_m = 100.0
optimize = false
[expect]
collisions = 0
standoff_error_rms_m = {bound}
"""


@dataclass(frozen=True, slots=True)
class Ran:
    """What one command gave: exit status and the text it printed."""

    returncode: int
    stdout: str
    stderr: str


@pytest.fixture
def flowtrack(capsys, monkeypatch, tmp_path):
    """Call ``main([...])`` here, from a folder outside the checkout, like a user's shell would."""
    monkeypatch.chdir(tmp_path)
    capsys.readouterr()

    def call(*args: str) -> Ran:
        try:
            code = main(list(args))
        except SystemExit as exc:  # argparse: --help, or a usage error
            code = exc.code if isinstance(exc.code, int) else 2
        out, err = capsys.readouterr()
        return Ran(code, out, err)

    return call


def installed_flowtrack(*args: str, cwd: Path = ROOT, env: dict | None = None) -> subprocess.CompletedProcess:
    """The console script in a subprocess: entry point, imports and exit status as installed."""
    assert FLOWTRACK.is_file(), f"no console script {FLOWTRACK}: is the package installed (make install)?"
    return subprocess.run(
        [str(FLOWTRACK), *args], capture_output=True, text=True, cwd=cwd, env=env, timeout=E2E_TIMEOUT_S
    )


def short_scenario(tmp_path: Path, bound: float = 1000.0, name: str = "short") -> Path:
    path = tmp_path / f"{name}.toml"
    path.write_text(SHORT.format(bound=bound).replace('name = "short"', f'name = "{name}"'))
    return path


# ----------------------------------------------------------------------------------------------
# End to end, one per command, through the installed console script


def test_e2e_run_writes_metrics_trajectory_and_recording(tmp_path):
    scenario = short_scenario(tmp_path)
    out = tmp_path / "out"
    # From outside the checkout: aircraft/ and scenarios/ must not be looked up from the cwd.
    proc = installed_flowtrack("run", str(scenario), "--out", str(out), "--seed", "5", cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    assert "standoff_error_rms_m" in proc.stdout and "seed 5" in proc.stdout
    payload = json.loads((out / "metrics.json").read_text())
    assert set(payload["metrics"]) == CONTRACT_METRICS
    assert payload["seed"] == 5 and payload["passed"] is True
    assert payload["metrics"]["sim_time_s"] == pytest.approx(20.0)
    with open(out / "trajectory.csv") as fh:
        rows = list(csv.DictReader(fh))
    assert len(rows) == 20 * 120 + 1  # every vehicle tick, t = 0 included
    for column in (
        "time_s",
        "uav_x_m",
        "uav_vz_mps",
        "target_y_m",
        "target_vx_mps",
        "estimate_x_m",
        "clearance_post_m",
    ):
        assert column in rows[0]
    assert float(rows[-1]["time_s"]) == pytest.approx(20.0)
    assert (out / "run.rrd").stat().st_size > 0


def test_e2e_check_reports_metric_bound_and_value_and_exits_1(tmp_path):
    good, bad = short_scenario(tmp_path), short_scenario(tmp_path, bound=0.001, name="strict")
    proc = installed_flowtrack("check", str(good), str(bad))
    assert proc.returncode == 1, proc.stdout + proc.stderr
    assert "PASS short" in proc.stdout and "FAIL strict" in proc.stdout
    failing = [line for line in proc.stdout.splitlines() if "FAILED" in line]
    assert len(failing) == 1 and failing[0].strip().startswith("standoff_error_rms_m: ")
    assert "(bound <= 0.001)" in failing[0]
    assert "1 passed, 1 failed" in proc.stdout


def test_e2e_view_without_a_display_says_how_to_view_the_recording(tmp_path, flowtrack):
    run_dir = tmp_path / "run"
    assert flowtrack("run", str(short_scenario(tmp_path)), "--out", str(run_dir)).returncode == 0
    env = {k: v for k, v in os.environ.items() if k not in ("DISPLAY", "WAYLAND_DISPLAY")}
    proc = installed_flowtrack("view", str(run_dir), env=env)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.startswith("No display here")
    assert f"rerun {run_dir / 'run.rrd'}" in proc.stdout


def test_e2e_batch_runs_every_seed_and_writes_results(tmp_path):
    out = tmp_path / "batch"
    proc = installed_flowtrack(
        "batch", str(short_scenario(tmp_path)), "--seeds", "2", "--workers", "0", "--out", str(out), "--no-progress"
    )
    assert proc.returncode == 0, proc.stderr
    assert f"2/2 runs passed; results in {out / 'results.csv'}" in proc.stdout
    with open(out / "results.csv") as fh:
        rows = list(csv.DictReader(fh))
    assert [(r["scenario"], r["model"], r["termination"]) for r in rows] == [("short", "point-mass", "completed")] * 2
    assert len({r["seed"] for r in rows}) == 2


def test_e2e_report_writes_the_markdown_report(tmp_path, flowtrack):
    out = tmp_path / "batch"
    assert (
        flowtrack(
            "batch", str(short_scenario(tmp_path)), "--seeds", "2", "--workers", "0", "--out", str(out), "--no-progress"
        ).returncode
        == 0
    )
    proc = installed_flowtrack("report", str(out), "--no-html")
    assert proc.returncode == 0, proc.stderr
    wrote = [line.removeprefix("wrote ") for line in proc.stdout.splitlines()]
    assert wrote[0] == str(out / "report.md") and str(out / "clearance.png") in wrote
    assert all(Path(w).is_file() for w in wrote) and str(out / "standoff_error.png") in wrote
    md = (out / "report.md").read_text()
    assert md.startswith(f"# Batch report: {out.name}\n") and "2 of 2 runs done; 2 passed" in md
    assert "| short | point-mass | lgvf-ifds | 2 | 2 | 100.0 % |" in md


@pytest.mark.parametrize("command", ["bench", "ablate"])
def test_e2e_help_of_the_measuring_commands(command):
    # Their real work takes minutes (tests of it: test_batch, test_ablation); --help proves the wiring.
    proc = installed_flowtrack(command, "--help")
    assert proc.returncode == 0 and proc.stdout.startswith(f"usage: flowtrack {command}"), proc.stderr


# ----------------------------------------------------------------------------------------------
# In this process


def test_run_no_rrd_and_rrd_path(tmp_path, flowtrack):
    scenario = short_scenario(tmp_path)
    proc = flowtrack("run", str(scenario), "--out", str(tmp_path / "a"), "--no-rrd")
    assert proc.returncode == 0, proc.stderr
    assert not (tmp_path / "a" / "run.rrd").exists()
    proc = flowtrack("run", str(scenario), "--out", str(tmp_path / "b"), "--rrd", str(tmp_path / "elsewhere.rrd"))
    assert proc.returncode == 0, proc.stderr
    assert (tmp_path / "elsewhere.rrd").exists() and not (tmp_path / "b" / "run.rrd").exists()


def test_check_exits_0_when_every_bound_holds(tmp_path, flowtrack):
    proc = flowtrack("check", str(short_scenario(tmp_path)))
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert "PASS short" in proc.stdout and "1 passed, 0 failed" in proc.stdout


@pytest.mark.parametrize("command", [[], ["run"], ["check"], ["batch"], ["report"], ["view"], ["bench"], ["ablate"]])
def test_help_everywhere(command, flowtrack):
    proc = flowtrack(*command, "--help")
    assert proc.returncode == 0 and "usage: flowtrack" in proc.stdout


def test_bad_override_is_a_user_error(tmp_path, flowtrack):
    scenario = short_scenario(tmp_path)
    proc = flowtrack("run", str(scenario), "--set", "planner.rho0=-1", "--no-rrd", "--out", str(tmp_path / "o"))
    assert proc.returncode == 2
    assert proc.stderr.strip() == f"flowtrack: error: {scenario}: planner.rho0: must be > 0, got -1"
    assert "Traceback" not in proc.stderr


def test_malformed_set_is_a_user_error_not_a_traceback(flowtrack):
    proc = flowtrack("run", "--set", "bad key=1", "--no-rrd")
    assert proc.returncode == 2
    assert proc.stderr.strip() == (
        "flowtrack: error: --set: bad key 'bad key' in 'bad key=1': expected a dotted "
        "key path such as planner.rho0 or obstacles[2].radius_m"
    )


# ----------------------------------------------------------------------------------------------
# Aircraft that cannot fly: one line, exit 2, no run started


@pytest.mark.parametrize("command", ["run", "check"])
def test_jsbsim_model_without_autopilot_data_is_one_line(tmp_path, flowtrack, command):
    scenario = short_scenario(tmp_path)
    out = ["--no-rrd", "--out", str(tmp_path / "o")] if command == "run" else []
    proc = flowtrack(command, str(scenario), "--model", "f16", *out)
    assert proc.returncode == 2
    assert proc.stderr == (
        f'flowtrack: error: {scenario}: uav.model: JSBSim model "f16" has no autopilot data: '
        f"expected {ROOT / 'aircraft' / 'f16' / 'autopilot.toml'} (gains and an envelope; "
        f"see docs/aircraft.md)\n"
    )
    assert proc.stdout == "" and not (tmp_path / "o").exists()


def test_bad_autopilot_file_is_one_line(tmp_path, flowtrack, monkeypatch):
    from flowtrack.sim.vehicles import aircraft_data

    aircraft = tmp_path / "aircraft"
    (aircraft / "f16").mkdir(parents=True)
    good = (ROOT / "aircraft" / "c172p" / "autopilot.toml").read_text()
    (aircraft / "f16" / "autopilot.toml").write_text(good.replace("ki = 0.3", "kI = 0.3"))
    monkeypatch.setattr(aircraft_data, "AIRCRAFT_DIR", aircraft)
    proc = flowtrack("run", str(short_scenario(tmp_path)), "--model", "f16", "--no-rrd", "--out", str(tmp_path / "o"))
    assert proc.returncode == 2
    assert proc.stderr == (
        f"flowtrack: error: {aircraft / 'f16' / 'autopilot.toml'}: pitch_from_flight_path.kI: "
        f"unknown key; did you mean 'ki'?\n"
    )


@pytest.mark.parametrize("command", ["run", "check"])
def test_model_that_does_not_trim_is_one_line(tmp_path, flowtrack, command):
    # SHORT flies at 20 m/s: below the c172p's stall speed, so JSBSim finds no trim.
    scenario = short_scenario(tmp_path)
    out = ["--no-rrd", "--out", str(tmp_path / "o")] if command == "run" else []
    proc = flowtrack(command, str(scenario), "--model", "c172p", *out)
    assert proc.returncode == 2
    assert proc.stderr == (
        f"flowtrack: error: {scenario}: uav: JSBSim model 'c172p' does not trim at the initial "
        f"condition (airspeed 20.0 m/s, height 100 m)\n"
    )
    assert not (tmp_path / "o").exists()


def test_stock_jsbsim_model_flies_from_outside_the_checkout(tmp_path, flowtrack):
    proc = flowtrack(
        "run",
        str(short_scenario(tmp_path)),
        "--model",
        "c172p",
        "--set",
        "uav.speed_mps=50",
        "--set",
        "duration_s=2",
        "--no-rrd",
        "--out",
        str(tmp_path / "o"),
    )
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.startswith("scenario short  model c172p  seed 0  termination completed")


def test_batch_refuses_a_model_that_cannot_fly_before_any_run(tmp_path, flowtrack):
    scenario = short_scenario(tmp_path)
    proc = flowtrack(
        "batch",
        str(scenario),
        "--model",
        "point-mass,f16",
        "--workers",
        "0",
        "--out",
        str(tmp_path / "o"),
        "--no-progress",
    )
    assert proc.returncode == 2
    assert proc.stderr == (
        f'flowtrack batch: error: {scenario}: uav.model: JSBSim model "f16" has no autopilot '
        f"data: expected {ROOT / 'aircraft' / 'f16' / 'autopilot.toml'} (gains and an envelope; "
        f"see docs/aircraft.md)\n"
    )
    assert not (tmp_path / "o").exists()
