"""The receding-horizon optimiser's horizon rule N_k (docs/method.md §6.3)."""

from __future__ import annotations

import math

import numpy as np
from numba import njit

AVOID_SHELL_M = 35.0
"""δ: depth of the penalised shell outside each surrogate (m).  The surrogate already carries
the safety margin, so this is clearance wanted *beyond* it (Γ_safe in flowtrack.planner.optimize,
which re-exports it); also the gap of the horizon rule."""


def horizon_steps(position_m: np.ndarray, velocity_mps: np.ndarray, centers_m: np.ndarray,
                  velocities_mps: np.ndarray, extents_m: np.ndarray, dt_s: float, speed_mps: float,
                  n_min: int, n_max: int, gap_m: float = AVOID_SHELL_M,
                  moving_speed_mps: float = 0.5) -> int:
    """N_k = clip(max_i N_i, N_min, N_max) over the given obstacles.

    Static obstacle: N_i = ceil((‖P − P_i‖ + R*_i + δ) / (V0 Δt)), far enough to get past it.
    Moving (‖v_i‖ > ``moving_speed_mps``) and closing: the time to get past the closest
    approach, N_i = ceil((t_cpa + (R*_i + δ)/‖v_rel‖) / Δt), t_cpa = −p_rel·v_rel/‖v_rel‖²;
    a moving obstacle that is opening uses the static rule.

    Parameters
    ----------
    position_m, velocity_mps : (3,) UAV position (m) and velocity (m/s), ENU.
    centers_m, velocities_mps : (K, 3) obstacle centres (m) and velocities (m/s), ENU.
    extents_m : (K,) R*_i, the obstacle's largest horizontal semi-axis (m).
    Returns 0 when K = 0 (nothing to plan for).
    """
    centers_m = np.ascontiguousarray(centers_m, float).reshape(-1, 3)
    if centers_m.shape[0] == 0:
        return 0
    K = centers_m.shape[0]
    return int(_horizon_rule(np.asarray(position_m, float), np.asarray(velocity_mps, float),
                             centers_m, np.ascontiguousarray(velocities_mps, float).reshape(K, 3),
                             np.ascontiguousarray(extents_m, float).reshape(K), np.arange(K),
                             float(dt_s), float(speed_mps), int(n_min), int(n_max), float(gap_m),
                             float(moving_speed_mps)))


@njit(cache=True)
def _horizon_rule(p, v, centers, vel, extents, idx, dt, V0, n_min, n_max, gap, moving_speed):
    """:func:`horizon_steps` over the obstacles ``idx``."""
    best = 0
    for m in range(idx.shape[0]):
        i = idx[m]
        rx = p[0] - centers[i, 0]
        ry = p[1] - centers[i, 1]
        rz = p[2] - centers[i, 2]
        R = extents[i]
        n_i = math.ceil((math.sqrt(rx * rx + ry * ry + rz * rz) + R + gap) / (V0 * dt))
        if math.sqrt(vel[i, 0] ** 2 + vel[i, 1] ** 2 + vel[i, 2] ** 2) > moving_speed:
            wx = v[0] - vel[i, 0]
            wy = v[1] - vel[i, 1]
            wz = v[2] - vel[i, 2]
            vv = wx * wx + wy * wy + wz * wz
            if vv > 1e-12:
                t_cpa = -(rx * wx + ry * wy + rz * wz) / vv
                if t_cpa > 0.0:
                    n_i = math.ceil((t_cpa + (R + gap) / math.sqrt(vv)) / dt)
        best = max(best, n_i)
    return min(max(best, n_min), n_max)


@njit(cache=True)
def _nearest_horizon(p, v, centers, axes, vel, n_near, dt, V0, n_min, n_max, gap):
    """:func:`horizon_steps` over the ``n_near`` obstacles nearest to p (distance to the centre
    less the largest horizontal semi-axis; ties in index order, as a stable sort)."""
    K = centers.shape[0]
    extents = np.empty(K)
    dist = np.empty(K)
    for i in range(K):
        extents[i] = max(axes[i, 0], axes[i, 1])
        dx = centers[i, 0] - p[0]
        dy = centers[i, 1] - p[1]
        dz = centers[i, 2] - p[2]
        dist[i] = math.sqrt(dx * dx + dy * dy + dz * dz) - extents[i]
    idx = np.argsort(dist, kind="mergesort")[:n_near]
    return _horizon_rule(p, v, centers, vel, extents, idx, dt, V0, n_min, n_max, gap, 0.5)
