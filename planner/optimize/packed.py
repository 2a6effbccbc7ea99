"""The optimiser's kernel arguments as a few plain arrays and tuples (docs/method.md §6.6,
"Kernel calls").

numba checks the type of every argument of a call from Python: a plain array, number or plain
tuple of them is typed in C (≈ 0.1 µs an array), but a named tuple is typed field by field in
Python (≈ 4 µs for the 12-array :class:`~flowtrack.planner.types.ObstacleSet`, ≈ 6 µs for
the 28-array :class:`~flowtrack.planner.optimize.records.RolloutBuffers`).  So the entry
kernels called from Python take

* the rollout problem as one plain tuple, :data:`PACKED_PROBLEM` (:func:`pack_problem`), its
  limits, LGVF and weights as one float array (:func:`rollout_params`), its obstacles as the
  four flowtrack.planner.avoidance.obstacles.PackedObstacles arrays;
* the buffers of a batch as one float array (:class:`PackedBuffers`: a header of its
  dimensions, then the nine :class:`Workspace` arrays);

and rebuild the named tuples inside numba (:func:`unpack_problem`, :func:`workspace_of`: views
of the packed arrays, of the same numba types as separate arrays, for nothing).  Every offset
is derived from the NamedTuples' ``_fields`` at import (numba freezes module-level tuples as
constants).
"""

from __future__ import annotations

from collections import namedtuple
from typing import Any, NamedTuple

import numpy as np
from numba import njit

from flowtrack.planner.avoidance.obstacles import (  # noqa: F401  (the obstacle containers live with the obstacles)
    OBS_SCALARS,
    OBS_VECS,
    PackedObstacles,
    unpack_obstacles,
)
from flowtrack.planner.optimize.records import RolloutBuffers, RolloutProblem
from flowtrack.planner.optimize.staged import N_WORK
from flowtrack.planner.types import CostWeights, LgvfParams, StepLimits

# RolloutBuffers fields in the packed arrays: kp[i] (K, P), cols[i] (P,), angles[i] (P, N+1).
BUF_KP = ("rho0", "sigma0", "ct", "st", "perx", "pery", "perz", "gam", "omega")
BUF_COLS = ("x", "y", "z", "psi", "gmm", "ux", "uy", "uz", "track", "alt", "smooth", "costs", "avoid")
BUF_ANGLES = ("course", "climb")


def _index_record(name: str, fields: tuple[str, ...]) -> Any:
    """A named tuple whose every field holds its own position (numba freezes it); Any: its
    class is made at run time, so its fields are unknown to a type checker."""
    return namedtuple(name, fields)(*range(len(fields)))


_KP = _index_record("KpRows", BUF_KP)
_COL = _index_record("ColRows", BUF_COLS)
_ANG = _index_record("AngleRows", BUF_ANGLES)

# The params array: the StepLimits, LgvfParams and CostWeights fields in that order.
PARAMS = StepLimits._fields + LgvfParams._fields + CostWeights._fields
N_PARAMS = len(PARAMS)
_LIM = StepLimits(*range(0, len(StepLimits._fields)))
_LGVF = LgvfParams(*range(len(StepLimits._fields), len(StepLimits._fields) + len(LgvfParams._fields)))
_W = CostWeights(*range(len(StepLimits._fields) + len(LgvfParams._fields), N_PARAMS))


# --------------------------------------------------------------------------------------
# The problem
# --------------------------------------------------------------------------------------
def rollout_params(lim: StepLimits, lgvf: LgvfParams, weights: CostWeights) -> np.ndarray:
    """(N_PARAMS,) float: the StepLimits, LgvfParams and CostWeights fields (PARAMS)."""
    return np.array([*lim, *lgvf, *weights], float)


@njit(cache=True)
def unpack_params(p):
    """(StepLimits, LgvfParams, CostWeights) of a :func:`rollout_params` array."""
    return (
        StepLimits(
            p[_LIM.V0], p[_LIM.dt], p[_LIM.dpsi_max], p[_LIM.gam_climb], p[_LIM.gam_dive], p[_LIM.h_min], p[_LIM.h_max]
        ),
        LgvfParams(
            p[_LGVF.r_d], p[_LGVF.h_star], p[_LGVF.H_s], p[_LGVF.tan_gc], p[_LGVF.orbit_sign], int(p[_LGVF.mode])
        ),
        CostWeights(p[_W.track], p[_W.avoid], p[_W.alt], p[_W.smooth], p[_W.dgamma_max]),
    )


