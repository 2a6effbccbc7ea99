"""flowtrack warmup compiles what a run uses (flowtrack.sim.tools.warmup), and the cold/warm start
measurement (flowtrack.sim.tools.coldstart) compiles from an empty cache, then loads."""

from __future__ import annotations

from dataclasses import replace

import pytest

from flowtrack.sim.run.loop import run_scenario
from flowtrack.sim.scenario.loader import load_scenario
from flowtrack.sim.scenario.paths import DEFAULT_SCENARIO
from flowtrack.sim.tools import warmup
from flowtrack.sim.tools.coldstart import cold_warm_start


def test_a_longer_flight_after_the_warmup_compiles_nothing_new():
    warmup.warm_up(models=("point-mass",))
    before = warmup._kernel_stats()  # private on purpose: numba's compile counts, read the same way
    # 40 s: the demo's first encounter, full optimisations, the turn guard and the metrics.
    run_scenario(replace(load_scenario(DEFAULT_SCENARIO, model="point-mass"), duration_s=40.0))
    assert warmup._kernel_stats() == before, "the flight compiled a kernel the warm-up did not"


def test_the_command_reports_the_cache_folder(capsys):
    from flowtrack.planner.jit_cache import configure
    from flowtrack.sim.tools.cli import main

    assert main(["warmup", "--model", "point-mass"]) == 0
    out = capsys.readouterr().out
    assert out.startswith("flowtrack warmup: ") and out.rstrip().endswith(f"cache: {configure()}")


@pytest.mark.slow
def test_an_empty_cache_compiles_and_a_travelled_one_loads():
    times = cold_warm_start(duration_s=1.0, model="point-mass")
    assert times.compile_compiled > 0, "the empty cache folder compiled nothing"
    # The new folder holding the first one's pack compiles nothing, neither then nor warm.
    assert times.cold_compiled == 0 and times.warm_compiled == 0 and times.warm_loaded > 0
    assert times.compile_start_s > 0 and times.cold_start_s > 0 and times.warm_start_s > 0 and times.pack_mb > 0


def test_a_failing_dask_warm_up_is_logged_and_skipped_never_raised(monkeypatch, caplog):
    import logging

    from flowtrack.sim.batch import dask_warmup
    from flowtrack.sim.tools import warmup

    def broken(models):
        raise RuntimeError("Cannot set NUMBA_NUM_THREADS\nto a different value")

    monkeypatch.setattr(warmup, "warm_up", broken)
    with caplog.at_level(logging.WARNING, logger="flowtrack.dask_warmup"):
        dask_warmup._warm()  # private on purpose (the plugin's body, without a cluster); returns: the worker stays in the batch
    assert [r.getMessage() for r in caplog.records] == [
        "flowtrack warm-up skipped on this worker: RuntimeError: Cannot set NUMBA_NUM_THREADS | to a different value"
    ]


def test_the_bench_start_part_reports_both_times_and_their_ratio(monkeypatch):
    from flowtrack.sim.tools import bench, coldstart

    times = coldstart.StartTimes(6.0, 4.0, 0, 0, 95, compile_start_s=60.0, compile_compiled=95, pack_mb=12.5)
    monkeypatch.setattr(coldstart, "cold_warm_start", lambda: times)
    keys = bench.run_bench(["start"])
    assert keys["cold_start_s"] == 6.0 and keys["warm_start_s"] == 4.0 and keys["compile_start_s"] == 60.0
    assert keys["cold_over_warm_start"] == 1.5 and keys["compile_over_warm_start"] == 15.0
    assert (keys["cold_start_compiled"], keys["warm_start_compiled"], keys["compile_start_compiled"]) == (
        0.0,
        0.0,
        95.0,
    )
    assert keys["kernel_pack_mb"] == 12.5
    assert "start" in bench.PARTS
