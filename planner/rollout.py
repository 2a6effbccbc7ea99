"""Rollouts of the receding-horizon optimiser: the UAV flown N steps along the IFDS flow under
its limits, and the cost of each rollout (docs/method.md §6.4, §6.5).

Symbols and design choices are those of :mod:`flowtrack.planner.optimize`.  ``vehicle_step`` is
the one vehicle step shared by these rollouts and the turn-feasibility guard.
"""

from __future__ import annotations

import math

from typing import NamedTuple

import numpy as np
from numba import njit

from flowtrack.planner.ifds_fast import gamma_normal_lazy, modulated_one_at, obstacle_at
from flowtrack.planner.lgvf import lgvf_kernel

COLLISION_PENALTY = 1e3
"""K_c: φ(Γ) inside a surrogate (per step and obstacle), docs/method.md §6.5."""

ALTITUDE_MARGIN_M = 10.0
"""The altitude term starts this far inside the band (m): rollouts are clipped to the band,
so a penalty only at the limit itself would never fire (docs/method.md §6.5)."""

STALL_SPEED_FRACTION = 1e-3
"""‖ū‖ below this × V0 keeps the previous direction in the rollout (as flowtrack.planner.planner)."""


@njit(cache=True)
def wrap_angle(a):
    """(a + π) mod 2π − π (Python's float modulo), bit for bit, without the fmod call when a
    is already in [−π, π): fmod of a value below its divisor is that value."""
    y = a + math.pi
    if y >= 0.0 and y < 2.0 * math.pi:
        return y - math.pi
    return y % (2.0 * math.pi) - math.pi


# --------------------------------------------------------------------------------------
# Cost terms (docs/method.md §6.5).  Path arrays hold row 0 = the current state (not scored).
# --------------------------------------------------------------------------------------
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
        dx = path[j, 0] - tpos[j, 0]
        dy = path[j, 1] - tpos[j, 1]
        er = (math.sqrt(dx * dx + dy * dy) - r_d) / r_d
        eh = (path[j, 2] - tpos[j, 2] - h_star) / r_d
        acc += er * er + eh * eh
    return acc / n_steps


@njit(cache=True)
def avoidance_cost(gammas, n_steps, n_obstacles, gamma_safe, collision_penalty):
    """J_avoid = Σ_j Σ_i φ(Γ_i(P̃_j)), j = 1..N; ``gammas`` (≥ N+1, ≥ K), ``gamma_safe`` (K,).

    φ = K_c for Γ < 1, ((Γ_safe − Γ)/(Γ_safe − 1))² for 1 ≤ Γ < Γ_safe, 0 beyond.
    """
    acc = 0.0
    for j in range(1, n_steps + 1):
        for i in range(n_obstacles):
            g = gammas[j, i]
            gs = gamma_safe[i]
            if g < 1.0:
                acc += collision_penalty
            elif g < gs:
                x = (gs - g) / (gs - 1.0)
                acc += x * x
    return acc


@njit(cache=True)
def altitude_cost(path, n_steps, h_min, h_max, H_s, margin):
    """J_alt = Σ_j (max(0, H_min + m − z)² + max(0, z − H_max + m)²) / H_s², j = 1..N."""
    acc = 0.0
    lo = h_min + margin
    hi = h_max - margin
    for j in range(1, n_steps + 1):
        z = path[j, 2]
        if z < lo:
            acc += (lo - z) ** 2
        elif z > hi:
            acc += (z - hi) ** 2
    return acc / (H_s * H_s)


@njit(cache=True)
def smoothness_cost(courses, climbs, n_steps, dpsi_max, dgamma_max):
    """J_smooth = mean over j = 1..N of (Δψ_j/Δψ_max)² + (Δγ_j/Δγ_max)², Δ from row j−1 to j."""
    if n_steps <= 0:
        return 0.0
    acc = 0.0
    for j in range(1, n_steps + 1):
        dpsi = courses[j] - courses[j - 1]
        dpsi = (dpsi + math.pi) % (2.0 * math.pi) - math.pi
        dgam = climbs[j] - climbs[j - 1]
        acc += (dpsi / dpsi_max) ** 2 + (dgam / dgamma_max) ** 2
    return acc / n_steps