class PackedProblem(NamedTuple):
    """One rollout problem as the kernels pass it on (flat: arrays and a count, so it also
    enters numba's parallel regions): candidates X (P, 3M) set the (ρ0, σ0, θ) of the
    obstacles ``opt_idx`` (M,) int, the others keep ``base`` (K, 3); ``state`` (5,) = (x, y,
    z m ENU, course, climb rad) the UAV now; ``n_steps`` N; ``tpos``, ``tvel`` (≥ N+1, 3) the
    predicted target; ``params`` a :func:`rollout_params` array; the obstacles as
    PackedObstacles arrays.  From Python it crosses as a plain tuple in this order
    (:func:`pack_problem`; a named tuple is typed field by field in Python)."""

    opt_idx: np.ndarray
    base: np.ndarray
    state: np.ndarray
    n_steps: int
    tpos: np.ndarray
    tvel: np.ndarray
    params: np.ndarray
    vecs: np.ndarray
    ipow: np.ndarray
    scal: np.ndarray
    active: np.ndarray


PACKED_PROBLEM = PackedProblem._fields


def pack_problem(opt_idx, base, state, n_steps, tpos, tvel, params, obstacles: PackedObstacles) -> tuple:
    """The plain tuple (PACKED_PROBLEM order) of one rollout problem."""
    return (
        opt_idx,
        base,
        state,
        int(n_steps),
        tpos,
        tvel,
        params,
        obstacles.vecs,
        obstacles.ipow,
        obstacles.scal,
        obstacles.active,
    )


@njit(cache=True)
def unpack_problem(t):
    """The PackedProblem of a :func:`pack_problem` tuple, inside a kernel."""
    return PackedProblem(t[0], t[1], t[2], t[3], t[4], t[5], t[6], t[7], t[8], t[9], t[10])


@njit(cache=True)
def rollout_problem(pp):
    """The RolloutProblem of a PackedProblem (its candidates aside), inside a kernel."""
    lim, lgvf, w = unpack_params(pp.params)
    return RolloutProblem(
        pp.state[0:3],
        pp.state[3],
        pp.state[4],
        pp.n_steps,
        pp.tpos,
        pp.tvel,
        lim,
        lgvf,
        w,
        unpack_obstacles(pp.vecs, pp.ipow, pp.scal, pp.active),
    )


# --------------------------------------------------------------------------------------
# The buffers
# --------------------------------------------------------------------------------------
class Workspace(NamedTuple):
    """The buffers of a batch of at most P candidates, N+1 rows, K obstacles, split into C
    chunks of Pc particles (one chunk per kernel thread): ``kp`` (C, 9, K, Pc) in the order of
    BUF_KP, ``cols`` (C, 13, Pc) in the order of BUF_COLS, ``centers`` (C, K, 3), ``path``
    (C, Pc, N+1, 3), ``angles`` (C, 2, Pc, N+1) (course, climb), ``gamma`` (C, Pc, N+1, K),
    ``infl`` (C, Pc, K), ``work`` (C, N_WORK, Pc) (the staged evaluation's columns), and ``out``
    (2, P): the costs J and J_avoid of the whole batch.  Chunk c is one RolloutBuffers
    (:func:`chunk_buffers`)."""

    kp: np.ndarray
    cols: np.ndarray
    centers: np.ndarray
    path: np.ndarray
    angles: np.ndarray
    gamma: np.ndarray
    infl: np.ndarray
    work: np.ndarray
    out: np.ndarray


class WorkspaceDims(NamedTuple):
    """The header of a :class:`PackedBuffers` array: chunks C, particles per chunk Pc, rows
    N+1, obstacles K, capacity P (floats, exact)."""

    chunks: int
    chunk_rows: int
    rows: int
    obstacles: int
    capacity: int


