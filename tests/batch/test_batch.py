"""Batch engine: plan, parsing, engines agree row for row, kill + resume, failing runs."""

from __future__ import annotations

import csv
import json
import os
import signal
import socket
import subprocess
import sys
import time
from argparse import Namespace
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from flowtrack.sim.batch import cli as batch_cli
from flowtrack.sim.batch.engines import run_batch
from flowtrack.sim.batch.plan import BatchError, derive_seed, describe_scenario, plan_batch
from flowtrack.sim.batch.rows import NONDETERMINISTIC_COLUMNS, ResultRow, ResultsError, read_rows
from flowtrack.sim.run.results import ExpectationResult, Metrics, RunResult, Termination
from flowtrack.sim.scenario.overrides import OverrideError, format_value, parse_grid, parse_override, parse_value

REPO = Path(__file__).resolve().parents[2]
TESTS = Path(__file__).resolve().parent
PY = sys.executable
#: Budget for a cluster or a subprocess batch to come up / finish; generous because CI machines are shared.
STARTUP_TIMEOUT_S = 60.0
SUBPROCESS_TIMEOUT_S = 120.0

SCENARIO = """\
format = 1
name = "{name}"
duration_s = {duration_s}
seed = {seed}

[uav]
model = "point-mass"
position_m = [-400.0, -250.0, 120.0]
heading_deg = 90.0
speed_mps = 22.0

[target]
position_m = [0.0, 0.0, 0.0]
velocity_mps = [4.0, 0.0, 0.0]

[[obstacles]]
name = "tower"
shape = "cylinder"
base_m = [120.0, 100.0, 0.0]
radius_m = 30.0
height_m = 160.0

[planner]
standoff_radius_m = 150.0
standoff_height_m = 100.0

[expect]
collisions = 0
min_clearance_m = {min_clearance_m}
"""


def write_scenario(d: Path, name: str, seed: int = 3, duration_s: float = 8.0, min_clearance_m: float = 5.0) -> Path:
    p = d / f"{name}.toml"
    p.write_text(SCENARIO.format(name=name, seed=seed, duration_s=duration_s, min_clearance_m=min_clearance_m))
    return p


# ----------------------------------------------------------------------------------------------
# A stand-in simulator: deterministic in (scenario, overrides, seed), controllable through env.
# Module level so that pool, LocalCluster and external Dask workers can import it (test_batch).
# ----------------------------------------------------------------------------------------------
FAKE_SLEEP_ENV = "FLOWTRACK_TEST_FAKE_SLEEP_S"


def fake_runner(scenario_path: str, overrides: dict, model: str | None, seed: int):
    import tomllib

    data = tomllib.loads(Path(scenario_path).read_text())
    name = data.get("name", Path(scenario_path).stem)
    if "crash" in name:
        os.kill(os.getpid(), signal.SIGKILL)  # a native crash: the worker process dies
    if "boom" in name:
        raise RuntimeError(f"{name}: the planner blew up\nsecond line of the message")
    time.sleep(float(os.environ.get(FAKE_SLEEP_ENV, "0")))
    rng = np.random.default_rng([seed, len(name)])
    rho0 = float(overrides.get("planner.rho0", 1.0))
    speed = float(overrides.get("uav.speed_mps", 22.0))
    draws = rng.normal(size=200).cumsum()  # a little work whose result depends on the seed only
    clearance = 10.0 * rho0 + float(draws[-1])
    metrics = Metrics(
        collisions=int(clearance < 0.0),
        min_clearance_m=clearance,
        min_clearance_by_obstacle_m={"tower": clearance},
        standoff_error_rms_m=abs(float(draws.std())) + speed / 10.0,
        standoff_error_max_m=float(np.abs(draws).max()),
        height_error_rms_m=float(rng.uniform(0, 5)),
        settle_time_s=None if rho0 > 1.5 else float(rng.uniform(10, 30)),
        path_length_m=speed * float(data["duration_s"]),
        target_estimate_rmse_m=float(rng.uniform(1, 3)),
        planner_ms_mean=float(rng.uniform()),  # "timing": excluded from comparisons like the real one
        planner_ms_max=1.0,
        sim_time_s=float(data["duration_s"]),
        wall_time_s=time.perf_counter() % 1.0,
        real_time_factor=100.0,
    )
    bound = float(data["expect"]["min_clearance_m"])
    expectations = (
        ExpectationResult("collisions", 0.0, float(metrics.collisions), metrics.collisions == 0),
        ExpectationResult("min_clearance_m", bound, clearance, clearance >= bound),
    )
    return RunResult(
        scenario_name=name,
        model=model or data["uav"]["model"],
        seed=seed,
        termination=Termination.COMPLETED,
        termination_message="",
        metrics=metrics,
        expectations=expectations,
        vehicle=None,
        planner=None,
    )


