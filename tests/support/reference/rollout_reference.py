"""The optimiser's batch evaluation as it was before the batched kernel (planner/optimize/rollout.py):
one particle at a time, the logarithmic IFDS kernel (tests/support/reference/ifds_log.py), its own
vehicle step and cost sums.  The reference the product's rollouts are tested against (to
1e-9); used only by tests.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

from flowtrack.planner.guidance.lgvf import MODE_3D, LgvfField, lgvf_kernel
from flowtrack.planner.optimize.cost import (
    ALTITUDE_MARGIN_M,
    COLLISION_PENALTY,
    altitude_cost,
    avoidance_cost,
    smoothness_cost,
    tracking_cost,
)
from flowtrack.planner.optimize.rollout import STALL_SPEED_FRACTION
from reference.ifds_log import _modulated_one, obstacle_weights
from reference.ifds_log import gamma as _gamma_of


@njit(cache=True)
def _modulate_into(p, u, tp, obs, coeffs, active, scratch, out, influence, V0):
    """ū of flowtrack.planner.avoidance.ifds.modulated_velocity into ``out`` without allocating; Γ_i into ``gam``;
    influence[i] = max(influence[i], ω̃_i ‖ū_i − u‖/V0).  ``obs`` = (centers, axes, exps, yaw,
    vel) the obstacles at this step; ``scratch`` = (per (K, 3), gam (K,), omega (K,))."""
    centers, axes, exps, yaw, vel = obs
    per, gam, omega = scratch
    K = centers.shape[0]
    for i in range(K):
        if active[i]:
            gam[i] = _modulated_one(
                p, u, tp, centers[i], axes[i], exps[i], yaw[i], vel[i], coeffs[i, 0], coeffs[i, 1], coeffs[i, 2], per[i]
            )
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
def vehicle_step(pvec, psi, gmm, ubar, turn, lim, step):
    """One rollout step of the UAV model (docs/method.md §6.4) along ``ubar`` (3,) m/s, in place on
    ``pvec`` (3,) m; returns the new (course, climb) in rad.

    ``turn`` 0 turns towards ū by at most ``dpsi_max``; ±1 turns by ±``dpsi_max`` whatever ū
    (the turn guard's escapes).  A vanishing ū (below STALL_SPEED_FRACTION·V0) holds course and
    climb.  The climb is clipped to [−γ_dive, γ_climb] and to the altitude band; ``lim`` a
    StepLimits (its dt unused); ``step`` m.
    """
    V0, dpsi_max, gam_climb, gam_dive, h_min, h_max = (
        lim.V0,
        lim.dpsi_max,
        lim.gam_climb,
        lim.gam_dive,
        lim.h_min,
        lim.h_max,
    )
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
def rollout(state0, n_steps, lim, target, lgvf, obs, coeffs, active, out, scratch):
    """Fly the UAV N steps along the IFDS flow under its limits (docs/method.md §5, §6.4).

    Parameters
    ----------
    state0 : (p0 (3,) m ENU, course0 rad, climb0 rad) — current state.
    n_steps : N; lim : StepLimits (V0 m/s, dt s, dpsi_max rad per step, gam_climb, gam_dive rad
    > 0, the altitude band h_min, h_max m).
    target : (tpos, tvel) (≥ N+1, 3) m, m/s ENU — predicted target at t_j = j·dt.
    lgvf : LgvfParams (r_d, h_star, H_s, tan_gc, orbit_sign; flowtrack.planner.guidance.lgvf.lgvf_kernel).
    obs : (centers0 (K, 3) m, axes (K, 3) m, exps (K, 3), yaw (K,), vel (K, 3) m/s);
    coeffs (K, 3), active (K,) bool — obstacles now; centres move as c + v t.

    out (preallocated, rows 0..N written; row 0 = start): (path (·, 3), courses (·), climbs
    (·), gammas (·, K) Γ at P̃_j and t_j, influence (K,) (reset here)).
    scratch: (centers (K, 3), per (K, 3), gam (K,), omega (K,), pvec, uvec, ubar (3,)).
    """
    p0, course0, climb0 = state0
    tpos, tvel = target
    centers0, axes, exps, yaw, vel = obs
    path, courses, climbs, gammas, influence = out
    centers, per, gam, omega, pvec, uvec, ubar = scratch
    V0, dt = lim.V0, lim.dt
    r_d, h_star, H_s, tan_gc, orbit_sign = lgvf.r_d, lgvf.h_star, lgvf.H_s, lgvf.tan_gc, lgvf.orbit_sign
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
                gammas[j, i] = _gamma_of(pvec, centers[i], axes[i], exps[i], yaw[i]) if active[i] else np.inf
            break
        ux, uy, uz = lgvf_kernel(
            pvec[0],
            pvec[1],
            pvec[2],
            (tpos[j, 0], tpos[j, 1], tpos[j, 2], tvel[j, 0], tvel[j, 1], tvel[j, 2]),
            LgvfField(r_d, h_star, H_s, tan_gc, V0, orbit_sign, MODE_3D),
        )
        uvec[0] = ux
        uvec[1] = uy
        uvec[2] = uz
        _modulate_into(
            pvec, uvec, tpos[j], (centers, axes, exps, yaw, vel), coeffs, active, (per, gam, omega), ubar, influence, V0
        )
        for i in range(K):
            gammas[j, i] = gam[i]
        psi, gmm = vehicle_step(pvec, psi, gmm, ubar, 0.0, lim, step)


def _evaluate_batch_py(X, opt_idx, base_coeffs, state0, n_steps, lim, target, lgvf, obs, w, bufs, results):
    """Rollout + cost for each row of X (P, 3·len(opt_idx)); one candidate per particle.

    ``state0``, ``lim``, ``target``, ``lgvf`` as in :func:`rollout`; ``obs`` = (centers0, axes,
    exps, yaw, vel, active, gamma_safe); ``w`` a CostWeights; ``bufs`` = (coeff_buf, path_buf,
    course_buf, climb_buf, gamma_buf, infl_buf, c_buf, per_buf, gam_buf, omega_buf, v3_buf),
    per-particle scratch indexed by the particle so the loop can be a prange; ``results`` =
    (costs, avoid_parts) (P,), written.
    """
    centers0, axes, exps, yaw, vel, active, gamma_safe = obs
    (coeff_buf, path_buf, course_buf, climb_buf, gamma_buf, infl_buf, c_buf, per_buf, gam_buf, omega_buf, v3_buf) = bufs
    costs, avoid_parts = results
    tpos = target[0]
    h_min, h_max, dpsi_max = lim.h_min, lim.h_max, lim.dpsi_max
    r_d, h_star, H_s = lgvf.r_d, lgvf.h_star, lgvf.H_s
    w_track, w_avoid, w_alt, w_smooth, dgamma_max = w.track, w.avoid, w.alt, w.smooth, w.dgamma_max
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
        rollout(
            state0,
            n_steps,
            lim,
            target,
            lgvf,
            (centers0, axes, exps, yaw, vel),
            cf,
            active,
            (path_buf[k], course_buf[k], climb_buf[k], gamma_buf[k], infl_buf[k]),
            (c_buf[k], per_buf[k], gam_buf[k], omega_buf[k], v3_buf[k, 0], v3_buf[k, 1], v3_buf[k, 2]),
        )
        ja = avoidance_cost(gamma_buf[k], n_steps, K, gamma_safe, COLLISION_PENALTY)
        avoid_parts[k] = ja
        costs[k] = (
            w_track * tracking_cost(path_buf[k], tpos, n_steps, r_d, h_star)
            + w_avoid * ja
            + w_alt * altitude_cost(path_buf[k], n_steps, h_min, h_max, H_s, ALTITUDE_MARGIN_M)
            + w_smooth * smoothness_cost(course_buf[k], climb_buf[k], n_steps, dpsi_max, dgamma_max)
        )


_evaluate_batch_serial = njit(cache=True)(_evaluate_batch_py)
