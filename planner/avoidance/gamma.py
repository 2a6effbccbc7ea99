"""The surface function Γ of an IFDS surrogate and its unit outward normal (docs/method.md §4.1).

Γ = |d0/a|^e0 + |d1/b|^e1 + |d2/c|^e2 in the surrogate's body frame (d = R(−ψ)(P − P_i)), with
the powers e_k = 2 max(p_k, EXP_MIN); < 1 inside, 1 on the surface, > 1 outside.

* **Integer powers as products.**  Every surrogate of flowtrack has powers that are small
  integers (1 for the cone's axis, 2 for ellipsoids, 4..40 for boxes and cylinders), so Γ and
  ∇Γ are products, with one logarithm per Γ where a gain needs it (:func:`gamma_normal_lazy`).
* **The logarithmic form as the fallback** (:func:`_gamma_normal_body`): for a power that is
  not a small integer, and wherever the product form leaves the finite range (Γ = 0,
  Γ > e^LOG_CLIP, or an overflowing gradient).  It cannot overflow for exponent 40 or huge
  distances (Γ capped at e^LOG_CLIP); absolute values make fractional powers sign-safe, so the
  cone surrogate (power 1) is the paraboloid mirrored below its base, never a negative Γ.
* At the exact centre of an obstacle (∇Γ = 0) the normal falls back to +z.

Every IFDS evaluation of flowtrack, flown or predicted, takes Γ and n̂ from here.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

# exp() argument limit: e^700 ≈ 1e304 leaves headroom for sums of three terms.
LOG_CLIP = 700.0
# Floors on semi-axes and exponents (degenerate input must not give log(0) or 0 powers).
AXES_MIN = 1e-9
EXP_MIN = 1e-6

GAMMA_CLIP = math.exp(LOG_CLIP)
"""Largest Γ the product path returns (beyond it, the logarithmic form)."""

MAX_INT_POWER = 64
"""Largest power 2p taken as a product (higher or fractional powers use logarithms)."""


@njit(cache=True)
def _log_term(d, a, e):
    """log |d/a|^e, -inf for d = 0."""
    ad = abs(d)
    if ad == 0.0:
        return -np.inf
    return e * (math.log(ad) - math.log(max(a, AXES_MIN)))


@njit(cache=True)
def _gamma_normal_body(d0, d1, d2, a0, a1, a2, e0, e1, e2, cy, sy):
    """:func:`_gamma_normal` from the body-frame offset (d0, d1, d2), the semi-axes, the powers
    e_k = 2 max(p_k, EXP_MIN) and cos ψ, sin ψ: the logarithmic form, robust for any power."""
    L0 = _log_term(d0, a0, e0)
    L1 = _log_term(d1, a1, e1)
    L2 = _log_term(d2, a2, e2)
    Lm = max(L0, max(L1, L2))
    if Lm == -np.inf:
        log_gamma = -np.inf
    else:
        log_gamma = Lm + math.log(math.exp(L0 - Lm) + math.exp(L1 - Lm) + math.exp(L2 - Lm))
    gamma_ = math.exp(min(log_gamma, LOG_CLIP))
    # ∂Γ/∂d_k = e_k |d_k/a_k|^e_k / d_k: log-magnitude log e_k + L_k - log|d_k|.
    G0 = math.log(e0) + L0 - math.log(abs(d0)) if d0 != 0.0 else -np.inf
    G1 = math.log(e1) + L1 - math.log(abs(d1)) if d1 != 0.0 else -np.inf
    G2 = math.log(e2) + L2 - math.log(abs(d2)) if d2 != 0.0 else -np.inf
    Gm = max(G0, max(G1, G2))
    if Gm == -np.inf:
        return log_gamma, gamma_, 0.0, 0.0, 1.0
    nb0 = math.copysign(math.exp(G0 - Gm), d0) if d0 != 0.0 else 0.0
    nb1 = math.copysign(math.exp(G1 - Gm), d1) if d1 != 0.0 else 0.0
    nb2 = math.copysign(math.exp(G2 - Gm), d2) if d2 != 0.0 else 0.0
    norm = math.sqrt(nb0 * nb0 + nb1 * nb1 + nb2 * nb2)
    nb0 /= norm
    nb1 /= norm
    nb2 /= norm
    return log_gamma, gamma_, cy * nb0 - sy * nb1, sy * nb0 + cy * nb1, nb2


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