def comparable(rows: list[ResultRow]) -> list[dict[str, str]]:
    """Rows sorted by index, as cells, without the clock-measured columns."""
    return [
        {k: v for k, v in r.to_cells().items() if k not in NONDETERMINISTIC_COLUMNS}
        for r in sorted(rows, key=lambda r: r.index)
    ]


@pytest.fixture()
def scenarios(tmp_path):
    d = tmp_path / "scen"
    d.mkdir()
    write_scenario(d, "alpha", seed=3)
    write_scenario(d, "beta", seed=7, min_clearance_m=9.0)
    return d


def plan_for(scen_dir: Path, seeds: int = 3):
    # 2 scenarios x 2 x 2 grid x 3 seeds = 24 runs
    return plan_batch(
        [scen_dir],
        seeds=seeds,
        grid=[parse_grid("planner.rho0=0.5,2.0"), parse_grid("uav.speed_mps=18,24")],
        describe=describe_scenario,
    )


# ----------------------------------------------------------------------------------------------
# Parsing
# ----------------------------------------------------------------------------------------------
@pytest.mark.parametrize(
    "text, expected",
    [
        ("planner.rho0=1.5", ("planner.rho0", 1.5)),
        ("uav.speed_mps=20", ("uav.speed_mps", 20)),
        ("planner.optimize=false", ("planner.optimize", False)),
        ("obstacles[2].center_m=[1, 2.5, 3]", ("obstacles[2].center_m", [1, 2.5, 3])),
        ("planner.orbit=cw", ("planner.orbit", "cw")),
        ('planner.orbit="cw"', ("planner.orbit", "cw")),
        ("uav.model=point-mass", ("uav.model", "point-mass")),
        ("description=a = b", ("description", "a = b")),
        ("expect.point-mass.collisions=0", ("expect.point-mass.collisions", 0)),
    ],
)
def test_parse_override(text, expected):
    assert parse_override(text) == expected


@pytest.mark.parametrize("text", ["planner.rho0", "=1", "planner..rho0=1", "obstacles[x].r=1", "a b=1"])
def test_parse_override_rejects(text):
    with pytest.raises(OverrideError):
        parse_override(text)


def test_parse_value_cannot_inject_keys():
    assert parse_value("1\nevil = 2") == "1\nevil = 2"


def test_parse_grid_splits_top_level_only():
    assert parse_grid("obstacles[0].center_m=[1,2,3],[4,5,6]") == ("obstacles[0].center_m", ([1, 2, 3], [4, 5, 6]))
    assert parse_grid("planner.orbit=ccw,cw") == ("planner.orbit", ("ccw", "cw"))
    with pytest.raises(OverrideError):
        parse_grid("seed=1,2")
    with pytest.raises(OverrideError):
        parse_grid("planner.rho0=")


toml_scalars = st.one_of(
    st.booleans(),
    st.integers(-(2**40), 2**40),
    st.floats(allow_nan=False, allow_infinity=False),
    st.text(st.characters(codec="utf-8", exclude_categories=("Cs", "Cc")), max_size=12),
)


@given(st.one_of(toml_scalars, st.lists(toml_scalars, max_size=4)))
def test_format_value_round_trips(value):
    assert parse_value(format_value(value)) == value


