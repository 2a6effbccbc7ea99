"""Batch sweeps and Monte Carlo: many runs of the closed loop on all cores or on a Dask cluster.

A batch is the cross product ``scenarios x models x grid values x seeds``.  Every run is described
by a small picklable :class:`RunSpec` (the scenario *path*, the overrides, model and seed); each
worker loads the scenario and builds its own simulator, so nothing unpicklable (a JSBSim
``FGFDMExec``, a Rerun stream) ever crosses a process boundary, and a run's result does not depend
on where or next to what it ran.

Seeds
-----
Seed index 0 is the scenario's own ``seed`` (so a one-seed batch reproduces ``flowtrack run``);
index k >= 1 is ``SeedSequence(entropy=scenario_seed, spawn_key=(k,))`` folded to 31 bits, which
is numpy's ``SeedSequence(scenario_seed).spawn(k + 1)[k]``.  The same seeds are used for every
grid point and model of a scenario (common random numbers: grid points differ by the grid value
only).

Output
------
``DIR/results.csv`` gets one row per run as each run finishes, flushed row by row, so a killed
batch loses only the runs in flight.  When every run of the batch is done the file is rewritten
sorted by ``index`` (write to a temporary file, then an atomic rename): a finished batch's file
is the same whatever the worker count, the engine or the completion order, except for the
columns in :data:`NONDETERMINISTIC_COLUMNS`.  ``DIR/batch.json`` records what the batch is;
``--resume`` refuses a directory whose batch differs.  Tracebacks of failed runs go to
``DIR/errors/<index>.txt``.
"""

from __future__ import annotations

import argparse
import csv
import importlib
import json
import math
import multiprocessing
import os
import re
import resource
import shlex
import signal
import sys
import time
import tomllib
import traceback
from collections.abc import Callable, Iterable, Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

MANIFEST_FORMAT = 1
RESULTS_FILE = "results.csv"
MANIFEST_FILE = "batch.json"
ERRORS_DIR = "errors"

#: Metric columns, in the order of the contract (sim.results.Metrics).
METRIC_COLUMNS: tuple[str, ...] = (
    "collisions",
    "min_clearance_m",
    "min_clearance_by_obstacle_m",
    "standoff_error_rms_m",
    "standoff_error_max_m",
    "height_error_rms_m",
    "settle_time_s",
    "path_length_m",
    "target_estimate_rmse_m",
    "planner_ms_mean",
    "planner_ms_max",
    "sim_time_s",
    "wall_time_s",
    "real_time_factor",
)

#: The ``[expect]`` bounds of the contract; each gets an ``expect.<key>`` column (pass/fail/empty).
EXPECT_KEYS: tuple[str, ...] = (
    "collisions",
    "min_clearance_m",
    "standoff_error_rms_m",
    "standoff_error_max_m",
    "height_error_rms_m",
)

#: Columns measured with a clock or the OS: they differ between two runs of the same batch.
NONDETERMINISTIC_COLUMNS: frozenset[str] = frozenset(
    {"wall_time_s", "real_time_factor", "planner_ms_mean", "planner_ms_max", "run_wall_s", "worker_rss_mb"}
)

_KEY_RE = re.compile(r"^[A-Za-z_][\w-]*(\[\d+\])?(\.[A-Za-z_][\w-]*(\[\d+\])?)*$")


class BatchError(ValueError):
    """A user mistake in a batch request (bad --set/--grid, resume mismatch, ...)."""


# ----------------------------------------------------------------------------------------------
# Parsing of KEY=VALUE overrides
# ----------------------------------------------------------------------------------------------
def parse_value(text: str) -> Any:
    """Parse a command-line value as a TOML literal, falling back to the raw string.

    ``"1.5"`` -> 1.5, ``"3"`` -> 3, ``"true"`` -> True, ``"[1, 2]"`` -> [1, 2], ``'"ccw"'`` -> "ccw",
    ``"ccw"`` -> "ccw" (not valid TOML, so kept as text).
    """
    stripped = text.strip()
    if "\n" in stripped or "\r" in stripped:
        return text
    try:
        parsed = tomllib.loads(f"v = {stripped}")
    except tomllib.TOMLDecodeError:
        return stripped
    if set(parsed) != {"v"}:
        return stripped
    return parsed["v"]


def _check_key(key: str, text: str) -> str:
    if not _KEY_RE.match(key):
        raise BatchError(
            f"bad key {key!r} in {text!r}: expected a dotted key path such as planner.rho0 or obstacles[2].radius_m"
        )
    return key


