"""The turn guard's margin: a lower bound of the signed distance to a surrogate (docs/method.md §6.7).

The margin of a point is min over the active obstacles of a lower bound of the signed
Euclidean distance to surrogate i (metres, > 0 outside, 0 on the surface, < 0 inside), for
every shape: in the body frame (centre c = 0, yaw removed) with powers e_k = 2p_k ≥ 1 the set
K = {Γ ≤ 1} is convex.  Let μ be its gauge at P, the λ with Γ(P/λ) = 1 (one monotone 1-D
equation in log λ, Newton; μ = Γ^(1/e) for one power), S = P/μ the surface point on the ray
from the centre, g a subgradient of Γ at S (∇Γ; 0 in a coordinate where S_k = 0) and
n̂ = g/‖g‖.  Then

    margin = (μ − 1) · n̂·S,      n̂·S = Σ_k e_k Γ_k(S) / ‖g‖ > 0.

Proof.  Convexity gives Γ(X) ≥ Γ(S) + g·(X − S) = 1 + g·(X − S), so K lies in the half-space
H = {X : n̂·(X − S) ≤ 0}.  Outside (μ > 1): dist(P, K) ≥ dist(P, H) = n̂·(P − S) = (μ − 1) n̂·S.
Inside (μ < 1): the complement of K contains that of H, so the depth of P is at most
dist(P, ∂H) = n̂·(S − P) = (1 − μ) n̂·S, i.e. signed distance ≥ (μ − 1) n̂·S.  On the surface
both are 0.  As n̂·S ≥ r_in (the largest ball about the centre inside K) and ≤ ‖S‖, this is
never weaker than r_in(μ − 1) outside nor than the radial depth (1 − μ)‖P‖/μ inside, and it is
exact to first order at the wall (P → S).  Powers below 1 (not built by flowtrack's
surrogates; a user superellipsoid has p ≥ 0.5) are raised to 1: that set contains K, and a
larger set has a smaller signed distance, so the bound still holds.  At the centre the margin
is −min a_k (the nearest axis end).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

# Newton steps of the gauge solve at most (it converges monotonically, quadratically near the
# root; 6-10 steps reach the tolerance from the start point for powers up to 40).
GAUGE_MAX_ITERS = 60
GAUGE_TOL = 1e-13


@njit(cache=True)
def _log_ratio(d, a):
    """log(|d|/a), -inf for d = 0."""
    return math.log(abs(d) / a) if d != 0.0 else -math.inf


@njit(cache=True)
def _support_term(L, s, e, a):
    """(e t, g) of one axis at the radial surface point S = d/μ, log μ = s: t = |S/a|^e its Γ
    term, g = e |S|^(e-1)/a^e the magnitude of ∂Γ/∂S (0 on the axis plane: a subgradient)."""
    if L == -math.inf:
        return 0.0, 0.0
    r = L - s  # log(|S|/a) ≤ 0 at the root
    return e * math.exp(e * r), e * math.exp((e - 1.0) * r) / a


@njit(cache=True)
def surface_margin(d0, d1, d2, a0, a1, a2, e0, e1, e2):
    """Lower bound of the signed distance (m, < 0 inside) from body-frame offset (d0, d1, d2)
    to the surrogate Σ |d_k/a_k|^(e_k) ≤ 1 (powers e_k): (μ - 1) n̂(S)·S, see the module
    docstring.  Powers below 1 are raised to 1 (a convex superset: still a lower bound)."""
    e0 = max(e0, 1.0)
    e1 = max(e1, 1.0)
    e2 = max(e2, 1.0)
    L0 = _log_ratio(d0, a0)
    L1 = _log_ratio(d1, a1)
    L2 = _log_ratio(d2, a2)
    s = max(L0, max(L1, L2))
    if s == -math.inf:  # at the centre: the nearest axis end is min a away
        return -min(a0, min(a1, a2))
    # log μ solves logsumexp_k(e_k (L_k - s)) = 0: convex decreasing in s, f(max L) ≥ 0, so
    # Newton from there stays left of the root and converges monotonically.
    for _ in range(GAUGE_MAX_ITERS):
        t0 = e0 * (L0 - s)
        t1 = e1 * (L1 - s)
        t2 = e2 * (L2 - s)
        m = max(t0, max(t1, t2))
        w0 = math.exp(t0 - m)
        w1 = math.exp(t1 - m)
        w2 = math.exp(t2 - m)
        sw = w0 + w1 + w2
        step = (m + math.log(sw)) * sw / (e0 * w0 + e1 * w1 + e2 * w2)
        s += step
        if abs(step) <= GAUGE_TOL * max(1.0, abs(s)):
            break
    et0, g0 = _support_term(L0, s, e0, a0)
    et1, g1 = _support_term(L1, s, e1, a1)
    et2, g2 = _support_term(L2, s, e2, a2)
    # n̂·S = ∇Γ(S)·S / ‖∇Γ(S)‖ = Σ e_k t_k / ‖g‖: the support value h of the tangent plane at S.
    h = (et0 + et1 + et2) / math.sqrt(g0 * g0 + g1 * g1 + g2 * g2)
    return (math.exp(s) - 1.0) * h


MARGIN_SKIP_SLACK_M = 1e-6
"""An obstacle is skipped at a point only when its cheap lower bound exceeds the minimum so far
by more than this (far above the gauge solve's rounding): the minimum is the same bits."""


@njit(cache=True)
def margin_floor(d0, d1, d2, a0, a1, a2):
    """A lower bound of :func:`surface_margin` for any powers (m; −inf inside the box
    |d_k| ≤ a_k): (q − 1) r_× with q = max_k |d_k|/a_k and r_× = 1/√(Σ a_k⁻²) (see
    :func:`margin_of_set`).  No transcendental call."""
    q = max(abs(d0) / a0, max(abs(d1) / a1, abs(d2) / a2))
    if q <= 1.0:
        return -math.inf
    return (q - 1.0) / math.sqrt(1.0 / (a0 * a0) + 1.0 / (a1 * a1) + 1.0 / (a2 * a2))


@njit(cache=True)
def margin_of_set(x, y, z, centers, obs, below=np.inf):
    """min(``below``, min over the active obstacles of :func:`surface_margin`) (+inf if none),
    m; obstacle i centred at ``centers[i]``.

    An obstacle whose margin cannot be below the minimum so far is not solved for: with the
    powers raised to ≥ 1 the set lies in the box |d_k| ≤ a_k, so its gauge is μ ≥ q =
    max_k |d_k|/a_k, and it contains the cross-polytope Σ |d_k|/a_k ≤ 1, so n̂·S ≥ r_× =
    1/√(Σ a_k⁻²); for q > 1 the margin (μ − 1) n̂·S ≥ (q − 1) r_× (module docstring).  This
    changes no result (the minimum of the rest is the same minimum) and saves the Newton solve
    for every obstacle that is clearly farther than the nearest one."""
    return margin_of_arrays(x, y, z, centers, obs.active, obs.axes, obs.powers, obs.cos_yaw, obs.sin_yaw, below)


@njit(cache=True)
def margin_of_arrays(x, y, z, centers, active, axes, pw, cos_yaw, sin_yaw, below, cut=np.inf):
    """:func:`margin_of_set` on the obstacle arrays themselves (the rollout's loop); an obstacle
    whose floor is above both the minimum so far and ``cut`` is not solved for."""
    m = below
    skipped = np.inf
    for i in range(centers.shape[0]):
        if not active[i]:
            continue
        dx = x - centers[i, 0]
        dy = y - centers[i, 1]
        cyw = cos_yaw[i]
        syw = sin_yaw[i]
        d0 = cyw * dx + syw * dy
        d1 = -syw * dx + cyw * dy
        d2 = z - centers[i, 2]
        a0 = axes[i, 0]
        a1 = axes[i, 1]
        a2 = axes[i, 2]
        th = min(m, cut)
        if th < math.inf:
            fl = margin_floor(d0, d1, d2, a0, a1, a2)
            if fl > th + MARGIN_SKIP_SLACK_M * (1.0 + abs(th)):
                if fl < skipped:
                    skipped = fl
                continue
        v = surface_margin(d0, d1, d2, a0, a1, a2, pw[i, 0], pw[i, 1], pw[i, 2])
        if v < m:
            m = v
    return min(m, skipped)
