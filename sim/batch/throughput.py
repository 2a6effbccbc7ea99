"""Throughput of the batch engine (``flowtrack bench``'s batch fields)."""

from __future__ import annotations

import tempfile
import time
from pathlib import Path

import numpy as np

from flowtrack.sim.batch.engines import Runner, run_batch, run_from_file
from flowtrack.sim.batch.plan import plan_batch

BENCH_SCENARIO = """\
format = 1
name = "bench-batch"
duration_s = {duration_s}
seed = 11

[uav]
model = "point-mass"
position_m = [-500.0, -300.0, 120.0]
heading_deg = 90.0
speed_mps = 22.0

[target]
position_m = [0.0, 0.0, 0.0]
velocity_mps = [5.0, 1.0, 0.0]

[[obstacles]]
name = "tower"
shape = "cylinder"
base_m = [150.0, 120.0, 0.0]
radius_m = 40.0
height_m = 180.0

[planner]
standoff_radius_m = 150.0
standoff_height_m = 100.0

"""


def _measured(value: float | None, what: str) -> float:
    """A run's measurement, which a run made by this process always has (None only in a file)."""
    if value is None:
        raise RuntimeError(f"bench_batch: a run has no {what}")
    return value


def bench_batch(runs: int = 16, duration_s: float = 120.0, runner: Runner = run_from_file) -> dict:
    """Throughput of the process pool with 1 and 2 workers on ``runs`` runs of a generated scenario.

    Includes pool start-up and result collection: the overhead a user pays.  A warm-up run first
    fills JIT caches so both measurements see the same per-process start cost.
    """

    with tempfile.TemporaryDirectory(prefix="flowtrack-bench-") as tmp:
        scen = Path(tmp) / "bench-batch.toml"
        scen.write_text(BENCH_SCENARIO.format(duration_s=duration_s))
        plan = plan_batch([scen], seeds=runs)
        warm = plan_batch([scen], seeds=1)
        run_batch(warm, Path(tmp) / "warm", workers=1, runner=runner, progress=False)
        rates, rss, run_s, busy = {}, [], {}, {}
        for n in (1, 2):
            t0 = time.perf_counter()
            outcome = run_batch(plan, Path(tmp) / f"w{n}", workers=n, runner=runner, progress=False)
            elapsed = time.perf_counter() - t0
            rates[n] = len(outcome.rows) / elapsed
            errors = [r.error for r in outcome.rows if r.error]
            if errors:
                raise RuntimeError(f"bench_batch: runs failed: {errors[0]}")
            rss += [_measured(r.worker_rss_mb, "worker_rss_mb") for r in outcome.rows]
            walls = [_measured(r.run_wall_s, "run_wall_s") for r in outcome.rows]
            run_s[n] = float(np.median(walls))
            busy[n] = sum(walls) / (n * elapsed)
    return {
        "batch_runs_per_s_1": rates[1],
        "batch_runs_per_s_2": rates[2],
        "batch_scaling_2_workers": rates[2] / rates[1],
        "peak_rss_mb_per_worker": max(rss),
        # Diagnostics: a run slower with 2 workers than with 1 means the cores were shared (other
        # load, or thread oversubscription); busy < 1 means engine overhead or idle workers.
        "batch_run_wall_s_median_1": run_s[1],
        "batch_run_wall_s_median_2": run_s[2],
        "batch_worker_busy_fraction_1": busy[1],
        "batch_worker_busy_fraction_2": busy[2],
    }