def parse_override(text: str) -> tuple[str, Any]:
    """``"planner.rho0=1.5"`` -> ``("planner.rho0", 1.5)``; the value is parsed by :func:`parse_value`.

    Raises
    ------
    BatchError
        No ``=``, or a key that is not a dotted key path.
    """
    key, sep, value = text.partition("=")
    if not sep:
        raise BatchError(f"bad override {text!r}: expected KEY=VALUE")
    return _check_key(key.strip(), text), parse_value(value)


def split_top_level(text: str, sep: str = ",") -> list[str]:
    """Split on ``sep`` outside brackets, braces and quotes: ``"[1,2],[3,4]"`` -> ``["[1,2]", "[3,4]"]``."""
    parts, depth, quote, start = [], 0, "", 0
    for i, ch in enumerate(text):
        if quote:
            if ch == quote:
                quote = ""
        elif ch in "\"'":
            quote = ch
        elif ch in "[{":
            depth += 1
        elif ch in "]}":
            depth -= 1
        elif ch == sep and depth == 0:
            parts.append(text[start:i])
            start = i + 1
    parts.append(text[start:])
    return parts


def parse_grid(text: str) -> tuple[str, tuple[Any, ...]]:
    """``"planner.rho0=0.5,1,2"`` -> ``("planner.rho0", (0.5, 1, 2))``; lists may be values: ``k=[1,2],[3,4]``."""
    key, sep, values = text.partition("=")
    if not sep:
        raise BatchError(f"bad grid {text!r}: expected KEY=V1,V2,...")
    key = _check_key(key.strip(), text)
    items = [v for v in split_top_level(values) if v.strip()]
    if not items:
        raise BatchError(f"bad grid {text!r}: no values")
    if key == "seed":
        raise BatchError("grid over 'seed' is not supported: use --seeds N")
    return key, tuple(parse_value(v) for v in items)


def _toml_string(text: str) -> str:
    # JSON string escapes are TOML basic-string escapes, except that TOML also forbids a raw DEL.
    return json.dumps(text, ensure_ascii=False).replace("\x7f", "\\u007f")