# ----------------------------------------------------------------------------------------------
# Plan
# ----------------------------------------------------------------------------------------------
def test_plan_is_the_cross_product_with_derived_seeds(scenarios):
    plan = plan_for(scenarios)
    assert len(plan.specs) == 24
    assert len({s.run_id for s in plan.specs}) == 24
    alpha = [s for s in plan.specs if s.scenario_name == "alpha"]
    seeds = sorted({s.seed for s in alpha})
    assert seeds == sorted([3, derive_seed(3, 1), derive_seed(3, 2)])
    # seed index 0 is the scenario's own seed; the others come from SeedSequence(3).spawn
    children = np.random.SeedSequence(3).spawn(3)
    assert derive_seed(3, 2) == int(children[2].generate_state(1, np.uint32)[0]) & 0x7FFFFFFF
    # grid values and --set reach the run as overrides, grid after --set
    plan2 = plan_batch([scenarios / "alpha.toml"], sets=[("planner.rho0", 9.0)], grid=[("planner.rho0", (1.0,))])
    assert dict(plan2.specs[0].overrides) == {"planner.rho0": 1.0}
    assert plan2.specs[0].run_id == "alpha/seed=3/planner.rho0=1.0/point-mass"
    # the plan is reproducible
    assert plan_for(scenarios).specs == plan.specs


def test_model_list_is_a_dimension(scenarios):
    plan = plan_batch([scenarios / "alpha.toml"], models=["point-mass", "c172p"])
    assert [(s.model, s.model_name) for s in plan.specs] == [("point-mass", "point-mass"), ("c172p", "c172p")]


# ----------------------------------------------------------------------------------------------
# Engines agree
# ----------------------------------------------------------------------------------------------
def test_two_workers_equal_one_worker_and_serial(scenarios, tmp_path):
    plan = plan_for(scenarios)
    out1 = run_batch(plan, tmp_path / "w1", workers=1, runner=fake_runner, progress=False)
    out2 = run_batch(plan, tmp_path / "w2", workers=2, runner=fake_runner, progress=False)
    out0 = run_batch(plan, tmp_path / "w0", workers=0, runner=fake_runner, progress=False)
    assert out1.complete and out2.complete
    rows1 = read_rows(tmp_path / "w1" / "results.csv")
    rows2 = read_rows(tmp_path / "w2" / "results.csv")
    assert len(rows1) == 24
    assert comparable(rows1) == comparable(rows2) == comparable(out0.rows)
    # the finished file is sorted by index whatever the completion order
    assert [r.index for r in rows2] == list(range(24))
    # the failing bound of beta (9 m) is visible per row
    assert any(r.expect.get("min_clearance_m") is False for r in rows1)
    assert all(r.passed == (not r.expect_failed) for r in rows1)


def test_dask_local_equals_process_pool(scenarios, tmp_path):
    import distributed  # noqa: F401  (a declared dependency: a broken import fails here, never skips)

    plan = plan_for(scenarios, seeds=1)
    ref = run_batch(plan, tmp_path / "pool", workers=2, runner=fake_runner, progress=False)
    got = run_batch(plan, tmp_path / "dask", workers=2, dask="local", runner=fake_runner, progress=False)
    assert got.complete
    assert comparable(got.rows) == comparable(ref.rows)


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _env(**extra) -> dict:
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([str(TESTS), str(REPO), env.get("PYTHONPATH", "")]).rstrip(os.pathsep)
    env.update(extra)
    return env


def test_external_dask_scheduler_and_worker_equal_process_pool(scenarios, tmp_path):
    import distributed  # a declared dependency: a broken import fails here, never skips

    dask_bin = Path(PY).with_name("dask")
    port = _free_port()
    address = f"tcp://127.0.0.1:{port}"
    procs = []
    try:
        procs.append(
            subprocess.Popen(
                [str(dask_bin), "scheduler", "--host", "127.0.0.1", "--port", str(port), "--no-dashboard"],
                env=_env(),
                stdout=subprocess.DEVNULL,
                stderr=subprocess.DEVNULL,
                start_new_session=True,
            )
        )
        procs.append(
            subprocess.Popen(
                [str(dask_bin), "worker", address, "--nworkers", "2", "--nthreads", "1", "--no-dashboard"],
                env=_env(),
                stdout=subprocess.DEVNULL,
                stderr=subprocess.DEVNULL,
                start_new_session=True,
                cwd=tmp_path,
            )
        )
        deadline = time.monotonic() + STARTUP_TIMEOUT_S
        while True:
            try:
                with distributed.Client(address, timeout="5s") as client:
                    client.wait_for_workers(2, timeout=STARTUP_TIMEOUT_S)
                break
            except (OSError, TimeoutError):
                if time.monotonic() > deadline:
                    raise
                time.sleep(0.5)
        plan = plan_for(scenarios, seeds=1)
        ref = run_batch(plan, tmp_path / "pool", workers=2, runner=fake_runner, progress=False)
        got = run_batch(plan, tmp_path / "cluster", dask=address, runner=fake_runner, progress=False)
        assert got.complete
        assert comparable(got.rows) == comparable(ref.rows)
    finally:
        for p in reversed(procs):
            os.killpg(p.pid, signal.SIGTERM)
        for p in procs:
            try:
                p.wait(timeout=15)
            except subprocess.TimeoutExpired:
                os.killpg(p.pid, signal.SIGKILL)
                p.wait()


