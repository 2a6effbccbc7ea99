"""Turn-feasibility guard: keep a turn-limited UAV out of the IFDS surrogates (docs/method.md §6.7).

The IFDS flow is impenetrable (no streamline enters Γ_i < 1), but a fixed-wing UAV is not a
fluid particle: it turns at most ω_max and climbs at most γ_c.  Where the flow bends faster
than that (a small obstacle met late, a box edge, the near-stagnation region on the upstream
face where the fixed tangent t(θ) pushes against the flow's own lean) the UAV overruns the
streamline and can cut into the surrogate and through the safety margin.  Measured on the
seeded Monte Carlo of ``tests/test_ifds.py`` (point-mass 20 m/s, 30° bank, fixed (2, 2, 0)):
8 of 800 fields collide with the flow alone; with an unlimited turn rate only 1 does.

The guard is a predictive check in the spirit of the receding-horizon optimiser, but it never
changes the coefficients:

1. every planner cycle, roll the UAV out for the look-ahead (``HORIZON_T90``) along the flow
   under its turn, climb and altitude limits (:func:`flowtrack.planner.optimize.rollout.vehicle_step`, the
   optimiser's own vehicle model);
2. if the rollout stays outside every active surrogate, follow the flow (no intervention);
   when no surrogate is within reach of the look-ahead at all, no rollout is flown;
3. otherwise try escape manoeuvres: a full-rate turn to the left or right for τ seconds
   (τ from ``ESCAPE_T90``), then the flow again for the rest of the horizon.  The shortest
   τ whose rollout is clear wins; of its two sides the one turned last time if it is clear
   (hysteresis), else the one with the larger margin;
4. if nothing is clear, the candidate with the largest minimum margin wins.

The margin of a rollout is min over its points and the active obstacles of a lower bound of
the signed Euclidean distance to surrogate i (metres, > 0 outside, 0 on the surface, < 0
inside), for every shape: in the body frame (centre c = 0, yaw removed) with powers
e_k = 2p_k ≥ 1 the set K = {Γ ≤ 1} is convex.  Let μ be its gauge at P, the λ with
Γ(P/λ) = 1 (one monotone 1-D equation in log λ, Newton; μ = Γ^(1/e) for one power), S = P/μ
the surface point on the ray from the centre, g a subgradient of Γ at S (∇Γ; 0 in a
coordinate where S_k = 0) and n̂ = g/‖g‖.  Then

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

A rollout is *clear* when its margin exceeds −GRAZE_FRACTION × the safety margin: grazing the
inflated surrogate by less than a quarter of the margin that inflated it is not a threat (the
vehicle model of the rollout is not the vehicle), and treating it as one made the guard escape
needlessly (tower-and-dome with fixed coefficients: a 0.4 m graze of the surrogate set off an
escape and a 40 s excursion from the circle).

Original fluid of the rollout
-----------------------------
``FLUID_LGVF`` (the planner): the LGVF of docs/method.md §3 towards the predicted target rows
``tpos[j]``, ``tvel[j]`` (t_j = j·dt).  ``FLUID_SINK`` (the classic IFDS setting, used by the
Monte Carlo test): u = V0 (P_goal − P)/‖P_goal − P‖ with the goal in ``tpos[0]``.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
from numba import njit

from flowtrack.planner.avoidance.ifds_fast import modulate_point_arrays, obstacle_set
from flowtrack.planner.optimize.packed import PackedObstacles, unpack_obstacles
from flowtrack.planner.guidance.lgvf import lgvf_kernel
from flowtrack.planner.optimize.rollout import vehicle_step
from flowtrack.planner.types import EscapeTurn, Fluid, LgvfParams, StepLimits, UavLimits

# The kernels compare plain ints (numba freezes module globals): the values of flowtrack.planner.types.Fluid.
FLUID_SINK = int(Fluid.SINK)
FLUID_LGVF = int(Fluid.LGVF)

# Times are in units of T90 = (π/2)/ω_max, the time a full-rate turn takes to swing the course
# by 90° (5.5 s at 20 m/s and 30° bank).  Look-ahead: 1.5 T90 (8.3 s, 167 m there), longer
# than the 90° swing itself, so a threat is seen while a turn away is still possible.
HORIZON_T90 = 1.5
# Escape turns tried, in T90: full-rate turn for this long, then the flow again.
ESCAPE_T90 = (0.2, 0.4, 0.6, 0.8, 1.1)
# Rollout step, s (4 m at 20 m/s: well inside a 10 m safety margin).
STEP_S = 0.2
# A rollout grazing a surrogate by less than this fraction of the safety margin is clear.
GRAZE_FRACTION = 0.25

_TURNS = {int(t): t for t in EscapeTurn}  # the kernel's sign → EscapeTurn, without Enum lookup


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
    :func:`_margin`).  No transcendental call."""
    q = max(abs(d0) / a0, max(abs(d1) / a1, abs(d2) / a2))
    if q <= 1.0:
        return -math.inf
    return (q - 1.0) / math.sqrt(1.0 / (a0 * a0) + 1.0 / (a1 * a1) + 1.0 / (a2 * a2))


