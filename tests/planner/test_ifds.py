"""Property tests of the IFDS kernels (planner/avoidance/ifds.py) and surrogates (planner/avoidance/surrogate.py).

Run ``.venv/bin/python tests/planner/test_ifds.py [SEED ...]`` for the speed bench and the Monte Carlo
report (flow alone and with the turn guard, per seed).
"""

from __future__ import annotations

import math
import time

import numpy as np
import pytest
from conftest import flown_velocity
from numba import njit

from flowtrack.planner.avoidance import ifds
from flowtrack.planner.avoidance.guard import TurnGuard
from flowtrack.planner.avoidance.guard_kernel import FLUID_SINK, GuardCycle, guard_choose, guard_scratch
from flowtrack.planner.avoidance.ifds import modulated_velocity
from flowtrack.planner.avoidance.obstacles import PackedObstacles, gamma, gamma_normal, obstacle_set
from flowtrack.planner.avoidance.surrogate import (
    Surrogate,
    pack,
    superellipsoid_surface_points,
    surrogate_from_geometry,
)
from flowtrack.planner.avoidance.velocity import modulated_velocity_py
from flowtrack.planner.types import LgvfParams, ObstacleGeometry, Shape, UavLimits
from flowtrack.sim.world.clearance import signed_distance

# Impenetrability is algebraically exact; what remains is rounding of O(10) flops on values of
# size ‖u‖ (plus Γ = 1 ± 1e-15 amplified by 1/ρ ≤ 1/(0.05 e^-3) ≈ 400).
NORMAL_TOL = 1e-9
# Γ of the surrogate on the dilated true surface: the enclosure factor carries a 1e-3 pad, so
# Γ there is ≤ (1 + 1e-3)^-2 in exact arithmetic; 1e-9 only absorbs the ray bisection.
ENCLOSURE_TOL = 1e-9
MARGIN_M = 10.0


def _geometries(rng: np.random.Generator, n: int) -> list[ObstacleGeometry]:
    """n random contract geometries, cycling through every shape."""
    out = []
    shapes = list(Shape)
    for k in range(n):
        shape = shapes[k % len(shapes)]
        anchor = tuple(rng.uniform(-200, 200, 3) * np.array([1, 1, 0.2]))
        if shape is Shape.SPHERE:
            g = ObstacleGeometry(shape, anchor, radius_m=rng.uniform(10, 120))
        elif shape is Shape.ELLIPSOID:
            g = ObstacleGeometry(
                shape, anchor, semi_axes_m=tuple(rng.uniform(10, 100, 3)), yaw_rad=rng.uniform(-math.pi, math.pi)
            )
        elif shape is Shape.CYLINDER:
            g = ObstacleGeometry(shape, anchor, radius_m=rng.uniform(10, 80), height_m=rng.uniform(30, 300))
        elif shape is Shape.CONE:
            g = ObstacleGeometry(shape, anchor, radius_m=rng.uniform(20, 150), height_m=rng.uniform(30, 300))
        elif shape is Shape.BOX:
            g = ObstacleGeometry(
                shape, anchor, size_m=tuple(rng.uniform(20, 200, 3)), yaw_rad=rng.uniform(-math.pi, math.pi)
            )
        else:
            g = ObstacleGeometry(
                shape,
                anchor,
                semi_axes_m=tuple(rng.uniform(10, 100, 3)),
                exponents=tuple(rng.uniform(1.0, 4.0, 3)),
                yaw_rad=rng.uniform(-math.pi, math.pi),
            )
        out.append(g)
    return out


def _surface_points(s: Surrogate, n: int, rng: np.random.Generator) -> np.ndarray:
    """n points (ENU) on the surrogate surface Γ = 1 (random rotation of a Fibonacci set)."""
    body = superellipsoid_surface_points(s.semi_axes_m, s.exponents, n)
    body = body[rng.permutation(n)]
    c, sn = math.cos(s.yaw_rad), math.sin(s.yaw_rad)
    rot = np.array([[c, -sn, 0.0], [sn, c, 0.0], [0.0, 0.0, 1.0]])
    return body @ rot.T + np.asarray(s.center_m)