# ----------------------------------------------------------------------------------------------
# Interruption, resume, failures
# ----------------------------------------------------------------------------------------------
def _batch_cmd(scen_dir: Path, out: Path, *extra: str) -> list[str]:
    return [
        PY,
        "-m",
        "flowtrack.sim.batch.cli",
        "batch",
        str(scen_dir),
        "--seeds",
        "3",
        "--grid",
        "planner.rho0=0.5,2.0",
        "--grid",
        "uav.speed_mps=18,24",
        "--runner",
        "test_batch:fake_runner",
        "--workers",
        "2",
        "--out",
        str(out),
        "--no-progress",
        *extra,
    ]


@pytest.mark.parametrize("sig", [signal.SIGKILL, signal.SIGTERM])
def test_killed_batch_resumes_with_every_run_exactly_once(scenarios, tmp_path, sig):
    out = tmp_path / "killed"
    proc = subprocess.Popen(
        _batch_cmd(scenarios, out),
        env=_env(**{FAKE_SLEEP_ENV: "0.1"}),
        cwd=REPO,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        start_new_session=True,
    )
    deadline = time.monotonic() + SUBPROCESS_TIMEOUT_S
    try:
        while len(read_rows(out / "results.csv")) < 6:
            assert proc.poll() is None, proc.communicate()
            assert time.monotonic() < deadline
            time.sleep(0.05)
        os.killpg(proc.pid, sig)
        proc.communicate(timeout=SUBPROCESS_TIMEOUT_S)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
    partial = read_rows(out / "results.csv")
    assert 6 <= len(partial) < 24
    if sig == signal.SIGTERM:
        assert proc.returncode == 130

    done = subprocess.run(
        _batch_cmd(scenarios, out, "--resume"),
        env=_env(),
        cwd=REPO,
        capture_output=True,
        text=True,
        timeout=SUBPROCESS_TIMEOUT_S,
    )
    assert done.returncode == 1, done.stderr  # beta fails its 9 m clearance bound in some runs
    assert f"({len(partial)} runs were already done" in done.stdout
    rows = read_rows(out / "results.csv")
    ids = [r.run_id for r in rows]
    assert len(ids) == len(set(ids)) == 24
    ref = run_batch(plan_for(scenarios), tmp_path / "ref", workers=1, runner=fake_runner, progress=False)
    assert comparable(rows) == comparable(ref.rows)


def test_torn_last_line_is_dropped_and_rerun(scenarios, tmp_path):
    plan = plan_for(scenarios, seeds=1)
    out = tmp_path / "torn"
    run_batch(plan, out, workers=0, runner=fake_runner, progress=False)
    text = (out / "results.csv").read_text()
    (out / "results.csv").write_text(text[: len(text) - 7])  # cut inside the last row
    assert len(read_rows(out / "results.csv")) == 7
    again = run_batch(plan, out, workers=0, resume=True, runner=fake_runner, progress=False)
    assert (again.skipped, again.ran) == (7, 1)
    assert [r.run_id for r in read_rows(out / "results.csv")] == [s.run_id for s in plan.specs]


def test_resume_refuses_a_different_batch(scenarios, tmp_path):
    out = tmp_path / "b"
    run_batch(plan_for(scenarios, seeds=1), out, workers=0, runner=fake_runner, progress=False)
    with pytest.raises(BatchError, match="differs in: runs, seeds"):
        run_batch(plan_for(scenarios, seeds=2), out, workers=0, resume=True, runner=fake_runner, progress=False)
    with pytest.raises(BatchError, match="already holds results.csv"):
        run_batch(plan_for(scenarios, seeds=1), out, workers=0, runner=fake_runner, progress=False)