@njit(cache=True)
def _margin(x, y, z, centers, obs, below=np.inf):
    """min(``below``, min over the active obstacles of :func:`surface_margin`) (+inf if none),
    m; obstacle i centred at ``centers[i]``.

    An obstacle whose margin cannot be below the minimum so far is not solved for: with the
    powers raised to ≥ 1 the set lies in the box |d_k| ≤ a_k, so its gauge is μ ≥ q =
    max_k |d_k|/a_k, and it contains the cross-polytope Σ |d_k|/a_k ≤ 1, so n̂·S ≥ r_× =
    1/√(Σ a_k⁻²); for q > 1 the margin (μ − 1) n̂·S ≥ (q − 1) r_× (module docstring).  This
    changes no result (the minimum of the rest is the same minimum) and saves the Newton solve
    for every obstacle that is clearly farther than the nearest one."""
    return _margin_of(x, y, z, centers, obs.active, obs.axes, obs.powers, obs.cos_yaw,
                      obs.sin_yaw, below)


@njit(cache=True)
def _margin_of(x, y, z, centers, active, axes, pw, cos_yaw, sin_yaw, below, cut=np.inf):
    """:func:`_margin` on the obstacle arrays themselves (the rollout's loop)."""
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


class GuardScratch(NamedTuple):
    """Per-call scratch of the guard kernels for K obstacles: centres at t_j (K, 3), the
    coefficients split as (K,) columns (ρ0, σ0, cos θ, sin θ), and ū_i, Γ_i, ω̃_i."""

    centers: np.ndarray
    rho0: np.ndarray
    sigma0: np.ndarray
    ct: np.ndarray
    st: np.ndarray
    per: np.ndarray
    gam: np.ndarray
    omega: np.ndarray


def guard_scratch(coeffs: np.ndarray) -> GuardScratch:
    """Scratch for the (K, 3) coefficients (ρ0, σ0, θ)."""
    coeffs = np.asarray(coeffs, float).reshape(-1, 3)
    K = coeffs.shape[0]
    return GuardScratch(np.zeros((K, 3)), np.ascontiguousarray(coeffs[:, 0]),
                        np.ascontiguousarray(coeffs[:, 1]), np.cos(coeffs[:, 2]),
                        np.sin(coeffs[:, 2]), np.zeros((K, 3)), np.zeros(K), np.zeros(K))