def _random_units(rng, n):
    v = rng.normal(size=(n, 3))
    return v / np.linalg.norm(v, axis=1, keepdims=True)


def _random_coeffs(rng, k):
    return np.column_stack([rng.uniform(0.05, 3.0, k), rng.uniform(0.05, 3.0, k), rng.uniform(-math.pi, math.pi, k)])


@pytest.fixture(scope="module")
def surrogates():
    rng = np.random.default_rng(7)
    geoms = _geometries(rng, 12)
    return geoms, [surrogate_from_geometry(g, MARGIN_M) for g in geoms]


def test_no_obstacle_returns_u_unchanged():
    rng = np.random.default_rng(1)
    empty = pack([])
    for _ in range(100):
        p, u, tgt = rng.normal(size=(3, 3)) * 100
        assert np.array_equal(modulated_velocity_py(p, u, tgt, empty), u)
    sur = pack([surrogate_from_geometry(ObstacleGeometry(Shape.SPHERE, (0, 0, 0), radius_m=50), 5.0)])
    p, u = np.array([60.0, 1.0, 2.0]), np.array([-20.0, 0.0, 0.0])
    assert np.array_equal(modulated_velocity_py(p, u, p, sur, active=np.zeros(1, bool)), u)
    # Far away the modulation decays like Γ^(-1/ρ) ~ (R/r)^(2/(e ρ0)) (algebraic, not 0).
    devs = [
        np.linalg.norm(modulated_velocity_py(np.array([r, 0, 0]), u, np.zeros(3), sur) - u) for r in (1e3, 1e5, 1e7)
    ]
    assert devs[0] > devs[1] > devs[2] and devs[2] < 1e-3 * 20


def test_impenetrable_on_every_surrogate_surface(surrogates):
    """10^4 surface points over all shapes: no inward normal component, exactly zero normal
    component for inward flow (single obstacle, static)."""
    _, surs = surrogates
    rng = np.random.default_rng(11)
    n_per = 10_000 // len(surs) + 1
    total = 0
    worst = 0.0
    for s in surs:
        pk = pack([s])
        pts = _surface_points(s, n_per, rng)
        us = _random_units(rng, n_per) * rng.uniform(1.0, 40.0, (n_per, 1))
        coeffs = _random_coeffs(rng, n_per)
        tgts = rng.uniform(-500, 500, (n_per, 3))
        for p, u, c, tgt in zip(pts, us, coeffs, tgts):
            g, n = gamma_normal(p, pk.centers[0], pk.axes[0], pk.exps[0], pk.yaw[0])
            assert abs(g - 1.0) < 1e-12
            ub = flown_velocity(
                p, u, tgt, pk.centers, pk.axes, pk.exps, pk.yaw, pk.velocities, c[None, :], np.ones(1, np.bool_)
            )
            un = float(n @ ub) / np.linalg.norm(u)
            assert un >= -NORMAL_TOL, (s, p, u, c, un)
            if n @ u <= 0.0:
                assert abs(un) <= NORMAL_TOL
                worst = max(worst, abs(un))
            total += 1
    assert total >= 10_000