def test_a_scenario_that_raises_is_a_row_and_the_others_finish(scenarios, tmp_path, capsys):
    write_scenario(scenarios, "boom", seed=1)
    args = Namespace(
        scenarios=[str(scenarios)],
        seeds=2,
        set=None,
        grid=None,
        model=None,
        workers=2,
        dask=None,
        out=str(tmp_path / "out"),
        resume=False,
        runner="test_batch:fake_runner",
        no_progress=True,
    )
    assert batch_cli.batch_handler(args) == 1
    rows = read_rows(tmp_path / "out" / "results.csv")
    assert len(rows) == 6
    boom = [r for r in rows if r.scenario == "boom"]
    assert [r.termination for r in boom] == [Termination.ERROR, Termination.ERROR]
    assert boom[0].error == "RuntimeError: boom: the planner blew up | second line of the message"
    assert boom[0].passed is False and boom[0].min_clearance_m is None and boom[0].collisions is None
    assert boom[0].to_cells()["min_clearance_m"] == ""
    assert "Traceback" in (tmp_path / "out" / "errors" / f"{boom[0].index}.txt").read_text()
    assert all(r.termination is Termination.COMPLETED for r in rows if r.scenario != "boom")
    summary = capsys.readouterr().out
    assert "boom" in summary and "runs passed" in summary


def test_a_run_that_kills_its_worker_is_a_row_and_the_others_finish(scenarios, tmp_path):
    write_scenario(scenarios, "crash", seed=1)
    plan = plan_batch([scenarios], seeds=2)
    outcome = run_batch(plan, tmp_path / "out", workers=2, runner=fake_runner, progress=False)
    assert outcome.complete
    by_scenario = {}
    for r in outcome.rows:
        by_scenario.setdefault(r.scenario, []).append(r)
    assert [r.error for r in by_scenario["crash"]] == [
        "RuntimeError: the worker process died during this run (native crash or out of memory)"
    ] * 2
    assert all(r.completed for s in ("alpha", "beta") for r in by_scenario[s])


def test_bad_override_is_a_usage_error(scenarios, tmp_path, capsys):
    args = Namespace(
        scenarios=[str(scenarios)],
        seeds=1,
        set=["planner.rho0"],
        grid=None,
        model=None,
        workers=1,
        dask=None,
        out=str(tmp_path / "o"),
        resume=False,
        runner=None,
        no_progress=True,
    )
    assert batch_cli.batch_handler(args) == 2
    assert "expected KEY=VALUE" in capsys.readouterr().err
    assert not (tmp_path / "o").exists()


def test_header_matches_documented_columns(scenarios, tmp_path):
    plan = plan_for(scenarios, seeds=1)
    run_batch(plan, tmp_path / "h", workers=0, runner=fake_runner, progress=False)
    with open(tmp_path / "h" / "results.csv", newline="") as fh:
        header = next(csv.reader(fh))
    assert tuple(header) == plan.columns
    assert "grid.planner.rho0" in header and "expect.min_clearance_m" in header
    doc = (REPO / "docs" / "batch.md").read_text()
    for name in header:
        if not name.startswith(("grid.", "expect.")) or name == "expect_failed":
            assert f"`{name}`" in doc, f"column {name} is not documented in docs/batch.md"
    assert json.loads((tmp_path / "h" / "batch.json").read_text())["runs"] == 8


# ----------------------------------------------------------------------------------------------
# The typed row: written and read back in one place
# ----------------------------------------------------------------------------------------------
def test_row_to_cells_to_row_is_the_same_row(scenarios, tmp_path):
    write_scenario(scenarios, "boom", seed=1)  # an error row too: every metric None
    plan = plan_for(scenarios, seeds=1)
    outcome = run_batch(plan, tmp_path / "rt", workers=0, runner=fake_runner, progress=False)
    assert {r.termination for r in outcome.rows} == {Termination.COMPLETED, Termination.ERROR}
    for row in outcome.rows:
        cells = row.to_cells()
        assert tuple(cells) == plan.columns
        assert ResultRow.from_cells(cells) == row
    # what the file holds reads back to the rows the engine made
    assert read_rows(tmp_path / "rt" / "results.csv") == outcome.rows
    alpha = next(r for r in outcome.rows if r.scenario == "alpha")
    assert isinstance(alpha.index, int) and isinstance(alpha.collisions, int)
    assert isinstance(alpha.min_clearance_m, float) and alpha.min_clearance_by_obstacle_m == {
        "tower": alpha.min_clearance_m
    }
    assert alpha.grid == (("planner.rho0", "0.5"), ("uav.speed_mps", "18"))
    assert alpha.overrides == {"planner.rho0": 0.5, "uav.speed_mps": 18}
    assert alpha.expect == {"collisions": alpha.collisions == 0, "min_clearance_m": alpha.min_clearance_m >= 5.0}