@njit(cache=True)
def rollout_margin(p0, course0, climb0, turn_sign, turn_steps, n_steps, fluid, tpos, tvel, lim,
                   lgvf, obs, s, cut=np.inf):
    """Minimum margin along one rollout (see the module docstring).

    Parameters
    ----------
    p0 : (3,) m ENU; course0, climb0 : rad — the UAV now.
    turn_sign : +1 (left, course increasing), -1 (right) or 0; turn_steps : steps of full-rate
        turn before the flow is followed.
    n_steps : rollout length; lim : StepLimits (the step is lim.dt s).
    fluid : FLUID_SINK or FLUID_LGVF; tpos, tvel : (≥ n_steps + 1, 3) predicted target (or the
        goal in row 0 for the sink); lgvf : LgvfParams.
    obs : ObstacleSet, the obstacles now (centres move as c + v t); s : GuardScratch.
    cut : m; where an obstacle's floor (:func:`margin_floor`) at a point is above both the
        minimum so far and ``cut``, its margin is not solved for (default +inf: never).

    Returns
    -------
    float — the minimum margin over rows 1..n_steps (> 0: the rollout stays outside), exactly
    when it is at most ``cut``; above ``cut``, a lower bound of it that is above ``cut`` (the
    least floor of the obstacles skipped, if below the rest).  So a test ``margin > cut`` is
    the same decision either way.
    """
    K = obs.centers.shape[0]
    x = p0[0]
    y = p0[1]
    z = p0[2]
    psi = course0
    gmm = climb0
    V0 = lim.V0
    dt = lim.dt
    step = V0 * dt
    worst = np.inf
    # Every array read once here: a named tuple handed to a call inside the loop costs a
    # reference count per array per step (docs/method.md §6.7).
    c0 = obs.centers
    vel = obs.vel
    active = obs.active
    axes = obs.axes
    ipow = obs.ipow
    powers = obs.powers
    cos_yaw = obs.cos_yaw
    sin_yaw = obs.sin_yaw
    R = obs.R
    centers = s.centers
    rho0 = s.rho0
    sigma0 = s.sigma0
    ct = s.ct
    st = s.st
    per = s.per
    gam = s.gam
    omega = s.omega
    for i in range(K):
        for k in range(3):
            centers[i, k] = c0[i, k]
    for j in range(n_steps):
        # centers holds the obstacles at t_j = j·dt here, and at t_(j+1) after the step.
        if fluid == FLUID_SINK:
            g0 = tpos[0, 0] - x
            g1 = tpos[0, 1] - y
            g2 = tpos[0, 2] - z
            dist = math.sqrt(g0 * g0 + g1 * g1 + g2 * g2)
            if dist < step:
                break  # reached the goal
            ux = V0 * g0 / dist
            uy = V0 * g1 / dist
            uz = V0 * g2 / dist
            r = 0
        else:
            ux, uy, uz = lgvf_kernel(x, y, z, tpos[j, 0], tpos[j, 1], tpos[j, 2],
                                     tvel[j, 0], tvel[j, 1], tvel[j, 2], lgvf.r_d, lgvf.h_star,
                                     lgvf.H_s, lgvf.tan_gc, V0, lgvf.orbit_sign, lgvf.mode)
            r = j
        bx, by, bz = modulate_point_arrays(x, y, z, ux, uy, uz, tpos[r, 0], tpos[r, 1],
                                           tpos[r, 2], centers, active, cos_yaw, sin_yaw, axes,
                                           ipow, powers, R, vel, rho0, sigma0, ct, st, per, gam,
                                           omega)
        x, y, z, psi, gmm = vehicle_step(x, y, z, psi, gmm, bx, by, bz,
                                         turn_sign if j < turn_steps else 0.0, lim)
        t1 = (j + 1) * dt
        for i in range(K):
            for k in range(3):
                centers[i, k] = c0[i, k] + vel[i, k] * t1
        worst = _margin_of(x, y, z, centers, active, axes, powers, cos_yaw, sin_yaw, worst, cut)
    return worst


@njit(cache=True)
def _any_within_reach(p0, n_steps, lim, obs):
    """Whether any active surrogate may be met by a rollout of n_steps from p0.

    A surrogate lies within the box of its semi-axes (|d_k| ≤ a_k in its body frame, for any
    exponents), so its surface is at least the distance from P to that box away: the
    rollout covers at most V0·dt·(n_steps + 1) and an obstacle drifts at most ‖v‖·dt·n_steps.
    The box is tighter than the sphere ‖(a, b, c)‖ around it for the tall towers and blocks
    of a town, so fewer cycles fly a rollout that cannot meet anything (the decision, follow
    the flow, is the same either way).
    """
    dt = lim.dt
    reach = lim.V0 * dt * (n_steps + 1)
    c0 = obs.centers
    axes = obs.axes
    vel = obs.vel
    for i in range(c0.shape[0]):
        if not obs.active[i]:
            continue
        dx = p0[0] - c0[i, 0]
        dy = p0[1] - c0[i, 1]
        cy = obs.cos_yaw[i]
        sy = obs.sin_yaw[i]
        q0 = max(abs(cy * dx + sy * dy) - axes[i, 0], 0.0)
        q1 = max(abs(-sy * dx + cy * dy) - axes[i, 1], 0.0)
        q2 = max(abs(p0[2] - c0[i, 2]) - axes[i, 2], 0.0)
        drift = math.sqrt(vel[i, 0] ** 2 + vel[i, 1] ** 2 + vel[i, 2] ** 2) * dt * n_steps
        # The rounding of the rotation is far below the metre-scale slack of this bound.
        if math.sqrt(q0 * q0 + q1 * q1 + q2 * q2) - drift <= reach:
            return True
    return False


