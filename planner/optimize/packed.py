"""Kernel arguments as a few plain arrays (docs/method.md §6.6, "Kernel calls").

numba checks the type of every argument of a call from Python: a plain array or float takes
≈ 0.2 µs, but a tuple is typed element by element in Python (≈ 4 µs for the 12-array
:class:`~flowtrack.planner.types.ObstacleSet`, ≈ 6 µs for the 28-array
:class:`~flowtrack.planner.optimize.rollout.RolloutBuffers`).  So the entry kernels called from Python
take their data packed into a few arrays, and rebuild the named tuples inside numba (free
there: views of the packed arrays, of the same numba types as the unpacked arrays).  The
names stay at the Python level: :class:`PackedObstacles`, :class:`PackedBuffers` and
:func:`rollout_params` document the index of every field.
"""

from __future__ import annotations

import functools
import importlib
import threading

import numba
import numpy as np
from numba import njit, prange

from flowtrack.planner.avoidance.obstacles import (  # noqa: F401  (moved: the obstacle containers live with the obstacles)
    OBS_SCALARS, OBS_VECS, PackedObstacles, unpack_obstacles,
)
from flowtrack.planner.optimize.records import RolloutProblem
from flowtrack.planner.optimize.rollout import N_WORK, RolloutBuffers, evaluate_batch
from flowtrack.planner.types import CostWeights, LgvfParams, ObstacleSet, StepLimits

# RolloutBuffers fields in the packed arrays: kp[i] (K, P), cols[i] (P,), angles[i] (P, N+1).
BUF_KP = ("rho0", "sigma0", "ct", "st", "perx", "pery", "perz", "gam", "omega")
BUF_COLS = ("x", "y", "z", "psi", "gmm", "ux", "uy", "uz", "track", "alt", "smooth", "costs",
            "avoid")
BUF_ANGLES = ("course", "climb")

N_PARAMS = len(StepLimits._fields) + len(LgvfParams._fields) + len(CostWeights._fields)