def format_value(value: Any) -> str:
    """Inverse of :func:`parse_value`: a TOML literal (or bare text) that parses back to ``value``."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        if math.isnan(value):
            return "nan"
        if math.isinf(value):
            return "inf" if value > 0 else "-inf"
        return repr(value)
    if isinstance(value, str):
        return value if parse_value(value) == value and value == value.strip() and value else _toml_string(value)
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(format_value(v) if not isinstance(v, str) else _toml_string(v) for v in value) + "]"
    if isinstance(value, dict):
        inner = ", ".join(f"{k} = {format_value(v) if not isinstance(v, str) else _toml_string(v)}" for k, v in value.items())
        return "{" + inner + "}"
    raise BatchError(f"cannot format override value {value!r}")


def derive_seed(base_seed: int, index: int) -> int:
    """Seed number ``index`` of a scenario whose own seed is ``base_seed`` (see module docstring)."""
    if index == 0:
        return int(base_seed)
    state = np.random.SeedSequence(entropy=int(base_seed), spawn_key=(int(index),)).generate_state(1, np.uint32)
    return int(state[0]) & 0x7FFFFFFF


# ----------------------------------------------------------------------------------------------
# The plan: which runs make a batch
# ----------------------------------------------------------------------------------------------
@dataclass(frozen=True, slots=True)
class ScenarioIdentity:
    """What the planner of a batch needs to know about one scenario file (after ``--set``)."""

    path: str
    name: str
    seed: int
    model: str


@dataclass(frozen=True, slots=True)
class RunSpec:
    """One run of a batch; small and picklable, sent to a worker.

    ``overrides`` are the ``--set`` values followed by this run's grid values (grid wins).
    ``model`` is None when the scenario's own ``uav.model`` is flown.
    """

    index: int
    run_id: str
    scenario_path: str
    scenario_name: str
    seed_index: int
    seed: int
    model: str | None
    model_name: str
    overrides: tuple[tuple[str, Any], ...]
    grid: tuple[tuple[str, Any], ...]


@dataclass(frozen=True, slots=True)
class BatchPlan:
    specs: tuple[RunSpec, ...]
    grid_keys: tuple[str, ...]
    manifest: dict = field(hash=False)

    @property
    def columns(self) -> tuple[str, ...]:
        return result_columns(self.grid_keys)


def result_columns(grid_keys: Sequence[str]) -> tuple[str, ...]:
    """The header of results.csv for a batch with these grid keys (documented in docs/batch.md)."""
    return (
        ("index", "run_id", "scenario", "scenario_path", "seed_index", "seed", "model")
        + tuple(f"grid.{k}" for k in grid_keys)
        + ("overrides", "termination", "termination_message", "error", "passed")
        + METRIC_COLUMNS
        + tuple(f"expect.{k}" for k in EXPECT_KEYS)
        + ("expect_failed", "run_wall_s", "worker_rss_mb")
    )


def make_run_id(scenario: str, seed: int, grid: Iterable[tuple[str, Any]], model: str) -> str:
    """``tower-and-dome/seed=3/planner.rho0=1.5/point-mass``: scenario + seed + grid + model."""
    parts = [scenario, f"seed={seed}"] + [f"{k}={format_value(v)}" for k, v in grid] + [model]
    return "/".join(parts)


def expand_scenarios(paths: Iterable[str | os.PathLike]) -> list[Path]:
    """Files as given, directories expanded to their ``*.toml`` files (sorted)."""
    out: list[Path] = []
    for p in map(Path, paths):
        if p.is_dir():
            found = sorted(p.glob("*.toml"))
            if not found:
                raise BatchError(f"{p}: no *.toml scenario files in this directory")
            out.extend(found)
        elif p.is_file():
            out.append(p)
        else:
            raise BatchError(f"{p}: no such scenario file or directory")
    return [q.resolve() for q in out]


def describe_scenario(path: Path, overrides: dict[str, Any]) -> ScenarioIdentity:
    """Name, seed and model of a scenario with ``overrides`` applied (validated by the loader).

    Raises ``sim.scenario.ScenarioError`` for a bad scenario (the batch then does not start).
    """
    from sim.scenario import load_scenario

    scenario = load_scenario(path, overrides=dict(overrides))
    return ScenarioIdentity(str(path), scenario.name, int(scenario.seed), str(scenario.uav.model))


def plan_batch(
    scenarios: Sequence[str | os.PathLike],
    *,
    seeds: int = 1,
    sets: Sequence[tuple[str, Any]] = (),
    grid: Sequence[tuple[str, Sequence[Any]]] = (),
    models: Sequence[str | None] = (None,),
    describe: Callable[[Path, dict[str, Any]], ScenarioIdentity] = describe_scenario,
) -> BatchPlan:
    """The runs of ``scenarios x models x grid x seeds``, in that nesting order (seeds innermost).

    Parameters
    ----------
    scenarios : scenario files or directories of them.
    seeds : seeds per (scenario, model, grid point), derived by :func:`derive_seed`.
    sets : ``--set`` overrides applied to every run (before the grid values).
    grid : ``(key, values)`` pairs; several keys give their cross product.
    models : ``uav.model`` values to fly; ``None`` means the scenario's own model.
    """
    if seeds < 1:
        raise BatchError("--seeds must be >= 1")
    grid_keys = tuple(k for k, _ in grid)
    if len(set(grid_keys)) != len(grid_keys):
        raise BatchError(f"a grid key is given twice: {grid_keys}")
    files = expand_scenarios(scenarios)
    base_overrides = dict(sets)
    grid_points: list[tuple[tuple[str, Any], ...]] = [()]
    for key, values in grid:
        grid_points = [point + ((key, v),) for point in grid_points for v in values]
    specs: list[RunSpec] = []
    seen: set[str] = set()
    for path in files:
        ident = describe(path, base_overrides)
        for model in models:
            for point in grid_points:
                point_overrides = {**base_overrides, **dict(point)}
                model_name = model or str(point_overrides.get("uav.model", ident.model))
                for k in range(seeds):
                    seed = derive_seed(ident.seed, k)
                    run_id = make_run_id(ident.name, seed, point, model_name)
                    if run_id in seen:
                        raise BatchError(f"two runs would have the same id {run_id!r} (same scenario name twice?)")
                    seen.add(run_id)
                    specs.append(
                        RunSpec(
                            index=len(specs),
                            run_id=run_id,
                            scenario_path=str(path),
                            scenario_name=ident.name,
                            seed_index=k,
                            seed=seed,
                            model=model,
                            model_name=model_name,
                            overrides=tuple(point_overrides.items()),
                            grid=point,
                        )
                    )
    manifest = {
        "format": MANIFEST_FORMAT,
        "scenarios": [str(p) for p in files],
        "seeds": seeds,
        "sets": [[k, v] for k, v in sets],
        "grid": [[k, list(vs)] for k, vs in grid],
        "models": list(models),
        "runs": len(specs),
    }
    return BatchPlan(tuple(specs), grid_keys, manifest)


# ----------------------------------------------------------------------------------------------
# What runs in a worker
# ----------------------------------------------------------------------------------------------
#: A runner flies one run: ``runner(scenario_path, overrides, model, seed) -> sim.results.RunResult``.
Runner = Callable[[str, dict, "str | None", int], Any]


def run_from_file(scenario_path: str, overrides: dict, model: str | None, seed: int):
    """The default runner: load the scenario in this process and fly it."""
    from sim.loop import run_scenario
    from sim.scenario import load_scenario

    return run_scenario(load_scenario(scenario_path, overrides=overrides, model=model, seed=seed))


def _cell(value: Any) -> str:
    if value is None:
        return ""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        return repr(value)
    if isinstance(value, dict):
        return json.dumps(value, sort_keys=True)
    return str(value)


def _one_line(text: str) -> str:
    return " | ".join(line.strip() for line in str(text).splitlines() if line.strip())


def _peak_rss_mb() -> float:
    # ru_maxrss is in kilobytes on Linux (bytes on macOS).
    scale = 1.0 / 1024.0 if sys.platform != "darwin" else 1.0 / (1024.0 * 1024.0)
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * scale


def execute(spec: RunSpec, runner: Runner = run_from_file) -> dict[str, str]:
    """Fly one run and return its results.csv row (all cells as text).

    Never raises for a failing run: an exception becomes ``termination = error`` with the message in
    ``error``; the traceback travels under the private key ``_traceback`` (not a CSV column).
    """
    t0 = time.perf_counter()
    row: dict[str, str] = {
        "index": str(spec.index),
        "run_id": spec.run_id,
        "scenario": spec.scenario_name,
        "scenario_path": spec.scenario_path,
        "seed_index": str(spec.seed_index),
        "seed": str(spec.seed),
        "model": spec.model_name,
        "overrides": json.dumps(dict(spec.overrides), sort_keys=True),
    }
    for key, value in spec.grid:
        row[f"grid.{key}"] = format_value(value)
    try:
        result = runner(spec.scenario_path, dict(spec.overrides), spec.model, spec.seed)
        metrics = result.metrics.as_dict()
        for name in METRIC_COLUMNS:
            row[name] = _cell(metrics.get(name))
        row["termination"] = result.termination.value
        row["termination_message"] = _one_line(result.termination_message)
        row["error"] = ""
        by_key = {e.key: e for e in result.expectations}
        for key in EXPECT_KEYS:
            e = by_key.get(key)
            row[f"expect.{key}"] = "" if e is None else ("pass" if e.passed else "fail")
        row["expect_failed"] = ";".join(e.key for e in result.expectations if not e.passed)
        row["passed"] = _cell(bool(result.passed))
        row["model"] = str(result.model) or spec.model_name
    except Exception as exc:  # a failing run is a row, and the batch goes on
        row["termination"] = "error"
        row["error"] = _one_line(f"{type(exc).__name__}: {exc}") or type(exc).__name__
        row["passed"] = "false"
        row["_traceback"] = traceback.format_exc()
    row["run_wall_s"] = f"{time.perf_counter() - t0:.3f}"
    row["worker_rss_mb"] = f"{_peak_rss_mb():.1f}"
    return row


#: Thread pools that would oversubscribe the cores when every core already runs one worker.
_THREAD_ENV = ("NUMBA_NUM_THREADS", "OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")


def _one_thread_per_worker() -> None:
    # Read by numba (prange kernels) and BLAS at import: set before the first run imports them.
    # A value the user exported wins.
    for var in _THREAD_ENV:
        os.environ.setdefault(var, "1")


def _worker_init() -> None:
    _one_thread_per_worker()
    # Ctrl-C goes to the whole process group: let the parent decide, it terminates the workers.
    signal.signal(signal.SIGINT, signal.SIG_IGN)


def _dask_execute(spec: RunSpec, runner: Runner) -> dict[str, str]:
    _one_thread_per_worker()
    return execute(spec, runner)


# ----------------------------------------------------------------------------------------------
# The results file
# ----------------------------------------------------------------------------------------------
def read_rows(path: Path) -> list[dict[str, str]]:
    """Rows of a results.csv; a torn last line (a batch killed mid-write) is dropped."""
    if not path.exists():
        return []
    text = path.read_text(encoding="utf-8")
    if text and not text.endswith("\n"):
        text = text[: text.rfind("\n") + 1]
    return list(csv.DictReader(text.splitlines(keepends=True)))


def _repair_tail(path: Path) -> None:
    data = path.read_bytes()
    if data and not data.endswith(b"\n"):
        with open(path, "r+b") as fh:
            fh.truncate(data.rfind(b"\n") + 1)


def _write_sorted(path: Path, columns: Sequence[str], rows: list[dict[str, str]]) -> None:
    tmp = path.with_suffix(".csv.tmp")
    with open(tmp, "w", newline="", encoding="utf-8") as fh:
        writer = csv.DictWriter(fh, fieldnames=list(columns), extrasaction="ignore", lineterminator="\n")
        writer.writeheader()
        writer.writerows(sorted(rows, key=lambda r: int(r["index"])))
    os.replace(tmp, path)


@dataclass(slots=True)
class BatchOutcome:
    out_dir: Path
    rows: list[dict[str, str]]
    ran: int
    skipped: int
    interrupted: bool
    total: int

    @property
    def failed(self) -> list[dict[str, str]]:
        return [r for r in self.rows if r.get("passed") != "true"]

    @property
    def complete(self) -> bool:
        return not self.interrupted and len(self.rows) == self.total


# ----------------------------------------------------------------------------------------------
# Engines
# ----------------------------------------------------------------------------------------------
def default_workers() -> int:
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:
        return os.cpu_count() or 1


#: Imported once by the fork server, so that every worker forks with the simulator already imported
#: (about 2.5 s of imports and numba cache loads per worker otherwise).
FORKSERVER_PRELOAD = ("sim.batch", "sim.loop")


def _mp_context(preload: Sequence[str] = FORKSERVER_PRELOAD):
    # fork is unsafe once threads exist (pytest plugins, Dask, tqdm's monitor): forkserver on POSIX.
    if "forkserver" not in multiprocessing.get_all_start_methods():
        return multiprocessing.get_context("spawn")
    import multiprocessing.forkserver as forkserver

    ctx = multiprocessing.get_context("forkserver")
    ctx.set_forkserver_preload(list(preload))  # a preload that fails to import is skipped
    # The server imports numba: give it the one-thread settings now (it inherits our environment),
    # without changing this process's environment.
    saved = {var: os.environ.get(var) for var in _THREAD_ENV}
    try:
        _one_thread_per_worker()
        forkserver.ensure_running()
    finally:
        for var, value in saved.items():
            if value is None:
                os.environ.pop(var, None)
            else:
                os.environ[var] = value
    return ctx


#: Fresh pools started after a worker process died, before the remaining runs are isolated.
POOL_RESTARTS = 1


def _pool_pass(specs: Sequence[RunSpec], runner: Runner, workers: int, broken: list):
    """Run ``specs`` on one pool; yields rows.  If the pool breaks, the unfinished specs go to ``broken``."""
    # Preloading the simulator only pays for the simulator (the fork server starts once per process).
    preload = FORKSERVER_PRELOAD if runner is run_from_file else ("sim.batch",)
    ex = ProcessPoolExecutor(max_workers=workers, mp_context=_mp_context(preload), initializer=_worker_init)
    finished = False
    try:
        futures = {ex.submit(execute, spec, runner): spec for spec in specs}
        pending = set(futures)
        for fut in as_completed(futures):
            try:
                row = fut.result()
            except BrokenProcessPool:
                broken.extend(sorted((futures[f] for f in pending), key=lambda s: s.index))
                break
            pending.discard(fut)
            yield row
        finished = True
    finally:
        if not finished or broken:
            # A stopped batch must not wait for the runs in flight (they are redone on --resume):
            # terminate the workers.  ``_processes`` is private but stable since Python 3.2.
            procs = list((getattr(ex, "_processes", None) or {}).values())
            ex.shutdown(wait=False, cancel_futures=True)
            for proc in procs:
                if proc.is_alive():
                    proc.terminate()
        ex.shutdown(wait=True)


def _iter_pool(todo: Sequence[RunSpec], runner: Runner, workers: int, state: dict):
    if workers == 0:  # in-process, serial: for debuggers and profilers
        for spec in todo:
            yield execute(spec, runner)
        return
    remaining = list(todo)
    for _ in range(POOL_RESTARTS + 1):
        broken: list[RunSpec] = []
        yield from _pool_pass(remaining, runner, workers, broken)
        if not broken:
            return
        remaining = broken
    # A worker died again (a native crash or the OOM killer, not a Python exception): run what is
    # left one per fresh process, so that only the run that kills its process gets an error row.
    for spec in remaining:
        broken = []
        yield from _pool_pass([spec], runner, 1, broken)
        if broken:
            yield execute(spec, _raiser("the worker process died during this run (native crash or out of memory)"))


def _iter_dask(todo: Sequence[RunSpec], runner: Runner, address: str, workers: int, state: dict):
    import logging

    from distributed import Client, LocalCluster
    from distributed import as_completed as dask_as_completed

    cluster = None
    if address == "local":
        cluster = LocalCluster(
            n_workers=workers,
            threads_per_worker=1,
            processes=True,
            dashboard_address=None,
            silence_logs=logging.WARNING,
        )
        client = Client(cluster)
    else:
        client = Client(address, timeout="20s")
    try:
        futures = [client.submit(_dask_execute, spec, runner, pure=False) for spec in todo]
        by_key = {f.key: spec for f, spec in zip(futures, todo)}
        for fut in dask_as_completed(futures):
            try:
                yield fut.result()
            except Exception as exc:  # the worker died (KilledWorker) or the task could not be unpickled
                spec = by_key[fut.key]
                row = execute(spec, _raiser(f"{type(exc).__name__} on the Dask cluster: {exc}"))
                yield row
        futures = []
    finally:
        if futures:
            client.cancel(futures)
        client.close()
        if cluster is not None:
            cluster.close()


class _raiser:
    def __init__(self, message: str) -> None:
        self.message = message

    def __call__(self, *args):
        raise RuntimeError(self.message)


def run_batch(
    plan: BatchPlan,
    out_dir: str | os.PathLike,
    *,
    workers: int | None = None,
    dask: str | None = None,
    resume: bool = False,
    runner: Runner = run_from_file,
    progress: bool = True,
) -> BatchOutcome:
    """Run the batch, appending each finished run to ``out_dir/results.csv``.

    Parameters
    ----------
    workers : processes (default: the usable cores); 0 runs in this process, serially.
        With ``dask="local"`` it is the number of LocalCluster workers; ignored for a cluster address.
    dask : None for the local process pool, ``"local"`` for a Dask LocalCluster, or a scheduler
        address such as ``tcp://10.0.0.5:8786``.
    resume : continue a batch in ``out_dir``; runs whose id is already in results.csv are skipped.
    runner : flies one run (see :data:`Runner`); must be importable by the workers (module level).

    A KeyboardInterrupt (or SIGTERM turned into one by :func:`handler`) stops the batch: the rows
    written stay, the runs in flight are dropped, and ``interrupted`` is set.
    """
    out = Path(out_dir)
    results = out / RESULTS_FILE
    manifest_path = out / MANIFEST_FILE
    columns = plan.columns
    if resume:
        if not manifest_path.exists():
            raise BatchError(f"{out}: nothing to resume (no {MANIFEST_FILE})")
        old = json.loads(manifest_path.read_text())
        mine = {k: v for k, v in plan.manifest.items()}
        mine = json.loads(json.dumps(mine))  # normalise tuples to lists like the stored file
        if old != mine:
            diff = sorted(k for k in set(old) | set(mine) if old.get(k) != mine.get(k))
            raise BatchError(f"{out}: --resume with a different batch (differs in: {', '.join(diff)})")
    elif results.exists():
        raise BatchError(f"{out}: already holds {RESULTS_FILE}; use --resume or another --out")
    out.mkdir(parents=True, exist_ok=True)
    if not resume:
        manifest_path.write_text(json.dumps(plan.manifest, indent=2) + "\n")

    done_rows: list[dict[str, str]] = []
    if results.exists():
        _repair_tail(results)
        header = next(csv.reader(open(results, newline="", encoding="utf-8")), None)
        if header is not None and tuple(header) != columns:
            raise BatchError(f"{results}: columns differ from this batch's; cannot resume")
        planned = {s.run_id for s in plan.specs}
        seen: set[str] = set()
        for r in read_rows(results):
            if r["run_id"] in planned and r["run_id"] not in seen:
                seen.add(r["run_id"])
                done_rows.append(r)
    done_ids = {r["run_id"] for r in done_rows}
    todo = [s for s in plan.specs if s.run_id not in done_ids]

    new_file = not results.exists() or results.stat().st_size == 0
    fh = open(results, "a", newline="", encoding="utf-8")
    writer = csv.DictWriter(fh, fieldnames=list(columns), extrasaction="ignore", lineterminator="\n")
    if new_file:
        writer.writeheader()
        fh.flush()
    rows = list(done_rows)
    interrupted = False
    state: dict = {}
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(
            total=len(plan.specs), initial=len(done_rows), unit="run", file=sys.stderr, dynamic_ncols=True, smoothing=0.1
        )
    n_failed = sum(r.get("passed") != "true" for r in done_rows)
    try:
        if todo:
            n_workers = default_workers() if workers is None else int(workers)
            if dask:
                stream = _iter_dask(todo, runner, dask, max(n_workers, 1), state)
            else:
                stream = _iter_pool(todo, runner, n_workers, state)
            try:
                for row in stream:
                    tb = row.pop("_traceback", None)
                    if tb:
                        (out / ERRORS_DIR).mkdir(exist_ok=True)
                        (out / ERRORS_DIR / f"{row['index']}.txt").write_text(f"{row['run_id']}\n{tb}")
                    writer.writerow(row)
                    fh.flush()
                    rows.append(row)
                    n_failed += row.get("passed") != "true"
                    if bar is not None:
                        bar.update(1)
                        bar.set_postfix(failed=n_failed, refresh=False)
            finally:
                stream.close()
    except KeyboardInterrupt:
        interrupted = True
    finally:
        fh.close()
        if bar is not None:
            bar.close()
    outcome = BatchOutcome(out, rows, len(rows) - len(done_rows), len(done_rows), interrupted, len(plan.specs))
    if outcome.complete:
        _write_sorted(results, columns, rows)
        outcome.rows = sorted(rows, key=lambda r: int(r["index"]))
    return outcome


# ----------------------------------------------------------------------------------------------
# Summary and command line
# ----------------------------------------------------------------------------------------------
def _floats(rows: list[dict[str, str]], key: str) -> np.ndarray:
    vals = [float(r[key]) for r in rows if r.get(key) not in (None, "")]
    return np.asarray(vals, dtype=float)


def summary_table(rows: list[dict[str, str]]) -> str:
    """A plain-text table: per scenario and model, runs, passed, failed, errors, clearance and standoff error."""
    groups: dict[tuple[str, str], list[dict[str, str]]] = {}
    for r in rows:
        groups.setdefault((r["scenario"], r["model"]), []).append(r)
    head = ("scenario", "model", "runs", "passed", "exp.failed", "errors", "min clear. m", "standoff rms p50 m")
    lines = [head]
    for (scen, model), rs in sorted(groups.items()):
        clear = _floats(rs, "min_clearance_m")
        sto = _floats(rs, "standoff_error_rms_m")
        lines.append(
            (
                scen,
                model,
                str(len(rs)),
                str(sum(r["passed"] == "true" for r in rs)),
                str(sum(bool(r.get("expect_failed")) for r in rs)),
                str(sum(r["termination"] != "completed" for r in rs)),
                f"{clear.min():.1f}" if clear.size else "-",
                f"{np.median(sto):.2f}" if sto.size else "-",
            )
        )
    widths = [max(len(line[i]) for line in lines) for i in range(len(head))]
    out = ["  ".join(c.ljust(w) if i < 2 else c.rjust(w) for i, (c, w) in enumerate(zip(line, widths))) for line in lines]
    out.insert(1, "  ".join("-" * w for w in widths))
    return "\n".join(out)


def _load_runner(text: str) -> Runner:
    module, _, name = text.partition(":")
    if not name:
        raise BatchError(f"--runner {text!r}: expected MODULE:FUNCTION")
    try:
        return getattr(importlib.import_module(module), name)
    except (ImportError, AttributeError) as exc:
        raise BatchError(f"--runner {text!r}: {exc}") from None


def _sigterm_to_interrupt(signum, frame):
    raise KeyboardInterrupt


def batch_handler(args: argparse.Namespace) -> int:
    """``flowtrack batch``: 0 when every run passed, 1 when a run failed or errored, 2 on a usage error, 130 when stopped."""
    try:
        sets = [parse_override(s) for s in args.set or []]
        grid = [parse_grid(g) for g in args.grid or []]
        models: list[str | None] = [m.strip() for m in args.model.split(",") if m.strip()] if args.model else [None]
        runner = _load_runner(args.runner) if args.runner else run_from_file
        if args.resume and not args.out:
            raise BatchError("--resume needs --out DIR (the batch to continue)")
        try:
            plan = plan_batch(args.scenarios, seeds=args.seeds, sets=sets, grid=grid, models=models)
        except Exception as exc:
            if type(exc).__name__ == "ScenarioError":  # the loader's message names file, key, problem
                raise BatchError(str(exc)) from None
            raise
        out = Path(args.out) if args.out else Path("runs") / time.strftime("batch-%Y%m%d-%H%M%S")
        previous = signal.signal(signal.SIGTERM, _sigterm_to_interrupt)
        try:
            print(f"flowtrack batch: {len(plan.specs)} runs -> {out / RESULTS_FILE}", file=sys.stderr)
            outcome = run_batch(
                plan, out, workers=args.workers, dask=args.dask, resume=args.resume, runner=runner,
                progress=not args.no_progress,
            )
        finally:
            signal.signal(signal.SIGTERM, previous)
    except BatchError as exc:
        print(f"flowtrack batch: error: {exc}", file=sys.stderr)
        return 2
    if outcome.interrupted:
        print(
            f"flowtrack batch: stopped after {len(outcome.rows)}/{outcome.total} runs; "
            f"continue with: flowtrack batch ... --out {shlex.quote(str(out))} --resume",
            file=sys.stderr,
        )
        return 130
    print(summary_table(outcome.rows))
    failed = outcome.failed
    if outcome.skipped:
        print(f"({outcome.skipped} runs were already done, {outcome.ran} run now)")
    print(f"{len(outcome.rows) - len(failed)}/{len(outcome.rows)} runs passed; results in {out / RESULTS_FILE}")
    return 1 if failed else 0


def add_batch_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("scenarios", nargs="+", metavar="SCENARIO_OR_DIR", help="scenario TOML files or directories of them")
    p.add_argument("--seeds", type=int, default=1, help="seeds per scenario and grid point (default 1: the scenario's seed)")
    p.add_argument("--set", action="append", metavar="KEY=VALUE", help="override a scenario key in every run (repeatable)")
    p.add_argument("--grid", action="append", metavar="KEY=V1,V2,...", help="sweep a key; several --grid give the cross product")
    p.add_argument("--model", metavar="M[,M2...]", help="fly this uav.model instead of the scenario's (a list sweeps models)")
    p.add_argument("--workers", type=int, default=None, help="processes (default: all cores); 0 = serial in this process")
    p.add_argument("--dask", metavar="ADDRESS", help="run on a Dask cluster: a scheduler address, or 'local' for a LocalCluster")
    p.add_argument("--out", metavar="DIR", help="output directory (default runs/batch-<timestamp>)")
    p.add_argument("--resume", action="store_true", help="continue the batch in --out DIR, skipping finished runs")
    p.add_argument("--runner", metavar="MODULE:FUNCTION", help="fly runs with this function instead of the simulator (testing)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")


def register_cli(subparsers) -> None:
    """Add the ``batch`` and ``report`` subcommands to an argparse subparsers object."""
    p = subparsers.add_parser("batch", help="run a sweep / Monte Carlo batch on all cores or a Dask cluster")
    add_batch_arguments(p)
    p.set_defaults(func=batch_handler)
    from sim import report

    report.add_report_parser(subparsers)


handler = batch_handler


# ----------------------------------------------------------------------------------------------
# Benchmark
# ----------------------------------------------------------------------------------------------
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


def bench_batch(runs: int = 16, duration_s: float = 120.0, runner: Runner = run_from_file) -> dict:
    """Throughput of the process pool with 1 and 2 workers on ``runs`` runs of a generated scenario.

    Includes pool start-up and result collection: the overhead a user pays.  A warm-up run first
    fills JIT caches so both measurements see the same per-process start cost.
    """
    import tempfile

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
            rss += [float(r["worker_rss_mb"]) for r in outcome.rows]
            walls = [float(r["run_wall_s"]) for r in outcome.rows]
            run_s[n] = float(np.median(walls))
            busy[n] = sum(walls) / (n * elapsed)
            errors = [r["error"] for r in outcome.rows if r["error"]]
            if errors:
                raise RuntimeError(f"bench_batch: runs failed: {errors[0]}")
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


def main(argv: Sequence[str] | None = None) -> int:
    """Stand-alone entry point (``python -m sim.batch batch ...``) until the CLI wires these in."""
    parser = argparse.ArgumentParser(prog="flowtrack")
    sub = parser.add_subparsers(dest="command", required=True)
    register_cli(sub)
    args = parser.parse_args(argv)
    return args.func(args)


if __name__ == "__main__":
    sys.exit(main())