@njit(cache=True)
def guard_choose(p0, course0, climb0, prev_sign, n_steps, fluid, tpos, tvel, lim, lgvf, obs, s,
                 escape_steps, tolerance_m):
    """Pick follow-the-flow or an escape turn (module docstring, steps 1-4).

    ``prev_sign`` is the side of the last escape (0 if none); ``escape_steps`` (E,) int are the
    turn lengths tried, in steps of ``lim.dt``; a rollout is clear when its margin exceeds
    −``tolerance_m`` (m).  Other arguments as in :func:`rollout_margin`.

    Returns
    -------
    (sign, turn_steps, flow_margin, chosen_margin) — sign 0 means follow the flow; a clear
    flow's margin is a lower bound above −``tolerance_m`` (:func:`rollout_margin` with that cut),
    every other margin exact.
    """
    if not _any_within_reach(p0, n_steps, lim, obs):
        return 0, 0, np.inf, np.inf
    # The flow's rollout needs only its decision unless it fails (then its margin is exact):
    # no gauge solve where the floor already clears the tolerance.  The escapes' margins are
    # compared with each other, so they are exact.
    flow = rollout_margin(p0, course0, climb0, 0.0, 0, n_steps, fluid, tpos, tvel, lim, lgvf, obs,
                          s, -tolerance_m)
    if flow > -tolerance_m:
        return 0, 0, flow, flow
    best_sign = 0
    best_steps = 0
    best = flow
    first = 1.0 if prev_sign >= 0 else -1.0
    for k in range(escape_steps.shape[0]):
        n_turn = min(escape_steps[k], n_steps)
        m_first = rollout_margin(p0, course0, climb0, first, n_turn, n_steps, fluid, tpos, tvel,
                                 lim, lgvf, obs, s)
        m_other = rollout_margin(p0, course0, climb0, -first, n_turn, n_steps, fluid, tpos, tvel,
                                 lim, lgvf, obs, s)
        # Hysteresis against left-right chatter: after an escape, its side wins whenever it is
        # clear; otherwise (or with no previous escape) the larger margin wins.
        if prev_sign != 0 and m_first > -tolerance_m:
            s_, m = first, m_first
        elif m_first >= m_other:
            s_, m = first, m_first
        else:
            s_, m = -first, m_other
        if m > best:
            best, best_sign, best_steps = m, int(s_), n_turn
        if m > -tolerance_m:
            break  # shortest clear escape
    return best_sign, best_steps, flow, best


@njit(cache=True)
def guard_choose_packed(cycle, tpos, tvel, params, ovecs, oipow, oscal, oactive, coeffs, s3, s1,
                        escape_steps):
    """:func:`guard_choose` on packed arguments (plain arrays cross a kernel call ≈ 20× faster
    than named tuples, flowtrack.planner.optimize.packed): ``cycle`` (GUARD_CYCLE,) this cycle's
    scalars in the order of GUARD_CYCLE; ``params`` (13,) the StepLimits then the LgvfParams
    fields; the obstacles as PackedObstacles arrays; ``coeffs`` (K, 3) (ρ0, σ0, θ); scratch
    ``s3`` (2, K, 3) and ``s1`` (6, K)."""
    p = params
    lim = StepLimits(p[0], p[1], p[2], p[3], p[4], p[5], p[6])
    lgvf = LgvfParams(p[7], p[8], p[9], p[10], p[11], int(p[12]))
    obs = unpack_obstacles(ovecs, oipow, oscal, oactive)
    for i in range(coeffs.shape[0]):
        s1[0, i] = coeffs[i, 0]
        s1[1, i] = coeffs[i, 1]
        s1[2, i] = math.cos(coeffs[i, 2])
        s1[3, i] = math.sin(coeffs[i, 2])
    s = GuardScratch(s3[0], s1[0], s1[1], s1[2], s1[3], s3[1], s1[4], s1[5])
    return guard_choose(cycle[0:3], cycle[3], cycle[4], int(cycle[5]), int(cycle[6]),
                        int(cycle[7]), tpos, tvel, lim, lgvf, obs, s, escape_steps, cycle[8])


