"""A batch of rollouts split over numba's threads (docs/method.md §6.6): the candidates' rows
go in chunks of a :class:`~flowtrack.planner.optimize.packed.Workspace`, one chunk per thread.
Each particle's rollout reads only its own row and columns, so the costs are those of one
batch, bit for bit, however the rows are split (tested)."""

from __future__ import annotations

import functools
import importlib
import threading

import numba
import numpy as np
from numba import njit, prange

from flowtrack.planner.optimize.packed import chunk_buffers, rollout_problem, unpack_problem, workspace_of
from flowtrack.planner.optimize.rollout import evaluate_batch

MAX_KERNEL_THREADS = 4
"""Most chunks a batch of rollouts is split into (the PSO's 16 particles: 4 per thread)."""

MIN_CHUNK_PARTICLES = 2
"""Fewest particles per chunk: a batch of P goes to min(chunks, P // 2) threads.  Waking a
second thread costs more than one rollout saves (the held re-score, P = 2: 32.7 µs split,
28.1 µs on one thread; P = 4: 53 against 84 µs; P = 16: 145 against 241 µs; obstacle-field,
2-core machine)."""


def kernel_threads() -> int:
    """Chunks per batch of rollouts: numba's thread count (NUMBA_NUM_THREADS; the batch engine
    sets 1 per worker process), at most MAX_KERNEL_THREADS; 1 off the main thread (a thread
    pool's tasks, e.g. a Dask worker's, must not share numba's thread pool), and 1 without an
    OpenMP or TBB threading layer (numba's fallback, the workqueue, costs about 0.1 ms per
    parallel launch, more than a batch takes).  Every particle's rollout is computed alone, so
    the costs are the same bits on any count."""
    if threading.current_thread() is not threading.main_thread() or not _fast_threading_layer():
        return 1
    return max(1, min(numba.get_num_threads(), MAX_KERNEL_THREADS))


@functools.cache
def _fast_threading_layer() -> bool:
    """Whether numba will launch parallel regions on OpenMP or TBB (not its workqueue)."""
    layer = str(numba.config.THREADING_LAYER).lower()  # type: ignore[attr-defined]  # set from the environment at run time
    if layer == "workqueue":
        return False
    wanted = {"omp": ("omppool",), "tbb": ("tbbpool",)}.get(layer, ("tbbpool", "omppool"))
    for name in wanted:
        try:
            importlib.import_module(f"numba.np.ufunc.{name}")
            return True
        except Exception:  # not built or its runtime library missing
            continue
    return False


@njit(cache=True)
def evaluate_chunk0(X, pp, ws):
    """:func:`evaluate_chunks` of a batch that fits chunk 0 (P ≤ Pc), on the calling thread."""
    check_chunk0(X, ws)
    chunk0_unchecked(X, pp, ws)


@njit(cache=True, inline="always")
def check_chunk0(X, ws):
    """The refusal of a batch larger than chunk 0 (before a parallel region: a raise inside
    one would keep it serial)."""
    if X.shape[0] > ws.kp.shape[3]:
        raise ValueError("evaluate_chunk0: more candidates than a chunk holds")


@njit(cache=True, inline="always")
def chunk0_unchecked(X, pp, ws):
    """:func:`evaluate_chunk0` once :func:`check_chunk0` passed, inlined into its callers (one
    compiled copy of the rollouts fewer: compile time)."""
    b = chunk_buffers(ws, np.int64(0))  # int64 as in evaluate_chunks: one specialisation
    evaluate_batch(X, pp.opt_idx, pp.base, rollout_problem(pp), b)
    out = ws.out
    for k in range(X.shape[0]):
        out[0, k] = b.costs[k]
        out[1, k] = b.avoid[k]


@njit(cache=True, parallel=True)
def evaluate_chunks(X, pp, ws):
    """:func:`~flowtrack.planner.optimize.rollout.evaluate_batch` of the candidates X (P, 3·M)
    of the PackedProblem ``pp``, their rows split evenly over min(C, P // MIN_CHUNK_PARTICLES)
    chunks of the Workspace ``ws``, or as many as the rows need if more (all in chunk 0 when
    that is 1), one thread per chunk; the costs go to ``ws.out`` (2, P).  (Both records enter
    the parallel region as arguments: numba rebuilds a flat record there, not one holding
    records, so the chunk's RolloutProblem is built in it.)"""
    P = X.shape[0]
    C = ws.kp.shape[0]
    Pc = ws.kp.shape[3]
    if P > ws.out.shape[1]:  # the buffers' capacity (C·Pc can exceed it by up to C − 1 rows)
        raise ValueError("evaluate_chunks: more candidates than the buffers hold")
    # min(C, P // MIN_CHUNK_PARTICLES) threads, but never fewer chunks than the rows need.
    used = max(min(C, P // MIN_CHUNK_PARTICLES), (P + Pc - 1) // Pc)
    if used <= 1:  # then P <= Pc: chunk 0 holds the batch
        chunk0_unchecked(X, pp, ws)
        return
    h = (P + used - 1) // used
    out = ws.out  # (written through ``ws.out[...]`` inside the parallel region, the costs were lost)
    for c in prange(used):
        k0 = c * h
        k1 = min(P, k0 + h)
        if k1 > k0:
            bc = chunk_buffers(ws, np.int64(c))
            evaluate_batch(X[k0:k1], pp.opt_idx, pp.base, rollout_problem(pp), bc)
            for k in range(k1 - k0):
                out[0, k0 + k] = bc.costs[k]
                out[1, k0 + k] = bc.avoid[k]


@njit(cache=True)
def evaluate_packed(X, problem, data):
    """:func:`evaluate_chunks` called from Python: the candidates X (P, 3·M) of the problem
    ``problem`` (a flowtrack.planner.optimize.packed.pack_problem tuple) on the PackedBuffers
    array ``data`` (the costs in its ``out``)."""
    evaluate_chunks(X, unpack_problem(problem), workspace_of(data))
