"""Rollouts of the receding-horizon optimiser: the UAV flown N steps along the IFDS flow under
its limits, and the cost of each rollout (docs/method.md §6.4, §6.5).

Symbols and design choices are those of :mod:`flowtrack.planner.optimize.optimizer`.  ``vehicle_step`` is
the one vehicle step shared by these rollouts and the turn-feasibility guard.
"""

from __future__ import annotations

import math

from typing import NamedTuple

import numpy as np
from numba import njit

from flowtrack.planner.avoidance.ifds import ACTIVATION_WIDTH, AXIS_EPS, RHO_MIN, SCHEDULE_EXP_MIN, _gain
from flowtrack.planner.avoidance.ifds_fast import (
    GAMMA_CLIP, MAX_INT_POWER, gamma_normal_lazy, modulated_one_at, obstacle_at,
)
from flowtrack.planner.guidance.lgvf import lgvf_field, lgvf_kernel
from flowtrack.planner.optimize.records import RolloutProblem

COLLISION_PENALTY = 1e3
"""K_c: φ(Γ) inside a surrogate (per step and obstacle), docs/method.md §6.5."""

ALTITUDE_MARGIN_M = 10.0
"""The altitude term starts this far inside the band (m): rollouts are clipped to the band,
so a penalty only at the limit itself would never fire (docs/method.md §6.5)."""