def test_impenetrable_with_neighbours(surrogates):
    """On one surface with other (non-overlapping there) obstacles around: still no inward
    component (their weights vanish exactly on the surface)."""
    _, surs = surrogates
    rng = np.random.default_rng(12)
    pk = pack(surs)
    K = pk.size
    for i, s in enumerate(surs):
        pts = _surface_points(s, 200, rng)
        for p in pts:
            others = [gamma(p, pk.centers[j], pk.axes[j], pk.exps[j], pk.yaw[j]) for j in range(K) if j != i]
            if min(others) <= 1.0:
                continue  # inside a neighbour: the union's surface is elsewhere
            u = _random_units(rng, 1)[0] * 20
            ub = flown_velocity(
                p,
                u,
                np.zeros(3),
                pk.centers,
                pk.axes,
                pk.exps,
                pk.yaw,
                pk.velocities,
                _random_coeffs(rng, K),
                np.ones(K, np.bool_),
            )
            _, n = gamma_normal(p, pk.centers[i], pk.axes[i], pk.exps[i], pk.yaw[i])
            assert n @ ub >= -NORMAL_TOL * 20


def test_moving_obstacle_relative_normal_velocity(surrogates):
    """Moving obstacle: on its surface the normal component of ū - v_i is 0 for inward
    relative flow and ≥ 0 otherwise (docs/method.md §4.6)."""
    _, surs = surrogates
    rng = np.random.default_rng(13)
    for s in surs:
        v = rng.normal(size=3) * 8
        pk = pack([s.moved_to(s.center_m, tuple(v))])
        for p in _surface_points(s, 300, rng):
            u = _random_units(rng, 1)[0] * 20
            c = _random_coeffs(rng, 1)
            ub = flown_velocity(
                p, u, np.zeros(3), pk.centers, pk.axes, pk.exps, pk.yaw, pk.velocities, c, np.ones(1, np.bool_)
            )
            _, n = gamma_normal(p, pk.centers[0], pk.axes[0], pk.exps[0], pk.yaw[0])
            w = u - v
            rel = float(n @ (ub - v)) / np.linalg.norm(w)
            assert rel >= -NORMAL_TOL
            if n @ w <= 0:
                assert abs(rel) <= NORMAL_TOL


@njit(cache=True)
def _count_nonfinite(P, U, T, C, A, vecs, ipow, scal):
    bad = 0
    for k in range(P.shape[0]):
        ub = modulated_velocity(P[k], U[k], T[k], vecs, ipow, scal, A[k], C[k])
        for j in range(3):
            if not np.isfinite(ub[j]):
                bad += 1
                break
    return bad


def test_no_nan_or_inf_on_degenerate_states(surrogates):
    """10^5 random states, degenerate ones included, give finite ū."""
    _, surs = surrogates
    rng = np.random.default_rng(14)
    # Overlapping obstacles: a copy of one surrogate at the same centre and one shifted.
    overl = [surs[0], surs[0], surs[0].moved_to(tuple(np.asarray(surs[0].center_m) + 5.0))]
    pk = pack(list(surs[:6]) + overl)
    K = pk.size
    N = 100_000
    kind = np.arange(N) % 10
    c0 = pk.centers[rng.integers(K, size=N)]
    P = c0 + rng.normal(size=(N, 3)) * rng.choice([1e-6, 1.0, 30.0, 300.0], (N, 1))
    P[kind == 0] = c0[kind == 0]  # at a centre
    P[kind == 1, :2] = c0[kind == 1, :2]  # on the vertical axis
    P[kind == 2, 1:] = c0[kind == 2, 1:]  # on a horizontal axis
    P[kind == 3] = rng.normal(size=(np.sum(kind == 3), 3)) * 1e8  # huge distances
    U = rng.normal(size=(N, 3)) * rng.choice([0.0, 1e-12, 20.0, 1e6], (N, 1))
    U[kind == 4, :2] = 0.0  # vertical flow
    T = rng.normal(size=(N, 3)) * 300
    T[kind == 5] = P[kind == 5]  # r = 0: target at P
    C = np.stack(
        [
            rng.choice([0.0, 1e-12, 1.0, 1e12], (N, K)),
            rng.choice([0.0, 1e-12, 1.0, 1e12], (N, K)),
            rng.uniform(-10, 10, (N, K)),
        ],
        axis=2,
    )
    A = rng.random((N, K)) < 0.8
    packed = PackedObstacles.of(obstacle_set(pk.centers, pk.axes, pk.exps, pk.yaw, pk.velocities))
    assert _count_nonfinite(P, U, T, C, A, packed.vecs, packed.ipow, packed.scal) == 0