# --------------------------------------------------------------------------------------
# Vehicle step (shared with flowtrack.planner.guard)
# --------------------------------------------------------------------------------------
@njit(cache=True)
def vehicle_step(x, y, z, psi, gmm, bx, by, bz, turn, lim):
    """One rollout step of the UAV model (docs/method.md §6.4) along ū = (bx, by, bz) m/s from
    (x, y, z) m with course ``psi`` and climb ``gmm`` rad; returns the new (x, y, z, psi, gmm).

    ``lim`` (:class:`~flowtrack.planner.types.StepLimits`): the step is V0·dt m; ``turn`` 0
    turns towards ū by at most Δψ_max; ±1 turns by ±Δψ_max whatever ū (the turn guard's
    escapes).  A vanishing ū (below STALL_SPEED_FRACTION·V0) holds course and climb.  The climb
    is clipped to [−γ_dive, γ_climb] and to the altitude band.
    """
    dpsi_max = lim.dpsi_max
    step = lim.V0 * lim.dt
    nrm = math.sqrt(bx ** 2 + by ** 2 + bz ** 2)
    if nrm >= STALL_SPEED_FRACTION * lim.V0 and nrm == nrm:
        psi_d = math.atan2(by, bx)
        gam_d = math.atan2(bz, math.sqrt(bx ** 2 + by ** 2))
    else:
        psi_d = psi
        gam_d = gmm
    if turn != 0.0:
        dpsi = turn * dpsi_max
    else:
        dpsi = wrap_angle(psi_d - psi)
        dpsi = min(max(dpsi, -dpsi_max), dpsi_max)
    psi = psi + dpsi
    psi = wrap_angle(psi)
    gam_climb = lim.gam_climb
    gam_dive = lim.gam_dive
    gmm = min(max(gam_d, -gam_dive), gam_climb)
    if z + step * math.sin(gmm) < lim.h_min:
        gmm = min(gam_climb, math.asin(min(1.0, max(-1.0, (lim.h_min - z) / step))))
    elif z + step * math.sin(gmm) > lim.h_max:
        gmm = max(-gam_dive, math.asin(min(1.0, max(-1.0, (lim.h_max - z) / step))))
    cg = math.cos(gmm)
    return (x + step * cg * math.cos(psi), y + step * cg * math.sin(psi), z + step * math.sin(gmm),
            psi, gmm)


# --------------------------------------------------------------------------------------
# Batched rollout: all particles side by side (docs/method.md §6.4)
# --------------------------------------------------------------------------------------
class RolloutBuffers(NamedTuple):
    """Scratch and outputs of :func:`evaluate_batch` for P particles, N+1 rows, K obstacles.

    Per-particle state lives in columns (P,) and per-obstacle terms in (K, P) arrays, so every
    inner loop runs over particles on contiguous memory.  Outputs: ``path`` (P, N+1, 3) m,
    ``course``/``climb`` (P, N+1) rad, ``gamma`` (P, N+1, K), ``infl`` (P, K), ``costs``,
    ``avoid`` (P,) (J and its J_avoid part).
    """

    rho0: np.ndarray
    sigma0: np.ndarray
    ct: np.ndarray
    st: np.ndarray
    x: np.ndarray
    y: np.ndarray
    z: np.ndarray
    psi: np.ndarray
    gmm: np.ndarray
    ux: np.ndarray
    uy: np.ndarray
    uz: np.ndarray
    perx: np.ndarray
    pery: np.ndarray
    perz: np.ndarray
    gam: np.ndarray
    omega: np.ndarray
    centers: np.ndarray
    track: np.ndarray
    alt: np.ndarray
    smooth: np.ndarray
    path: np.ndarray
    course: np.ndarray
    climb: np.ndarray
    gamma: np.ndarray
    infl: np.ndarray
    costs: np.ndarray
    avoid: np.ndarray


def rollout_buffers(P: int, N1: int, K: int) -> RolloutBuffers:
    """Zeroed :class:`RolloutBuffers` (allocate once, reuse for every batch of ≤ P particles)."""
    kp = [np.zeros((K, P)) for _ in range(4)]
    cols = [np.zeros(P) for _ in range(8)]
    per = [np.zeros((K, P)) for _ in range(5)]
    return RolloutBuffers(*kp, *cols, *per, np.zeros((K, 3)), np.zeros(P), np.zeros(P),
                          np.zeros(P), np.zeros((P, N1, 3)), np.zeros((P, N1)), np.zeros((P, N1)),
                          np.zeros((P, N1, K)), np.zeros((P, K)), np.zeros(P), np.zeros(P))