def test_rewriting_a_results_file_gives_the_same_bytes(scenarios, tmp_path):
    plan = plan_for(scenarios, seeds=2)
    out = tmp_path / "bytes"
    run_batch(plan, out, workers=0, runner=fake_runner, progress=False)
    before = (out / "results.csv").read_bytes()
    # resume of a complete batch: every row is read back, nothing runs, the file is rewritten
    again = run_batch(plan, out, workers=0, resume=True, runner=fake_runner, progress=False)
    assert (again.skipped, again.ran) == (16, 0)
    assert (out / "results.csv").read_bytes() == before


def _drop_column(path, name):
    with open(path, newline="") as fh:
        table = list(csv.reader(fh))
    i = table[0].index(name)
    with open(path, "w", newline="") as fh:
        csv.writer(fh, lineterminator="\n").writerows([row[:i] + row[i + 1 :] for row in table])


def test_a_results_file_from_before_the_planner_column_resumes_in_its_own_columns(scenarios, tmp_path):
    plan = plan_for(scenarios, seeds=2)
    out = tmp_path / "old"
    run_batch(plan, out, workers=0, runner=fake_runner, progress=False)
    assert {r.planner for r in read_rows(out / "results.csv")} == {"lgvf-ifds"}
    _drop_column(out / "results.csv", "planner")  # the file an earlier version wrote
    before = (out / "results.csv").read_bytes()
    again = run_batch(plan, out, workers=0, resume=True, runner=fake_runner, progress=False)
    assert (again.skipped, again.ran) == (16, 0)
    assert (out / "results.csv").read_bytes() == before
    assert {r.planner for r in read_rows(out / "results.csv")} == {None}
    # a half-done old file: the runs still to fly are written in the file's own columns
    lines = before.decode().splitlines(keepends=True)
    (out / "results.csv").write_text("".join(lines[:6]))
    resumed = run_batch(plan, out, workers=0, resume=True, runner=fake_runner, progress=False)
    assert (resumed.skipped, resumed.ran) == (5, 11)
    with open(out / "results.csv", newline="") as fh:
        table = list(csv.DictReader(fh))
    assert list(table[0]) == next(csv.reader(lines[:1]))  # the file's own header, no planner
    want = list(csv.DictReader(lines))
    drop = NONDETERMINISTIC_COLUMNS
    assert [{k: v for k, v in r.items() if k not in drop} for r in table] == [
        {k: v for k, v in r.items() if k not in drop} for r in want
    ]


def test_the_planner_column_names_the_kind_a_grid_flies(scenarios, tmp_path):
    plan = plan_batch([scenarios], seeds=1, grid=[("planner.kind", ["lgvf-ifds", "lgvf-apf"])])
    assert {s.planner for s in plan.specs} == {"lgvf-ifds", "lgvf-apf"}
    outcome = run_batch(plan, tmp_path / "kinds", workers=0, runner=fake_runner, progress=False)
    for row in outcome.rows:
        assert row.planner == row.overrides["planner.kind"]


