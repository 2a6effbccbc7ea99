"""The turn guard's kernels: the rollouts along the flow and the escape decision (docs/method.md §6.7).

The decision rule is :mod:`flowtrack.planner.avoidance.guard`'s (module docstring, steps 1-4);
the margin of a point :mod:`flowtrack.planner.avoidance.margin`'s.  A kernel takes the cycle's
scalars as one :class:`GuardCycle`; Python calls :func:`guard_choose_packed`, whose arrays
follow the NamedTuples' field order (:data:`GUARD_CYCLE`, :data:`GUARD_PARAMS`).

Original fluid of the rollout
-----------------------------
``FLUID_LGVF`` (the planner): the LGVF of docs/method.md §3 towards the predicted target rows
``tpos[j]``, ``tvel[j]`` (t_j = j·dt).  ``FLUID_SINK`` (the classic IFDS setting, used by the
Monte Carlo test): u = V0 (P_goal − P)/‖P_goal − P‖ with the goal in ``tpos[0]``.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numba import njit

from flowtrack.planner.avoidance.guard_lag import lagged_turn
from flowtrack.planner.avoidance.ifds import modulate_point
from flowtrack.planner.avoidance.margin import margin_of_arrays
from flowtrack.planner.guidance.lgvf import lgvf_field, lgvf_kernel
from flowtrack.planner.optimize.packed import unpack_obstacles
from flowtrack.planner.optimize.rollout import vehicle_step
from flowtrack.planner.types import Fluid, LgvfParams, StepLimits

# The kernels compare plain ints (numba freezes module globals): the values of flowtrack.planner.types.Fluid.
FLUID_SINK = int(Fluid.SINK)
FLUID_LGVF = int(Fluid.LGVF)


class GuardCycle(NamedTuple):
    """One cycle's scalars of the guard: the UAV at (``x``, ``y``, ``z``) m ENU on ``course``,
    ``climb`` rad; ``prev_sign`` the side of the last escape (+1 left, -1 right, 0 none);
    ``n_steps`` the rollout's length; ``fluid`` FLUID_SINK or FLUID_LGVF; a rollout is clear
    when its margin exceeds −``tolerance_m`` (m); ``turn_rate`` the UAV's course rate now
    (rad/s, CCW +) and ``turn_accel`` the most the rollout's course rate changes per second
    (rad/s², :mod:`flowtrack.planner.avoidance.guard_lag`; +inf: the point-mass rollout)."""

    x: float
    y: float
    z: float
    course: float
    climb: float
    prev_sign: int
    n_steps: int
    fluid: int
    tolerance_m: float
    turn_rate: float
    turn_accel: float

    @classmethod
    def of(
        cls,
        position_m,
        course_rad,
        climb_rad,
        prev_sign,
        n_steps,
        fluid,
        tolerance_m,
        turn_rate=0.0,
        turn_accel=math.inf,
    ) -> GuardCycle:
        """A cycle with each field of the type the kernels are compiled for (without a turn rate
        and its ramp: the point-mass rollout)."""
        return cls(
            float(position_m[0]),
            float(position_m[1]),
            float(position_m[2]),
            float(course_rad),
            float(climb_rad),
            int(prev_sign),
            int(n_steps),
            int(fluid),
            float(tolerance_m),
            float(turn_rate),
            float(turn_accel),
        )


GUARD_CYCLE = GuardCycle._fields
"""The per-cycle scalars of :func:`guard_choose_packed`, in order (one float array)."""

GUARD_PARAMS = StepLimits._fields + LgvfParams._fields
"""The ``params`` array of :func:`guard_choose_packed`: the StepLimits, then the LgvfParams."""

LIMITS_SLICE = slice(0, len(StepLimits._fields))
"""Where the StepLimits lie in a GUARD_PARAMS array."""

LGVF_SLICE = slice(len(StepLimits._fields), len(GUARD_PARAMS))
"""Where the LgvfParams lie in a GUARD_PARAMS array."""

# Index records: each field holds its own offset in the packed array (numba freezes them).
_CYCLE = GuardCycle(*range(len(GUARD_CYCLE)))
_LIM = StepLimits(*range(LIMITS_SLICE.start, LIMITS_SLICE.stop))
_LGVF = LgvfParams(*range(LGVF_SLICE.start, LGVF_SLICE.stop))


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
    return GuardScratch(
        np.zeros((K, 3)),
        np.ascontiguousarray(coeffs[:, 0]),
        np.ascontiguousarray(coeffs[:, 1]),
        np.cos(coeffs[:, 2]),
        np.sin(coeffs[:, 2]),
        np.zeros((K, 3)),
        np.zeros(K),
        np.zeros(K),
    )


@njit(cache=True)
def rollout_margin(cycle, turn_sign, turn_steps, tpos, tvel, lim, lgvf, obs, s, cut=np.inf):
    """Minimum margin along one rollout (see the module docstring).

    Parameters
    ----------
    cycle : GuardCycle — the UAV now (position, course, climb), ``n_steps`` and ``fluid``.
    turn_sign : +1 (left, course increasing), -1 (right) or 0; turn_steps : steps of full-rate
        turn before the flow is followed.
    tpos, tvel : (≥ n_steps + 1, 3) predicted target (or the goal in row 0 for the sink).
    lim : StepLimits (the step is lim.dt s); lgvf : LgvfParams.
    obs : ObstacleSet, the obstacles now (centres move as c + v t); s : GuardScratch.
    cut : m; where an obstacle's floor (margin.margin_floor) at a point is above both the
        minimum so far and ``cut``, its margin is not solved for (default +inf: never).

    Returns
    -------
    float — the minimum margin over rows 1..n_steps (> 0: the rollout stays outside), exactly
    when it is at most ``cut``; above ``cut``, a lower bound of it that is above ``cut`` (the
    least floor of the obstacles skipped, if below the rest).  So a test ``margin > cut`` is
    the same decision either way.
    """
    K = obs.centers.shape[0]
    x = cycle.x
    y = cycle.y
    z = cycle.z
    psi = cycle.course
    gmm = cycle.climb
    n_steps = cycle.n_steps
    fluid = cycle.fluid
    V0 = lim.V0
    dt = lim.dt
    step = V0 * dt
    field = lgvf_field(lgvf, V0)
    worst = np.inf
    rate = cycle.turn_rate
    accel = cycle.turn_accel
    lagged = accel < np.inf  # else the point-mass step of §6.4, untouched
    # Every array read once here: a named tuple handed to a call inside the loop costs a
    # reference count per array per step (docs/method.md §6.7).
    c0 = obs.centers
    vel = obs.vel
    active = obs.active
    axes = obs.axes
    powers = obs.powers
    cos_yaw = obs.cos_yaw
    sin_yaw = obs.sin_yaw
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
            ux, uy, uz = lgvf_kernel(
                x, y, z, (tpos[j, 0], tpos[j, 1], tpos[j, 2], tvel[j, 0], tvel[j, 1], tvel[j, 2]), field
            )
            r = j
        bx, by, bz = modulate_point(
            (x, y, z),
            (ux, uy, uz),
            (tpos[r, 0], tpos[r, 1], tpos[r, 2]),
            centers,
            obs,
            (rho0, sigma0, ct, st),
            (per, gam, omega),
        )
        turn = turn_sign if j < turn_steps else 0.0
        if lagged:
            turn, rate = lagged_turn(psi, bx, by, bz, turn, rate, accel, lim)
        x, y, z, psi, gmm = vehicle_step(x, y, z, psi, gmm, bx, by, bz, turn, lim)
        t1 = (j + 1) * dt
        for i in range(K):
            for k in range(3):
                centers[i, k] = c0[i, k] + vel[i, k] * t1
        worst = margin_of_arrays(x, y, z, centers, active, axes, powers, cos_yaw, sin_yaw, worst, cut)
    return worst


@njit(cache=True)
def _any_within_reach(cycle, lim, obs):
    """Whether any active surrogate may be met by a rollout of ``cycle.n_steps`` from the UAV.

    A surrogate lies within the box of its semi-axes (|d_k| ≤ a_k in its body frame, for any
    exponents), so its surface is at least the distance from P to that box away: the
    rollout covers at most V0·dt·(n_steps + 1) and an obstacle drifts at most ‖v‖·dt·n_steps.
    The box is tighter than the sphere ‖(a, b, c)‖ around it for the tall towers and blocks
    of a town, so fewer cycles fly a rollout that cannot meet anything (the decision, follow
    the flow, is the same either way).
    """
    n_steps = cycle.n_steps
    dt = lim.dt
    reach = lim.V0 * dt * (n_steps + 1)
    c0 = obs.centers
    axes = obs.axes
    vel = obs.vel
    for i in range(c0.shape[0]):
        if not obs.active[i]:
            continue
        dx = cycle.x - c0[i, 0]
        dy = cycle.y - c0[i, 1]
        cy = obs.cos_yaw[i]
        sy = obs.sin_yaw[i]
        q0 = max(abs(cy * dx + sy * dy) - axes[i, 0], 0.0)
        q1 = max(abs(-sy * dx + cy * dy) - axes[i, 1], 0.0)
        q2 = max(abs(cycle.z - c0[i, 2]) - axes[i, 2], 0.0)
        drift = math.sqrt(vel[i, 0] ** 2 + vel[i, 1] ** 2 + vel[i, 2] ** 2) * dt * n_steps
        # The rounding of the rotation is far below the metre-scale slack of this bound.
        if math.sqrt(q0 * q0 + q1 * q1 + q2 * q2) - drift <= reach:
            return True
    return False


@njit(cache=True)
def guard_choose(cycle, tpos, tvel, lim, lgvf, obs, s, escape_steps):
    """Pick follow-the-flow or an escape turn (flowtrack.planner.avoidance.guard, steps 1-4).

    ``cycle`` a GuardCycle; ``escape_steps`` (E,) int are the turn lengths tried, in steps of
    ``lim.dt``.  Other arguments as in :func:`rollout_margin`.

    Returns
    -------
    (sign, turn_steps, flow_margin, chosen_margin) — sign 0 means follow the flow; a clear
    flow's margin is a lower bound above −``cycle.tolerance_m`` (:func:`rollout_margin` with
    that cut), every other margin exact.
    """
    if not _any_within_reach(cycle, lim, obs):
        return 0, 0, np.inf, np.inf
    tolerance_m = cycle.tolerance_m
    prev_sign = cycle.prev_sign
    n_steps = cycle.n_steps
    # The flow's rollout needs only its decision unless it fails (then its margin is exact):
    # no gauge solve where the floor already clears the tolerance.  The escapes' margins are
    # compared with each other, so they are exact.
    flow = rollout_margin(cycle, 0.0, np.int64(0), tpos, tvel, lim, lgvf, obs, s, -tolerance_m)
    if flow > -tolerance_m:
        return 0, 0, flow, flow
    best_sign = 0
    best_steps = 0
    best = flow
    first = 1.0 if prev_sign >= 0 else -1.0
    for k in range(escape_steps.shape[0]):
        n_turn = min(escape_steps[k], n_steps)
        m_first = rollout_margin(cycle, first, n_turn, tpos, tvel, lim, lgvf, obs, s, np.inf)
        m_other = rollout_margin(cycle, -first, n_turn, tpos, tvel, lim, lgvf, obs, s, np.inf)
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
def guard_choose_packed(cycle, tpos, tvel, params, ovecs, oipow, oscal, oactive, coeffs, s3, s1, escape_steps):
    """:func:`guard_choose` on packed arguments (plain arrays cross a kernel call ≈ 20× faster
    than named tuples, flowtrack.planner.optimize.packed): ``cycle`` (GUARD_CYCLE,) this cycle's
    scalars in the order of GUARD_CYCLE; ``params`` (GUARD_PARAMS,) the StepLimits then the
    LgvfParams fields; the obstacles as PackedObstacles arrays; ``coeffs`` (K, 3) (ρ0, σ0, θ);
    scratch ``s3`` (2, K, 3) and ``s1`` (6, K)."""
    cyc, lim, lgvf = _unpack_guard(cycle, params)
    obs = unpack_obstacles(ovecs, oipow, oscal, oactive)
    for i in range(coeffs.shape[0]):
        s1[0, i] = coeffs[i, 0]
        s1[1, i] = coeffs[i, 1]
        s1[2, i] = math.cos(coeffs[i, 2])
        s1[3, i] = math.sin(coeffs[i, 2])
    s = GuardScratch(s3[0], s1[0], s1[1], s1[2], s1[3], s3[1], s1[4], s1[5])
    return guard_choose(cyc, tpos, tvel, lim, lgvf, obs, s, escape_steps)


@njit(cache=True, inline="always")
def _unpack_guard(cycle, params):
    """(GuardCycle, StepLimits, LgvfParams) of the packed ``cycle`` and ``params`` arrays."""
    p = params
    lim = StepLimits(
        p[_LIM.V0], p[_LIM.dt], p[_LIM.dpsi_max], p[_LIM.gam_climb], p[_LIM.gam_dive], p[_LIM.h_min], p[_LIM.h_max]
    )
    lgvf = LgvfParams(
        p[_LGVF.r_d], p[_LGVF.h_star], p[_LGVF.H_s], p[_LGVF.tan_gc], p[_LGVF.orbit_sign], int(p[_LGVF.mode])
    )
    c = cycle
    cyc = GuardCycle(
        c[_CYCLE.x],
        c[_CYCLE.y],
        c[_CYCLE.z],
        c[_CYCLE.course],
        c[_CYCLE.climb],
        int(c[_CYCLE.prev_sign]),
        int(c[_CYCLE.n_steps]),
        int(c[_CYCLE.fluid]),
        c[_CYCLE.tolerance_m],
        c[_CYCLE.turn_rate],
        c[_CYCLE.turn_accel],
    )
    return cyc, lim, lgvf


@njit(cache=True)
def guard_reaches_packed(cycle, params, ovecs, oipow, oscal, oactive):
    """Whether :func:`guard_choose_packed` of these arguments flies a rollout at all: when no
    active surrogate is within reach (:func:`_any_within_reach`) it follows the flow,
    (0, 0, inf, inf), for any coefficients."""
    cyc, lim, _ = _unpack_guard(cycle, params)
    return _any_within_reach(cyc, lim, unpack_obstacles(ovecs, oipow, oscal, oactive))
