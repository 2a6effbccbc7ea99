"""The optimiser's obstacle evaluation in stages over the particles (docs/method.md §6.4, §6.6).

The same operations per particle as flowtrack.planner.avoidance.ifds.modulated_one_at and
obstacle_weights (the same helpers, in the same order), so the same bits, arranged so that
every inner loop runs over particles on contiguous memory and the compiler vectorises it.
error_model="numpy": no divide-by-zero branch per division, so the loops vectorise; every
division by zero they might meet lies in a lane whose result is not selected.
"""

from __future__ import annotations

import math

from numba import njit

from flowtrack.planner.avoidance.gamma import GAMMA_CLIP, MAX_INT_POWER, gamma_normal_lazy
from flowtrack.planner.avoidance.ifds import (
    ACTIVATION_WIDTH,
    AXIS_EPS,
    distance,
    gains,
    modulated,
    modulated_one_at,
    obstacle_weights,
    relative_flow,
    schedule_exponent,
    tangent_from,
)

# Rows of RolloutBuffers.work (N_WORK, P): the staged obstacle evaluation's columns.
(W_NX, W_NY, W_NZ, W_WN, W_CAT, W_EXPO, W_F, W_GT, W_W, W_TOT, W_NZERO, W_BX, W_BY, W_BZ, W_BEND) = range(15)
N_WORK = 15

IPOW_BITS = MAX_INT_POWER.bit_length()
"""Bits of the largest integer power taken as a product (the unrolled _ipow)."""

STAGED_MIN_PARTICLES = 6
"""Fewest particles evaluate_batch runs in stages (single thread, obstacle-field, the planner's
own batches: 16 particles 170 µs staged against 241 µs one by one, 8: 95 against 111 µs, 4: 104
against 84 µs, 1: 80 against 30 µs)."""

# Categories of one particle against one obstacle in a step (row W_CAT).
CAT_LEAVING = 0.0  # the flow leaves the surrogate (s = 0), or meets it head-on at wn = 0: ū_i = u
CAT_INWARD = 2.0  # s = 1 on the product path: the gains (one log, three exp)
CAT_SCALAR = 3.0  # the rest (activation band, logarithmic path, the vertical axis):
# flowtrack.planner.avoidance.ifds.modulated_one_at itself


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
def gamma_columns(P, x, y, z, ob, gam, i, wk):
    """gam[i, k] ← Γ of the surrogate ``ob`` at particle k < P (gamma_normal_lazy's Γ: the
    product path in one vector loop, the rest one by one)."""
    if _gamma_normal_columns(P, x, y, z, ob, gam, i, wk) > 0:
        for k in range(P):
            if gam[i, k] != gam[i, k]:
                gam[i, k] = gamma_normal_lazy(x[k], y[k], z[k], ob)[1]