def test_surrogate_encloses_dilated_true_shape(surrogates):
    """Γ_surrogate ≤ 1 on the true surface dilated by the margin (points found by bisection
    of the exact clearance along rays from an interior point) and on the true surface."""
    geoms, surs = surrogates
    rng = np.random.default_rng(15)
    for g, s in zip(geoms, surs):
        pk = pack([s])
        centre = np.asarray(g.anchor_m, float)
        if g.shape in (Shape.CYLINDER, Shape.CONE, Shape.BOX):
            h = g.height_m if g.shape is not Shape.BOX else g.size_m[2]
            centre = centre + np.array([0.0, 0.0, 0.25 * h])  # strictly inside
        dirs = _random_units(rng, 2000)
        lo = np.zeros(len(dirs))
        hi = np.full(len(dirs), 2000.0)
        for _ in range(42):
            mid = 0.5 * (lo + hi)
            out = signed_distance(g, centre + mid[:, None] * dirs) > MARGIN_M
            hi = np.where(out, mid, hi)
            lo = np.where(out, lo, mid)
        pts = centre + lo[:, None] * dirs
        gam = np.array([gamma(p, pk.centers[0], pk.axes[0], pk.exps[0], pk.yaw[0]) for p in pts])
        assert gam.max() <= 1.0 + ENCLOSURE_TOL, (g, s, gam.max())


def test_enclosure_factors_cover_box_corners_and_cylinder_rims():
    """Grown axes alone leave box corners and cylinder rims outside; the factor
    is 1 for a sphere and > 1.1 for boxes and cylinders."""
    sph = surrogate_from_geometry(ObstacleGeometry(Shape.SPHERE, (0, 0, 0), radius_m=50), 10)
    cyl = surrogate_from_geometry(ObstacleGeometry(Shape.CYLINDER, (0, 0, 0), radius_m=40, height_m=180), 10)
    box = surrogate_from_geometry(ObstacleGeometry(Shape.BOX, (0, 0, 0), size_m=(100, 60, 120)), 10)
    assert sph.scale == pytest.approx(1.0, abs=2e-3)
    assert 1.1 < cyl.scale < 1.3
    assert 1.15 < box.scale < 1.35


def test_deflection_directions():
    """θ = 0 goes round horizontally (towards -y for flow along +x), θ = π/2 goes over."""
    pk = pack([surrogate_from_geometry(ObstacleGeometry(Shape.SPHERE, (0, 0, 0), radius_m=50), 0)])
    p = np.array([-60.0, 0.0, 0.0])
    u = np.array([20.0, 0.0, 0.0])
    ub0 = modulated_velocity_py(p, u, np.array([500.0, 0, 0]), pk, coeffs=[1.0, 1.0, 0.0])
    ub1 = modulated_velocity_py(p, u, np.array([500.0, 0, 0]), pk, coeffs=[1.0, 1.0, 0.5 * math.pi])
    assert ub0[1] < -1.0 and abs(ub0[2]) < 1e-9
    assert ub1[2] > 1.0 and abs(ub1[1]) < 1e-9
    # No stagnation head-on with σ0 = ρ0: ‖ū‖ ≥ ‖u‖/√2 along the approach line.
    for x in np.linspace(-400, -50.0, 50):
        ub = modulated_velocity_py(np.array([x, 0, 0]), u, np.array([500.0, 0, 0]), pk)
        assert np.linalg.norm(ub) >= 20 / math.sqrt(2) - 1e-9


