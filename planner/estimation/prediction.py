"""The target's predicted path over a horizon, in closed form (docs/method.md §2)."""

from __future__ import annotations

import math

import numpy as np
from numba import njit


def target_path(estimate, n_steps: int, dt_s: float) -> tuple[np.ndarray, np.ndarray]:
    """Predicted target positions and velocities at t_j = j·Δt, j = 0..N, ((N+1, 3) each, ENU).

    Closed form of the tracker's own models from one estimate (docs/method.md §2): constant
    velocity, or the coordinated turn at the estimate's ω.  Equal to
    ``TargetTracker.predict_path(..., include_start=True)`` (both are exact for constant
    parameters) at a fraction of its cost (one filter prediction instead of N + 1).
    """
    pos = np.empty((n_steps + 1, 3))
    vel = np.empty((n_steps + 1, 3))
    p, v = estimate.position_m, estimate.velocity_mps
    target_rows(
        float(p[0]),
        float(p[1]),
        float(p[2]),
        float(v[0]),
        float(v[1]),
        float(v[2]),
        float(estimate.turn_rate_rad_s),
        float(dt_s),
        pos,
        vel,
    )
    return pos, vel


@njit(cache=True)
def target_rows(px, py, pz, vx, vy, vz, w, dt, pos, vel):
    """Rows of :func:`target_path` into pos, vel (N+1, 3)."""
    n1 = pos.shape[0]
    straight = abs(w) * dt * max(n1 - 1, 1) < 1e-9
    for j in range(n1):
        t = dt * j
        if straight:
            pos[j, 0] = px + t * vx
            pos[j, 1] = py + t * vy
            pos[j, 2] = pz + t * vz
            vel[j, 0] = vx
            vel[j, 1] = vy
            vel[j, 2] = vz
            continue
        wt = w * t
        s_ = math.sin(wt)
        c_ = math.cos(wt)
        pos[j, 0] = px + (vx * s_ - vy * (1.0 - c_)) / w
        pos[j, 1] = py + (vx * (1.0 - c_) + vy * s_) / w
        pos[j, 2] = pz + vz * t
        vel[j, 0] = vx * c_ - vy * s_
        vel[j, 1] = vx * s_ + vy * c_
        vel[j, 2] = vz