GUARD_CYCLE = ("x", "y", "z", "course", "climb", "prev_sign", "n_steps", "fluid", "tolerance_m")
"""The per-cycle scalars of :func:`guard_choose_packed`, in order (one float array)."""


class GuardJob:
    """One cycle's guard problem but for the coefficients (:meth:`TurnGuard.prepare`): the
    arguments of :func:`guard_choose_packed` as ``head`` (before ``coeffs``) and ``tail``
    (after).  A kernel that runs the guard beside other work (flowtrack.planner.optimize.pso_kernel.
    evaluate_beside_guard) writes (sign, turn steps, flow margin, chosen margin) into
    ``result`` and sets ``key`` to the bytes of the coefficients it used."""

    __slots__ = ("head", "tail", "result", "key")

    def __init__(self, head: tuple, tail: tuple):
        self.head = head
        self.tail = tail
        self.result = np.zeros(4)
        self.key: bytes | None = None


@dataclass(frozen=True, slots=True)
class GuardDecision:
    """One cycle's guard decision: ``turn`` a full-rate escape turn or follow the flow;
    ``flow_margin`` and ``margin`` the rollout margins of the flow and of the chosen manoeuvre
    (see the module docstring; when the flow is clear, a lower bound of its margin that clears
    the tolerance, :func:`guard_choose`)."""

    turn: EscapeTurn
    flow_margin: float
    margin: float