def test_tangent_on_vertical_axis_is_horizontal_and_perpendicular_to_flow():
    n = np.array([0.0, 0.0, 1.0])
    # private on purpose: the inlined tangent helper against its closed form
    t1 = np.array(ifds._tangent_cs(0.0, 0.0, 1.0, 3.0, 4.0, 1.0, 0.0))  # θ = 0: t̂1
    np.testing.assert_allclose(t1, [0.8, -0.6, 0.0], atol=1e-12)
    t2 = np.array(ifds._tangent_cs(0.0, 0.0, 1.0, 3.0, 4.0, 0.0, 1.0))  # θ = π/2: t̂2
    assert abs(t2 @ n) < 1e-12 and abs(np.linalg.norm(t2) - 1) < 1e-12
    t = np.array(ifds._tangent_cs(0.0, 0.0, 1.0, 0.0, 0.0, math.cos(0.3), math.sin(0.3)))
    assert np.all(np.isfinite(t)) and abs(np.linalg.norm(t) - 1) < 1e-12 and abs(t @ n) < 1e-12


def test_activation_is_exact_for_inward_flow_and_smooth():
    cs = np.linspace(-1, 1, 4001)
    s = np.array([ifds.activation(c) for c in cs])
    assert np.all(s[cs <= 0] == 1.0)
    assert np.all(s[cs >= ifds.ACTIVATION_WIDTH] == 0.0)
    assert np.all(np.diff(s) <= 0.0)
    assert np.max(np.abs(np.diff(s))) < 0.01  # no jump at this resolution (5e-4 in c)


def test_weights_are_a_partition_of_unity_and_favour_the_nearest():
    out = np.empty(4)
    act = np.ones(4, np.bool_)
    ifds.obstacle_weights(np.array([1.5, 3.0, 10.0, 1e300]), act, out)
    assert out.sum() == pytest.approx(1.0) and np.all(out >= 0) and out.argmax() == 0
    ifds.obstacle_weights(np.array([0.2, 1.0, 10.0, 2.0]), act, out)  # inside one, on another
    np.testing.assert_allclose(out, [0.5, 0.5, 0.0, 0.0])
    ifds.obstacle_weights(np.array([1.0 + 1e-300, 1.0 + 1e-300, 5, 5]), act, out)
    assert np.all(np.isfinite(out)) and out.sum() == pytest.approx(1.0)
    # The full product over j ≠ i, not only the first neighbour.
    g = np.array([2.0, 3.0, 5.0, 9.0])
    ifds.obstacle_weights(g, act, out)
    x = g - 1
    ref = np.array([np.prod([x[j] / (x[i] + x[j]) for j in range(4) if j != i]) for i in range(4)])
    np.testing.assert_allclose(out, ref / ref.sum())


# ---------------------------------------------------------------------------------------
# Seeded Monte Carlo: point-mass flights through random static obstacle fields.

MC_FIELDS = 200
MC_SPEED_MPS = 20.0
MC_DT_S = 0.05
MC_BANK_RAD = math.radians(30.0)
MC_TURN_RATE = 9.80665 * math.tan(MC_BANK_RAD) / MC_SPEED_MPS
MC_GAMMA_MAX = math.radians(15.0)
MC_COEFFS = (2.0, 2.0, 0.0)
MC_LIMITS = UavLimits(MC_SPEED_MPS, MC_BANK_RAD, MC_GAMMA_MAX, MC_GAMMA_MAX, -1e9, 1e9)
# The sink fluid takes no LGVF parameters (its goal is tpos[0]).
SINK_LGVF = LgvfParams(0.0, 0.0, 1.0, 0.0, 1.0)
# The guard decides every planner cycle (0.2 s here, 5 Hz; the scenarios plan at 10 Hz).
MC_GUARD_EVERY = 4
# Measured with these fixed coefficients, seeds 2015, 7, 11, 3 (200 fields each): the flow
# alone collides in 2, 2, 2, 2 fields (turn-rate limited overruns at box edges and near the
# upstream stagnation region; one wedge between overlapping surrogates); with the turn guard
# in 0, 0, 0, 0, the guard acting in 1-3 % of the fields.
MC_MAX_GUARD_FIELD_FRACTION = 0.1
# 1-3 of 200 fields time out (200 s) circling in a trap between close obstacles (a near-stagnation saddle).
MC_MIN_REACHED_FRACTION = 0.98