@njit(cache=True)
def evaluate_batch(X, opt_idx, base, p0, course0, climb0, n_steps, tpos, tvel, lim, lgvf, w,
                   obs, b):
    """Rollout + cost (docs/method.md §6.4, §6.5) of each row of X, all particles side by side.

    Parameters
    ----------
    X : (P, 3·M) candidates: (ρ0, σ0, θ) of obstacles ``opt_idx`` (M,) int; the others keep
        ``base`` (K, 3).  p0 (3,) m ENU, course0, climb0 rad: the UAV now; n_steps: N.
    tpos, tvel : (≥ N+1, 3) predicted target at t_j = j·dt (m, m/s ENU).
    lim : StepLimits; lgvf : LgvfParams; w : CostWeights; obs : ObstacleSet (centres move as
        c + v t); b : RolloutBuffers with at least P columns (outputs in its first P).
    """
    P = X.shape[0]
    K = obs.centers.shape[0]
    (rho0, sigma0, ct, st, x, y, z, psi, gmm, ux, uy, uz, perx, pery, perz, gam, omega, centers,
     track, alt, smooth, path, course, climb, gamma, infl, costs, avoid) = b
    active = obs.active
    for i in range(K):
        for k in range(P):
            rho0[i, k] = base[i, 0]
            sigma0[i, k] = base[i, 1]
            ct[i, k] = base[i, 2]
    for m in range(opt_idx.shape[0]):
        i = opt_idx[m]
        for k in range(P):
            rho0[i, k] = X[k, 3 * m]
            sigma0[i, k] = X[k, 3 * m + 1]
            ct[i, k] = X[k, 3 * m + 2]
    for i in range(K):
        for k in range(P):
            th = ct[i, k]
            ct[i, k] = math.cos(th)
            st[i, k] = math.sin(th)
    for k in range(P):
        x[k] = p0[0]
        y[k] = p0[1]
        z[k] = p0[2]
        psi[k] = course0
        gmm[k] = climb0
        track[k] = 0.0
        alt[k] = 0.0
        smooth[k] = 0.0
        avoid[k] = 0.0
        for i in range(K):
            infl[k, i] = 0.0
    V0 = lim.V0
    lo = lim.h_min + ALTITUDE_MARGIN_M
    hi = lim.h_max - ALTITUDE_MARGIN_M
    for j in range(n_steps + 1):
        t = j * lim.dt
        for i in range(K):
            for c in range(3):
                centers[i, c] = obs.centers[i, c] + obs.vel[i, c] * t
        tx = tpos[j, 0]
        ty = tpos[j, 1]
        tz = tpos[j, 2]
        for k in range(P):
            path[k, j, 0] = x[k]
            path[k, j, 1] = y[k]
            path[k, j, 2] = z[k]
            course[k, j] = psi[k]
            climb[k, j] = gmm[k]
        if j > 0:
            for k in range(P):
                dx = x[k] - tx
                dy = y[k] - ty
                er = (math.sqrt(dx * dx + dy * dy) - lgvf.r_d) / lgvf.r_d
                eh = (z[k] - tz - lgvf.h_star) / lgvf.r_d
                track[k] += er * er + eh * eh
                zk = z[k]
                if zk < lo:
                    alt[k] += (lo - zk) ** 2
                elif zk > hi:
                    alt[k] += (zk - hi) ** 2
                dpsi = course[k, j] - course[k, j - 1]
                dpsi = wrap_angle(dpsi)
                dgam = climb[k, j] - climb[k, j - 1]
                smooth[k] += (dpsi / lim.dpsi_max) ** 2 + (dgam / w.dgamma_max) ** 2
        if j == n_steps:
            # Last point: only Γ is needed for the cost.
            for i in range(K):
                ob = obstacle_at(obs, i, centers[i, 0], centers[i, 1], centers[i, 2])
                for k in range(P):
                    gam[i, k] = (gamma_normal_lazy(x[k], y[k], z[k], ob)[1]
                                   if active[i] else np.inf)
        else:
            for k in range(P):
                u0, u1, u2 = lgvf_kernel(x[k], y[k], z[k], tx, ty, tz, tvel[j, 0],
                                         tvel[j, 1], tvel[j, 2], lgvf.r_d, lgvf.h_star, lgvf.H_s,
                                         lgvf.tan_gc, V0, lgvf.orbit_sign, lgvf.mode)
                ux[k] = u0
                uy[k] = u1
                uz[k] = u2
            for i in range(K):
                if not active[i]:
                    for k in range(P):
                        gam[i, k] = np.inf
                    continue
                ob = obstacle_at(obs, i, centers[i, 0], centers[i, 1], centers[i, 2])
                for k in range(P):
                    g, ox, oy, oz = modulated_one_at(
                        x[k], y[k], z[k], ux[k], uy[k], uz[k], tx, ty, tz, ob,
                        rho0[i, k], sigma0[i, k], ct[i, k], st[i, k])
                    gam[i, k] = g
                    perx[i, k] = ox
                    pery[i, k] = oy
                    perz[i, k] = oz
        for i in range(K):
            gs = obs.gamma_safe[i]
            for k in range(P):
                g = gam[i, k]
                gamma[k, j, i] = g
                if j > 0:
                    if g < 1.0:
                        avoid[k] += COLLISION_PENALTY
                    elif g < gs:
                        xs = (gs - g) / (gs - 1.0)
                        avoid[k] += xs * xs
        if j == n_steps:
            break
        for k in range(P):
            _weights_column(gam, active, omega, k)
            bx = 0.0
            by = 0.0
            bz = 0.0
            for i in range(K):
                wi = omega[i, k]
                if wi != 0.0:
                    bx += wi * perx[i, k]
                    by += wi * pery[i, k]
                    bz += wi * perz[i, k]
                    dx = perx[i, k] - ux[k]
                    dy = pery[i, k] - uy[k]
                    dz = perz[i, k] - uz[k]
                    bend = wi * math.sqrt(dx * dx + dy * dy + dz * dz) / V0
                    if bend > infl[k, i]:
                        infl[k, i] = bend
            x[k], y[k], z[k], psi[k], gmm[k] = vehicle_step(
                x[k], y[k], z[k], psi[k], gmm[k], bx, by, bz, 0.0, lim)
    for k in range(P):
        tr = track[k] / n_steps if n_steps > 0 else 0.0
        sm = smooth[k] / n_steps if n_steps > 0 else 0.0
        costs[k] = (w.track * tr + w.avoid * avoid[k]
                    + w.alt * (alt[k] / (lgvf.H_s * lgvf.H_s)) + w.smooth * sm)