class TurnGuard:
    """The guard of one UAV (keeps the side of its last escape, for hysteresis).

    Parameters
    ----------
    limits : the UAV's envelope (speed, turn rate from the bank limit, climb, altitude band).
    safety_margin_m : the margin the surrogates were inflated by; rollouts that graze them by
        less than GRAZE_FRACTION of it count as clear.
    """

    def __init__(self, limits: UavLimits, safety_margin_m: float = 0.0):
        self.limits = limits
        self.tolerance_m = GRAZE_FRACTION * float(safety_margin_m)
        self.dt = STEP_S
        t90 = 0.5 * math.pi / limits.max_turn_rate_rad_s
        self.n_steps = max(1, int(round(HORIZON_T90 * t90 / STEP_S)))
        self.escape_steps = np.array([max(1, int(round(f * t90 / STEP_S))) for f in ESCAPE_T90],
                                     dtype=np.int64)
        self.dpsi_max = limits.max_turn_rate_rad_s * STEP_S
        self.step_limits = StepLimits(float(limits.speed_mps), STEP_S, float(self.dpsi_max),
                                      float(limits.max_climb_rad), float(limits.max_dive_rad),
                                      float(limits.min_altitude_m), float(limits.max_altitude_m))
        self.prev_sign = 0
        self.seconds = 0.0  # wall time inside prepare() and decide() (flowtrack bench: guard_us_per_cycle)
        self.decisions = 0  # decide() calls
        self.beside = 0  # of them, taken from a kernel that ran the guard beside other work
        self._static_key = None
        self._static: PackedObstacles | None = None
        self._params = np.zeros(13)
        self._params[:7] = self.step_limits
        self._vecs: np.ndarray | None = None
        self._scratch: tuple[np.ndarray, np.ndarray] | None = None

    def warm_up_job(self, pack) -> GuardJob | None:
        """A job of the kind :meth:`warm_up` decides (for another kernel's warm-up; the guard's
        state is kept), or None without obstacles."""
        if pack.size == 0:
            return None
        p = np.asarray(pack.centers[0], float) + np.array([0.0, 0.0, float(pack.axes[0, 2])]) * 1.5
        rows = np.zeros((self.n_steps + 1, 3))
        seconds = self.seconds
        job = self.prepare(p, 0.0, 0.0, Fluid.LGVF, rows, rows, (100.0, 50.0, 40.0, 0.2, 1.0, 0),
                           pack, np.ones(pack.size, dtype=np.bool_))
        self.seconds = seconds
        return job

    def warm_up(self, pack, coeffs: np.ndarray) -> None:
        """Compile (or load from numba's cache) the kernels now, so no cycle pays for it: one
        decision next to the first obstacle, for both fluids."""
        if pack.size == 0:
            return
        p = np.asarray(pack.centers[0], float) + np.array([0.0, 0.0, float(pack.axes[0, 2])]) * 1.5
        rows = np.zeros((self.n_steps + 1, 3))
        active = np.ones(pack.size, dtype=np.bool_)
        prev = self.prev_sign
        for fluid in Fluid:
            self.check(p, 0.0, 0.0, fluid, rows, rows, (100.0, 50.0, 40.0, 0.2, 1.0, 0), pack, coeffs,
                       active)
        self.prev_sign = prev
        self.seconds = 0.0
        self.decisions = 0
        self.beside = 0

    def prepare(self, position_m, course_rad: float, climb_rad: float, fluid: Fluid,
                tpos: np.ndarray, tvel: np.ndarray,
                lgvf: tuple[float, float, float, float, float, int], pack,
                active: np.ndarray) -> GuardJob:
        """This cycle's problem, all but the coefficients (arguments as in :meth:`check`)."""
        t0 = time.perf_counter()
        if self._static_key is not pack.axes:
            st = PackedObstacles.of(obstacle_set(pack.centers, pack.axes, pack.exps, pack.yaw,
                                                 pack.velocities))
            K = st.size
            # The kernel's own copy of the arrays: the static rows once, the centres and
            # velocities written in place each cycle (no allocation per cycle).
            self._static = st
            self._vecs = st.vecs.copy()
            self._scratch = (np.zeros((2, K, 3)), np.zeros((6, K)))
            self._static_key = pack.axes
        st = self._static
        vecs = self._vecs
        vecs[0] = pack.centers
        vecs[3] = pack.velocities
        self._params[7:] = lgvf
        s3, s1 = self._scratch
        p = position_m
        cycle = np.array((p[0], p[1], p[2], course_rad, climb_rad, self.prev_sign, self.n_steps,
                          int(fluid), self.tolerance_m), float)
        job = GuardJob((cycle, tpos, tvel, self._params, vecs, st.ipow, st.scal,
                        np.ascontiguousarray(active, dtype=np.bool_)),
                       (s3, s1, self.escape_steps))
        self.seconds += time.perf_counter() - t0
        return job

    def decide(self, job: GuardJob, coeffs: np.ndarray) -> GuardDecision:
        """The decision of ``job`` for the (K, 3) coefficients ``coeffs``: the result a kernel
        already computed beside other work when it was for these coefficients, else the
        guard's kernel now."""
        t0 = time.perf_counter()
        coeffs = np.ascontiguousarray(coeffs, float)
        if job.key is not None and job.key == coeffs.tobytes():
            r = job.result
            sign, flow, best = int(r[0]), float(r[2]), float(r[3])
            self.beside += 1
        else:
            sign, _, flow, best = guard_choose_packed(*job.head, coeffs, *job.tail)
        if sign != 0:
            self.prev_sign = int(sign)
        self.decisions += 1
        self.seconds += time.perf_counter() - t0
        return GuardDecision(_TURNS[sign], float(flow), float(best))

    def check(self, position_m, course_rad: float, climb_rad: float, fluid: Fluid,
              tpos: np.ndarray, tvel: np.ndarray, lgvf: tuple[float, float, float, float, float, int],
              pack, coeffs: np.ndarray, active: np.ndarray) -> GuardDecision:
        """Decide this cycle.  ``tpos``/``tvel`` (n_steps + 1, 3) predicted target at
        t_j = j·dt (``dt`` = :data:`STEP_S`), or the goal in row 0 for ``Fluid.SINK``;
        ``lgvf`` = (r_d, h*, H_s, tan γ_c, orbit sign, LgvfMode.code); ``pack`` the obstacle
        surrogates now."""
        return self.decide(self.prepare(position_m, course_rad, climb_rad, fluid, tpos, tvel,
                                        lgvf, pack, active), coeffs)
