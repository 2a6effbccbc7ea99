"""The rollout cost of the receding-horizon optimiser (docs/method.md §6.5): one helper per term and
step (tracking, avoidance, altitude, smoothness), summed by the rollouts
(:mod:`flowtrack.planner.optimize.rollout`) and by the array forms here.  Path arrays hold
row 0 = the current state (not scored).
"""

from __future__ import annotations

import math

from numba import njit

from flowtrack.planner.optimize.records import RolloutBuffers, RolloutProblem, rollout_buffers  # noqa: F401

COLLISION_PENALTY = 1e3
"""K_c: φ(Γ) inside a surrogate (per step and obstacle), docs/method.md §6.5."""

ALTITUDE_MARGIN_M = 10.0
"""The altitude term starts this far inside the band (m): rollouts are clipped to the band,
so a penalty only at the limit itself would never fire (docs/method.md §6.5)."""


@njit(cache=True)
def wrap_angle(a):
    """(a + π) mod 2π − π (Python's float modulo), bit for bit, without the fmod call when a
    is already in [−π, π): fmod of a value below its divisor is that value."""
    y = a + math.pi
    if y >= 0.0 and y < 2.0 * math.pi:
        return y - math.pi
    return y % (2.0 * math.pi) - math.pi


# --------------------------------------------------------------------------------------
# Cost terms: one helper per term and step.
# --------------------------------------------------------------------------------------
@njit(cache=True, inline="always")
def track_term(x, y, z, tx, ty, tz, r_d, h_star):
    """((r_xy − r_d)² + (z − z_T − h*)²) / r_d² of one point: the squared distance to the
    desired circle, radial and vertical metres alike, relative to r_d."""
    dx = x - tx
    dy = y - ty
    er = (math.sqrt(dx * dx + dy * dy) - r_d) / r_d
    eh = (z - tz - h_star) / r_d
    return er * er + eh * eh


@njit(cache=True, inline="always")
def avoid_term(g, gs, collision_penalty):
    """φ(Γ): K_c for Γ < 1, ((Γ_safe − Γ)/(Γ_safe − 1))² for 1 ≤ Γ < Γ_safe, 0 beyond."""
    if g < 1.0:
        return collision_penalty
    if g < gs:
        x = (gs - g) / (gs - 1.0)
        return x * x
    return 0.0


@njit(cache=True, inline="always")
def alt_term(z, lo, hi):
    """max(0, lo − z)² + max(0, z − hi)² (m²; lo, hi the band shrunk by the margin)."""
    if z < lo:
        return (lo - z) ** 2
    if z > hi:
        return (z - hi) ** 2
    return 0.0


@njit(cache=True, inline="always")
def smooth_term(dpsi, dgam, dpsi_max, dgamma_max):
    """(Δψ/Δψ_max)² + (Δγ/Δγ_max)² of one step (Δψ wrapped to [−π, π))."""
    return (dpsi / dpsi_max) ** 2 + (dgam / dgamma_max) ** 2


@njit(cache=True)
def tracking_cost(path, tpos, n_steps, r_d, h_star):
    """J_track: mean over j = 1..N of ((r_xy − r_d)² + (z − z_T − h*)²) / r_d²: the squared
    distance to the desired circle, radial and vertical metres alike, relative to r_d.

    ``path`` (≥ N+1, 3) m ENU, ``tpos`` (≥ N+1, 3) m ENU, target at the same times.
    """
    if n_steps <= 0:
        return 0.0
    acc = 0.0
    for j in range(1, n_steps + 1):
        acc += track_term(path[j, 0], path[j, 1], path[j, 2], tpos[j, 0], tpos[j, 1], tpos[j, 2], r_d, h_star)
    return acc / n_steps


@njit(cache=True)
def avoidance_cost(gammas, n_steps, n_obstacles, gamma_safe, collision_penalty):
    """J_avoid = Σ_j Σ_i φ(Γ_i(P̃_j)), j = 1..N; ``gammas`` (≥ N+1, ≥ K), ``gamma_safe`` (K,).

    φ = K_c for Γ < 1, ((Γ_safe − Γ)/(Γ_safe − 1))² for 1 ≤ Γ < Γ_safe, 0 beyond.
    """
    acc = 0.0
    for j in range(1, n_steps + 1):
        for i in range(n_obstacles):
            acc += avoid_term(gammas[j, i], gamma_safe[i], collision_penalty)
    return acc


@njit(cache=True)
def altitude_cost(path, n_steps, h_min, h_max, H_s, margin):
    """J_alt = Σ_j (max(0, H_min + m − z)² + max(0, z − H_max + m)²) / H_s², j = 1..N."""
    acc = 0.0
    lo = h_min + margin
    hi = h_max - margin
    for j in range(1, n_steps + 1):
        acc += alt_term(path[j, 2], lo, hi)
    return acc / (H_s * H_s)


@njit(cache=True)
def smoothness_cost(courses, climbs, n_steps, dpsi_max, dgamma_max):
    """J_smooth = mean over j = 1..N of (Δψ_j/Δψ_max)² + (Δγ_j/Δγ_max)², Δ from row j−1 to j."""
    if n_steps <= 0:
        return 0.0
    acc = 0.0
    for j in range(1, n_steps + 1):
        acc += smooth_term(wrap_angle(courses[j] - courses[j - 1]), climbs[j] - climbs[j - 1], dpsi_max, dgamma_max)
    return acc / n_steps
