"""Rollouts of the receding-horizon optimiser: the UAV flown N steps along the IFDS flow under
its limits, and the cost of each rollout (docs/method.md §6.4, §6.5).

Symbols and design choices are those of :mod:`flowtrack.planner.optimize`.  ``vehicle_step`` is
the one vehicle step shared by these rollouts and the turn-feasibility guard.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

from flowtrack.planner.ifds import _modulated_one, gamma as _gamma_of, obstacle_weights
from flowtrack.planner.lgvf import lgvf_kernel

COLLISION_PENALTY = 1e3
"""K_c: φ(Γ) inside a surrogate (per step and obstacle), docs/method.md §6.5."""

ALTITUDE_MARGIN_M = 10.0
"""The altitude term starts this far inside the band (m): rollouts are clipped to the band,
so a penalty only at the limit itself would never fire (docs/method.md §6.5)."""

STALL_SPEED_FRACTION = 1e-3
"""‖ū‖ below this × V0 keeps the previous direction in the rollout (as flowtrack.planner.planner)."""


# --------------------------------------------------------------------------------------
# Cost terms (docs/method.md §6.5).  Path arrays hold row 0 = the current state (not scored).
# --------------------------------------------------------------------------------------
@njit(cache=True)
def tracking_cost(path, tpos, n_steps, r_d, h_star, H_s):
    """J_track: mean over j = 1..N of ((r_xy − r_d)/r_d)² + ((z − z_T − h*)/H_s)².

    ``path`` (≥ N+1, 3) m ENU, ``tpos`` (≥ N+1, 3) m ENU, target at the same times.
    """
    if n_steps <= 0:
        return 0.0
    acc = 0.0
    for j in range(1, n_steps + 1):
        dx = path[j, 0] - tpos[j, 0]
        dy = path[j, 1] - tpos[j, 1]
        er = (math.sqrt(dx * dx + dy * dy) - r_d) / r_d
        eh = (path[j, 2] - tpos[j, 2] - h_star) / H_s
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
# Rollout
# --------------------------------------------------------------------------------------
@njit(cache=True)
def _modulate_into(p, u, tp, centers, axes, exps, yaw, vel, coeffs, active, per, gam, omega,
                   out, influence, V0):
    """ū of flowtrack.planner.ifds.modulated_velocity into ``out`` without allocating; Γ_i into ``gam``;
    influence[i] = max(influence[i], ω̃_i ‖ū_i − u‖/V0)."""
    K = centers.shape[0]
    for i in range(K):
        if active[i]:
            gam[i] = _modulated_one(p, u, tp, centers[i], axes[i], exps[i], yaw[i], vel[i],
                                    coeffs[i, 0], coeffs[i, 1], coeffs[i, 2], per[i])
        else:
            gam[i] = np.inf
    obstacle_weights(gam, active, omega)
    out[0] = 0.0
    out[1] = 0.0
    out[2] = 0.0
    for i in range(K):
        w = omega[i]
        if w != 0.0:
            out[0] += w * per[i, 0]
            out[1] += w * per[i, 1]
            out[2] += w * per[i, 2]
            dx = per[i, 0] - u[0]
            dy = per[i, 1] - u[1]
            dz = per[i, 2] - u[2]
            infl = w * math.sqrt(dx * dx + dy * dy + dz * dz) / V0
            if infl > influence[i]:
                influence[i] = infl


@njit(cache=True)
def vehicle_step(pvec, psi, gmm, ubar, turn, V0, dpsi_max, gam_climb, gam_dive, h_min, h_max,
                 step):
    """One rollout step of the UAV model (docs/method.md §6.4) along ``ubar`` (3,) m/s, in place on
    ``pvec`` (3,) m; returns the new (course, climb) in rad.

    ``turn`` 0 turns towards ū by at most ``dpsi_max``; ±1 turns by ±``dpsi_max`` whatever ū
    (the turn guard's escapes).  A vanishing ū (below STALL_SPEED_FRACTION·V0) holds course and
    climb.  The climb is clipped to [−γ_dive, γ_climb] and to the altitude band; ``step`` m.
    """
    nrm = math.sqrt(ubar[0] ** 2 + ubar[1] ** 2 + ubar[2] ** 2)
    if nrm >= STALL_SPEED_FRACTION * V0 and nrm == nrm:
        psi_d = math.atan2(ubar[1], ubar[0])
        gam_d = math.atan2(ubar[2], math.sqrt(ubar[0] ** 2 + ubar[1] ** 2))
    else:
        psi_d = psi
        gam_d = gmm
    if turn != 0.0:
        dpsi = turn * dpsi_max
    else:
        dpsi = (psi_d - psi + math.pi) % (2.0 * math.pi) - math.pi
        dpsi = min(max(dpsi, -dpsi_max), dpsi_max)
    psi = psi + dpsi
    psi = (psi + math.pi) % (2.0 * math.pi) - math.pi
    gmm = min(max(gam_d, -gam_dive), gam_climb)
    z = pvec[2]
    if z + step * math.sin(gmm) < h_min:
        gmm = min(gam_climb, math.asin(min(1.0, max(-1.0, (h_min - z) / step))))
    elif z + step * math.sin(gmm) > h_max:
        gmm = max(-gam_dive, math.asin(min(1.0, max(-1.0, (h_max - z) / step))))
    cg = math.cos(gmm)
    pvec[0] += step * cg * math.cos(psi)
    pvec[1] += step * cg * math.sin(psi)
    pvec[2] += step * math.sin(gmm)
    return psi, gmm


@njit(cache=True)
def rollout(p0, course0, climb0, n_steps, dt, V0, dpsi_max, gam_climb, gam_dive, h_min, h_max,
            tpos, tvel, r_d, h_star, H_s, tan_gc, orbit_sign,
            centers0, axes, exps, yaw, vel, coeffs, active,
            path, courses, climbs, gammas, influence, centers, per, gam, omega, pvec, uvec, ubar):
    """Fly the UAV N steps along the IFDS flow under its limits (docs/method.md §5, §6.4).

    Parameters
    ----------
    p0 : (3,) m ENU; course0, climb0 : rad — current state.
    n_steps : N; dt : s; V0 : m/s; dpsi_max : rad per step; gam_climb, gam_dive : rad (> 0);
    h_min, h_max : m — the altitude band.
    tpos, tvel : (≥ N+1, 3) m, m/s ENU — predicted target at t_j = j·dt.
    r_d, h_star, H_s, tan_gc, orbit_sign : LGVF parameters (flowtrack.planner.lgvf.lgvf_kernel).
    centers0 (K, 3) m, axes (K, 3) m, exps (K, 3), yaw (K,), vel (K, 3) m/s, coeffs (K, 3),
    active (K,) bool — obstacles now; centres move as c + v t.

    Outputs (preallocated, rows 0..N written; row 0 = start): path (·, 3), courses (·),
    climbs (·), gammas (·, K) Γ at P̃_j and t_j; influence (K,) (reset here).
    Scratch: centers (K, 3), per (K, 3), gam (K,), omega (K,), pvec, uvec, ubar (3,).
    """
    K = centers0.shape[0]
    for i in range(K):
        influence[i] = 0.0
    psi = course0
    gmm = climb0
    pvec[0] = p0[0]
    pvec[1] = p0[1]
    pvec[2] = p0[2]
    step = V0 * dt
    for j in range(n_steps + 1):
        t = j * dt
        for i in range(K):
            centers[i, 0] = centers0[i, 0] + vel[i, 0] * t
            centers[i, 1] = centers0[i, 1] + vel[i, 1] * t
            centers[i, 2] = centers0[i, 2] + vel[i, 2] * t
        path[j, 0] = pvec[0]
        path[j, 1] = pvec[1]
        path[j, 2] = pvec[2]
        courses[j] = psi
        climbs[j] = gmm
        if j == n_steps:
            # Last point: only Γ is needed for the cost.
            for i in range(K):
                gammas[j, i] = _gamma_of(pvec, centers[i], axes[i], exps[i], yaw[i]) if active[i] \
                    else np.inf
            break
        ux, uy, uz = lgvf_kernel(pvec[0], pvec[1], pvec[2], tpos[j, 0], tpos[j, 1], tpos[j, 2],
                                 tvel[j, 0], tvel[j, 1], tvel[j, 2], r_d, h_star, H_s, tan_gc,
                                 V0, orbit_sign)
        uvec[0] = ux
        uvec[1] = uy
        uvec[2] = uz
        _modulate_into(pvec, uvec, tpos[j], centers, axes, exps, yaw, vel, coeffs, active, per,
                       gam, omega, ubar, influence, V0)
        for i in range(K):
            gammas[j, i] = gam[i]
        psi, gmm = vehicle_step(pvec, psi, gmm, ubar, 0.0, V0, dpsi_max, gam_climb, gam_dive,
                                h_min, h_max, step)


def _evaluate_batch_py(X, opt_idx, base_coeffs, p0, course0, climb0, n_steps, dt, V0, dpsi_max,
                       gam_climb, gam_dive, h_min, h_max, tpos, tvel, r_d, h_star, H_s, tan_gc,
                       orbit_sign, centers0, axes, exps, yaw, vel, active, gamma_safe,
                       w_track, w_avoid, w_alt, w_smooth, dgamma_max,
                       coeff_buf, path_buf, course_buf, climb_buf, gamma_buf, infl_buf,
                       c_buf, per_buf, gam_buf, omega_buf, v3_buf, costs, avoid_parts):
    """Rollout + cost for each row of X (P, 3·len(opt_idx)); one candidate per particle.

    Per-particle scratch buffers are indexed by the particle so the loop can be a prange.
    """
    P = X.shape[0]
    K = centers0.shape[0]
    n_opt = opt_idx.shape[0]
    for k in prange(P):
        cf = coeff_buf[k]
        for i in range(K):
            cf[i, 0] = base_coeffs[i, 0]
            cf[i, 1] = base_coeffs[i, 1]
            cf[i, 2] = base_coeffs[i, 2]
        for m in range(n_opt):
            i = opt_idx[m]
            cf[i, 0] = X[k, 3 * m]
            cf[i, 1] = X[k, 3 * m + 1]
            cf[i, 2] = X[k, 3 * m + 2]
        rollout(p0, course0, climb0, n_steps, dt, V0, dpsi_max, gam_climb, gam_dive, h_min, h_max,
                tpos, tvel, r_d, h_star, H_s, tan_gc, orbit_sign, centers0, axes, exps, yaw, vel,
                cf, active, path_buf[k], course_buf[k], climb_buf[k], gamma_buf[k], infl_buf[k],
                c_buf[k], per_buf[k], gam_buf[k], omega_buf[k], v3_buf[k, 0], v3_buf[k, 1],
                v3_buf[k, 2])
        ja = avoidance_cost(gamma_buf[k], n_steps, K, gamma_safe, COLLISION_PENALTY)
        avoid_parts[k] = ja
        costs[k] = (w_track * tracking_cost(path_buf[k], tpos, n_steps, r_d, h_star, H_s)
                    + w_avoid * ja
                    + w_alt * altitude_cost(path_buf[k], n_steps, h_min, h_max, H_s,
                                            ALTITUDE_MARGIN_M)
                    + w_smooth * smoothness_cost(course_buf[k], climb_buf[k], n_steps, dpsi_max,
                                                 dgamma_max))


_evaluate_batch_serial = njit(cache=True)(_evaluate_batch_py)
_evaluate_batch_parallel = njit(cache=True, parallel=True)(_evaluate_batch_py)


def target_path(estimate, n_steps: int, dt_s: float) -> tuple[np.ndarray, np.ndarray]:
    """Predicted target positions and velocities at t_j = j·Δt, j = 0..N, ((N+1, 3) each, ENU).

    Closed form of the tracker's own models from one estimate (docs/method.md §2): constant
    velocity, or the coordinated turn at the estimate's ω.  Equal to
    ``TargetTracker.predict_path(..., include_start=True)`` (both are exact for constant
    parameters) at a fraction of its cost (one filter prediction instead of N + 1).
    """
    t = dt_s * np.arange(n_steps + 1)
    p = np.asarray(estimate.position_m, float)
    v = np.asarray(estimate.velocity_mps, float)
    w = float(estimate.turn_rate_rad_s)
    pos = np.empty((n_steps + 1, 3))
    vel = np.empty((n_steps + 1, 3))
    wt = w * t
    if abs(w) * dt_s * max(n_steps, 1) < 1e-9:
        pos[:] = p[None, :] + t[:, None] * v[None, :]
        vel[:] = v[None, :]
        return pos, vel
    s_, c_ = np.sin(wt), np.cos(wt)
    pos[:, 0] = p[0] + (v[0] * s_ - v[1] * (1.0 - c_)) / w
    pos[:, 1] = p[1] + (v[0] * (1.0 - c_) + v[1] * s_) / w
    pos[:, 2] = p[2] + v[2] * t
    vel[:, 0] = v[0] * c_ - v[1] * s_
    vel[:, 1] = v[0] * s_ + v[1] * c_
    vel[:, 2] = v[2]
    return pos, vel
