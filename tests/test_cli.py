"""The CLI end to end, in subprocesses, as a user runs it."""

import csv
import json
import subprocess
import sys

import pytest

from conftest import ROOT

CONTRACT_METRICS = {
    "collisions", "min_clearance_m", "min_clearance_by_obstacle_m", "standoff_error_rms_m",
    "standoff_error_max_m", "height_error_rms_m", "settle_time_s", "path_length_m",
    "target_estimate_rmse_m", "planner_ms_mean", "planner_ms_max", "sim_time_s", "wall_time_s",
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


def flowtrack(*args, cwd=ROOT):
    return subprocess.run([sys.executable, "-m", "flowtrack.sim.cli", *args], capture_output=True, text=True, cwd=cwd,
                          timeout=300)


def test_run_writes_metrics_trajectory_and_recording(tmp_path):
    scenario = tmp_path / "short.toml"
    scenario.write_text(SHORT.format(bound=1000.0))
    out = tmp_path / "out"
    proc = flowtrack("run", str(scenario), "--out", str(out), "--seed", "5")
    assert proc.returncode == 0, proc.stderr
    assert "standoff_error_rms_m" in proc.stdout and "seed 5" in proc.stdout
    payload = json.loads((out / "metrics.json").read_text())
    assert set(payload["metrics"]) == CONTRACT_METRICS
    assert payload["seed"] == 5 and payload["passed"] is True
    assert payload["metrics"]["sim_time_s"] == pytest.approx(20.0)
    with open(out / "trajectory.csv") as fh:
        rows = list(csv.DictReader(fh))
    assert len(rows) == 20 * 120 + 1  # every vehicle tick, t = 0 included
    for column in ("time_s", "uav_x_m", "uav_vz_mps", "target_y_m", "target_vx_mps", "estimate_x_m",
                   "clearance_post_m"):
        assert column in rows[0]
    assert float(rows[-1]["time_s"]) == pytest.approx(20.0)
    assert (out / "run.rrd").stat().st_size > 0


def test_run_no_rrd_and_rrd_path(tmp_path):
    scenario = tmp_path / "short.toml"
    scenario.write_text(SHORT.format(bound=1000.0))
    proc = flowtrack("run", str(scenario), "--out", str(tmp_path / "a"), "--no-rrd")
    assert proc.returncode == 0, proc.stderr
    assert not (tmp_path / "a" / "run.rrd").exists()
    proc = flowtrack("run", str(scenario), "--out", str(tmp_path / "b"), "--rrd", str(tmp_path / "elsewhere.rrd"))
    assert proc.returncode == 0, proc.stderr
    assert (tmp_path / "elsewhere.rrd").exists() and not (tmp_path / "b" / "run.rrd").exists()


def test_check_reports_metric_bound_and_value_and_exits_1(tmp_path):
    good, bad = tmp_path / "good.toml", tmp_path / "bad.toml"
    good.write_text(SHORT.format(bound=1000.0))
    bad.write_text(SHORT.format(bound=0.001).replace('name = "short"', 'name = "strict"'))
    proc = flowtrack("check", str(good), str(bad))
    assert proc.returncode == 1, proc.stdout + proc.stderr
    assert "PASS short" in proc.stdout and "FAIL strict" in proc.stdout
    failing = [line for line in proc.stdout.splitlines() if "FAILED" in line]
    assert len(failing) == 1 and failing[0].strip().startswith("standoff_error_rms_m: ")
    assert "(bound <= 0.001)" in failing[0]
    assert "1 passed, 1 failed" in proc.stdout
    assert flowtrack("check", str(good)).returncode == 0


@pytest.mark.parametrize("command", [[], ["run"], ["check"], ["batch"], ["report"], ["view"], ["bench"]])
def test_help_everywhere(command):
    proc = flowtrack(*command, "--help")
    assert proc.returncode == 0 and "usage: flowtrack" in proc.stdout


def test_bad_override_is_a_user_error(tmp_path):
    scenario = tmp_path / "short.toml"
    scenario.write_text(SHORT.format(bound=1000.0))
    proc = flowtrack("run", str(scenario), "--set", "planner.rho0=-1", "--no-rrd", "--out", str(tmp_path / "o"))
    assert proc.returncode == 2
    assert proc.stderr.strip() == f"flowtrack: error: {scenario}: planner.rho0: must be > 0, got -1"
    assert "Traceback" not in proc.stderr


def test_malformed_set_is_a_user_error_not_a_traceback():
    proc = flowtrack("run", "--set", "bad key=1", "--no-rrd")
    assert proc.returncode == 2
    assert proc.stderr.strip() == ("flowtrack: error: --set: bad key 'bad key' in 'bad key=1': expected a dotted "
                                   "key path such as planner.rho0 or obstacles[2].radius_m")
