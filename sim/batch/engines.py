"""Flying a planned batch: one run in a worker, the process pool and Dask engines, resume.

Output
------
``DIR/results.csv`` gets one row per run as each run finishes, flushed row by row, so a killed batch loses
only the runs in flight. When every run of the batch is done the file is rewritten sorted by ``index`` (write
to a temporary file, then an atomic rename): a finished batch's file is the same whatever the worker count,
the engine or the completion order, except for the columns in
:data:`~flowtrack.sim.batch.rows.NONDETERMINISTIC_COLUMNS`. ``DIR/batch.json`` records what the batch is;
``--resume`` refuses a directory whose batch differs. Tracebacks of failed runs go to
``DIR/errors/<index>.txt``.
"""

from __future__ import annotations

import csv
import json
import multiprocessing
import os
import sys
from collections.abc import Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass
from pathlib import Path

from flowtrack.sim.batch import worker
from flowtrack.sim.batch.plan import BatchError, BatchPlan, RunSpec
from flowtrack.sim.batch.resume import read_manifest, resume_rows, write_manifest
from flowtrack.sim.batch.rows import (
    ERRORS_DIR,
    MANIFEST_FILE,
    RESULTS_FILE,
    ResultRow,
    write_sorted,
)
from flowtrack.sim.batch.worker import Runner, execute, run_from_file


@dataclass(slots=True)
class BatchOutcome:
    out_dir: Path
    rows: list[ResultRow]
    ran: int
    skipped: int
    interrupted: bool
    total: int

    @property
    def failed(self) -> list[ResultRow]:
        return [r for r in self.rows if not r.passed]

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
FORKSERVER_PRELOAD = ("flowtrack.sim.batch.engines", "flowtrack.sim.batch.worker", "flowtrack.sim.run.loop")


def _mp_context(preload: Sequence[str] = FORKSERVER_PRELOAD):
    # fork is unsafe once threads exist (pytest plugins, Dask, tqdm's monitor): forkserver on POSIX.
    if "forkserver" not in multiprocessing.get_all_start_methods():
        return multiprocessing.get_context("spawn")
    import multiprocessing.forkserver as forkserver

    ctx = multiprocessing.get_context("forkserver")
    ctx.set_forkserver_preload(list(preload))  # a preload that fails to import is skipped
    # The server imports numba: give it the one-thread settings now (it inherits our environment),
    # without changing this process's environment.
    saved = {var: os.environ.get(var) for var in worker.THREAD_ENV}
    try:
        worker.one_thread_per_worker()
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
    """Run ``specs`` on one pool; yields :class:`FinishedRun`.  If the pool breaks, the unfinished specs go to ``broken``."""
    # Preloading the simulator only pays for the simulator (the fork server starts once per process).
    preload = FORKSERVER_PRELOAD if runner is run_from_file else ("flowtrack.sim.batch.engines",)
    ex = ProcessPoolExecutor(max_workers=workers, mp_context=_mp_context(preload), initializer=worker.worker_init)
    finished = False
    try:
        futures = {ex.submit(execute, spec, runner): spec for spec in specs}
        pending = set(futures)
        for fut in as_completed(futures):
            try:
                finished_run = fut.result()
            except BrokenProcessPool:
                broken.extend(sorted((futures[f] for f in pending), key=lambda s: s.index))
                break
            pending.discard(fut)
            yield finished_run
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


#: How long ``--dask ADDRESS`` waits for the scheduler before the batch is refused.
DASK_CONNECT_TIMEOUT_S = 5


def _connect_dask(address: str, workers: int):
    """A Dask client (and the LocalCluster it owns, for ``"local"``); a scheduler that cannot be
    reached or an address that is none is a :class:`BatchError`, before any file is written."""
    import logging

    from distributed import Client, LocalCluster

    if address == "local":
        cluster = LocalCluster(
            n_workers=workers,
            threads_per_worker=1,
            processes=True,
            dashboard_address=None,
            silence_logs=logging.WARNING,
        )
        return Client(cluster), cluster
    try:
        return Client(address, timeout=f"{DASK_CONNECT_TIMEOUT_S}s"), None
    except Exception as exc:  # distributed raises OSError, ValueError, TimeoutError, ... by address kind
        detail = worker.one_line(str(exc)) or type(exc).__name__
        raise BatchError(
            f"--dask {address}: cannot reach a Dask scheduler there "
            f"({type(exc).__name__}: {detail}); give tcp://HOST:PORT or 'local'"
        ) from None


