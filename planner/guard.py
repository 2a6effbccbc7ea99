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
   under its turn, climb and altitude limits (:func:`flowtrack.planner.rollout.vehicle_step`, the
   optimiser's own vehicle model);
2. if the rollout stays outside every active surrogate, follow the flow (no intervention);
   when no surrogate is within reach of the look-ahead at all, no rollout is flown;
3. otherwise try escape manoeuvres: a full-rate turn to the left or right for τ seconds
   (τ from ``ESCAPE_T90``), then the flow again for the rest of the horizon.  The shortest
   τ whose rollout is clear wins; of its two sides the one turned last time if it is clear
   (hysteresis), else the one with the larger margin;
4. if nothing is clear, the candidate with the largest minimum margin wins.

The margin of a rollout is min over its points and the active obstacles of
a_i log Γ_i / (2 max(p, q, r)_i), a_i the smallest semi-axis: ≈ a log(r/a) ≈ r − a metres for
a point at radius r of a surrogate of size a; > 0 outside, 0 on the surface, < 0 inside.  A
rollout is *clear* when its margin exceeds −GRAZE_FRACTION × the safety margin: grazing the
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
from dataclasses import dataclass

import numpy as np
from numba import njit

from flowtrack.planner.ifds import _gamma_normal, modulated_velocity
from flowtrack.planner.lgvf import lgvf_kernel
from flowtrack.planner.rollout import vehicle_step
from flowtrack.planner.types import EscapeTurn, Fluid, UavLimits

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


@njit(cache=True)
def _margin(p, centers, axes, exps, yaw, active):
    """min_i a_i log Γ_i / (2 max exponent_i) over the active obstacles (+inf if none), m;
    a_i the smallest semi-axis."""
    m = np.inf
    for i in range(centers.shape[0]):
        if not active[i]:
            continue
        lg = _gamma_normal(p, centers[i], axes[i], exps[i], yaw[i])[0]
        e = 2.0 * max(exps[i, 0], max(exps[i, 1], exps[i, 2]))
        v = lg / e * min(axes[i, 0], min(axes[i, 1], axes[i, 2]))
        if v < m:
            m = v
    return m


@njit(cache=True)
def rollout_margin(p0, course0, climb0, turn_sign, turn_steps, n_steps, dt, V0, dpsi_max,
                   gam_climb, gam_dive, h_min, h_max, fluid, tpos, tvel, r_d, h_star, H_s,
                   tan_gc, orbit_sign, centers0, axes, exps, yaw, vel, coeffs, active,
                   centers, u):
    """Minimum margin along one rollout (see the module docstring).

    Parameters
    ----------
    p0 : (3,) m ENU; course0, climb0 : rad — the UAV now.
    turn_sign : +1 (left, course increasing), -1 (right) or 0; turn_steps : steps of full-rate
        turn before the flow is followed.
    n_steps, dt : rollout length and step (s); V0 : m/s; dpsi_max : rad per step;
    gam_climb, gam_dive : rad (> 0); h_min, h_max : m.
    fluid : FLUID_SINK or FLUID_LGVF; tpos, tvel : (≥ n_steps + 1, 3) predicted target (or the
        goal in row 0 for the sink); r_d, h_star, H_s, tan_gc, orbit_sign : LGVF parameters.
    centers0, axes, exps, yaw, vel, coeffs, active : the obstacles now (centres move as c + v t).
    centers (K, 3), u (3,) : scratch.

    Returns
    -------
    float — the minimum margin over rows 1..n_steps (> 0: the rollout stays outside).
    """
    K = centers0.shape[0]
    p = p0.copy()
    psi = course0
    gmm = climb0
    step = V0 * dt
    worst = np.inf
    for i in range(K):
        for k in range(3):
            centers[i, k] = centers0[i, k]
    for j in range(n_steps):
        # centers holds the obstacles at t_j = j·dt here, and at t_(j+1) after the step.
        if fluid == FLUID_SINK:
            g0 = tpos[0, 0] - p[0]
            g1 = tpos[0, 1] - p[1]
            g2 = tpos[0, 2] - p[2]
            dist = math.sqrt(g0 * g0 + g1 * g1 + g2 * g2)
            if dist < step:
                break  # reached the goal
            u[0] = V0 * g0 / dist
            u[1] = V0 * g1 / dist
            u[2] = V0 * g2 / dist
            tp = tpos[0]
        else:
            ux, uy, uz = lgvf_kernel(p[0], p[1], p[2], tpos[j, 0], tpos[j, 1], tpos[j, 2],
                                     tvel[j, 0], tvel[j, 1], tvel[j, 2], r_d, h_star, H_s,
                                     tan_gc, V0, orbit_sign)
            u[0] = ux
            u[1] = uy
            u[2] = uz
            tp = tpos[j]
        ub = modulated_velocity(p, u, tp, centers, axes, exps, yaw, vel, coeffs, active)
        psi, gmm = vehicle_step(p, psi, gmm, ub, turn_sign if j < turn_steps else 0.0, V0,
                                dpsi_max, gam_climb, gam_dive, h_min, h_max, step)
        t1 = (j + 1) * dt
        for i in range(K):
            for k in range(3):
                centers[i, k] = centers0[i, k] + vel[i, k] * t1
        m = _margin(p, centers, axes, exps, yaw, active)
        if m < worst:
            worst = m
    return worst


@njit(cache=True)
def guard_choose(p0, course0, climb0, prev_sign, n_steps, dt, V0, dpsi_max, gam_climb,
                 gam_dive, h_min, h_max, fluid, tpos, tvel, r_d, h_star, H_s, tan_gc,
                 orbit_sign, centers0, axes, exps, yaw, vel, coeffs, active, escape_steps,
                 tolerance_m):
    """Pick follow-the-flow or an escape turn (module docstring, steps 1-4).

    ``prev_sign`` is the side of the last escape (0 if none); ``escape_steps`` (E,) int are the
    turn lengths tried, in steps of ``dt``; a rollout is clear when its margin exceeds
    −``tolerance_m`` (m).  Other arguments as in :func:`rollout_margin`.

    Returns
    -------
    (sign, turn_steps, flow_margin, chosen_margin) — sign 0 means follow the flow.
    """
    K = centers0.shape[0]
    # Nothing can be reached within the horizon: no rollout needed.  A surrogate lies within
    # the box of its semi-axes, so its surface is at least ‖P − P_i‖ − ‖(a, b, c)‖ away.
    reach = V0 * dt * (n_steps + 1)
    near = False
    for i in range(K):
        if not active[i]:
            continue
        dx = p0[0] - centers0[i, 0]
        dy = p0[1] - centers0[i, 1]
        dz = p0[2] - centers0[i, 2]
        size = math.sqrt(axes[i, 0] ** 2 + axes[i, 1] ** 2 + axes[i, 2] ** 2)
        drift = math.sqrt(vel[i, 0] ** 2 + vel[i, 1] ** 2 + vel[i, 2] ** 2) * dt * n_steps
        if math.sqrt(dx * dx + dy * dy + dz * dz) - size - drift <= reach:
            near = True
            break
    if not near:
        return 0, 0, np.inf, np.inf
    centers = np.empty((K, 3))
    u = np.empty(3)
    flow = rollout_margin(p0, course0, climb0, 0.0, 0, n_steps, dt, V0, dpsi_max, gam_climb,
                          gam_dive, h_min, h_max, fluid, tpos, tvel, r_d, h_star, H_s, tan_gc,
                          orbit_sign, centers0, axes, exps, yaw, vel, coeffs, active, centers, u)
    if flow > -tolerance_m:
        return 0, 0, flow, flow
    best_sign = 0
    best_steps = 0
    best = flow
    first = 1.0 if prev_sign >= 0 else -1.0
    for k in range(escape_steps.shape[0]):
        n_turn = min(escape_steps[k], n_steps)
        m_first = rollout_margin(p0, course0, climb0, first, n_turn, n_steps, dt, V0, dpsi_max,
                                 gam_climb, gam_dive, h_min, h_max, fluid, tpos, tvel, r_d,
                                 h_star, H_s, tan_gc, orbit_sign, centers0, axes, exps, yaw, vel,
                                 coeffs, active, centers, u)
        m_other = rollout_margin(p0, course0, climb0, -first, n_turn, n_steps, dt, V0, dpsi_max,
                                 gam_climb, gam_dive, h_min, h_max, fluid, tpos, tvel, r_d,
                                 h_star, H_s, tan_gc, orbit_sign, centers0, axes, exps, yaw, vel,
                                 coeffs, active, centers, u)
        # Hysteresis against left-right chatter: after an escape, its side wins whenever it is
        # clear; otherwise (or with no previous escape) the larger margin wins.
        if prev_sign != 0 and m_first > -tolerance_m:
            s, m = first, m_first
        elif m_first >= m_other:
            s, m = first, m_first
        else:
            s, m = -first, m_other
        if m > best:
            best, best_sign, best_steps = m, int(s), n_turn
        if m > -tolerance_m:
            break  # shortest clear escape
    return best_sign, best_steps, flow, best


@dataclass(frozen=True, slots=True)
class GuardDecision:
    """One cycle's guard decision: ``turn`` a full-rate escape turn or follow the flow;
    ``flow_margin`` and ``margin`` the rollout margins of the flow and of the chosen manoeuvre
    (see the module docstring)."""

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
        self.prev_sign = 0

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
            self.check(p, 0.0, 0.0, fluid, rows, rows, (100.0, 50.0, 40.0, 0.2, 1.0), pack, coeffs,
                       active)
        self.prev_sign = prev

    def check(self, position_m, course_rad: float, climb_rad: float, fluid: Fluid,
              tpos: np.ndarray, tvel: np.ndarray, lgvf: tuple[float, float, float, float, float],
              pack, coeffs: np.ndarray, active: np.ndarray) -> GuardDecision:
        """Decide this cycle.  ``tpos``/``tvel`` (n_steps + 1, 3) predicted target at
        t_j = j·dt (``dt`` = :data:`STEP_S`), or the goal in row 0 for ``Fluid.SINK``;
        ``lgvf`` = (r_d, h*, H_s, tan γ_c, orbit sign); ``pack`` the obstacle surrogates now."""
        lim = self.limits
        r_d, h_star, H_s, tan_gc, orbit_sign = lgvf
        sign, _, flow, best = guard_choose(
            np.asarray(position_m, float), float(course_rad), float(climb_rad), self.prev_sign,
            self.n_steps, self.dt, float(lim.speed_mps), self.dpsi_max, float(lim.max_climb_rad),
            float(lim.max_dive_rad), float(lim.min_altitude_m), float(lim.max_altitude_m), int(fluid),
            tpos, tvel, float(r_d), float(h_star), float(H_s), float(tan_gc), float(orbit_sign),
            pack.centers, pack.axes, pack.exps, pack.yaw, pack.velocities, coeffs,
            np.ascontiguousarray(active, dtype=np.bool_), self.escape_steps, self.tolerance_m)
        if sign != 0:
            self.prev_sign = int(sign)
        return GuardDecision(EscapeTurn(int(sign)), float(flow), float(best))
