"""Rollouts of the receding-horizon optimiser: the UAV flown N steps along the IFDS flow under
its limits, and the cost of each rollout (docs/method.md §6.4, §6.5).

Symbols and design choices are those of :mod:`flowtrack.planner.optimize.optimizer`.  ``vehicle_step`` is
the one vehicle step shared by these rollouts and the turn-feasibility guard.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from flowtrack.planner.avoidance.gamma import gamma_normal_lazy
from flowtrack.planner.avoidance.ifds import modulated_one_at
from flowtrack.planner.avoidance.obstacles import obstacle_at
from flowtrack.planner.guidance.lgvf import lgvf_field, lgvf_kernel
from flowtrack.planner.optimize.cost import (
    ALTITUDE_MARGIN_M,
    COLLISION_PENALTY,
    alt_term,
    avoid_term,
    smooth_term,
    track_term,
    wrap_angle,
)
from flowtrack.planner.optimize.records import RolloutBuffers, RolloutProblem, rollout_buffers  # noqa: F401
from flowtrack.planner.optimize.staged import (
    STAGED_MIN_PARTICLES,
    W_BX,
    W_BY,
    W_BZ,
    blend_columns,
    gamma_columns,
    modulated_columns,
    weights_column,
    weights_columns,
)

STALL_SPEED_FRACTION = 1e-3
"""‖ū‖ below this × V0 keeps the previous direction in the rollout (as flowtrack.planner.lgvf_ifds)."""


# --------------------------------------------------------------------------------------
# Vehicle step (shared with flowtrack.planner.avoidance.guard)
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
    nrm = math.sqrt(bx**2 + by**2 + bz**2)
    if nrm >= STALL_SPEED_FRACTION * lim.V0 and nrm == nrm:
        psi_d = math.atan2(by, bx)
        gam_d = math.atan2(bz, math.sqrt(bx**2 + by**2))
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
    return (x + step * cg * math.cos(psi), y + step * cg * math.sin(psi), z + step * math.sin(gmm), psi, gmm)


# --------------------------------------------------------------------------------------
# Batched rollout: all particles side by side (docs/method.md §6.4).  evaluate_batch and its two
# one-line variants are inline="always": their callers call _evaluate directly, so the rollout is
# not optimised once more per wrapper when they compile (cold compile time).
# --------------------------------------------------------------------------------------
@njit(cache=True, inline="always")
def evaluate_batch(X, opt_idx, base, prob, b):
    """Rollout + cost (docs/method.md §6.4, §6.5) of each row of X, all particles side by side.

    Each obstacle's evaluation of a step runs in stages over the particles
    (:func:`_modulated_columns`, :func:`_weights_columns`, :func:`_blend_columns`): loops
    without calls, which the compiler vectorises, and scalar loops only for the logarithms and
    exponentials and the rare cases.  Every particle gets the same operations in the same order
    as in :func:`evaluate_batch_scalar`, so the same bits.  A batch of fewer than
    STAGED_MIN_PARTICLES takes evaluate_batch_scalar: the stages' fixed cost per loop (the
    vector loops' alias checks and remainders) outweighs what they save on so few.

    Parameters
    ----------
    X : (P, 3·M) candidates: (ρ0, σ0, θ) of obstacles ``opt_idx`` (M,) int; the others keep
        ``base`` (K, 3).  p0 (3,) m ENU, course0, climb0 rad: the UAV now; n_steps: N.
    tpos, tvel : (≥ N+1, 3) predicted target at t_j = j·dt (m, m/s ENU).
    lim : StepLimits; lgvf : LgvfParams; w : CostWeights; obs : ObstacleSet (centres move as
        c + v t); b : RolloutBuffers with at least P columns (outputs in its first P).
    """
    if X.shape[0] < STAGED_MIN_PARTICLES:
        evaluate_batch_scalar(X, opt_idx, base, prob, b)
    else:
        evaluate_batch_staged(X, opt_idx, base, prob, b)


@njit(cache=True, inline="always")
def evaluate_batch_staged(X, opt_idx, base, prob, b):
    """:func:`evaluate_batch` in stages over the particles, whatever their number."""
    _evaluate(X, opt_idx, base, prob, b, True)


@njit(cache=True, inline="always")
def evaluate_batch_scalar(X, opt_idx, base, prob, b):
    """:func:`evaluate_batch` one particle after another through each obstacle
    (modulated_one_at, _weights_column), as the kernel was before its stages: their reference
    (both give the same bits, tested)."""
    _evaluate(X, opt_idx, base, prob, b, False)


@njit(cache=True)
def _evaluate(X, opt_idx, base, prob, b, staged):
    """The rollouts of :func:`evaluate_batch`; ``staged`` chooses how each step's obstacles are
    evaluated (the same operations per particle either way)."""
    p0, course0, climb0, n_steps, tpos, tvel, lim, lgvf, w, obs = prob
    P = X.shape[0]
    K = obs.centers.shape[0]
    (
        rho0,
        sigma0,
        ct,
        st,
        x,
        y,
        z,
        psi,
        gmm,
        ux,
        uy,
        uz,
        perx,
        pery,
        perz,
        gam,
        omega,
        centers,
        track,
        alt,
        smooth,
        path,
        course,
        climb,
        gamma,
        infl,
        costs,
        avoid,
        wk,
    ) = b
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
                track[k] += track_term(x[k], y[k], z[k], tx, ty, tz, lgvf.r_d, lgvf.h_star)
                alt[k] += alt_term(z[k], lo, hi)
                smooth[k] += smooth_term(
                    wrap_angle(course[k, j] - course[k, j - 1]),
                    climb[k, j] - climb[k, j - 1],
                    lim.dpsi_max,
                    w.dgamma_max,
                )
        if j == n_steps:
            # Last point: only Γ is needed for the cost.
            for i in range(K):
                if not active[i]:
                    for k in range(P):
                        gam[i, k] = np.inf
                    continue
                ob = obstacle_at(obs, i, centers[i, 0], centers[i, 1], centers[i, 2])
                if staged:
                    gamma_columns(P, x, y, z, ob, gam, i, wk)
                else:
                    for k in range(P):
                        gam[i, k] = gamma_normal_lazy(x[k], y[k], z[k], ob)[1]
        else:
            for k in range(P):
                u0, u1, u2 = lgvf_kernel(
                    x[k], y[k], z[k], (tx, ty, tz, tvel[j, 0], tvel[j, 1], tvel[j, 2]), lgvf_field(lgvf, V0)
                )
                ux[k] = u0
                uy[k] = u1
                uz[k] = u2
            for i in range(K):
                if not active[i]:
                    for k in range(P):
                        gam[i, k] = np.inf
                    continue
                ob = obstacle_at(obs, i, centers[i, 0], centers[i, 1], centers[i, 2])
                if staged:
                    modulated_columns(
                        P,
                        i,
                        (x, y, z),
                        (ux, uy, uz),
                        (tx, ty, tz),
                        ob,
                        (rho0, sigma0, ct, st),
                        (gam, perx, pery, perz),
                        wk,
                    )
                    continue
                for k in range(P):
                    g, ox, oy, oz = modulated_one_at(
                        (x[k], y[k], z[k]),
                        (ux[k], uy[k], uz[k]),
                        (tx, ty, tz),
                        ob,
                        (rho0[i, k], sigma0[i, k], ct[i, k], st[i, k]),
                    )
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
                    avoid[k] += avoid_term(g, gs, COLLISION_PENALTY)
        if j == n_steps:
            break
        if staged:
            weights_columns(P, gam, active, omega, wk)
            blend_columns(P, omega, perx, pery, perz, ux, uy, uz, V0, infl, wk)
            for k in range(P):
                x[k], y[k], z[k], psi[k], gmm[k] = vehicle_step(
                    x[k], y[k], z[k], psi[k], gmm[k], wk[W_BX, k], wk[W_BY, k], wk[W_BZ, k], 0.0, lim
                )
            continue
        for k in range(P):
            weights_column(gam, active, omega, k)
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
            x[k], y[k], z[k], psi[k], gmm[k] = vehicle_step(x[k], y[k], z[k], psi[k], gmm[k], bx, by, bz, 0.0, lim)
    for k in range(P):
        tr = track[k] / n_steps if n_steps > 0 else 0.0
        sm = smooth[k] / n_steps if n_steps > 0 else 0.0
        costs[k] = w.track * tr + w.avoid * avoid[k] + w.alt * (alt[k] / (lgvf.H_s * lgvf.H_s)) + w.smooth * sm


def rollout_one(p0, course0, climb0, n_steps, tpos, tvel, lim, lgvf, weights, obs, coeffs):
    """One rollout of the (K, 3) coefficients ``coeffs`` (a convenience for tests and tools).

    Returns (path (N+1, 3), courses (N+1,), climbs (N+1,), gammas (N+1, K), influence (K,),
    cost).
    """
    K = obs.centers.shape[0]
    b = rollout_buffers(1, n_steps + 1, K)
    prob = RolloutProblem(
        np.asarray(p0, float), float(course0), float(climb0), int(n_steps), tpos, tvel, lim, lgvf, weights, obs
    )
    evaluate_batch(np.zeros((1, 0)), np.zeros(0, np.int64), np.ascontiguousarray(coeffs, float), prob, b)
    return (
        b.path[0].copy(),
        b.course[0].copy(),
        b.climb[0].copy(),
        b.gamma[0].copy(),
        b.infl[0].copy(),
        float(b.costs[0]),
    )
