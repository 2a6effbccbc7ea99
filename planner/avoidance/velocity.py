"""The IFDS modulated velocity ū from Python: a convenience wrapper of the jitted
:func:`flowtrack.planner.avoidance.ifds.modulated_velocity` (what the UAV flies) that takes any
obstacle container and fills in default coefficients and mask."""

from __future__ import annotations

import numpy as np

from flowtrack.planner.avoidance.ifds import modulated_velocity
from flowtrack.planner.avoidance.obstacles import as_packed


def modulated_velocity_py(p, u, target_pos, obstacles, coeffs=None, active=None) -> np.ndarray:
    """Python convenience wrapper of :func:`modulated_velocity`.

    Parameters
    ----------
    p, u, target_pos : array-like (3,) — position (m), original fluid (m/s), target (m), ENU.
    obstacles : an ObstaclePack (flowtrack.planner.avoidance.surrogate), ObstacleSet or
        PackedObstacles — the K obstacle surrogates.
    coeffs : array-like (K, 3) or (3,), optional — (ρ0, σ0, θ); default (1, 1, 0) for all.
    active : array-like (K,) bool, optional — default all active.

    Returns
    -------
    np.ndarray (3,), m/s — ū.
    """
    packed = as_packed(obstacles)
    K = packed.size
    if coeffs is None:
        coeffs = np.tile(np.array([1.0, 1.0, 0.0]), (K, 1))
    else:
        coeffs = np.ascontiguousarray(np.broadcast_to(np.asarray(coeffs, float), (K, 3)))
    active = np.ones(K, np.bool_) if active is None else np.ascontiguousarray(active, np.bool_)
    return modulated_velocity(
        np.asarray(p, float),
        np.asarray(u, float),
        np.asarray(target_pos, float),
        packed.vecs,
        packed.ipow,
        packed.scal,
        active,
        coeffs,
    )