@njit(cache=True)
def _fly(start, goal, flow, n_steps, dt, speed, turn_rate, gamma_max, guard, guard_every, escape_steps, tolerance_m):
    """Point mass at constant speed following ū (turn-rate and climb limited).  Every
    ``guard_every`` steps the turn guard (flowtrack.planner.avoidance.guard, sink fluid towards ``goal``) may
    replace ū by a full-rate escape turn; ``guard_every`` = 0 flies the flow alone.  ``flow`` =
    (vecs, ipow, scal, active, coeffs): the obstacles packed (PackedObstacles) and their
    coefficients; ``guard`` = (n_steps, StepLimits, LgvfParams, ObstacleSet, GuardScratch).
    Returns the path and the number of guard decisions that were escapes."""
    vecs, ipow, scal, active, coeffs = flow
    guard_steps, guard_lim, guard_lgvf, guard_obs, guard_scratch = guard
    path = np.empty((n_steps + 1, 3))
    p = start.copy()
    d = goal - p
    psi = math.atan2(d[1], d[0])
    gam = 0.0
    u = np.empty(3)
    tpos = np.empty((1, 3))
    tpos[0] = goal
    sign = 0
    prev = 0
    n_escapes = 0
    n_done = n_steps
    step = turn_rate * dt
    for k in range(n_steps):
        path[k] = p
        d = goal - p
        dist = math.sqrt(d[0] ** 2 + d[1] ** 2 + d[2] ** 2)
        if dist < 2.0 * speed * dt:
            n_done = k
            break
        if guard_every > 0 and k % guard_every == 0:
            sign = guard_choose(
                GuardCycle(p[0], p[1], p[2], psi, gam, prev, guard_steps, FLUID_SINK, tolerance_m, 0.0, np.inf),
                tpos,
                tpos,
                guard_lim,
                guard_lgvf,
                guard_obs,
                guard_scratch,
                escape_steps,
            )[0]
            if sign != 0:
                prev = sign
                n_escapes += 1
        for j in range(3):
            u[j] = speed * d[j] / dist
        ub = modulated_velocity(p, u, goal, vecs, ipow, scal, active, coeffs)
        sp = math.sqrt(ub[0] ** 2 + ub[1] ** 2 + ub[2] ** 2)
        if sp > 1e-6 * speed:  # hold the heading when ū vanishes (as the planner does, docs/method.md §7)
            psi_d = math.atan2(ub[1], ub[0])
            gam_d = math.atan2(ub[2], math.sqrt(ub[0] ** 2 + ub[1] ** 2))
            dpsi = (psi_d - psi + math.pi) % (2.0 * math.pi) - math.pi
            gam = min(max(gam_d, -gamma_max), gamma_max)
        else:
            dpsi = 0.0
        if sign != 0:
            dpsi = sign * step
        psi += min(max(dpsi, -step), step)
        p[0] += speed * dt * math.cos(gam) * math.cos(psi)
        p[1] += speed * dt * math.cos(gam) * math.sin(psi)
        p[2] += speed * dt * math.sin(gam)
    path[n_done] = p
    return path[: n_done + 1], n_escapes


