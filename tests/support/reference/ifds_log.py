"""The IFDS modulation in its logarithmic form, as flowtrack first wrote it: the independent
reference the product's kernels (flowtrack.planner.avoidance.gamma, .ifds) are tested against
to rounding.  Used only by tests.

The same formulas as flowtrack.planner.avoidance.ifds (docs/method.md §4), with Γ and ∇Γ
built from logarithms of |d_k/a_k| for every power, and arrays in and out.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

# The scalar pieces the product shares with this reference: the logarithmic Γ (the product's
# fallback), the activation, the gains, the tangent and the weights.  What this module writes
# again is the assembly: Γ from arrays, the schedule per coefficient, ū_i in its first form.
from flowtrack.planner.avoidance.gamma import AXES_MIN, EXP_MIN, _gamma_normal_body
from flowtrack.planner.avoidance.ifds import (  # noqa: F401
    ACTIVATION_WIDTH,
    RHO_MIN,
    SCHEDULE_EXP_MIN,
    _gain,
    _tangent_cs,
    activation,
    obstacle_weights,
)


@njit(cache=True)
def _body_offset(p, center, yaw):
    """Offset P - P_i rotated into the obstacle body frame (rotation by -ψ about z)."""
    dx = p[0] - center[0]
    dy = p[1] - center[1]
    dz = p[2] - center[2]
    cy = math.cos(yaw)
    sy = math.sin(yaw)
    return cy * dx + sy * dy, -sy * dx + cy * dy, dz


@njit(cache=True)
def _gamma_normal(p, center, axes, exps, yaw):
    """log Γ, Γ and the unit outward normal (world frame) of one surrogate.

    Returns (log_gamma, gamma_, nx, ny, nz).
    """
    d0, d1, d2 = _body_offset(p, center, yaw)
    return _gamma_normal_body(
        d0,
        d1,
        d2,
        axes[0],
        axes[1],
        axes[2],
        2.0 * max(exps[0], EXP_MIN),
        2.0 * max(exps[1], EXP_MIN),
        2.0 * max(exps[2], EXP_MIN),
        math.cos(yaw),
        math.sin(yaw),
    )


@njit(cache=True)
def gamma(p, center, axes, exps, yaw):
    """Surface function Γ of one superellipsoid surrogate (docs/method.md §4.1).

    Parameters
    ----------
    p : (3,) float, m, ENU — query point.
    center : (3,) float, m, ENU — surrogate centre P_i.
    axes : (3,) float, m — semi-axes (a, b, c) in the body frame.
    exps : (3,) float — index exponents (p, q, r); the powers are 2p, 2q, 2r.
    yaw : float, rad — body yaw about z.

    Returns
    -------
    float — Γ ≥ 0 (capped at e^700): < 1 inside, 1 on the surface, > 1 outside.
    """
    return _gamma_normal(p, center, axes, exps, yaw)[1]


@njit(cache=True)
def gamma_normal(p, center, axes, exps, yaw):
    """Γ and the unit outward normal n̂ = ∇Γ/‖∇Γ‖ (world frame, (3,)) of one surrogate."""
    lg, g, nx, ny, nz = _gamma_normal(p, center, axes, exps, yaw)
    n = np.empty(3)
    n[0] = nx
    n[1] = ny
    n[2] = nz
    return g, n


@njit(cache=True)
def _tangent(nx, ny, nz, wx, wy, theta):
    """Unit tangent t(θ) = cos θ t̂1 + sin θ t̂2 for the unit normal n̂ (docs/method.md §4.2)."""
    return _tangent_cs(nx, ny, nz, wx, wy, math.cos(theta), math.sin(theta))


@njit(cache=True)
def tangent_basis(n, u):
    """Unit tangent basis (t̂1, t̂2) at unit normal ``n`` (3,); ``u`` (3,) m/s is the flow
    used on the vertical axis (where n̂_xy = 0).  Returns two (3,) arrays."""
    t1 = np.empty(3)
    t2 = np.empty(3)
    t1[0], t1[1], t1[2] = _tangent(n[0], n[1], n[2], u[0], u[1], 0.0)
    t2[0], t2[1], t2[2] = _tangent(n[0], n[1], n[2], u[0], u[1], 0.5 * math.pi)
    return t1, t2


@njit(cache=True)
def tangent(n, u, theta):
    """Unit tangent t(θ) = cos θ t̂1 + sin θ t̂2, (3,)."""
    t = np.empty(3)
    t[0], t[1], t[2] = _tangent(n[0], n[1], n[2], u[0], u[1], theta)
    return t


@njit(cache=True)
def scheduled_coefficient(c0, d_i, d, R_i):
    """ρ_i (or σ_i) = c0·exp(1 - R_i²/(d_i d)), distances in units of R_i (in metres d_i·d ≫ 1 and the schedule would be constant; docs/method.md §4.4)."""
    prod = d_i * d
    if prod > 0.0:
        expo = max(1.0 - (R_i * R_i) / prod, SCHEDULE_EXP_MIN)
    else:
        expo = SCHEDULE_EXP_MIN
    return max(c0 * math.exp(expo), RHO_MIN)


@njit(cache=True)
def _modulated_one(p, u, target_pos, center, axes, exps, yaw, vel, rho0, sigma0, theta, out):
    """ū_i (into ``out`` (3,)) for obstacle i; returns Γ_i."""
    log_g, g, nx, ny, nz = _gamma_normal(p, center, axes, exps, yaw)
    wx = u[0] - vel[0]
    wy = u[1] - vel[1]
    wz = u[2] - vel[2]
    wn = nx * wx + ny * wy + nz * wz
    wnorm = math.sqrt(wx * wx + wy * wy + wz * wz)
    c = wn / wnorm if wnorm > 0.0 else 0.0
    s = activation(c)
    if s == 0.0 or wn == 0.0:
        out[0] = u[0]
        out[1] = u[1]
        out[2] = u[2]
        return g
    d_i = math.sqrt((p[0] - center[0]) ** 2 + (p[1] - center[1]) ** 2 + (p[2] - center[2]) ** 2)
    d = math.sqrt((p[0] - target_pos[0]) ** 2 + (p[1] - target_pos[1]) ** 2 + (p[2] - target_pos[2]) ** 2)
    R_i = (max(axes[0], AXES_MIN) * max(axes[1], AXES_MIN) * max(axes[2], AXES_MIN)) ** (1.0 / 3.0)
    rho = scheduled_coefficient(rho0, d_i, d, R_i)
    sigma = scheduled_coefficient(sigma0, d_i, d, R_i)
    f = _gain(log_g, rho)
    if wn > 0.0:
        f = min(f, 1.0)
    gt = _gain(log_g, sigma)
    tx, ty, tz = _tangent(nx, ny, nz, wx, wy, theta)
    kn = s * wn * f
    kt = s * wn * gt
    out[0] = vel[0] + wx - kn * nx + kt * tx
    out[1] = vel[1] + wy - kn * ny + kt * ty
    out[2] = vel[2] + wz - kn * nz + kt * tz
    return g


@njit(cache=True)
def modulated_velocity(p, u, target_pos, centers, axes, exps, yaw, velocities, coeffs, active):
    """IFDS modulated velocity ū at P (docs/method.md §4.3-4.6).

    Parameters
    ----------
    p : (3,) float, m, ENU — UAV position P.
    u : (3,) float, m/s, ENU — original fluid (LGVF velocity) at P.
    target_pos : (3,) float, m, ENU — (predicted) target position, gives d in the schedule.
    centers : (K, 3) float, m, ENU — surrogate centres P_i (predicted, for moving ones).
    axes : (K, 3) float, m — semi-axes (a, b, c).
    exps : (K, 3) float — exponents (p, q, r).
    yaw : (K,) float, rad — surrogate yaw.
    velocities : (K, 3) float, m/s, ENU — obstacle velocities v_i (0 if static).
    coeffs : (K, 3) float — (ρ0, σ0, θ [rad]) per obstacle.
    active : (K,) bool — inactive obstacles are ignored.

    Returns
    -------
    (3,) float, m/s, ENU — ū; equal to ``u`` when no obstacle is active.
    """
    K = centers.shape[0]
    ubar = np.zeros(3)
    n_active = 0
    for i in range(K):
        if active[i]:
            n_active += 1
    if n_active == 0:
        ubar[0] = u[0]
        ubar[1] = u[1]
        ubar[2] = u[2]
        return ubar
    per = np.empty((K, 3))
    gammas = np.empty(K)
    omega = np.empty(K)
    for i in range(K):
        if active[i]:
            gammas[i] = _modulated_one(
                p,
                u,
                target_pos,
                centers[i],
                axes[i],
                exps[i],
                yaw[i],
                velocities[i],
                coeffs[i, 0],
                coeffs[i, 1],
                coeffs[i, 2],
                per[i],
            )
        else:
            gammas[i] = np.inf
    obstacle_weights(gammas, active, omega)
    for i in range(K):
        if omega[i] != 0.0:
            ubar[0] += omega[i] * per[i, 0]
            ubar[1] += omega[i] * per[i, 1]
            ubar[2] += omega[i] * per[i, 2]
    return ubar