_DIM = WorkspaceDims(*range(len(WorkspaceDims._fields)))
ALIGN = 8
"""Every array of the packed buffers starts at a multiple of this many floats (64 bytes)."""
HEADER = -(-len(WorkspaceDims._fields) // ALIGN) * ALIGN


@njit(cache=True)
def _shapes(C, Pc, N1, K, P):
    """The shapes of the Workspace arrays, in its field order."""
    return (
        (C, len(BUF_KP), K, Pc),
        (C, len(BUF_COLS), Pc),
        (C, K, 3),
        (C, Pc, N1, 3),
        (C, len(BUF_ANGLES), Pc, N1),
        (C, Pc, N1, K),
        (C, Pc, K),
        (C, N_WORK, Pc),
        (2, P),
    )


# _size, _next, _view and chunk_buffers are inlined into their callers: a specialisation per
# array shape each, and tiny, so compiled apart they cost more to compile than to inline.
@njit(cache=True, inline="always")
def _size(shape):
    n = 1
    for s in shape:
        n *= s
    return n


@njit(cache=True, inline="always")
def _next(a, shape):
    """The offset after an array of ``shape`` at offset ``a``, rounded up to ALIGN."""
    return (a + _size(shape) + ALIGN - 1) // ALIGN * ALIGN


@njit(cache=True, inline="always")
def _view(data, a, shape):
    return data[a : a + _size(shape)].reshape(shape)


@njit(cache=True)
def _offsets(sh):
    """The offsets of the Workspace arrays of shapes ``sh`` (in its field order), and the end."""
    a0 = HEADER
    a1 = _next(a0, sh[0])
    a2 = _next(a1, sh[1])
    a3 = _next(a2, sh[2])
    a4 = _next(a3, sh[3])
    a5 = _next(a4, sh[4])
    a6 = _next(a5, sh[5])
    a7 = _next(a6, sh[6])
    a8 = _next(a7, sh[7])
    return a0, a1, a2, a3, a4, a5, a6, a7, a8, _next(a8, sh[8])


@njit(cache=True)
def workspace_size(C, Pc, N1, K, P):
    """Floats of a PackedBuffers array of these dimensions (header included)."""
    return _offsets(_shapes(C, Pc, N1, K, P))[9]


@njit(cache=True)
def workspace_of(data):
    """The Workspace of a :class:`PackedBuffers` array: views, in its field order."""
    sh = _shapes(
        int(data[_DIM.chunks]),
        int(data[_DIM.chunk_rows]),
        int(data[_DIM.rows]),
        int(data[_DIM.obstacles]),
        int(data[_DIM.capacity]),
    )
    a = _offsets(sh)
    return Workspace(
        _view(data, a[0], sh[0]),
        _view(data, a[1], sh[1]),
        _view(data, a[2], sh[2]),
        _view(data, a[3], sh[3]),
        _view(data, a[4], sh[4]),
        _view(data, a[5], sh[5]),
        _view(data, a[6], sh[6]),
        _view(data, a[7], sh[7]),
        _view(data, a[8], sh[8]),
    )


@njit(cache=True)
def unpack_buffers(kp, cols, centers, path, angles, gamma, infl, work):
    """The RolloutBuffers of one chunk's Workspace arrays (``kp[c]``, ``cols[c]``, ...)."""
    return RolloutBuffers(
        kp[_KP.rho0],
        kp[_KP.sigma0],
        kp[_KP.ct],
        kp[_KP.st],
        cols[_COL.x],
        cols[_COL.y],
        cols[_COL.z],
        cols[_COL.psi],
        cols[_COL.gmm],
        cols[_COL.ux],
        cols[_COL.uy],
        cols[_COL.uz],
        kp[_KP.perx],
        kp[_KP.pery],
        kp[_KP.perz],
        kp[_KP.gam],
        kp[_KP.omega],
        centers,
        cols[_COL.track],
        cols[_COL.alt],
        cols[_COL.smooth],
        path,
        angles[_ANG.course],
        angles[_ANG.climb],
        gamma,
        infl,
        cols[_COL.costs],
        cols[_COL.avoid],
        work,
    )


@njit(cache=True, inline="always")
def chunk_buffers(ws, c):
    """The RolloutBuffers of chunk ``c`` of a Workspace (views)."""
    return unpack_buffers(
        ws.kp[c], ws.cols[c], ws.centers[c], ws.path[c], ws.angles[c], ws.gamma[c], ws.infl[c], ws.work[c]
    )


class PackedBuffers:
    """A :class:`Workspace` for P particles, N+1 rows, K obstacles in C chunks of Pc = ⌈P/C⌉
    particles (C ≤ P) as one float array ``data``: a header of HEADER floats (its
    WorkspaceDims), then the Workspace arrays in their field order, each at a multiple of
    ALIGN floats.  ``arrays`` is the Workspace of views into it.  Particle 0 of a batch is
    always particle 0 of chunk 0 (``path0``, ``infl0``)."""

    __slots__ = ("data", "arrays")

    def __init__(self, P: int, N1: int, K: int, chunks: int = 1):
        C = max(1, min(int(chunks), int(P)))
        Pc = -(-int(P) // C)
        self.data = np.zeros(workspace_size(C, Pc, int(N1), int(K), int(P)))
        self.data[: len(WorkspaceDims._fields)] = WorkspaceDims(C, Pc, int(N1), int(K), int(P))
        self.arrays = workspace_of(self.data)

    @property
    def chunks(self) -> int:
        return self.arrays.kp.shape[0]

    @property
    def costs(self) -> np.ndarray:
        return self.arrays.out[0]

    @property
    def avoid(self) -> np.ndarray:
        return self.arrays.out[1]

    @property
    def path0(self) -> np.ndarray:
        """(N+1, 3) the path of particle 0 of the last batch."""
        return self.arrays.path[0, 0]

    @property
    def infl0(self) -> np.ndarray:
        """(K,) the influence of particle 0 of the last batch."""
        return self.arrays.infl[0, 0]