@njit(cache=True, inline="always")
def _weights_column(gam, active, omega, k):
    """flowtrack.planner.ifds.obstacle_weights for particle k of (K, P) columns."""
    K = gam.shape[0]
    n_zero = 0
    n_active = 0
    for i in range(K):
        omega[i, k] = 0.0
        if active[i]:
            n_active += 1
            if gam[i, k] <= 1.0:
                n_zero += 1
    if n_active == 0:
        return
    if n_zero > 0:
        for i in range(K):
            if active[i] and gam[i, k] <= 1.0:
                omega[i, k] = 1.0 / n_zero
        return
    total = 0.0
    for i in range(K):
        if not active[i]:
            continue
        xi = gam[i, k] - 1.0
        w = 1.0
        for j in range(K):
            if j == i or not active[j]:
                continue
            xj = gam[j, k] - 1.0
            w *= xj / (xi + xj)
        omega[i, k] = w
        total += w
    for i in range(K):
        omega[i, k] /= total


def rollout_one(p0, course0, climb0, n_steps, tpos, tvel, lim, lgvf, weights, obs, coeffs):
    """One rollout of the (K, 3) coefficients ``coeffs`` (a convenience for tests and tools).

    Returns (path (N+1, 3), courses (N+1,), climbs (N+1,), gammas (N+1, K), influence (K,),
    cost).
    """
    K = obs.centers.shape[0]
    b = rollout_buffers(1, n_steps + 1, K)
    evaluate_batch(np.zeros((1, 0)), np.zeros(0, np.int64), np.ascontiguousarray(coeffs, float),
                   np.asarray(p0, float), float(course0), float(climb0), int(n_steps), tpos, tvel,
                   lim, lgvf, weights, obs, b)
    return (b.path[0].copy(), b.course[0].copy(), b.climb[0].copy(), b.gamma[0].copy(),
            b.infl[0].copy(), float(b.costs[0]))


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
    _target_rows(float(p[0]), float(p[1]), float(p[2]), float(v[0]), float(v[1]), float(v[2]),
                 float(estimate.turn_rate_rad_s), float(dt_s), pos, vel)
    return pos, vel


@njit(cache=True)
def _target_rows(px, py, pz, vx, vy, vz, w, dt, pos, vel):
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
