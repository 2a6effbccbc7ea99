"""One run of a batch in a worker: fly it and turn what it gives (or raises) into its results row.

A failing run is a row, never an exception: the batch goes on."""

from __future__ import annotations

import json
import os
import resource
import signal
import sys
import time
import traceback
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from flowtrack.sim.batch.plan import RunSpec
from flowtrack.sim.batch.rows import EXPECT_KEYS, FLOAT_METRICS, RUN_WALL_DECIMALS, WORKER_RSS_DECIMALS, ResultRow
from flowtrack.sim.run.results import Termination
from flowtrack.sim.scenario.overrides import format_value

#: A runner flies one run: ``runner(scenario_path, overrides, model, seed) -> sim.results.RunResult``.
Runner = Callable[[str, dict, "str | None", int], Any]


def run_from_file(scenario_path: str, overrides: dict, model: str | None, seed: int):
    """The default runner: load the scenario in this process and fly it."""
    from flowtrack.sim.run.loop import run_scenario
    from flowtrack.sim.scenario.loader import load_scenario

    return run_scenario(load_scenario(scenario_path, overrides=overrides, model=model, seed=seed))


def one_line(text: str) -> str:
    return " | ".join(line.strip() for line in str(text).splitlines() if line.strip())


def _peak_rss_mb() -> float:
    # ru_maxrss is in kilobytes on Linux (bytes on macOS).
    scale = 1.0 / 1024.0 if sys.platform != "darwin" else 1.0 / (1024.0 * 1024.0)
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * scale


@dataclass(frozen=True, slots=True)
class FinishedRun:
    """What a worker sends back for one run: its row, and the traceback when the run raised.

    The traceback is no column of results.csv: it goes to ``errors/<index>.txt``.
    """

    row: ResultRow
    traceback: str = ""


def execute(spec: RunSpec, runner: Runner = run_from_file) -> FinishedRun:
    """Fly one run and return its results row.

    Never raises for a failing run: an exception becomes ``termination = error`` with the message in
    ``error`` and the traceback in :attr:`FinishedRun.traceback`.
    """
    t0 = time.perf_counter()
    identity = dict(
        index=spec.index,
        run_id=spec.run_id,
        scenario=spec.scenario_name,
        scenario_path=spec.scenario_path,
        seed_index=spec.seed_index,
        seed=spec.seed,
        planner=spec.planner,
        grid=tuple((key, format_value(value)) for key, value in spec.grid),
        # Through JSON and back: the row holds what the file holds (lists, not tuples).
        overrides=json.loads(json.dumps(dict(spec.overrides), sort_keys=True)),
    )
    tb = ""
    try:
        result = runner(spec.scenario_path, dict(spec.overrides), spec.model, spec.seed)
        m = result.metrics
        by_key = {e.key: e for e in result.expectations}
        fields: dict[str, Any] = dict(
            model=str(result.model) or spec.model_name,
            termination=result.termination,
            termination_message=one_line(result.termination_message),
            passed=bool(result.passed),
            collisions=None if m.collisions is None else int(m.collisions),
            min_clearance_by_obstacle_m=(
                None
                if m.min_clearance_by_obstacle_m is None
                else {str(k): float(v) for k, v in m.min_clearance_by_obstacle_m.items()}
            ),
            **{name: _float_or_none(getattr(m, name)) for name in FLOAT_METRICS},
            expect={key: bool(by_key[key].passed) for key in EXPECT_KEYS if key in by_key},
            expect_failed=tuple(e.key for e in result.expectations if not e.passed),
        )
    except Exception as exc:  # a failing run is a row, and the batch goes on
        fields = dict(
            model=spec.model_name,
            termination=Termination.ERROR,
            passed=False,
            error=one_line(f"{type(exc).__name__}: {exc}") or type(exc).__name__,
        )
        tb = traceback.format_exc()
    row = ResultRow(
        **identity,
        **fields,
        run_wall_s=round(time.perf_counter() - t0, RUN_WALL_DECIMALS),
        worker_rss_mb=round(_peak_rss_mb(), WORKER_RSS_DECIMALS),
    )
    return FinishedRun(row, tb)


def _float_or_none(value: Any) -> float | None:
    return None if value is None else float(value)


#: Thread pools that would oversubscribe the cores when every core already runs one worker.
THREAD_ENV = ("NUMBA_NUM_THREADS", "OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")


def one_thread_per_worker() -> None:
    # Read by numba (prange kernels) and BLAS at import: set before the first run imports them.
    # A value the user exported wins.
    for var in THREAD_ENV:
        os.environ.setdefault(var, "1")


def worker_init() -> None:
    one_thread_per_worker()
    # Ctrl-C goes to the whole process group: let the parent decide, it terminates the workers.
    signal.signal(signal.SIGINT, signal.SIG_IGN)


def dask_execute(spec: RunSpec, runner: Runner) -> FinishedRun:
    one_thread_per_worker()
    return execute(spec, runner)
