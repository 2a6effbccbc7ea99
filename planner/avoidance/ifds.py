"""Interfered Fluid Dynamical System (IFDS): numba kernels for obstacle avoidance.

The kernels modulate the *original fluid* u (the LGVF velocity, docs/method.md §3) so that the
flow cannot enter any obstacle surrogate Γ_i < 1 (docs/method.md §4).  All kernels are
``@njit(cache=True)`` scalar/array functions without Python objects, so the receding-horizon
optimiser can call them inside jitted rollout loops.  Obstacles come as an :class:`~flowtrack.planner.types.ObstacleSet`
(flowtrack.planner.avoidance.obstacles); index i runs over obstacles.

Symbols (docs/method.md §4)
----------------------
=============  ==================  =====  ==============================================
symbol         code                unit   meaning
=============  ==================  =====  ==============================================
P              ``p``               m      UAV position (3,), ENU
u              ``u``               m/s    original fluid (LGVF velocity) at P (3,), ENU
P_T            ``target_pos``      m      (predicted) target position, for d (§4.4)
P_i            ``centers[i]``      m      surrogate centre (ENU); the base centre for
                                          cylinder, cone and box surrogates
a, b, c        ``axes[i]``         m      surrogate semi-axes (body frame, §4.1)
p, q, r        ``exps[i]``         –      index exponents; Γ uses the powers 2p, 2q, 2r
ψ_i            ``yaw[i]``          rad    surrogate yaw about z (CCW, ENU); body = R(-ψ)(P-P_i)
v_i            ``velocities[i]``   m/s    obstacle velocity (§4.6), zero if static
ρ0, σ0, θ      ``coeffs[i]``       –,–,rad reaction coefficients (§4.4, §4.2)
Γ_i            ``gamma_``          –      Σ |d_k/a_k|^(2p_k) (§4.1); <1 inside, =1 on, >1 out
n̂_i            ``n``               –      unit outward normal ∇Γ/‖∇Γ‖ (§4.2)
t̂1, t̂2         ``t1``, ``t2``      –      unit tangent basis: t̂1 ∝ [n_y, -n_x, 0],
                                          t̂2 = n̂ × t̂1 ∝ [n_x n_z, n_y n_z, -(n_x²+n_y²)]
t(θ)           ``t``               –      cos θ t̂1 + sin θ t̂2 (normalised form, §4.2)
d_i, d         ``d_i``, ``d``      m      ‖P - P_i‖ and ‖P - P_T‖
R_i            ``R_i``             m      (a b c)^(1/3), the obstacle's length scale
ρ_i, σ_i       ``rho``, ``sigma``  –      ρ0 exp(1 - R_i²/(d_i d)), same for σ (§4.4)
w_i            ``w``               m/s    relative fluid u - v_i (§4.7)
c_i            ``c``               –      n̂·w/‖w‖, cosine between normal and relative flow
s(c)           ``s``               –      smooth activation, see below
ω_i, ω̃_i       ``omega``           –      obstacle weights and their normalisation (§4.5)
ū              return value        m/s    modulated velocity
=============  ==================  =====  ==============================================

Design choices (the method leaves them open; docs/method.md §4 marks them as ours)
-------------------------------------------------------------------
* **Modulated relative flow** (§4.6).  For obstacle i, with w = u - v_i::

      ū_i = v_i + w - s(c) (n̂·w) f̃ n̂ + s(c) (n̂·w) g t(θ),
      f = Γ^(-1/ρ),  g = Γ^(-1/σ)   (both capped at GAIN_MAX inside the obstacle)

  which is M_i w + v_i of §4.3 with M_i blended towards I by s.  ``ū = Σ ω̃_i ū_i``.
* **Smooth activation with exact impenetrability** (a hard switch M = I for outward flow kinks the field where the flow is tangent to a surface).  A tanh blend
  s = ½(1 - tanh(k c)) is below 1 for inward flow and then leaves an inward residual
  (1 - s)(n̂·w) on the surface.  Here s is a C^∞ smooth step that is *exactly 1 for all
  inward flow* (c ≤ 0), falls smoothly to exactly 0 at c = ACTIVATION_WIDTH, and is 0 beyond:
  s(c) = 1 - β(c/δ), β(x) = e^(-1/x) / (e^(-1/x) + e^(-1/(1-x))).  On Γ_i = 1 the normal
  part of ū_i - v_i is then exactly 0 for inward flow and (1 - s)(n̂·w) ≥ 0 for outward flow.
  The field is C^∞ outside the obstacle (f ≤ 1 there).  Inside (f > 1) the normal gain for
  outward flow is min(f, 1) (``f̃``) so that outward flow is never turned inward.
* **Schedule units** (§4.4).  In metres d_i·d ≫ 1 and exp(1 - 1/(d_i d)) ≡ e.  Here the
  distances are measured in units of the obstacle's own length scale R_i:
  ρ_i = ρ0 exp(1 - R_i²/(d_i d)), clipped below at ρ0 e^(SCHEDULE_EXP_MIN) and at RHO_MIN.
  So ρ_i ≈ e·ρ0 while the target is far from the obstacle (several R_i), and the reaction
  relaxes (towards ρ0 and below) only when the target is within a few R_i of it, which is the
  paper's intent "relax near the destination" in natural units.
* **Weights** (§4.5; robust where surfaces meet or overlap).  x_i = max(Γ_i - 1, 0) and ω_i = Π_{j≠i} x_j/(x_i + x_j) (full
  product).  This is the ε → 0 limit of Γ̃ = max(Γ, 1 + ε): if some x_i = 0 (on or inside a
  surface) those obstacles share the weight equally and the others get 0, so on a single
  surface its own ū_i is used exactly (impenetrability survives the weighting).  Every factor
  lies in [0, 1] and the nearest obstacle's weight is ≥ 2^-(K-1): no 0/0, no overflow.
* **Γ and normal** from :mod:`flowtrack.planner.avoidance.gamma`: products for the integer
  powers of every flowtrack surrogate, the logarithmic form (which cannot overflow) otherwise.
* **Tangent on the vertical axis** (there n̂_x = n̂_y = 0 and t̂1 would be 0/0).  If ‖n̂_xy‖ < AXIS_EPS, t̂1 is the horizontal
  unit vector ∝ [w_y, -w_x, 0] (perpendicular to the horizontal relative flow), or [0, -1, 0]
  if the flow is vertical too; it is then orthogonalised against n̂.
* **Deflection sign** (§4.2).  For inward flow the tangential term pushes along -t(θ):
  θ = 0 goes round horizontally (approaching a sphere along +x it turns towards -y),
  θ = +π/2 goes over, θ = -π/2 under, θ = π round the other side.
* At the exact centre of an obstacle (∇Γ = 0) the normal falls back to +z.

**One formula.**  :func:`modulated_one_at` is ū_i, written once from the scalar helpers below
(``inline="always"``: no call is left in a compiled loop).  The flight
(:func:`modulated_velocity`), the course-rate feed-forward, the turn guard and the optimiser's
rollouts, one particle at a time or in stages over the particles
(flowtrack.planner.optimize.staged), all evaluate these helpers in the same order: the
planner predicts exactly the velocity the UAV flies (tests/planner/test_flight_prediction.py).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from flowtrack.planner.avoidance.gamma import LOG_CLIP, gamma_normal_lazy
from flowtrack.planner.avoidance.obstacles import unpack_obstacles
from flowtrack.planner.types import ObstacleAt

# Largest gain Γ^(-1/ρ) inside an obstacle: bounds ‖ū‖ ≲ (2 + 2·GAIN_MAX)‖u‖ deep inside while
# still pushing out strongly (f = 1 on the surface, so impenetrability is untouched).
GAIN_MAX = 100.0
# Floors on ρ, σ: ρ0 → 0 would divide log Γ by zero.
RHO_MIN = 1e-6
# Lowest schedule exponent 1 - R²/(d_i d): keeps ρ_i ≥ ρ0·e^-3 when d_i·d → 0.
SCHEDULE_EXP_MIN = -3.0
# Width δ in c = n̂·ŵ over which the activation falls from 1 (tangent flow) to 0.
ACTIVATION_WIDTH = 0.2
# ‖n̂_xy‖ below which the horizontal tangent t̂1 is taken from the flow instead (on the axis it is 0/0).
AXIS_EPS = 1e-9
# log(GAIN_MAX), the gain's exponent cap.
_LOG_GAIN_MAX = math.log(GAIN_MAX)


@njit(cache=True, inline="always")
def _smooth_psi(x):
    return math.exp(-1.0 / x) if x > 0.0 else 0.0


@njit(cache=True)
def activation(c):
    """Smooth activation s(c), c = n̂·ŵ: exactly 1 for c ≤ 0, exactly 0 for c ≥ δ, C^∞."""
    x = c / ACTIVATION_WIDTH
    if x <= 0.0:
        return 1.0
    if x >= 1.0:
        return 0.0
    a = _smooth_psi(x)
    b = _smooth_psi(1.0 - x)
    return b / (a + b)


@njit(cache=True, inline="always")
def relative_flow(u, v, n):
    """w = u − v_i, n̂·w and c = n̂·w/‖w‖ (0 for w = 0) for the fluid u, the obstacle's velocity
    v_i and the unit normal n̂ (3-tuples).  Returns (wx, wy, wz, wn, c)."""
    wx = u[0] - v[0]
    wy = u[1] - v[1]
    wz = u[2] - v[2]
    wn = n[0] * wx + n[1] * wy + n[2] * wz
    wnorm = math.sqrt(wx * wx + wy * wy + wz * wz)
    c = wn / wnorm if wnorm > 0.0 else 0.0
    return wx, wy, wz, wn, c


@njit(cache=True, inline="always")
def distance(a, b):
    """‖a − b‖ of two 3-tuples (m)."""
    return math.sqrt((a[0] - b[0]) ** 2 + (a[1] - b[1]) ** 2 + (a[2] - b[2]) ** 2)


@njit(cache=True, inline="always")
def schedule_exponent(d_i, d, R_i):
    """1 − R_i²/(d_i d), floored at SCHEDULE_EXP_MIN (docs/method.md §4.4; distances in units of
    the obstacle's length scale R_i, see the module docstring)."""
    prod = d_i * d
    if prod > 0.0:
        return max(1.0 - (R_i * R_i) / prod, SCHEDULE_EXP_MIN)
    return SCHEDULE_EXP_MIN


@njit(cache=True)
def _gain(log_gamma, rho):
    """Γ^(-1/ρ), capped at GAIN_MAX (inside) and underflowing harmlessly to 0 (far away)."""
    if log_gamma == -np.inf:
        return GAIN_MAX
    x = -log_gamma / rho
    if not (x == x):  # NaN from inf/inf: treat as the surface value
        x = 0.0
    x = min(max(x, -LOG_CLIP), _LOG_GAIN_MAX)
    return math.exp(x)


@njit(cache=True, inline="always")
def gains(log_gamma, expo, rho0, sigma0, wn):
    """The normal and tangential gains (f̃, g) of one obstacle: ρ_i = ρ0 e^expo, σ_i likewise
    (floored at RHO_MIN), f = Γ^(-1/ρ_i) capped at 1 for outward flow (wn > 0), g = Γ^(-1/σ_i)."""
    sched = math.exp(expo)
    rho = max(rho0 * sched, RHO_MIN)
    sigma = max(sigma0 * sched, RHO_MIN)
    f = _gain(log_gamma, rho)
    if wn > 0.0:
        f = min(f, 1.0)
    return f, _gain(log_gamma, sigma)


@njit(cache=True, inline="always")
def tangent_from(t1x, t1y, t1z, n, ct, st):
    """t(θ) = cos θ t̂1 + sin θ t̂2 with t̂2 = n̂ × t̂1, for the unit horizontal tangent t̂1 and the
    unit normal ``n`` (3-tuple); ct, st = cos θ, sin θ."""
    nx, ny, nz = n
    t2x = ny * t1z - nz * t1y
    t2y = nz * t1x - nx * t1z
    t2z = nx * t1y - ny * t1x
    return ct * t1x + st * t2x, ct * t1y + st * t2y, ct * t1z + st * t2z


@njit(cache=True, inline="always")
def _tangent_cs(nx, ny, nz, wx, wy, ct, st):
    """Unit tangent t(θ) for the unit normal n̂ (docs/method.md §4.2); ct, st = cos θ, sin θ."""
    nxy = math.sqrt(nx * nx + ny * ny)
    if nxy >= AXIS_EPS:
        return tangent_from(ny / nxy, -nx / nxy, 0.0, (nx, ny, nz), ct, st)
    # On the vertical axis t̂1 ∝ [n_y, -n_x, 0] is 0/0; use the horizontal direction
    # perpendicular to the horizontal relative flow (same handedness as t̂1).
    wxy = math.sqrt(wx * wx + wy * wy)
    if wxy > 0.0:
        t1x = wy / wxy
        t1y = -wx / wxy
    else:
        t1x = 0.0
        t1y = -1.0
    t1z = 0.0
    dot = t1x * nx + t1y * ny
    t1x -= dot * nx
    t1y -= dot * ny
    t1z -= dot * nz
    tn = math.sqrt(t1x * t1x + t1y * t1y + t1z * t1z)
    return tangent_from(t1x / tn, t1y / tn, t1z / tn, (nx, ny, nz), ct, st)


@njit(cache=True, inline="always")
def modulated(v, w, kn, kt, n, t):
    """ū_i = v_i + w − kn n̂ + kt t(θ) (3-tuples; kn = s (n̂·w) f̃, kt = s (n̂·w) g)."""
    return (
        v[0] + w[0] - kn * n[0] + kt * t[0],
        v[1] + w[1] - kn * n[1] + kt * t[1],
        v[2] + w[2] - kn * n[2] + kt * t[2],
    )


@njit(cache=True)
def modulated_one_at(p, u, tp, ob, k):
    """ū_i of the surrogate ``ob`` (:class:`ObstacleAt`) for the UAV at ``p`` with the original
    fluid ``u`` and the target at ``tp`` (3-tuples, m, m/s, m ENU); ``k`` = (ρ0, σ0, cos θ,
    sin θ).  Returns (Γ_i, ūx, ūy, ūz): the one IFDS formula of flowtrack (module docstring)."""
    lg, g, nx, ny, nz = gamma_normal_lazy(p[0], p[1], p[2], ob)
    n = (nx, ny, nz)
    v = (ob.vx, ob.vy, ob.vz)
    wx, wy, wz, wn, c = relative_flow(u, v, n)
    s = activation(c)
    if s == 0.0 or wn == 0.0:
        return g, u[0], u[1], u[2]
    if lg != lg:
        lg = math.log(g)
    expo = schedule_exponent(distance(p, (ob.cx, ob.cy, ob.cz)), distance(p, tp), ob.R)
    f, gt = gains(lg, expo, k[0], k[1], wn)
    t = _tangent_cs(nx, ny, nz, wx, wy, k[2], k[3])
    bx, by, bz = modulated(v, (wx, wy, wz), s * wn * f, s * wn * gt, n, t)
    return g, bx, by, bz


@njit(cache=True)
def obstacle_weights(gammas, active, out):
    """Normalised weights ω̃_i (docs/method.md §4.5) into ``out`` (K,); inactive get 0.

    ``gammas`` (K,) Γ_i, ``active`` (K,) bool.  See the module docstring for the ε → 0 form.
    """
    K = gammas.shape[0]
    n_zero = 0
    n_active = 0
    for i in range(K):
        out[i] = 0.0
        if active[i]:
            n_active += 1
            if gammas[i] <= 1.0:
                n_zero += 1
    if n_active == 0:
        return
    if n_zero > 0:
        for i in range(K):
            if active[i] and gammas[i] <= 1.0:
                out[i] = 1.0 / n_zero
        return
    total = 0.0
    for i in range(K):
        if not active[i]:
            continue
        xi = gammas[i] - 1.0
        w = 1.0
        for j in range(K):
            if j == i or not active[j]:
                continue
            xj = gammas[j] - 1.0
            w *= xj / (xi + xj)
        out[i] = w
        total += w
    for i in range(K):
        out[i] /= total


@njit(cache=True, inline="always")
def modulate_point(p, u, tp, centers, obs, coef, scratch):
    """ū at ``p`` over all obstacles of ``obs`` (ObstacleSet) centred at ``centers`` (K, 3):
    :func:`modulated_one_at` of each active one, blended by :func:`obstacle_weights` in obstacle
    order.  ``coef`` = (ρ0, σ0, cos θ, sin θ), (K,) arrays; ``scratch`` = (per (K, 3), gam (K,),
    omega (K,)).  Returns (ūx, ūy, ūz); u itself when no obstacle is active."""
    rho0, sigma0, ct, st = coef
    per, gam, omega = scratch
    active = obs.active
    K = centers.shape[0]
    n_active = 0
    for i in range(K):
        if active[i]:
            n_active += 1
            ob = ObstacleAt(
                centers[i, 0],
                centers[i, 1],
                centers[i, 2],
                obs.cos_yaw[i],
                obs.sin_yaw[i],
                obs.axes[i, 0],
                obs.axes[i, 1],
                obs.axes[i, 2],
                obs.ipow[i, 0],
                obs.ipow[i, 1],
                obs.ipow[i, 2],
                obs.powers[i, 0],
                obs.powers[i, 1],
                obs.powers[i, 2],
                obs.R[i],
                obs.vel[i, 0],
                obs.vel[i, 1],
                obs.vel[i, 2],
            )
            g, ox, oy, oz = modulated_one_at(p, u, tp, ob, (rho0[i], sigma0[i], ct[i], st[i]))
            gam[i] = g
            per[i, 0] = ox
            per[i, 1] = oy
            per[i, 2] = oz
        else:
            gam[i] = np.inf
    if n_active == 0:
        return u[0], u[1], u[2]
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


@njit(cache=True, inline="always")
def coefficient_columns(coeffs):
    """(ρ0, σ0, cos θ, sin θ) (K,) arrays of a (K, 3) (ρ0, σ0, θ) table."""
    K = coeffs.shape[0]
    rho0 = np.empty(K)
    sigma0 = np.empty(K)
    ct = np.empty(K)
    st = np.empty(K)
    for i in range(K):
        rho0[i] = coeffs[i, 0]
        sigma0[i] = coeffs[i, 1]
        ct[i] = math.cos(coeffs[i, 2])
        st[i] = math.sin(coeffs[i, 2])
    return rho0, sigma0, ct, st


@njit(cache=True)
def modulated_velocity(p, u, tp, vecs, ipow, scal, active, coeffs):
    """IFDS modulated velocity ū at P (docs/method.md §4.3-4.6): what the UAV flies.

    Parameters
    ----------
    p : (3,) float, m, ENU — UAV position P.
    u : (3,) float, m/s, ENU — original fluid (LGVF velocity) at P.
    tp : (3,) float, m, ENU — (predicted) target position, gives d in the schedule.
    vecs, ipow, scal : the obstacles as :class:`~flowtrack.planner.avoidance.obstacles.PackedObstacles`
        arrays (centres predicted, for moving ones).
    active : (K,) bool — inactive obstacles are ignored.
    coeffs : (K, 3) float — (ρ0, σ0, θ [rad]) per obstacle.

    Returns
    -------
    (3,) float, m/s, ENU — ū; equal to ``u`` when no obstacle is active.
    """
    obs = unpack_obstacles(vecs, ipow, scal, active)
    K = vecs.shape[1]
    scratch = (np.empty((K, 3)), np.empty(K), np.empty(K))
    out = np.empty(3)
    out[0], out[1], out[2] = modulate_point(
        (p[0], p[1], p[2]),
        (u[0], u[1], u[2]),
        (tp[0], tp[1], tp[2]),
        vecs[0],
        obs,
        coefficient_columns(coeffs),
        scratch,
    )
    return out