def _random_field(rng: np.random.Generator):
    """3-6 random obstacles of random shapes between a start and a goal 1.5 km apart."""
    geoms = []
    for _ in range(rng.integers(3, 7)):
        shape = list(Shape)[rng.integers(6)]
        x, y = rng.uniform(200, 1300), rng.uniform(-150, 150)
        if shape is Shape.SPHERE:
            g = ObstacleGeometry(shape, (x, y, rng.uniform(0, 100)), radius_m=rng.uniform(20, 80))
        elif shape is Shape.ELLIPSOID:
            g = ObstacleGeometry(
                shape,
                (x, y, rng.uniform(0, 100)),
                semi_axes_m=tuple(rng.uniform(20, 80, 3)),
                yaw_rad=rng.uniform(-math.pi, math.pi),
            )
        elif shape is Shape.CYLINDER:
            g = ObstacleGeometry(shape, (x, y, 0.0), radius_m=rng.uniform(15, 70), height_m=rng.uniform(80, 300))
        elif shape is Shape.CONE:
            g = ObstacleGeometry(shape, (x, y, 0.0), radius_m=rng.uniform(40, 150), height_m=rng.uniform(80, 300))
        elif shape is Shape.BOX:
            g = ObstacleGeometry(
                shape,
                (x, y, 0.0),
                size_m=tuple(rng.uniform([20, 20, 80], [120, 120, 250])),
                yaw_rad=rng.uniform(-math.pi, math.pi),
            )
        else:
            g = ObstacleGeometry(
                shape,
                (x, y, rng.uniform(0, 100)),
                semi_axes_m=tuple(rng.uniform(20, 70, 3)),
                exponents=tuple(rng.uniform(1.0, 3.0, 3)),
                yaw_rad=rng.uniform(-math.pi, math.pi),
            )
        geoms.append(g)
    start = np.array([0.0, rng.uniform(-100, 100), rng.uniform(40, 150)])
    goal = np.array([1500.0, rng.uniform(-100, 100), rng.uniform(40, 150)])
    return geoms, start, goal


def run_monte_carlo(n_fields: int = MC_FIELDS, seed: int = 2015, coeffs=MC_COEFFS, guard: bool = True):
    """Fly ``n_fields`` seeded fields (with or without the turn guard); returns per-field
    minimum clearance (m), collision flags, whether the goal was reached and the number of
    escape decisions of the guard."""
    rng = np.random.default_rng(seed)
    tg = TurnGuard(MC_LIMITS, MARGIN_M)
    clear, collisions, reached, escapes = [], [], [], []
    while len(clear) < n_fields:
        geoms, start, goal = _random_field(rng)
        surs = [surrogate_from_geometry(g, MARGIN_M) for g in geoms]
        pk = pack(surs)
        K = pk.size
        if any(
            gamma(x, pk.centers[i], pk.axes[i], pk.exps[i], pk.yaw[i]) <= 1.0 for x in (start, goal) for i in range(K)
        ):
            continue  # start or goal inside a surrogate: not a valid field
        C = np.tile(np.asarray(coeffs, float), (K, 1))
        obs = obstacle_set(pk.centers, pk.axes, pk.exps, pk.yaw, pk.velocities)
        packed = PackedObstacles.of(obs)
        path, n_esc = _fly(
            start,
            goal,
            (packed.vecs, packed.ipow, packed.scal, np.ones(K, np.bool_), C),
            4000,
            MC_DT_S,
            MC_SPEED_MPS,
            MC_TURN_RATE,
            MC_GAMMA_MAX,
            (tg.n_steps, tg.step_limits, SINK_LGVF, obs, guard_scratch(C)),
            MC_GUARD_EVERY if guard else 0,
            tg.escape_steps,
            tg.tolerance_m,
        )
        sd = np.array([signed_distance(g, path) for g in geoms])
        clear.append(sd.min())
        collisions.append(int(np.sum(sd.min(axis=0) < 0.0) > 0))
        reached.append(np.linalg.norm(path[-1] - goal) < 2.5 * MC_SPEED_MPS * MC_DT_S)
        escapes.append(n_esc)
    return np.array(clear), np.array(collisions), np.array(reached), np.array(escapes)


