"""The obstacle surrogates as the kernels take them: an ObstacleSet of contiguous arrays, one
obstacle of it as scalars (ObstacleAt), and the same set packed into four arrays for the calls
from Python (numba types a tuple argument element by element in Python, ≈ 4 µs for the
12-array ObstacleSet against ≈ 0.2 µs a plain array; inside numba the set is rebuilt for free)."""

from __future__ import annotations

import numpy as np
from numba import njit

from flowtrack.planner.avoidance.gamma import AXES_MIN, EXP_MIN, MAX_INT_POWER, gamma_normal_at
from flowtrack.planner.types import ObstacleAt, ObstacleSet

# ObstacleSet fields in the packed arrays: vecs[v] (K, 3) and scal[s] (K,).
OBS_VECS = ("centers", "axes", "exps", "vel", "powers")
OBS_SCALARS = ("yaw", "cos_yaw", "sin_yaw", "R", "gamma_safe")


def obstacle_set(centers, axes, exps, yaw, velocities, gamma_safe=None, active=None) -> ObstacleSet:
    """An :class:`ObstacleSet` of K surrogates (contiguous float arrays, as the kernels want).

    Parameters
    ----------
    centers, axes, exps, velocities : (K, 3); yaw : (K,) rad; gamma_safe : (K,) (default 1);
    active : (K,) bool (default all).
    """
    centers = np.ascontiguousarray(centers, float).reshape(-1, 3)
    K = centers.shape[0]
    axes = np.ascontiguousarray(np.maximum(np.asarray(axes, float).reshape(K, 3), AXES_MIN))
    exps = np.ascontiguousarray(exps, float).reshape(K, 3)
    yaw = np.ascontiguousarray(yaw, float).reshape(K)
    powers = 2.0 * np.maximum(exps, EXP_MIN)
    rounded = np.rint(powers)
    ipow = np.where((rounded == powers) & (rounded >= 1) & (rounded <= MAX_INT_POWER), rounded, -1).astype(np.int64)
    R = np.array([(a[0] * a[1] * a[2]) ** (1.0 / 3.0) for a in axes.tolist()]).reshape(K)
    gs = np.ones(K) if gamma_safe is None else np.ascontiguousarray(gamma_safe, float).reshape(K)
    act = np.ones(K, np.bool_) if active is None else np.ascontiguousarray(active, np.bool_)
    return ObstacleSet(
        centers,
        axes,
        exps,
        yaw,
        np.cos(yaw),
        np.sin(yaw),
        np.ascontiguousarray(velocities, float).reshape(K, 3),
        np.ascontiguousarray(powers),
        ipow,
        R,
        gs,
        act,
    )


@njit(cache=True)
def obstacle_at(obs, i, cx, cy, cz):
    """Obstacle i of ``obs`` centred at (cx, cy, cz) as an :class:`ObstacleAt`."""
    return ObstacleAt(
        cx,
        cy,
        cz,
        obs.cos_yaw[i],
        obs.sin_yaw[i],
        obs.axes[i, 0],
        obs.axes[i, 1],
        obs.axes[i, 2],
        obs.ipow[i, 0],
        obs.ipow[i, 1],
        obs.ipow[i, 2],
        obs.powers[i, 0],
        obs.powers[i, 1],
        obs.powers[i, 2],
        obs.R[i],
        obs.vel[i, 0],
        obs.vel[i, 1],
        obs.vel[i, 2],
    )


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
        return cls(vecs, np.ascontiguousarray(obs.ipow, np.int64), scal, np.ascontiguousarray(obs.active, np.bool_))

    @property
    def size(self) -> int:
        return self.vecs.shape[1]

    def subset(self, idx: np.ndarray) -> "PackedObstacles":
        """The obstacles ``idx`` (copies, contiguous)."""
        return PackedObstacles(
            np.ascontiguousarray(self.vecs[:, idx]),
            self.ipow[idx],
            np.ascontiguousarray(self.scal[:, idx]),
            self.active[idx],
        )

    def moved(self, centers: np.ndarray, velocities: np.ndarray) -> "PackedObstacles":
        """A copy with new centres and velocities (K, 3) (the static parts shared)."""
        vecs = self.vecs.copy()
        vecs[0] = centers
        vecs[3] = velocities
        return PackedObstacles(vecs, self.ipow, self.scal, self.active)

    def as_set(self) -> ObstacleSet:
        """The ObstacleSet view of these arrays."""
        v, s = self.vecs, self.scal
        return ObstacleSet(v[0], v[1], v[2], s[0], s[1], s[2], v[3], v[4], self.ipow, s[3], s[4], self.active)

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
    return ObstacleSet(
        vecs[0], vecs[1], vecs[2], scal[0], scal[1], scal[2], vecs[3], vecs[4], ipow, scal[3], scal[4], active
    )


def gamma_normal(p, center, axes, exps, yaw):
    """Γ and the unit outward normal n̂ = ∇Γ/‖∇Γ‖ (world frame, (3,) array) of one surrogate at
    ``p`` (3,) m ENU: centre (3,) m, semi-axes (3,) m, index exponents (p, q, r), yaw rad.  A
    convenience for tools and tests (the kernels take an ObstacleAt)."""
    obs = obstacle_set(np.asarray(center, float), axes, exps, [float(yaw)], np.zeros(3))
    c = obs.centers[0]
    ob = obstacle_at(obs, 0, float(c[0]), float(c[1]), float(c[2]))
    _, g, nx, ny, nz = gamma_normal_at(float(p[0]), float(p[1]), float(p[2]), ob)
    return g, np.array([nx, ny, nz])


def gamma(p, center, axes, exps, yaw) -> float:
    """Γ of one surrogate at ``p`` (:func:`gamma_normal`'s first value)."""
    return gamma_normal(p, center, axes, exps, yaw)[0]


def as_packed(obstacles) -> PackedObstacles:
    """PackedObstacles of an ObstaclePack, an ObstacleSet or PackedObstacles."""
    if isinstance(obstacles, PackedObstacles):
        return obstacles
    if not isinstance(obstacles, ObstacleSet):
        o = obstacles
        obstacles = obstacle_set(o.centers, o.axes, o.exps, o.yaw, o.velocities)
    return PackedObstacles.of(obstacles)
