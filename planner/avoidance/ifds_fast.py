"""IFDS evaluations for the batched rollouts and the turn guard (docs/method.md §4, §6.4).

The same flow as :mod:`flowtrack.planner.avoidance.ifds` (same formulas, same design choices), evaluated
from scalars on an :class:`~flowtrack.planner.types.ObstacleSet` so that the rollouts can keep
their state in per-particle columns and allocate nothing:

* **Integer powers as products.**  Every surrogate of flowtrack has powers 2p, 2q, 2r that are
  small integers (1 for the cone's axis, 2 for ellipsoids, 4..40 for boxes and cylinders), so
  Γ = Σ |d_k/a_k|^(2p_k) and ∇Γ are products, with one logarithm per Γ (for the gains
  Γ^(-1/ρ)).  The logarithmic form of ifds.py, which cannot overflow, is the fallback: for a
  power that is not a small integer, and wherever the product form leaves the finite range
  (Γ = 0, Γ > e^LOG_CLIP, or an overflowing gradient), so both agree to rounding everywhere.
* **Per-obstacle constants once.**  cos ψ_i, sin ψ_i, the length scale R_i and the powers are
  in the ObstacleSet; cos θ, sin θ of a candidate are computed once per rollout; the
  schedule's exp(1 − R²/(d_i d)) is shared by ρ_i and σ_i.

* **No work that is not used.**  log Γ is taken only where a gain needs it (not where the
  flow leaves the obstacle, s = 0, nor at a rollout's last point, where only Γ is scored);
  powers 1 and 2 skip the squaring loop; angles are wrapped without fmod when already in
  range (flowtrack.planner.optimize.rollout.wrap_angle).  All of these give the same bits.

Worst case per evaluation: one log and three exp (two more inside the activation band), and
five square roots, against about twenty transcendental calls in ifds.py.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from flowtrack.planner.avoidance.ifds import (
    AXES_MIN, EXP_MIN, LOG_CLIP, RHO_MIN, SCHEDULE_EXP_MIN, _gain, _gamma_normal_body,
    _tangent_cs, activation, obstacle_weights,
)
from flowtrack.planner.types import ObstacleAt, ObstacleSet

GAMMA_CLIP = math.exp(LOG_CLIP)
"""Largest Γ the product path returns (beyond it, the logarithmic form)."""

MAX_INT_POWER = 64
"""Largest power 2p taken as a product (higher or fractional powers use logarithms)."""


def obstacle_set(centers, axes, exps, yaw, velocities, gamma_safe=None, active=None) -> ObstacleSet:
    """An :class:`ObstacleSet` of K surrogates (contiguous float arrays, as the kernels want).

    Parameters
    ----------
    centers, axes, exps, velocities : (K, 3); yaw : (K,) rad; gamma_safe : (K,) (default 1);
    active : (K,) bool (default all).
    """
    centers = np.ascontiguousarray(centers, float).reshape(-1, 3)
    K = centers.shape[0]
    axes = np.ascontiguousarray(np.maximum(np.asarray(axes, float).reshape(K, 3), AXES_MIN))
    exps = np.ascontiguousarray(exps, float).reshape(K, 3)
    yaw = np.ascontiguousarray(yaw, float).reshape(K)
    powers = 2.0 * np.maximum(exps, EXP_MIN)
    rounded = np.rint(powers)
    ipow = np.where((rounded == powers) & (rounded >= 1) & (rounded <= MAX_INT_POWER),
                    rounded, -1).astype(np.int64)
    R = np.array([(a[0] * a[1] * a[2]) ** (1.0 / 3.0) for a in axes.tolist()]).reshape(K)
    gs = np.ones(K) if gamma_safe is None else np.ascontiguousarray(gamma_safe, float).reshape(K)
    act = np.ones(K, np.bool_) if active is None else np.ascontiguousarray(active, np.bool_)
    return ObstacleSet(centers, axes, exps, yaw, np.cos(yaw), np.sin(yaw),
                       np.ascontiguousarray(velocities, float).reshape(K, 3),
                       np.ascontiguousarray(powers), ipow, R, gs, act)


@njit(cache=True)
def _ipow(x, n):
    """x^n for an integer n ≥ 1 by squaring."""
    # The two commonest powers (cone axis, ellipsoids) without the loop: the same products.
    if n == 1:
        return x
    if n == 2:
        return x * x
    r = 1.0
    b = x
    while n > 0:
        if n & 1:
            r *= b
        b *= b
        n >>= 1
    return r


@njit(cache=True)
def obstacle_at(obs, i, cx, cy, cz):
    """Obstacle i of ``obs`` centred at (cx, cy, cz) as an :class:`ObstacleAt`."""
    return ObstacleAt(cx, cy, cz, obs.cos_yaw[i], obs.sin_yaw[i], obs.axes[i, 0], obs.axes[i, 1],
                      obs.axes[i, 2], obs.ipow[i, 0], obs.ipow[i, 1], obs.ipow[i, 2],
                      obs.powers[i, 0], obs.powers[i, 1], obs.powers[i, 2], obs.R[i],
                      obs.vel[i, 0], obs.vel[i, 1], obs.vel[i, 2])


@njit(cache=True)
def gamma_normal_at(x, y, z, ob):
    """(log Γ, Γ, n̂x, n̂y, n̂z) of the surrogate ``ob`` (:class:`ObstacleAt`) at (x, y, z);
    equal to flowtrack.planner.avoidance.ifds._gamma_normal to rounding."""
    lg, g, nx, ny, nz = gamma_normal_lazy(x, y, z, ob)
    if lg != lg:
        lg = math.log(g)
    return lg, g, nx, ny, nz


@njit(cache=True)
def gamma_normal_lazy(x, y, z, ob):
    """:func:`gamma_normal_at` with log Γ = NaN where it is log(Γ) of the returned Γ (the
    product path): callers that need no gains (flow leaving the obstacle, the last rollout
    point) skip the logarithm.  The product path's range test Γ ≤ e^LOG_CLIP is
    log Γ ≤ LOG_CLIP but for Γ within one rounding of e^700 ≈ 1e304 (where both paths agree)."""
    dx = x - ob.cx
    dy = y - ob.cy
    dz = z - ob.cz
    cyw = ob.cos_yaw
    syw = ob.sin_yaw
    d0 = cyw * dx + syw * dy
    d1 = -syw * dx + cyw * dy
    d2 = dz
    n0 = ob.n0
    n1 = ob.n1
    n2 = ob.n2
    if n0 > 0 and n1 > 0 and n2 > 0:
        ad0 = abs(d0)
        ad1 = abs(d1)
        ad2 = abs(d2)
        t0 = _ipow(ad0 / ob.a0, n0)
        t1 = _ipow(ad1 / ob.a1, n1)
        t2 = _ipow(ad2 / ob.a2, n2)
        g = t0 + t1 + t2
        if g > 0.0 and g <= GAMMA_CLIP:
            # ∂Γ/∂d_k = n_k Γ_k / d_k.
            g0 = math.copysign(n0 * t0 / ad0, d0) if ad0 > 0.0 else 0.0
            g1 = math.copysign(n1 * t1 / ad1, d1) if ad1 > 0.0 else 0.0
            g2 = math.copysign(n2 * t2 / ad2, d2) if ad2 > 0.0 else 0.0
            norm = math.sqrt(g0 * g0 + g1 * g1 + g2 * g2)
            if norm > 0.0 and norm < math.inf:
                nb0 = g0 / norm
                nb1 = g1 / norm
                nb2 = g2 / norm
                return math.nan, g, cyw * nb0 - syw * nb1, syw * nb0 + cyw * nb1, nb2
    return _gamma_normal_body(d0, d1, d2, ob.a0, ob.a1, ob.a2, ob.e0, ob.e1, ob.e2, cyw, syw)


@njit(cache=True)
def log_gamma_at(x, y, z, ob):
    """log Γ of :func:`gamma_normal_at` (the same bits) without forming the normal where the
    product path holds (the turn guard's margin needs only log Γ)."""
    dx = x - ob.cx
    dy = y - ob.cy
    cyw = ob.cos_yaw
    syw = ob.sin_yaw
    d0 = cyw * dx + syw * dy
    d1 = -syw * dx + cyw * dy
    d2 = z - ob.cz
    n0 = ob.n0
    n1 = ob.n1
    n2 = ob.n2
    if n0 > 0 and n1 > 0 and n2 > 0:
        ad0 = abs(d0)
        ad1 = abs(d1)
        ad2 = abs(d2)
        t0 = _ipow(ad0 / ob.a0, n0)
        t1 = _ipow(ad1 / ob.a1, n1)
        t2 = _ipow(ad2 / ob.a2, n2)
        g = t0 + t1 + t2
        if g > 0.0 and g <= GAMMA_CLIP:
            # The same validity test as gamma_normal_lazy (a finite, non-zero gradient).
            g0 = n0 * t0 / ad0 if ad0 > 0.0 else 0.0
            g1 = n1 * t1 / ad1 if ad1 > 0.0 else 0.0
            g2 = n2 * t2 / ad2 if ad2 > 0.0 else 0.0
            norm = math.sqrt(g0 * g0 + g1 * g1 + g2 * g2)
            if norm > 0.0 and norm < math.inf:
                return math.log(g)
    return _gamma_normal_body(d0, d1, d2, ob.a0, ob.a1, ob.a2, ob.e0, ob.e1, ob.e2, cyw, syw)[0]


@njit(cache=True)
def modulated_one_at(x, y, z, ux, uy, uz, tx, ty, tz, ob, rho0, sigma0, ct, st):
    """ū_i of the surrogate ``ob`` (:class:`ObstacleAt`) for the UAV at (x, y, z) with original
    fluid (ux, uy, uz) and target at (tx, ty, tz); ct, st = cos θ, sin θ.  Returns (Γ_i, ū_i)
    as four floats; flowtrack.planner.avoidance.ifds._modulated_one to rounding."""
    lg, g, nx, ny, nz = gamma_normal_lazy(x, y, z, ob)
    vx = ob.vx
    vy = ob.vy
    vz = ob.vz
    wx = ux - vx
    wy = uy - vy
    wz = uz - vz
    wn = nx * wx + ny * wy + nz * wz
    wnorm = math.sqrt(wx * wx + wy * wy + wz * wz)
    c = wn / wnorm if wnorm > 0.0 else 0.0
    s = activation(c)
    if s == 0.0 or wn == 0.0:
        return g, ux, uy, uz
    if lg != lg:
        lg = math.log(g)
    cx = ob.cx
    cy = ob.cy
    cz = ob.cz
    d_i = math.sqrt((x - cx) ** 2 + (y - cy) ** 2 + (z - cz) ** 2)
    d = math.sqrt((x - tx) ** 2 + (y - ty) ** 2 + (z - tz) ** 2)
    R_i = ob.R
    prod = d_i * d
    if prod > 0.0:
        expo = max(1.0 - (R_i * R_i) / prod, SCHEDULE_EXP_MIN)
    else:
        expo = SCHEDULE_EXP_MIN
    sched = math.exp(expo)
    rho = max(rho0 * sched, RHO_MIN)
    sigma = max(sigma0 * sched, RHO_MIN)
    f = _gain(lg, rho)
    if wn > 0.0:
        f = min(f, 1.0)
    gt = _gain(lg, sigma)
    tnx, tny, tnz = _tangent_cs(nx, ny, nz, wx, wy, ct, st)
    kn = s * wn * f
    kt = s * wn * gt
    return g, vx + wx - kn * nx + kt * tnx, vy + wy - kn * ny + kt * tny, vz + wz - kn * nz + kt * tnz


@njit(cache=True)
def modulate_point(x, y, z, ux, uy, uz, tx, ty, tz, centers, obs, rho0, sigma0, ct, st,
                   per, gam, omega):
    """ū at one point over all obstacles (flowtrack.planner.avoidance.ifds.modulated_velocity to rounding),
    obstacles centred at ``centers`` (K, 3); coefficients per obstacle (K,) each.  Scratch
    ``per`` (K, 3), ``gam`` and ``omega`` (K,).  Returns (ūx, ūy, ūz)."""
    return modulate_point_arrays(x, y, z, ux, uy, uz, tx, ty, tz, centers, obs.active,
                                 obs.cos_yaw, obs.sin_yaw, obs.axes, obs.ipow, obs.powers, obs.R,
                                 obs.vel, rho0, sigma0, ct, st, per, gam, omega)


@njit(cache=True)
def modulate_point_arrays(x, y, z, ux, uy, uz, tx, ty, tz, centers, active, cos_yaw, sin_yaw,
                          axes, ipow, powers, R, vel, rho0, sigma0, ct, st, per, gam, omega):
    """:func:`modulate_point` on the ObstacleSet's arrays themselves (a loop that calls it
    every step reads them once: a named tuple handed to a call costs a reference count per
    array per call)."""
    K = centers.shape[0]
    n_active = 0
    for i in range(K):
        if active[i]:
            n_active += 1
            ob = ObstacleAt(centers[i, 0], centers[i, 1], centers[i, 2], cos_yaw[i], sin_yaw[i],
                            axes[i, 0], axes[i, 1], axes[i, 2], ipow[i, 0], ipow[i, 1],
                            ipow[i, 2], powers[i, 0], powers[i, 1], powers[i, 2], R[i],
                            vel[i, 0], vel[i, 1], vel[i, 2])
            g, ox, oy, oz = modulated_one_at(x, y, z, ux, uy, uz, tx, ty, tz, ob, rho0[i],
                                             sigma0[i], ct[i], st[i])
            gam[i] = g
            per[i, 0] = ox
            per[i, 1] = oy
            per[i, 2] = oz
        else:
            gam[i] = np.inf
    if n_active == 0:
        return ux, uy, uz
    obstacle_weights(gam, active, omega)
    bx = 0.0
    by = 0.0
    bz = 0.0
    for i in range(K):
        w = omega[i]
        if w != 0.0:
            bx += w * per[i, 0]
            by += w * per[i, 1]
            bz += w * per[i, 2]
    return bx, by, bz
