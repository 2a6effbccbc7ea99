"""Kernel arguments as a few plain arrays (docs/method.md §6.6, "Kernel calls").

numba checks the type of every argument of a call from Python: a plain array or float takes
≈ 0.2 µs, but a tuple is typed element by element in Python (≈ 4 µs for the 12-array
:class:`~flowtrack.planner.types.ObstacleSet`, ≈ 6 µs for the 28-array
:class:`~flowtrack.planner.rollout.RolloutBuffers`).  So the entry kernels called from Python
take their data packed into a few arrays, and rebuild the named tuples inside numba (free
there: views of the packed arrays, of the same numba types as the unpacked arrays).  The
names stay at the Python level: :class:`PackedObstacles`, :class:`PackedBuffers` and
:func:`rollout_params` document the index of every field.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from flowtrack.planner.rollout import RolloutBuffers
from flowtrack.planner.types import CostWeights, LgvfParams, ObstacleSet, StepLimits

# ObstacleSet fields in the packed arrays: vecs[v] (K, 3) and scal[s] (K,).
OBS_VECS = ("centers", "axes", "exps", "vel", "powers")
OBS_SCALARS = ("yaw", "cos_yaw", "sin_yaw", "R", "gamma_safe")

# RolloutBuffers fields in the packed arrays: kp[i] (K, P), cols[i] (P,), angles[i] (P, N+1).
BUF_KP = ("rho0", "sigma0", "ct", "st", "perx", "pery", "perz", "gam", "omega")
BUF_COLS = ("x", "y", "z", "psi", "gmm", "ux", "uy", "uz", "track", "alt", "smooth", "costs",
            "avoid")
BUF_ANGLES = ("course", "climb")

N_PARAMS = len(StepLimits._fields) + len(LgvfParams._fields) + len(CostWeights._fields)


class PackedObstacles:
    """An :class:`~flowtrack.planner.types.ObstacleSet` as four arrays.

    ``vecs`` (5, K, 3): rows in the order of OBS_VECS (centres m, semi-axes m, exponents,
    velocities m/s, Γ powers); ``ipow`` (K, 3) int; ``scal`` (5, K): OBS_SCALARS (yaw rad,
    cos, sin, length scale R m, Γ_safe); ``active`` (K,) bool.
    """

    __slots__ = ("vecs", "ipow", "scal", "active")

    def __init__(self, vecs: np.ndarray, ipow: np.ndarray, scal: np.ndarray, active: np.ndarray):
        self.vecs = vecs
        self.ipow = ipow
        self.scal = scal
        self.active = active

    @classmethod
    def of(cls, obs: ObstacleSet) -> "PackedObstacles":
        vecs = np.ascontiguousarray(np.stack([getattr(obs, f) for f in OBS_VECS]), float)
        scal = np.ascontiguousarray(np.stack([getattr(obs, f) for f in OBS_SCALARS]), float)
        return cls(vecs, np.ascontiguousarray(obs.ipow, np.int64), scal,
                   np.ascontiguousarray(obs.active, np.bool_))

    @property
    def size(self) -> int:
        return self.vecs.shape[1]

    def subset(self, idx: np.ndarray) -> "PackedObstacles":
        """The obstacles ``idx`` (copies, contiguous)."""
        return PackedObstacles(np.ascontiguousarray(self.vecs[:, idx]), self.ipow[idx],
                               np.ascontiguousarray(self.scal[:, idx]), self.active[idx])

    def moved(self, centers: np.ndarray, velocities: np.ndarray) -> "PackedObstacles":
        """A copy with new centres and velocities (K, 3) (the static parts shared)."""
        vecs = self.vecs.copy()
        vecs[0] = centers
        vecs[3] = velocities
        return PackedObstacles(vecs, self.ipow, self.scal, self.active)

    def as_set(self) -> ObstacleSet:
        """The ObstacleSet view of these arrays."""
        v, s = self.vecs, self.scal
        return ObstacleSet(v[0], v[1], v[2], s[0], s[1], s[2], v[3], v[4], self.ipow, s[3], s[4],
                           self.active)

    @property
    def centers(self) -> np.ndarray:
        return self.vecs[0]

    @property
    def axes(self) -> np.ndarray:
        return self.vecs[1]

    @property
    def vel(self) -> np.ndarray:
        return self.vecs[3]


@njit(cache=True)
def unpack_obstacles(vecs, ipow, scal, active):
    """The ObstacleSet of :class:`PackedObstacles` arrays, inside a kernel."""
    return ObstacleSet(vecs[0], vecs[1], vecs[2], scal[0], scal[1], scal[2], vecs[3], vecs[4],
                       ipow, scal[3], scal[4], active)


class PackedBuffers:
    """:class:`~flowtrack.planner.rollout.RolloutBuffers` for P particles, N+1 rows, K
    obstacles as seven arrays: ``kp`` (9, K, P) in the order of BUF_KP, ``cols`` (13, P) in
    the order of BUF_COLS, ``centers`` (K, 3), ``path`` (P, N+1, 3), ``angles`` (2, P, N+1)
    (course, climb), ``gamma`` (P, N+1, K), ``infl`` (P, K)."""

    __slots__ = ("kp", "cols", "centers", "path", "angles", "gamma", "infl", "arrays")

    def __init__(self, P: int, N1: int, K: int):
        self.kp = np.zeros((len(BUF_KP), K, P))
        self.cols = np.zeros((len(BUF_COLS), P))
        self.centers = np.zeros((K, 3))
        self.path = np.zeros((P, N1, 3))
        self.angles = np.zeros((len(BUF_ANGLES), P, N1))
        self.gamma = np.zeros((P, N1, K))
        self.infl = np.zeros((P, K))
        self.arrays = (self.kp, self.cols, self.centers, self.path, self.angles, self.gamma,
                       self.infl)

    @property
    def costs(self) -> np.ndarray:
        return self.cols[BUF_COLS.index("costs")]

    @property
    def avoid(self) -> np.ndarray:
        return self.cols[BUF_COLS.index("avoid")]


@njit(cache=True)
def unpack_buffers(kp, cols, centers, path, angles, gamma, infl):
    """The RolloutBuffers of :class:`PackedBuffers` arrays, inside a kernel."""
    return RolloutBuffers(kp[0], kp[1], kp[2], kp[3], cols[0], cols[1], cols[2], cols[3],
                          cols[4], cols[5], cols[6], cols[7], kp[4], kp[5], kp[6], kp[7], kp[8],
                          centers, cols[8], cols[9], cols[10], path, angles[0], angles[1], gamma,
                          infl, cols[11], cols[12])


def rollout_params(lim: StepLimits, lgvf: LgvfParams, weights: CostWeights) -> np.ndarray:
    """(N_PARAMS,) float: the StepLimits, LgvfParams and CostWeights fields in that order."""
    return np.array([*lim, *lgvf, *weights], float)


@njit(cache=True)
def unpack_params(p):
    """(StepLimits, LgvfParams, CostWeights) of a :func:`rollout_params` array."""
    return (StepLimits(p[0], p[1], p[2], p[3], p[4], p[5], p[6]),
            LgvfParams(p[7], p[8], p[9], p[10], p[11], int(p[12])),
            CostWeights(p[13], p[14], p[15], p[16], p[17]))