STALL_SPEED_FRACTION = 1e-3
"""‖ū‖ below this × V0 keeps the previous direction in the rollout (as flowtrack.planner.lgvf_ifds)."""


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
    """Scratch and outputs of :func:`evaluate_batch` for P particles, N+1 rows, K obstacles
    (``work`` (N_WORK, P): the staged evaluation's columns, rows W_*).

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
    work: np.ndarray


# Rows of RolloutBuffers.work (N_WORK, P): the staged obstacle evaluation's columns.
(W_NX, W_NY, W_NZ, W_WN, W_CAT, W_EXPO, W_F, W_GT, W_W, W_TOT, W_NZERO, W_BX, W_BY, W_BZ,
 W_BEND) = range(15)
N_WORK = 15

IPOW_BITS = MAX_INT_POWER.bit_length()
"""Bits of the largest integer power taken as a product (the unrolled _ipow)."""

STAGED_MIN_PARTICLES = 6
"""Fewest particles evaluate_batch runs in stages (single thread, obstacle-field, the planner's
own batches: 16 particles 170 µs staged against 241 µs one by one, 8: 95 against 111 µs, 4: 104
against 84 µs, 1: 80 against 30 µs)."""

# Categories of one particle against one obstacle in a step (row W_CAT).
CAT_LEAVING = 0.0  # the flow leaves the surrogate (s = 0), or meets it head-on at wn = 0: ū_i = u
CAT_INWARD = 2.0   # s = 1 on the product path: the gains (one log, three exp)
CAT_SCALAR = 3.0   # the rest (activation band, logarithmic path, the vertical axis):
                   # flowtrack.planner.avoidance.ifds_fast.modulated_one_at itself


def rollout_buffers(P: int, N1: int, K: int) -> RolloutBuffers:
    """Zeroed :class:`RolloutBuffers` (allocate once, reuse for every batch of ≤ P particles)."""
    kp = [np.zeros((K, P)) for _ in range(4)]
    cols = [np.zeros(P) for _ in range(8)]
    per = [np.zeros((K, P)) for _ in range(5)]
    return RolloutBuffers(*kp, *cols, *per, np.zeros((K, 3)), np.zeros(P), np.zeros(P),
                          np.zeros(P), np.zeros((P, N1, 3)), np.zeros((P, N1)), np.zeros((P, N1)),
                          np.zeros((P, N1, K)), np.zeros((P, K)), np.zeros(P), np.zeros(P),
                          np.zeros((N_WORK, P)))


@njit(cache=True)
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


@njit(cache=True)
def evaluate_batch_staged(X, opt_idx, base, prob, b):
    """:func:`evaluate_batch` in stages over the particles, whatever their number."""
    _evaluate(X, opt_idx, base, prob, b, True)


@njit(cache=True)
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
    (rho0, sigma0, ct, st, x, y, z, psi, gmm, ux, uy, uz, perx, pery, perz, gam, omega, centers,
     track, alt, smooth, path, course, climb, gamma, infl, costs, avoid, wk) = b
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
                if not active[i]:
                    for k in range(P):
                        gam[i, k] = np.inf
                    continue
                ob = obstacle_at(obs, i, centers[i, 0], centers[i, 1], centers[i, 2])
                if staged:
                    _gamma_columns(P, x, y, z, ob, gam, i, wk)
                else:
                    for k in range(P):
                        gam[i, k] = gamma_normal_lazy(x[k], y[k], z[k], ob)[1]
        else:
            for k in range(P):
                u0, u1, u2 = lgvf_kernel(x[k], y[k], z[k], (tx, ty, tz, tvel[j, 0], tvel[j, 1],
                                                             tvel[j, 2]), lgvf_field(lgvf, V0))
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
                    _modulated_columns(P, i, x, y, z, ux, uy, uz, tx, ty, tz, ob, rho0, sigma0,
                                       ct, st, gam, perx, pery, perz, wk)
                    continue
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
        if staged:
            _weights_columns(P, gam, active, omega, wk)
            _blend_columns(P, omega, perx, pery, perz, ux, uy, uz, V0, infl, wk)
            for k in range(P):
                x[k], y[k], z[k], psi[k], gmm[k] = vehicle_step(
                    x[k], y[k], z[k], psi[k], gmm[k], wk[W_BX, k], wk[W_BY, k], wk[W_BZ, k],
                    0.0, lim)
            continue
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



# --------------------------------------------------------------------------------------
# Staged obstacle evaluation over the particles (the same operations per particle as
# flowtrack.planner.avoidance.ifds_fast.modulated_one_at and _weights_column, so the same bits).
# error_model="numpy": no divide-by-zero branch per division, so the loops vectorise; every
# division by zero they might meet lies in a lane whose result is not selected.
# --------------------------------------------------------------------------------------
@njit(cache=True, error_model="numpy")
def _ipow_unrolled(x, n):
    """_ipow(x, n) for 1 ≤ n ≤ MAX_INT_POWER (= 64), branch-free: the same products in the same
    order, and a product by 1.0 (exact) for each bit of n that is 0, so the same bits."""
    b = x
    r = 1.0 * (b if n & 1 else 1.0)
    b = b * b
    r = r * (b if n & 2 else 1.0)
    b = b * b
    r = r * (b if n & 4 else 1.0)
    b = b * b
    r = r * (b if n & 8 else 1.0)
    b = b * b
    r = r * (b if n & 16 else 1.0)
    b = b * b
    r = r * (b if n & 32 else 1.0)
    b = b * b
    return r * (b if n & 64 else 1.0)


@njit(cache=True, error_model="numpy")
def _gamma_normal_columns(P, x, y, z, ob, gam, i, wk):
    """Γ and n̂ of the surrogate ``ob`` at particle k < P by gamma_normal_lazy's product path,
    into gam[i, k] (NaN where that path does not hold) and rows W_NX..W_NZ; returns how many
    particles it did not hold for.  The loop is written out (a call inside it keeps the
    compiler from vectorising it)."""
    cx = ob.cx
    cy = ob.cy
    cz = ob.cz
    cyw = ob.cos_yaw
    syw = ob.sin_yaw
    a0 = ob.a0
    a1 = ob.a1
    a2 = ob.a2
    n0 = ob.n0
    n1 = ob.n1
    n2 = ob.n2
    f0 = float(n0)
    f1 = float(n1)
    f2 = float(n2)
    product = n0 > 0 and n1 > 0 and n2 > 0
    n_other = 0
    for k in range(P):
        dx = x[k] - cx
        dy = y[k] - cy
        dz = z[k] - cz
        d0 = cyw * dx + syw * dy
        d1 = -syw * dx + cyw * dy
        d2 = dz
        ad0 = abs(d0)
        ad1 = abs(d1)
        ad2 = abs(d2)
        t0 = _ipow_unrolled(ad0 / a0, n0)
        t1 = _ipow_unrolled(ad1 / a1, n1)
        t2 = _ipow_unrolled(ad2 / a2, n2)
        g = t0 + t1 + t2
        g0 = math.copysign(f0 * t0 / ad0, d0) if ad0 > 0.0 else 0.0
        g1 = math.copysign(f1 * t1 / ad1, d1) if ad1 > 0.0 else 0.0
        g2 = math.copysign(f2 * t2 / ad2, d2) if ad2 > 0.0 else 0.0
        norm = math.sqrt(g0 * g0 + g1 * g1 + g2 * g2)
        ok = product & (g > 0.0) & (g <= GAMMA_CLIP) & (norm > 0.0) & (norm < math.inf)
        nb0 = g0 / norm
        nb1 = g1 / norm
        nb2 = g2 / norm
        gam[i, k] = g if ok else math.nan
        wk[W_NX, k] = cyw * nb0 - syw * nb1
        wk[W_NY, k] = syw * nb0 + cyw * nb1
        wk[W_NZ, k] = nb2
        n_other += 0 if ok else 1
    return n_other


@njit(cache=True, error_model="numpy")
def _gamma_columns(P, x, y, z, ob, gam, i, wk):
    """gam[i, k] ← Γ of the surrogate ``ob`` at particle k < P (gamma_normal_lazy's Γ: the
    product path in one vector loop, the rest one by one)."""
    if _gamma_normal_columns(P, x, y, z, ob, gam, i, wk) > 0:
        for k in range(P):
            if gam[i, k] != gam[i, k]:
                gam[i, k] = gamma_normal_lazy(x[k], y[k], z[k], ob)[1]


@njit(cache=True, error_model="numpy")
def _modulated_columns(P, i, x, y, z, ux, uy, uz, tx, ty, tz, ob, rho0, sigma0, ct, st, gam,
                       perx, pery, perz, wk):
    """Γ_i and ū_i of obstacle i (``ob``) at the particles k < P into gam[i], perx[i].. (K, P):
    flowtrack.planner.avoidance.ifds_fast.modulated_one_at for each particle, the same operations in the
    same order.  Vector loops (each writing few rows: more would cost the compiler's overlap
    checks its vectorising) do all but the logarithm and exponentials; a scalar loop those
    (inward flow only); and the rare particles (activation band, logarithmic path, the
    vertical axis) take modulated_one_at itself."""
    vx = ob.vx
    vy = ob.vy
    vz = ob.vz
    cx = ob.cx
    cy = ob.cy
    cz = ob.cz
    R_i = ob.R
    # 1. Γ and n̂ by gamma_normal_lazy's product path (NaN in gam where it does not hold).
    _gamma_normal_columns(P, x, y, z, ob, gam, i, wk)
    # 2. The category of each particle, and the schedule's exponent for the inward ones.
    n_inward = 0
    n_scalar = 0
    for k in range(P):
        nx = wk[W_NX, k]
        ny = wk[W_NY, k]
        nz = wk[W_NZ, k]
        wx = ux[k] - vx
        wy = uy[k] - vy
        wz = uz[k] - vz
        wn = nx * wx + ny * wy + nz * wz
        wnorm = math.sqrt(wx * wx + wy * wy + wz * wz)
        c = wn / wnorm if wnorm > 0.0 else 0.0
        xa = c / ACTIVATION_WIDTH
        nxy = math.sqrt(nx * nx + ny * ny)
        ok = gam[i, k] == gam[i, k]
        inward = ok & (xa <= 0.0) & (wn != 0.0) & (nxy >= AXIS_EPS)
        leaving = ok & ((xa >= 1.0) | ((xa <= 0.0) & (wn == 0.0)))
        cat = CAT_INWARD if inward else (CAT_LEAVING if leaving else CAT_SCALAR)
        n_inward += 1 if inward else 0
        n_scalar += 1 if cat == CAT_SCALAR else 0
        d_i = math.sqrt((x[k] - cx) ** 2 + (y[k] - cy) ** 2 + (z[k] - cz) ** 2)
        d = math.sqrt((x[k] - tx) ** 2 + (y[k] - ty) ** 2 + (z[k] - tz) ** 2)
        prod = d_i * d
        wk[W_EXPO, k] = (max(1.0 - (R_i * R_i) / prod, SCHEDULE_EXP_MIN) if prod > 0.0
                         else SCHEDULE_EXP_MIN)
        wk[W_CAT, k] = cat
        wk[W_WN, k] = wn
    # 3. The gains of the inward particles (one log, three exp: scalar).
    if n_inward > 0:
        for k in range(P):
            if wk[W_CAT, k] == CAT_INWARD:
                lg = math.log(gam[i, k])
                sched = math.exp(wk[W_EXPO, k])
                rho = max(rho0[i, k] * sched, RHO_MIN)
                sigma = max(sigma0[i, k] * sched, RHO_MIN)
                f = _gain(lg, rho)
                if wk[W_WN, k] > 0.0:
                    f = min(f, 1.0)
                wk[W_F, k] = f
                wk[W_GT, k] = _gain(lg, sigma)
    # 4. ū_i: modulated where inward, the fluid itself elsewhere (modulated_one_at returns u
    # where the flow leaves, not v + w).
    for k in range(P):
        inward = wk[W_CAT, k] == CAT_INWARD
        nx = wk[W_NX, k]
        ny = wk[W_NY, k]
        nz = wk[W_NZ, k]
        uxk = ux[k]
        uyk = uy[k]
        uzk = uz[k]
        wx = uxk - vx
        wy = uyk - vy
        wz = uzk - vz
        wn = wk[W_WN, k]
        nxy = math.sqrt(nx * nx + ny * ny)
        t1x = ny / nxy
        t1y = -nx / nxy
        t1z = 0.0
        t2x = ny * t1z - nz * t1y
        t2y = nz * t1x - nx * t1z
        t2z = nx * t1y - ny * t1x
        ck = ct[i, k]
        sk = st[i, k]
        tnx = ck * t1x + sk * t2x
        tny = ck * t1y + sk * t2y
        tnz = ck * t1z + sk * t2z
        s = 1.0
        kn = s * wn * wk[W_F, k]
        kt = s * wn * wk[W_GT, k]
        perx[i, k] = vx + wx - kn * nx + kt * tnx if inward else uxk
        pery[i, k] = vy + wy - kn * ny + kt * tny if inward else uyk
        perz[i, k] = vz + wz - kn * nz + kt * tnz if inward else uzk
    # 5. The rest, one by one.
    if n_scalar > 0:
        for k in range(P):
            if wk[W_CAT, k] == CAT_SCALAR:
                g, ox, oy, oz = modulated_one_at(x[k], y[k], z[k], ux[k], uy[k], uz[k], tx, ty,
                                                 tz, ob, rho0[i, k], sigma0[i, k], ct[i, k],
                                                 st[i, k])
                gam[i, k] = g
                perx[i, k] = ox
                pery[i, k] = oy
                perz[i, k] = oz


@njit(cache=True, error_model="numpy")
def _weights_columns(P, gam, active, omega, wk):
    """_weights_column for every particle k < P, in stages over the particles (the particles
    inside a surrogate, Γ ≤ 1, take _weights_column itself)."""
    K = gam.shape[0]
    n_active = 0
    for i in range(K):
        if active[i]:
            n_active += 1
        for k in range(P):
            omega[i, k] = 0.0
    if n_active == 0:
        return
    n_inside = 0
    for k in range(P):
        wk[W_NZERO, k] = 0.0
        wk[W_TOT, k] = 0.0
    for i in range(K):
        if active[i]:
            for k in range(P):
                inside = gam[i, k] <= 1.0
                wk[W_NZERO, k] += 1.0 if inside else 0.0
                n_inside += 1 if inside else 0
    for i in range(K):
        if not active[i]:
            continue
        for k in range(P):
            wk[W_W, k] = 1.0
        for j in range(K):
            if j == i or not active[j]:
                continue
            for k in range(P):
                xi = gam[i, k] - 1.0
                xj = gam[j, k] - 1.0
                wk[W_W, k] *= xj / (xi + xj)
        for k in range(P):
            omega[i, k] = wk[W_W, k]
            wk[W_TOT, k] += wk[W_W, k]
    for i in range(K):
        for k in range(P):
            omega[i, k] /= wk[W_TOT, k]
    if n_inside > 0:
        for k in range(P):
            if wk[W_NZERO, k] > 0.0:
                _weights_column(gam, active, omega, k)


@njit(cache=True, error_model="numpy")
def _blend_columns(P, omega, perx, pery, perz, ux, uy, uz, V0, infl, wk):
    """ū = Σ_i ω̃_i ū_i into rows W_BX..W_BZ and the influence (P, K) of each obstacle, for
    k < P: the blend loop of evaluate_batch_scalar, the obstacles in the same order."""
    K = omega.shape[0]
    for k in range(P):
        wk[W_BX, k] = 0.0
        wk[W_BY, k] = 0.0
        wk[W_BZ, k] = 0.0
    for i in range(K):
        for k in range(P):
            wi = omega[i, k]
            used = wi != 0.0
            px = perx[i, k]
            py = pery[i, k]
            pz = perz[i, k]
            wk[W_BX, k] = wk[W_BX, k] + wi * px if used else wk[W_BX, k]
            wk[W_BY, k] = wk[W_BY, k] + wi * py if used else wk[W_BY, k]
            wk[W_BZ, k] = wk[W_BZ, k] + wi * pz if used else wk[W_BZ, k]
            dx = px - ux[k]
            dy = py - uy[k]
            dz = pz - uz[k]
            bend = wi * math.sqrt(dx * dx + dy * dy + dz * dz) / V0
            wk[W_BEND, k] = bend if used else -1.0
        for k in range(P):
            if wk[W_BEND, k] > infl[k, i]:
                infl[k, i] = wk[W_BEND, k]


@njit(cache=True, inline="always")
def _weights_column(gam, active, omega, k):
    """flowtrack.planner.avoidance.ifds.obstacle_weights for particle k of (K, P) columns."""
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
    prob = RolloutProblem(np.asarray(p0, float), float(course0), float(climb0), int(n_steps),
                          tpos, tvel, lim, lgvf, weights, obs)
    evaluate_batch(np.zeros((1, 0)), np.zeros(0, np.int64), np.ascontiguousarray(coeffs, float),
                   prob, b)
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