@pytest.mark.slow
def test_monte_carlo_point_mass_collisions():
    """Zero collisions over 200 random static fields with fixed coefficients, the guard on;
    the flow does the avoiding (the guard acts in few fields) and the goal is reached."""
    clear, collisions, reached, escapes = run_monte_carlo()
    assert len(clear) == MC_FIELDS
    assert collisions.sum() == 0, f"collisions in {collisions.sum()} fields; min clearance {clear.min():.2f} m"
    assert (escapes > 0).mean() <= MC_MAX_GUARD_FIELD_FRACTION, (escapes > 0).mean()
    assert reached.mean() >= MC_MIN_REACHED_FRACTION, reached.mean()


def bench():
    """µs per modulated_velocity call with 5 obstacles, from Python and inside a jitted loop."""
    rng = np.random.default_rng(3)
    geoms = _geometries(rng, 5)
    pk = pack([surrogate_from_geometry(g, MARGIN_M) for g in geoms])
    coeffs = np.tile([1.0, 1.0, 0.0], (5, 1))
    act = np.ones(5, np.bool_)
    p = np.array([10.0, 20.0, 60.0])
    u = np.array([20.0, 0.0, 0.0])
    tgt = np.array([800.0, 0, 0])
    packed = PackedObstacles.of(obstacle_set(pk.centers, pk.axes, pk.exps, pk.yaw, pk.velocities))
    vecs, ipow, scal = packed.vecs, packed.ipow, packed.scal
    modulated_velocity(p, u, tgt, vecs, ipow, scal, act, coeffs)
    n = 200_000
    t = time.perf_counter()
    for _ in range(n):
        modulated_velocity(p, u, tgt, vecs, ipow, scal, act, coeffs)
    py_us = (time.perf_counter() - t) / n * 1e6
    t = time.perf_counter()
    for _ in range(20_000):
        modulated_velocity_py(p, u, tgt, pk, coeffs, act)
    wrap_us = (time.perf_counter() - t) / 20_000 * 1e6
    _loop(p, u, tgt, vecs, ipow, scal, coeffs, act, 10)
    t = time.perf_counter()
    _loop(p, u, tgt, vecs, ipow, scal, coeffs, act, 1_000_000)
    jit_us = (time.perf_counter() - t) / 1_000_000 * 1e6
    print(
        f"modulated_velocity, 5 obstacles: {py_us:.2f} µs/call from Python (njit kernel), "
        f"{wrap_us:.2f} µs via modulated_velocity_py, {jit_us:.3f} µs/call in a jitted loop"
    )


@njit(cache=True)
def _loop(p, u, tgt, vecs, ipow, scal, coeffs, act, n):
    acc = 0.0
    q = p.copy()
    for k in range(n):
        q[0] = p[0] + 1e-3 * (k % 1000)  # vary the state so the work is not hoisted
        acc += modulated_velocity(q, u, tgt, vecs, ipow, scal, act, coeffs)[1]
    return acc


def _report(seeds=(2015,)):
    for seed in seeds:
        for guard in (False, True):
            t0 = time.perf_counter()
            clear, col, reached, esc = run_monte_carlo(seed=seed, guard=guard)
            print(
                f"Monte Carlo seed {seed}, guard {'on ' if guard else 'off'}: {len(clear)} "
                f"fields, colliding {col.sum()}, reached goal {reached.mean():.1%}, guard "
                f"acted in {(esc > 0).mean():.1%}; clearance min {clear.min():.2f} m, p5 "
                f"{np.percentile(clear, 5):.2f} m, median {np.median(clear):.2f} m "
                f"({time.perf_counter() - t0:.1f} s)",
                flush=True,
            )


if __name__ == "__main__":
    # python tests/planner/test_ifds.py [SEED ...]: the kernel benchmark and the Monte Carlo table.
    import sys

    bench()
    _report(tuple(int(a) for a in sys.argv[1:]) or (2015,))
