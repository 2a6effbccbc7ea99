"""The receding-horizon optimiser's horizon rule N_k (docs/method.md §6.3)."""

from __future__ import annotations

import math

import numpy as np
from numba import njit

AVOID_SHELL_M = 25.0
"""δ: depth of the penalised shell outside each surrogate (m).  The surrogate already carries
the safety margin, so this is clearance wanted *beyond* it (Γ_safe in flowtrack.planner.optimize.optimizer,
which re-exports it).  The horizon rule's reach is the key ``horizon_reach_m`` (25 m by default; until
that key it was this shell)."""


@njit(cache=True)
def encounter_horizon(path, centers, vel, axes, dt, V0, n_min, n_max, gap):
    """N_k from the encounter along the default rollout (docs/method.md §6.3).

    ``path`` (N_max + 1, 3) is the rollout of the default coefficients (row j at t_j = j Δt);
    obstacle i moves as c_i + v_i t.  Its distance to the path at step j is measured to the
    box |Δxy| ≤ R*_i, |Δz| ≤ c_i (R*_i the largest horizontal semi-axis, c_i the vertical one).
    An obstacle the path comes within R*_i + δ of (the reach of its flow, which scales with the
    obstacle) is *encountered*; j_i is the step where the path passes it (closest horizontal
    approach to its axis) and the horizon must run on past it: N_i = j_i + ceil((R*_i + δ) / (V0 Δt)).  N_k = clip(max_i N_i, N_min, N_max);
    N_min when nothing is encountered (the defaults fly clear of every obstacle's reach).
    """
    best = 0
    n1 = path.shape[0]
    for i in range(centers.shape[0]):
        R = max(axes[i, 0], axes[i, 1])
        Hv = axes[i, 2]
        dmin = np.inf
        rmin = np.inf
        jmin = 0
        for j in range(n1):
            t = j * dt
            dx = path[j, 0] - (centers[i, 0] + vel[i, 0] * t)
            dy = path[j, 1] - (centers[i, 1] + vel[i, 1] * t)
            dz = path[j, 2] - (centers[i, 2] + vel[i, 2] * t)
            r = math.sqrt(dx * dx + dy * dy)
            dh = max(r - R, 0.0)
            dv = max(abs(dz) - Hv, 0.0)
            dmin = min(dmin, math.sqrt(dh * dh + dv * dv))
            if r < rmin:
                rmin = r
                jmin = j
        if dmin <= R + gap:
            best = max(best, jmin + math.ceil((R + gap) / (V0 * dt)))
    return min(max(best, n_min), n_max)