def _iter_dask(todo: Sequence[RunSpec], runner: Runner, connection, state: dict):
    from distributed import as_completed as dask_as_completed

    client, cluster = connection
    futures: list = []
    try:
        if runner is run_from_file:  # flowtrack's own runs: each worker's kernels warmed once, first
            from flowtrack.sim.batch.dask_warmup import WarmupPlugin, client_pack

            client.register_plugin(WarmupPlugin(client_pack()))
        futures = [client.submit(worker.dask_execute, spec, runner, pure=False) for spec in todo]
        by_key = {f.key: spec for f, spec in zip(futures, todo)}
        for fut in dask_as_completed(futures):
            try:
                yield fut.result()
            except Exception as exc:  # the worker died (KilledWorker) or the task could not be unpickled
                spec = by_key[fut.key]
                yield execute(spec, _raiser(f"{type(exc).__name__} on the Dask cluster: {exc}"))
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
        old = read_manifest(manifest_path)
        mine = {k: v for k, v in plan.manifest.items()}
        mine = json.loads(json.dumps(mine))  # normalise tuples to lists like the stored file
        if old != mine:
            diff = sorted(k for k in set(old) | set(mine) if old.get(k) != mine.get(k))
            raise BatchError(f"{out}: --resume with a different batch (differs in: {', '.join(diff)})")
    elif results.exists():
        raise BatchError(f"{out}: already holds {RESULTS_FILE}; use --resume or another --out")
    elif manifest_path.exists():
        # A batch whose results.csv is gone (or not written yet): writing here would replace its
        # record of what it was.
        raise BatchError(f"{out}: already holds {MANIFEST_FILE} (a batch without {RESULTS_FILE}); use another --out")
    connection = None
    if dask and plan.specs:
        n = default_workers() if workers is None else int(workers)
        connection = _connect_dask(dask, max(n, 1))
    try:
        return _run(plan, out, results, manifest_path, columns, resume, workers, connection, runner, progress)
    finally:
        if connection is not None:
            # Closed here unless the stream has run (it closes them itself); closing twice is harmless.
            connection[0].close()
            if connection[1] is not None:
                connection[1].close()


def _run(plan, out, results, manifest_path, columns, resume, workers, connection, runner, progress) -> BatchOutcome:
    out.mkdir(parents=True, exist_ok=True)
    if not resume:
        write_manifest(manifest_path, plan.manifest)

    done_rows: list[ResultRow] = []
    if results.exists():
        columns, done_rows = resume_rows(results, columns, plan)
    done_ids = {r.run_id for r in done_rows}
    todo = [s for s in plan.specs if s.run_id not in done_ids]

    new_file = not results.exists() or results.stat().st_size == 0
    fh = open(results, "a", newline="", encoding="utf-8")
    writer = csv.DictWriter(fh, fieldnames=list(columns), lineterminator="\n", extrasaction="ignore")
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
            total=len(plan.specs),
            initial=len(done_rows),
            unit="run",
            file=sys.stderr,
            dynamic_ncols=True,
            smoothing=0.1,
        )
    n_failed = sum(not r.passed for r in done_rows)
    try:
        if todo:
            n_workers = default_workers() if workers is None else int(workers)
            if connection is not None:
                stream = _iter_dask(todo, runner, connection, state)
            else:
                stream = _iter_pool(todo, runner, n_workers, state)
            try:
                for finished_run in stream:
                    row = finished_run.row
                    if finished_run.traceback:
                        (out / ERRORS_DIR).mkdir(exist_ok=True)
                        (out / ERRORS_DIR / f"{row.index}.txt").write_text(f"{row.run_id}\n{finished_run.traceback}")
                    writer.writerow(row.to_cells())
                    fh.flush()
                    rows.append(row)
                    n_failed += not row.passed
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
        write_sorted(results, columns, rows)
        outcome.rows = sorted(rows, key=lambda r: r.index)
    return outcome
