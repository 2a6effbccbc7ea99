"""Hostile input and faults: every file, override and output path gets a one-line answer, and
every verdict is honest (each test here failed before its fix)."""

from __future__ import annotations

import csv
import io
import json
import math
from argparse import Namespace
from pathlib import Path

import numpy as np
import pytest
from test_batch import fake_runner, plan_for, write_scenario

from flowtrack.planner.types import ObstacleGeometry, Shape
from flowtrack.sim.batch import cli as batch_cli
from flowtrack.sim.batch import report
from flowtrack.sim.batch.engines import run_batch
from flowtrack.sim.batch.plan import BatchError
from flowtrack.sim.batch.rows import read_rows
from flowtrack.sim.run.metrics import compute_metrics, evaluate
from flowtrack.sim.run.results import Metrics, ObstacleTrack, PlannerHistory, Termination, VehicleHistory
from flowtrack.sim.scenario.loader import load_scenario
from flowtrack.sim.scenario.sections import rates_that_divide
from flowtrack.sim.scenario.spec import Expectations, ScenarioError
from flowtrack.sim.tools import cli

SCENARIO = """\
format = 1
duration_s = 4.0
seed = 3

[uav]
model = "point-mass"
position_m = [-300.0, 0.0, 100.0]
heading_deg = 90.0
speed_mps = 20.0

[target]
position_m = [0.0, 0.0, 0.0]
velocity_mps = [2.0, 0.0, 0.0]

[[obstacles]]
name = "tower"
shape = "cylinder"
base_m = [-150.0, 60.0, 0.0]
radius_m = 20.0
height_m = 200.0

[planner]
standoff_radius_m = 150.0
standoff_height_m = 100.0
"""


@pytest.fixture()
def scen(tmp_path) -> Path:
    p = tmp_path / "hostile.toml"
    p.write_text(SCENARIO)
    return p


def error(path, **overrides) -> str:
    with pytest.raises(ScenarioError) as info:
        load_scenario(path, overrides=overrides)
    message = info.value.message
    assert "\n" not in message
    return message


def run_cli(argv, capsys) -> tuple[int, str, str]:
    code = cli.main(argv)
    out, err = capsys.readouterr()
    return code, out, err


def error_lines(err: str) -> list[str]:
    return [line for line in err.splitlines() if ": error: " in line]


# ----------------------------------------------------------------------------------------------
# 1. Names are one safe path component
# ----------------------------------------------------------------------------------------------
@pytest.mark.parametrize("name", ["../../escaped", "/abs/path", "", ".", "..", "a/b", "a,b", "a\nb", "-x", "x" * 65])
def test_scenario_name_must_be_one_safe_path_component(scen, name):
    assert error(scen, name=name).startswith(f"{scen}: name: {json.dumps(name)} is not allowed")


@pytest.mark.parametrize("name", ["a,b", "a\nb", "a b", "", "../up"])
def test_obstacle_name_is_restricted_to_a_safe_charset(scen, name):
    assert error(scen, **{"obstacles[0].name": name}).startswith(f"{scen}: obstacles[0].name: ")


def test_a_file_name_that_is_no_safe_name_needs_a_name_key(tmp_path):
    p = tmp_path / "my scenario.toml"
    p.write_text(SCENARIO)
    assert "set name = " in error(p)
    assert load_scenario(p, overrides={"name": "mine"}).name == "mine"