class PackedBuffers:
    """:class:`~flowtrack.planner.optimize.rollout.RolloutBuffers` for P particles, N+1 rows, K
    obstacles, in C chunks of Pc = ⌈P/C⌉ particles (one chunk per kernel thread,
    :func:`kernel_threads`), as eight arrays: ``kp`` (C, 9, K, Pc) in the order of BUF_KP,
    ``cols`` (C, 13, Pc) in the order of BUF_COLS, ``centers`` (C, K, 3), ``path``
    (C, Pc, N+1, 3), ``angles`` (C, 2, Pc, N+1) (course, climb), ``gamma`` (C, Pc, N+1, K),
    ``infl`` (C, Pc, K), ``work`` (C, N_WORK, Pc) (the staged evaluation's columns), and
    ``out`` (2, P): the costs J and J_avoid of the whole batch.
    Particle 0 of a batch is always particle 0 of chunk 0 (``path0``, ``infl0``)."""

    __slots__ = ("kp", "cols", "centers", "path", "angles", "gamma", "infl", "work", "out",
                 "arrays")

    def __init__(self, P: int, N1: int, K: int, chunks: int = 1):
        C = max(1, min(int(chunks), int(P)))
        Pc = -(-int(P) // C)
        self.kp = np.zeros((C, len(BUF_KP), K, Pc))
        self.cols = np.zeros((C, len(BUF_COLS), Pc))
        self.centers = np.zeros((C, K, 3))
        self.path = np.zeros((C, Pc, N1, 3))
        self.angles = np.zeros((C, len(BUF_ANGLES), Pc, N1))
        self.gamma = np.zeros((C, Pc, N1, K))
        self.infl = np.zeros((C, Pc, K))
        self.work = np.zeros((C, N_WORK, Pc))
        self.out = np.zeros((2, int(P)))
        self.arrays = (self.kp, self.cols, self.centers, self.path, self.angles, self.gamma,
                       self.infl, self.work, self.out)

    @property
    def chunks(self) -> int:
        return self.kp.shape[0]

    @property
    def costs(self) -> np.ndarray:
        return self.out[0]

    @property
    def avoid(self) -> np.ndarray:
        return self.out[1]

    @property
    def path0(self) -> np.ndarray:
        """(N+1, 3) the path of particle 0 of the last batch."""
        return self.path[0, 0]

    @property
    def infl0(self) -> np.ndarray:
        """(K,) the influence of particle 0 of the last batch."""
        return self.infl[0, 0]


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
    layer = str(numba.config.THREADING_LAYER).lower()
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
def unpack_buffers(kp, cols, centers, path, angles, gamma, infl, work):
    """The RolloutBuffers of one chunk of :class:`PackedBuffers` arrays (``kp[c]``, ...),
    inside a kernel."""
    return RolloutBuffers(kp[0], kp[1], kp[2], kp[3], cols[0], cols[1], cols[2], cols[3],
                          cols[4], cols[5], cols[6], cols[7], kp[4], kp[5], kp[6], kp[7], kp[8],
                          centers, cols[8], cols[9], cols[10], path, angles[0], angles[1], gamma,
                          infl, cols[11], cols[12], work)


@njit(cache=True)
def evaluate_chunk0(X, opt_idx, base, p0, course0, climb0, n_steps, tpos, tvel, lim, lgvf, w,
                    obs, kp, cols, centers, path, angles, gamma, infl, work, out):
    """:func:`evaluate_chunks` of a batch that fits chunk 0 (P ≤ Pc), on the calling thread."""
    P = X.shape[0]
    if P > kp.shape[3]:
        raise ValueError("evaluate_chunk0: more candidates than a chunk holds")
    b = unpack_buffers(kp[0], cols[0], centers[0], path[0], angles[0], gamma[0], infl[0], work[0])
    evaluate_batch(X, opt_idx, base, RolloutProblem(p0, course0, climb0, n_steps, tpos, tvel, lim,
                                                    lgvf, w, obs), b)
    for k in range(P):
        out[0, k] = b.costs[k]
        out[1, k] = b.avoid[k]


@njit(cache=True, parallel=True)
def evaluate_chunks(X, opt_idx, base, p0, course0, climb0, n_steps, tpos, tvel, lim, lgvf, w,
                    obs, kp, cols, centers, path, angles, gamma, infl, work, out):
    """:func:`~flowtrack.planner.optimize.rollout.evaluate_batch` of X (P, 3·M), its rows split evenly
    over min(C, P // MIN_CHUNK_PARTICLES) chunks of the :class:`PackedBuffers` arrays, or as
    many as the rows need if more (all in chunk 0 when that is 1), one thread per chunk; the
    costs go to
    ``out`` (2, P).  Each particle's rollout reads only its own row and columns, so the costs
    are those of one batch, bit for bit, however the rows are split."""
    P = X.shape[0]
    C = kp.shape[0]
    Pc = kp.shape[3]
    if P > out.shape[1]:  # the buffers' capacity (C·Pc can exceed it by up to C − 1 rows)
        raise ValueError("evaluate_chunks: more candidates than the buffers hold")
    # min(C, P // MIN_CHUNK_PARTICLES) threads, but never fewer chunks than the rows need.
    used = max(min(C, P // MIN_CHUNK_PARTICLES), (P + Pc - 1) // Pc)
    if used <= 1:
        evaluate_chunk0(X, opt_idx, base, p0, course0, climb0, n_steps, tpos, tvel, lim, lgvf, w,
                        obs, kp, cols, centers, path, angles, gamma, infl, work, out)
        return
    h = (P + used - 1) // used
    for c in prange(used):
        k0 = c * h
        k1 = min(P, k0 + h)
        if k1 > k0:
            bc = unpack_buffers(kp[c], cols[c], centers[c], path[c], angles[c], gamma[c], infl[c],
                                work[c])
            # Built inside the loop: a parallel loop's body cannot take a nested record.
            prob = RolloutProblem(p0, course0, climb0, n_steps, tpos, tvel, lim, lgvf, w, obs)
            evaluate_batch(X[k0:k1], opt_idx, base, prob, bc)
            for k in range(k1 - k0):
                out[0, k0 + k] = bc.costs[k]
                out[1, k0 + k] = bc.avoid[k]


def rollout_params(lim: StepLimits, lgvf: LgvfParams, weights: CostWeights) -> np.ndarray:
    """(N_PARAMS,) float: the StepLimits, LgvfParams and CostWeights fields in that order."""
    return np.array([*lim, *lgvf, *weights], float)


@njit(cache=True)
def unpack_params(p):
    """(StepLimits, LgvfParams, CostWeights) of a :func:`rollout_params` array."""
    return (StepLimits(p[0], p[1], p[2], p[3], p[4], p[5], p[6]),
            LgvfParams(p[7], p[8], p[9], p[10], p[11], int(p[12])),
            CostWeights(p[13], p[14], p[15], p[16], p[17]))