@pytest.mark.parametrize(
    "column, garbage, problem",
    [
        ("index", "7x", "'7x' is not an integer"),
        ("min_clearance_m", "far", "'far' is not a number"),
        ("collisions", "1.5", "'1.5' is not an integer"),
        ("passed", "yes", "'yes' is not one of 'true', 'false'"),
        ("termination", "crashed", "'crashed' is not a termination"),
        ("expect.min_clearance_m", "ok", "'ok' is not one of 'pass', 'fail', ''"),
        ("min_clearance_by_obstacle_m", "[1]", "expected a JSON object"),
    ],
)
def test_a_corrupt_cell_names_the_file_the_row_and_the_column(scenarios, tmp_path, column, garbage, problem):
    plan = plan_for(scenarios, seeds=1)
    out = tmp_path / "corrupt"
    run_batch(plan, out, workers=0, runner=fake_runner, progress=False)
    path = out / "results.csv"
    with open(path, newline="") as fh:
        table = list(csv.DictReader(fh))
    table[2][column] = garbage  # the third data row: line 4 of the file
    with open(path, "w", newline="") as fh:
        writer = csv.DictWriter(fh, fieldnames=list(plan.columns), lineterminator="\n")
        writer.writeheader()
        writer.writerows(table)
    with pytest.raises(ResultsError) as info:
        read_rows(path)
    message = str(info.value)
    assert "\n" not in message
    assert message.startswith(f"{path}: line 4")
    assert f"column {column!r}: {problem}" in message
    if column != "run_id":
        assert table[2]["run_id"] in message
    # the commands that read the file say so in one line and exit 2
    from flowtrack.sim.batch import report

    assert report.report_handler(Namespace(dir=str(out), no_html=True)) == 2


def test_a_results_file_with_a_missing_column_is_refused(tmp_path):
    path = tmp_path / "results.csv"
    path.write_text("index,run_id\n0,a/seed=1/point-mass\n")
    with pytest.raises(ResultsError, match=r"line 2 \(run a/seed=1/point-mass\), column 'scenario': missing"):
        read_rows(path)


def test_a_bad_scenario_key_stops_the_batch_before_any_run(scenarios, tmp_path, capsys):
    args = Namespace(
        scenarios=[str(scenarios)],
        seeds=1,
        set=["planner.no_such_key=1"],
        grid=None,
        model=None,
        workers=1,
        dask=None,
        out=str(tmp_path / "o"),
        resume=False,
        runner=None,
        no_progress=True,
    )
    assert batch_cli.batch_handler(args) == 2
    err = capsys.readouterr().err
    assert "alpha.toml" in err and "no_such_key" in err
    assert not (tmp_path / "o").exists()


# ----------------------------------------------------------------------------------------------
# The real simulator
# ----------------------------------------------------------------------------------------------
#: Short real runs (about 0.3 s each plus the per-process JIT start): long enough for tracking metrics.
REAL_DURATION_S = 6.0


def test_real_simulator_batch_is_identical_on_one_and_two_workers(tmp_path):
    d = tmp_path / "scen"
    d.mkdir()
    write_scenario(d, "real-a", seed=5, duration_s=REAL_DURATION_S)
    write_scenario(d, "real-b", seed=9, duration_s=REAL_DURATION_S)
    # 2 scenarios x 2 rho0 x 5 seeds = 20 runs, with the settle time early enough to get tracking metrics
    plan = plan_batch(
        [d],
        seeds=5,
        sets=[("expect.settle_s", 5.0), ("planner.optimize", False)],
        grid=[parse_grid("planner.rho0=0.5,2.0")],
    )
    assert len(plan.specs) == 20
    one = run_batch(plan, tmp_path / "w1", workers=1, progress=False)
    two = run_batch(plan, tmp_path / "w2", workers=2, progress=False)
    assert [r.error for r in one.rows] == [""] * 20, one.rows[0].error
    assert [r.error for r in two.rows] == [""] * 20, two.rows[0].error
    assert comparable(read_rows(tmp_path / "w1" / "results.csv")) == comparable(
        read_rows(tmp_path / "w2" / "results.csv")
    )
    # the seeds matter: within a (scenario, grid point), every seed gives another noise draw
    groups = {}
    for r in one.rows:
        groups.setdefault((r.scenario, r.grid_value("planner.rho0")), set()).add(r.target_estimate_rmse_m)
    assert [len(v) for v in groups.values()] == [5] * 4


def test_the_throughput_bench_refuses_a_run_without_its_timing():
    from flowtrack.sim.batch import throughput

    # private on purpose: the check bench_batch applies to every run's wall time and RSS
    assert throughput._measured(2.5, "run_wall_s") == 2.5
    with pytest.raises(RuntimeError, match=r"^bench_batch: a run has no run_wall_s$"):
        throughput._measured(None, "run_wall_s")