def test_run_with_an_escaping_name_writes_nothing(scen, tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    code, _, err = run_cli(["run", str(scen), "--set", 'name="../../escaped"', "--no-rrd"], capsys)
    assert code == 2 and len(error_lines(err)) == 1 and "Traceback" not in err
    assert not (tmp_path / "runs").exists() and not (tmp_path.parent.parent / "escaped").exists()


@pytest.mark.parametrize(
    "key, value", [("obstacles[0].shape", "a\nb"), ("planner.orbit", "l\r\x1b[2J"), ("bogus\nkey", 1)]
)
def test_a_quoted_value_with_control_characters_stays_on_one_line(scen, key, value):
    message = error(scen, **{key: value})  # error() asserts the single line
    assert "\\n" in message or "\\r" in message


def test_a_model_name_is_no_path(scen):
    assert "uav.model" in error(scen, **{"uav.model": "../../etc/passwd"})
    assert "uav.model" in error(scen, **{"uav.model": "x" * 300})  # OSError: name too long, before


# ----------------------------------------------------------------------------------------------
# 2. Rates: bounded, and the list of divisors is instant
# ----------------------------------------------------------------------------------------------
def test_huge_vehicle_rate_is_refused_before_any_divisor_is_listed(scen, monkeypatch):
    """The bound is checked first: the divisors of a huge rate (a loop up to its square root) are
    never computed for the message."""
    from flowtrack.sim.scenario import loader as scenario_module

    listed = []
    monkeypatch.setattr(scenario_module, "rates_that_divide", lambda base: listed.append(base) or "")
    for rate in (1000000007, 100000000003):
        assert error(scen, **{"uav.rate_hz": rate}) == f"{scen}: uav.rate_hz: must be <= 10000, got {rate}"
    assert listed == []


@pytest.mark.parametrize("base", [1, 2, 120, 97, 3600, 9973, 10000])
def test_rates_that_divide_are_the_divisors_in_order(base):
    assert rates_that_divide(base) == ", ".join(str(d) for d in range(1, base + 1) if base % d == 0)


def test_divisor_message_at_the_largest_rate(scen):
    message = error(scen, **{"uav.rate_hz": 9973, "planner.rate_hz": 10.0})  # a prime
    assert message.endswith("use one of 1, 9973")


# ----------------------------------------------------------------------------------------------
# 3. Values out of their documented range are one line naming the key
# ----------------------------------------------------------------------------------------------
@pytest.mark.parametrize(
    "key, value",
    [
        ("planner.rate_hz", 1e-310),
        ("sensor.rate_hz", 1e-310),
        ("uav.speed_mps", 123456789.123),
        ("uav.speed_mps", 1e308),
        ("uav.speed_mps", 1e-3),
        ("uav.max_bank_deg", 1e-10),
        ("uav.max_bank_deg", 1e-300),
        ("uav.heading_deg", 1e308),
        ("planner.height_scale_m", 1e-300),
        ("planner.ekf_accel_noise_mps2", 1e308),
        ("sensor.position_noise_m", 1e308),
        ("planner.standoff_height_m", 1e308),
        ("planner.rho0", 1e308),
        ("planner.horizon_max_steps", 10**9),
        ("planner.pso_particles", 10**9),
        ("uav.position_m", [1e308, 0.0, 100.0]),
        ("target.position_m", [-1e308, 0.0, 0.0]),
        ("target.velocity_mps", [1e308, 0.0, 0.0]),
        ("target.velocity_mps", [150.0, 150.0, 0.0]),
        ("environment.wind_mps", [1e308, 0.0, 0.0]),
        ("environment.wind_mps", [80.0, 80.0, 0.0]),
        ("obstacles[0].radius_m", 1e308),
        ("obstacles[0].base_m", [1e308, 0.0, 0.0]),
        ("obstacles[0].velocity_mps", [0.0, 1e308, 0.0]),
        ("obstacles[0].appear_s", 1e308),
    ],
)
def test_extreme_values_are_refused_with_their_key(scen, key, value):
    assert error(scen, **{key: value}).startswith(f"{scen}: {key}")


def test_superellipsoid_exponents_are_bounded(scen):
    extra = {
        "obstacles[0]": {
            "name": "s",
            "shape": "superellipsoid",
            "center_m": [0.0, 0.0, 0.0],
            "semi_axes_m": [10.0, 10.0, 10.0],
            "exponents": [1.0, 1e308, 1.0],
        }
    }
    assert error(scen, **extra) == (
        f"{scen}: obstacles[0].exponents[1]: must be <= 20 (already a box to the eye; "
        "larger overflows the surface function), got 1e+308"
    )


def test_a_target_that_accelerates_past_the_speed_limit_is_refused(scen):
    legs = [{"duration_s": 100.0, "accel_mps2": 5.0}]
    message = error(scen, **{"target.legs": legs})
    assert message.startswith(f"{scen}: target.legs[0].accel_mps2: the target reaches 502 m/s")


@pytest.mark.parametrize("duration", [1e12, 1e308])
def test_a_run_too_big_for_memory_is_refused_naming_duration(scen, duration):
    message = error(scen, duration_s=duration)
    assert message.startswith(f"{scen}: duration_s: the run would need about ")
    assert "the limit is 4 GiB of memory" in message


def test_memory_limit_counts_the_vehicle_rate(scen):
    load_scenario(scen, overrides={"duration_s": 36000.0})  # 10 h at 120 Hz fits
    assert "duration_s" in error(scen, duration_s=36000.0, **{"uav.rate_hz": 10000})


@pytest.mark.parametrize(
    "key, value, problem",
    [
        ("uav.min_altitude_m", 5000.0, "min_altitude_m 5000 must be < max_altitude_m 3000 (point-mass's default)"),
        ("uav.max_altitude_m", 10.0, "min_altitude_m 20 (point-mass's default) must be < max_altitude_m 10"),
    ],
)
def test_an_altitude_band_emptied_by_the_model_defaults_is_refused(scen, key, value, problem):
    assert error(scen, **{key: value}) == f"{scen}: {key}: the altitude band is empty: {problem}"


def test_an_altitude_band_of_a_jsbsim_model_uses_its_envelope(scen):
    message = error(scen, **{"uav.model": "aerosonde", "uav.speed_mps": 23.0, "uav.min_altitude_m": 9000.0})
    assert "(aerosonde's default)" in message


@pytest.mark.parametrize(
    "item",
    [
        "uav.position_m[0].x=1",
        "target.waypoints_m[0].x=1",
        "uav.position_m[1].x.y=1",
        "planner.rate_hz=1e-310",
        "duration_s=1e12",
        "duration_s=1e308",
        "uav.max_bank_deg=1e-10",
        "uav.speed_mps=123456789.123",
    ],
)
def test_run_and_batch_answer_bad_overrides_in_one_line(scen, tmp_path, capsys, item):
    code, _, err = run_cli(["run", str(scen), "--set", item, "--no-rrd", "--out", str(tmp_path / "o")], capsys)
    assert code == 2 and len(error_lines(err)) == 1 and "Traceback" not in err
    code = batch_cli.batch_handler(
        Namespace(
            scenarios=[str(scen)],
            seeds=1,
            set=[item],
            grid=None,
            model=None,
            workers=0,
            dask=None,
            out=str(tmp_path / "b"),
            resume=False,
            runner=None,
            no_progress=True,
        )
    )
    err = capsys.readouterr().err
    assert code == 2 and len(error_lines(err)) == 1
    assert not (tmp_path / "b").exists()


# ----------------------------------------------------------------------------------------------
# 4. Honest verdicts
# ----------------------------------------------------------------------------------------------
def _vehicle(n: int) -> VehicleHistory:
    t = np.arange(n) * 0.1
    pos = np.column_stack([150.0 * np.cos(t / 10), 150.0 * np.sin(t / 10), np.full(n, 100.0)])
    z3 = np.zeros((n, 3))
    return VehicleHistory(t, pos, z3, np.full(n, 20.0), np.zeros(n), np.zeros(n), z3, z3, z3, z3)


def _planner() -> PlannerHistory:
    e = np.zeros((0, 3))
    return PlannerHistory(
        np.zeros(0),
        e,
        np.zeros(0),
        np.zeros(0),
        np.zeros(0),
        e,
        np.zeros((0, 3, 3)),
        np.zeros(0),
        np.zeros(0, int),
        np.zeros((0, 0, 3)),
        (),
        [],
        [],
    )


def _track(clearance: np.ndarray) -> ObstacleTrack:
    n = clearance.size
    geometry = ObstacleGeometry(Shape.SPHERE, (0.0, 0.0, 0.0), radius_m=1.0)
    return ObstacleTrack("o", geometry, False, np.zeros((n, 3)), np.ones(n, bool), clearance)


@pytest.mark.parametrize("bad, expected", [(-np.inf, -np.inf), (np.nan, None)])
def test_an_infinite_or_unknown_clearance_is_never_dropped_from_the_minimum(bad, expected):
    clearance = np.full(50, 900.0)
    clearance[10] = bad
    m = compute_metrics(
        _vehicle(50),
        _planner(),
        (_track(clearance),),
        standoff_radius_m=150.0,
        standoff_height_m=100.0,
        settle_s=None,
        collisions=1,
        wall_time_s=1.0,
    )
    if expected is None:
        assert math.isnan(m.min_clearance_m)
    else:
        assert m.min_clearance_m == expected
    (result,) = evaluate(Expectations(min_clearance_m=5.0), m)
    assert not result.passed
    assert "min_clearance_m" in m.non_finite()


def test_a_nan_metric_fails_its_bound():
    m = compute_metrics(
        _vehicle(20),
        _planner(),
        (),
        standoff_radius_m=150.0,
        standoff_height_m=100.0,
        settle_s=None,
        collisions=0,
        wall_time_s=1.0,
    )
    nan = Metrics(**{**m.as_dict(), "standoff_error_rms_m": math.nan})
    (result,) = evaluate(Expectations(standoff_error_rms_m=1e9), nan)
    assert not result.passed


class _GoesNan:
    """A point mass whose state turns non-finite after ``after_s`` (what an overflow did)."""

    def __init__(self, inner, after_s: float):
        self.inner = inner
        self.after_s = after_s
        self.rate_hz = inner.rate_hz
        self.ticks = 0

    def state(self):
        s = self.inner.state()
        if self.ticks / self.rate_hz > self.after_s:
            from dataclasses import replace

            return replace(s, position_m=(math.nan, 0.0, 0.0))
        return s

    def command(self, guidance):
        self.inner.command(guidance)

    def step(self):
        self.ticks += 1
        self.inner.step()

    def saturated_limits(self):
        return self.inner.saturated_limits()


def test_a_non_finite_vehicle_state_ends_the_run_as_diverged(scen, monkeypatch):
    from flowtrack.sim.run import loop

    real = loop.make_vehicle
    monkeypatch.setattr(loop, "make_vehicle", lambda s, lim: _GoesNan(real(s, lim), 1.0))
    result = loop.run_scenario(load_scenario(scen))
    assert result.termination is Termination.DIVERGED_NAN
    assert "non-finite vehicle state" in result.termination_message
    assert not result.passed
    assert 1.0 <= result.metrics.sim_time_s < 1.2
    assert np.isfinite(result.vehicle.uav_position_m).all()
    assert not result.metrics.non_finite()


def test_check_says_fail_for_a_diverged_run(scen, monkeypatch, capsys):
    from flowtrack.sim.run import loop

    real = loop.make_vehicle
    monkeypatch.setattr(loop, "make_vehicle", lambda s, lim: _GoesNan(real(s, lim), 1.0))
    code, out, _ = run_cli(["check", str(scen)], capsys)
    assert code == 1 and out.startswith("FAIL hostile [point-mass] termination diverged-nan")


def test_metrics_json_writes_a_non_finite_metric_as_null(scen, tmp_path, monkeypatch):
    from flowtrack.sim.run import loop

    result = loop.run_scenario(load_scenario(scen))
    bad = Metrics(**{**result.metrics.as_dict(), "min_clearance_m": -math.inf, "real_time_factor": math.inf})
    from dataclasses import replace

    result = replace(result, metrics=bad)
    assert not result.passed
    cli.write_outputs(result, tmp_path / "o")  # ValueError (NaN/inf in JSON) before
    payload = json.loads((tmp_path / "o" / "metrics.json").read_text())
    assert payload["metrics"]["min_clearance_m"] is None and payload["passed"] is False


# ----------------------------------------------------------------------------------------------
# 5. Data that breaks files
# ----------------------------------------------------------------------------------------------
def test_trajectory_header_is_written_with_csv_quoting(scen, tmp_path):
    from dataclasses import replace

    from flowtrack.sim.run import loop

    result = loop.run_scenario(load_scenario(scen))
    # The loader refuses such a name; the writer must still not be broken by one.
    odd = replace(result.obstacles[0], name="a,b\nc")
    cli.write_outputs(replace(result, obstacles=(odd,)), tmp_path / "o")
    with open(tmp_path / "o" / "trajectory.csv", newline="") as fh:
        rows = list(csv.reader(fh))
    assert rows[0][-1] == "clearance_a,b\nc_m"
    assert all(len(r) == len(rows[0]) for r in rows)
    assert len(rows) == result.vehicle.time_s.size + 1


@pytest.mark.parametrize("where", ["root", "file", "under-file"])
def test_run_refuses_an_output_folder_that_cannot_be_one(scen, tmp_path, capsys, where):
    (tmp_path / "f").write_text("x")
    out = {"root": "/", "file": str(tmp_path / "f"), "under-file": str(tmp_path / "f" / "sub")}[where]
    code, _, err = run_cli(["run", str(scen), "--no-rrd", "--out", out], capsys)
    assert code == 2 and len(error_lines(err)) == 1 and err.count("\n") <= 2
    code = batch_cli.batch_handler(
        Namespace(
            scenarios=[str(scen)],
            seeds=1,
            set=None,
            grid=None,
            model=None,
            workers=0,
            dask=None,
            out=out,
            resume=False,
            runner=None,
            no_progress=True,
        )
    )
    assert code == 2 and len(error_lines(capsys.readouterr().err)) == 1


def test_an_unwritable_result_file_is_one_line(scen, tmp_path, capsys):
    (tmp_path / "o" / "metrics.json").mkdir(parents=True)  # IsADirectoryError when written
    code, _, err = run_cli(["run", str(scen), "--no-rrd", "--out", str(tmp_path / "o")], capsys)
    assert code == 2 and "cannot write the run's files" in err and "Traceback" not in err


def test_an_unwritable_batch_folder_is_one_line(tmp_path, capsys, monkeypatch):
    d = tmp_path / "scen"
    d.mkdir()
    write_scenario(d, "alpha")
    out = tmp_path / "b"
    out.mkdir()
    (out / "results.csv").mkdir()  # results.csv cannot be opened for writing
    (out / "batch.json").write_text("{}")
    code = batch_cli.batch_handler(
        Namespace(
            scenarios=[str(d)],
            seeds=1,
            set=None,
            grid=None,
            model=None,
            workers=0,
            dask=None,
            out=str(out),
            resume=True,
            runner="test_batch:fake_runner",
            no_progress=True,
        )
    )
    err = capsys.readouterr().err
    assert code == 2 and len(error_lines(err)) == 1 and "Traceback" not in err


@pytest.fixture()
def batch_dir(tmp_path):
    d = tmp_path / "scen"
    d.mkdir()
    write_scenario(d, "alpha", seed=3)
    write_scenario(d, "beta", seed=7, min_clearance_m=9.0)
    plan = plan_for(d, seeds=1)
    out = tmp_path / "batch"
    run_batch(plan, out, workers=0, runner=fake_runner, progress=False)
    return plan, out


def _damage_last_row(path: Path, how: str) -> None:
    data = path.read_bytes()
    body, last = data[:-1].rsplit(b"\n", 1)
    if how == "torn-with-newline":  # cut inside the last cell, then a newline (the row parses)
        path.write_bytes(body + b"\n" + last[:-1] + b"\n")
    elif how == "short":
        path.write_bytes(body + b"\n" + last[: len(last) // 2] + b"\n")
    elif how == "non-utf8":
        path.write_bytes(body + b"\n" + last[:5] + b"\xff" + last[6:] + b"\n")
    elif how == "garbage-index":
        path.write_bytes(body + b"\n" + b"99" + last[last.index(b",") :] + b"\n")


@pytest.mark.parametrize("how", ["torn-with-newline", "short", "non-utf8", "garbage-index"])
def test_resume_drops_and_reruns_a_row_it_cannot_trust(batch_dir, how, capsys):
    plan, out = batch_dir
    results = out / "results.csv"
    good = read_rows(results)
    _damage_last_row(results, how)
    again = run_batch(plan, out, workers=0, resume=True, runner=fake_runner, progress=False)
    assert (again.skipped, again.ran) == (len(plan.specs) - 1, 1)
    assert "dropped 1 row(s)" in capsys.readouterr().err
    rows = read_rows(results)
    assert [r.run_id for r in rows] == [s.run_id for s in plan.specs]
    assert rows[-1].worker_rss_mb is not None and rows[-1].index == good[-1].index
    assert report.report_handler(Namespace(dir=str(out), no_html=True)) == 0


def test_a_folder_holding_batch_json_is_not_overwritten(batch_dir):
    plan, out = batch_dir
    (out / "results.csv").unlink()
    before = (out / "batch.json").read_text()
    with pytest.raises(BatchError, match="already holds batch.json"):
        run_batch(plan, out, workers=0, runner=fake_runner, progress=False)
    assert (out / "batch.json").read_text() == before


@pytest.mark.parametrize(
    "manifest",
    [
        b"",
        b"[]",
        b"{",
        b'{"runs": "x"}',
        b'{"sets": 5}',
        b'{"sets": [[1]]}',
        b"\xff",
        b'{"sets": [["a", null]]}',
        "folder",
    ],
)
def test_report_on_a_corrupt_batch_json_is_one_line(batch_dir, capsys, manifest):
    _, out = batch_dir
    (out / "batch.json").unlink()
    if manifest == "folder":
        (out / "batch.json").mkdir()
    else:
        (out / "batch.json").write_bytes(manifest)
    assert report.report_handler(Namespace(dir=str(out), no_html=True)) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "batch.json" in err


@pytest.mark.parametrize("column, value", [("expect_failed", "bogus"), ("overrides", '{"planner.rho0": null}')])
def test_report_on_a_corrupt_cell_is_one_line(batch_dir, capsys, column, value):
    _, out = batch_dir
    path = out / "results.csv"
    table = list(csv.DictReader(io.StringIO(path.read_text())))
    table[0][column] = value
    buf = io.StringIO()
    writer = csv.DictWriter(buf, fieldnames=list(table[0]), lineterminator="\n")
    writer.writeheader()
    writer.writerows(table)
    path.write_text(buf.getvalue())
    assert report.report_handler(Namespace(dir=str(out), no_html=True)) == 2
    assert capsys.readouterr().err.count("\n") == 1


def test_report_on_a_results_folder_is_one_line(tmp_path, capsys):
    (tmp_path / "results.csv").mkdir()
    assert report.report_handler(Namespace(dir=str(tmp_path), no_html=True)) == 2
    assert "is a folder" in capsys.readouterr().err


@pytest.mark.parametrize("address", ["bogus", "tcp://127.0.0.1:1"])
def test_an_unusable_dask_address_is_one_line_before_any_file(tmp_path, capsys, address):
    d = tmp_path / "scen"
    d.mkdir()
    write_scenario(d, "alpha")
    code = batch_cli.batch_handler(
        Namespace(
            scenarios=[str(d)],
            seeds=1,
            set=None,
            grid=None,
            model=None,
            workers=1,
            dask=address,
            out=str(tmp_path / "b"),
            resume=False,
            runner="test_batch:fake_runner",
            no_progress=True,
        )
    )
    err = capsys.readouterr().err
    assert code == 2 and len(error_lines(err)) == 1 and f"--dask {address}: cannot reach" in err
    assert not (tmp_path / "b").exists()


# ----------------------------------------------------------------------------------------------
# 6. JSBSim seeds
# ----------------------------------------------------------------------------------------------
TURBULENT = (
    SCENARIO.replace('model = "point-mass"', 'model = "aerosonde"')
    .replace("speed_mps = 20.0", "speed_mps = 23.0")
    .replace("duration_s = 4.0", "duration_s = 1.0")
    + """
[sensor]
position_noise_m = 0.0

[environment]
turbulence = "severe"
"""
)


def test_distinct_seeds_give_distinct_jsbsim_turbulence(tmp_path):
    from flowtrack.sim.run.loop import run_scenario
    from flowtrack.sim.vehicles.jsbsim_fdm import jsbsim_seed

    seeds = [0, 1, 2, 2**31 - 1, 2**31, 2**32, 2**53, 2**53 + 1, 2**62, 2**63 - 1]
    assert len({jsbsim_seed(s) for s in seeds}) == len(seeds)
    assert all(0 <= jsbsim_seed(s) < 2**31 for s in seeds)
    p = tmp_path / "turbulent.toml"
    p.write_text(TURBULENT)
    paths = {}
    for s in seeds:
        v = run_scenario(load_scenario(p, seed=s)).vehicle
        paths[s] = np.column_stack([v.uav_position_m, v.attitude_rad]).tobytes()
    assert len(set(paths.values())) == len(seeds)
    # The same seed is the same flight.
    v = run_scenario(load_scenario(p, seed=2**53 + 1)).vehicle
    assert np.column_stack([v.uav_position_m, v.attitude_rad]).tobytes() == paths[2**53 + 1]


def test_a_denormal_obstacle_size_is_refused(scen):
    # 1e-310 m semi-axes divided by zero in the turn guard's warm-up (found by the campaign).
    extra = {
        "obstacles[0]": {
            "name": "s",
            "shape": "ellipsoid",
            "center_m": [0.0, 0.0, 40.0],
            "semi_axes_m": [50.0, 35.0, 1e-310],
        }
    }
    assert error(scen, **extra) == f"{scen}: obstacles[0].semi_axes_m[2]: must be >= 0.01, got 1e-310"