@njit(cache=True, error_model="numpy")
def modulated_columns(P, i, pos, fluid, tp, ob, coef, out, wk):
    """Γ_i and ū_i of obstacle i (``ob``) at the particles k < P into gam[i], perx[i].. (K, P):
    flowtrack.planner.avoidance.ifds.modulated_one_at for each particle, its helpers in the same
    order.  ``pos`` = (x, y, z) and ``fluid`` = (ux, uy, uz) columns (P,), ``tp`` the target
    (3-tuple), ``coef`` = (ρ0, σ0, cos θ, sin θ) and ``out`` = (gam, perx, pery, perz) (K, P).
    Vector loops (each writing few rows: more would cost the compiler's overlap checks its
    vectorising) do all but the logarithm and exponentials; a scalar loop those (inward flow
    only); and the rare particles (activation band, logarithmic path, the vertical axis) take
    modulated_one_at itself."""
    x, y, z = pos
    ux, uy, uz = fluid
    rho0, sigma0, ct, st = coef
    gam, perx, pery, perz = out
    v = (ob.vx, ob.vy, ob.vz)
    c_ob = (ob.cx, ob.cy, ob.cz)
    R_i = ob.R
    # 1. Γ and n̂ by gamma_normal_lazy's product path (NaN in gam where it does not hold).
    _gamma_normal_columns(P, x, y, z, ob, gam, i, wk)
    # 2. The category of each particle, and the schedule's exponent for the inward ones.
    n_inward = 0
    n_scalar = 0
    for k in range(P):
        n = (wk[W_NX, k], wk[W_NY, k], wk[W_NZ, k])
        wx, wy, wz, wn, c = relative_flow((ux[k], uy[k], uz[k]), v, n)
        xa = c / ACTIVATION_WIDTH
        nxy = math.sqrt(n[0] * n[0] + n[1] * n[1])
        ok = gam[i, k] == gam[i, k]
        inward = ok & (xa <= 0.0) & (wn != 0.0) & (nxy >= AXIS_EPS)
        leaving = ok & ((xa >= 1.0) | ((xa <= 0.0) & (wn == 0.0)))
        cat = CAT_INWARD if inward else (CAT_LEAVING if leaving else CAT_SCALAR)
        n_inward += 1 if inward else 0
        n_scalar += 1 if cat == CAT_SCALAR else 0
        p = (x[k], y[k], z[k])
        wk[W_EXPO, k] = schedule_exponent(distance(p, c_ob), distance(p, tp), R_i)
        wk[W_CAT, k] = cat
        wk[W_WN, k] = wn
    # 3. The gains of the inward particles (one log, three exp: scalar).
    if n_inward > 0:
        for k in range(P):
            if wk[W_CAT, k] == CAT_INWARD:
                f, gt = gains(math.log(gam[i, k]), wk[W_EXPO, k], rho0[i, k], sigma0[i, k], wk[W_WN, k])
                wk[W_F, k] = f
                wk[W_GT, k] = gt
    # 4. ū_i: modulated where inward (s = 1, off the vertical axis), the fluid itself elsewhere
    # (modulated_one_at returns u where the flow leaves, not v + w).
    for k in range(P):
        inward = wk[W_CAT, k] == CAT_INWARD
        n = (wk[W_NX, k], wk[W_NY, k], wk[W_NZ, k])
        uk = (ux[k], uy[k], uz[k])
        wx, wy, wz = uk[0] - v[0], uk[1] - v[1], uk[2] - v[2]
        wn = wk[W_WN, k]
        nxy = math.sqrt(n[0] * n[0] + n[1] * n[1])
        t = tangent_from(n[1] / nxy, -n[0] / nxy, 0.0, n, ct[i, k], st[i, k])
        s = 1.0
        bx, by, bz = modulated(v, (wx, wy, wz), s * wn * wk[W_F, k], s * wn * wk[W_GT, k], n, t)
        perx[i, k] = bx if inward else uk[0]
        pery[i, k] = by if inward else uk[1]
        perz[i, k] = bz if inward else uk[2]
    # 5. The rest, one by one.
    if n_scalar > 0:
        for k in range(P):
            if wk[W_CAT, k] == CAT_SCALAR:
                g, ox, oy, oz = modulated_one_at(
                    (x[k], y[k], z[k]), (ux[k], uy[k], uz[k]), tp, ob, (rho0[i, k], sigma0[i, k], ct[i, k], st[i, k])
                )
                gam[i, k] = g
                perx[i, k] = ox
                pery[i, k] = oy
                perz[i, k] = oz


@njit(cache=True, error_model="numpy")
def weights_columns(P, gam, active, omega, wk):
    """weights_column for every particle k < P, in stages over the particles (the particles
    inside a surrogate, Γ ≤ 1, take weights_column itself)."""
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
                weights_column(gam, active, omega, k)


@njit(cache=True, error_model="numpy")
def blend_columns(P, omega, perx, pery, perz, ux, uy, uz, V0, infl, wk):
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
def weights_column(gam, active, omega, k):
    """flowtrack.planner.avoidance.ifds.obstacle_weights for particle k of (K, P) columns."""
    obstacle_weights(gam[:, k], active, omega[:, k])
