"""The batched rollout kernel (planner/optimize/rollout.py) against the one-particle-at-a-time reference
(tests/support/reference/rollout_reference.py) and the logarithmic IFDS of tests/support/reference/ifds_log.py: the same flow to 1e-9."""

from __future__ import annotations

import math

import numpy as np
import pytest
from reference import ifds_log as ifds
from reference import rollout_reference as _reference

from flowtrack.planner.avoidance.gamma import gamma_normal_at
from flowtrack.planner.avoidance.ifds import modulate_point
from flowtrack.planner.avoidance.obstacles import obstacle_at, obstacle_set
from flowtrack.planner.optimize.records import RolloutProblem, rollout_buffers
from flowtrack.planner.optimize.rollout import evaluate_batch
from flowtrack.planner.optimize.situation import gamma_safe_of
from flowtrack.planner.types import CostWeights, LgvfParams, StepLimits

# Exponent sets of the surrogates flowtrack builds (sphere, cylinder, cone, box) and one
# fractional set, which takes the logarithmic path.
EXPONENT_SETS = [
    (1.0, 1.0, 1.0),
    (1.0, 1.0, 8.0),
    (1.0, 1.0, 0.5),
    (4.0, 4.0, 4.0),
    (20.0, 20.0, 20.0),
    (1.3, 1.7, 2.25),
]
REL_TOL = 1e-9


def _random_obstacles(rng, K):
    centers = rng.uniform([-300, -300, 0], [300, 300, 150], (K, 3))
    axes = rng.uniform(15.0, 120.0, (K, 3))
    exps = np.array([EXPONENT_SETS[i] for i in rng.integers(0, len(EXPONENT_SETS), K)])
    yaw = rng.uniform(-math.pi, math.pi, K)
    vel = rng.normal(0.0, 3.0, (K, 3)) * (rng.random((K, 1)) < 0.4)
    return centers, axes, exps, yaw, vel


def _case(seed):
    rng = np.random.default_rng(seed)
    K = int(rng.integers(1, 6))
    centers, axes, exps, yaw, vel = _random_obstacles(rng, K)
    gs = gamma_safe_of(axes, exps)
    n = int(rng.integers(5, 31))
    dt = 0.5
    V0 = float(rng.uniform(15.0, 30.0))
    lim = StepLimits(V0, dt, float(rng.uniform(0.1, 0.3)), 0.26, 0.26, 20.0, 3000.0)
    lg = LgvfParams(150.0, 100.0, 40.0, math.tan(0.26), float(rng.choice([-1.0, 1.0])))
    w = CostWeights(10.0, 10.0, 10.0, 0.1, 0.52)
    t = dt * np.arange(n + 1)
    tv = rng.normal(0.0, 4.0, 3) * np.array([1, 1, 0])
    tpos = rng.uniform(-100, 100, 3)[None, :] * np.array([1, 1, 0]) + t[:, None] * tv
    tvel = np.tile(tv, (n + 1, 1))
    p0 = rng.uniform([-400, -400, 60], [400, 400, 200])
    base = np.column_stack([rng.uniform(0.1, 3, K), rng.uniform(0.05, 3, K), rng.uniform(-3, 3, K)])
    m = int(rng.integers(0, K + 1))
    opt_idx = np.sort(rng.choice(K, m, replace=False)).astype(np.int64)
    P = int(rng.integers(1, 17))
    X = (
        np.column_stack(
            [
                np.column_stack([rng.uniform(0.1, 3, P), rng.uniform(0.05, 3, P), rng.uniform(-math.pi, math.pi, P)])
                for _ in range(m)
            ]
        )
        if m
        else np.zeros((P, 0))
    )
    return (
        X,
        opt_idx,
        base,
        p0,
        float(rng.uniform(-3, 3)),
        float(rng.uniform(-0.2, 0.2)),
        n,
        tpos,
        tvel,
        lim,
        lg,
        w,
        (centers, axes, exps, yaw, vel, gs),
    )


def _reference_batch(X, opt_idx, base, p0, c0, g0, n, tpos, tvel, lim, lg, w, obstacles):
    centers, axes, exps, yaw, vel, gs = obstacles
    P, K, N1 = X.shape[0], centers.shape[0], n + 1
    costs, avoid = np.zeros(P), np.zeros(P)
    path, infl = np.zeros((P, N1, 3)), np.zeros((P, K))
    _reference._evaluate_batch_serial(
        X,
        opt_idx,
        base,
        (p0, c0, g0),
        n,
        lim,
        (tpos, tvel),
        lg,
        (centers, axes, exps, yaw, vel, np.ones(K, np.bool_), gs),
        w,
        (
            np.zeros((P, K, 3)),
            path,
            np.zeros((P, N1)),
            np.zeros((P, N1)),
            np.zeros((P, N1, K)),
            infl,
            np.zeros((P, K, 3)),
            np.zeros((P, K, 3)),
            np.zeros((P, K)),
            np.zeros((P, K)),
            np.zeros((P, 3, 3)),
        ),
        (costs, avoid),
    )
    return costs, avoid, path, infl


@pytest.mark.parametrize("seed", range(60))
def test_batched_rollout_matches_the_reference(seed):
    X, opt_idx, base, p0, c0, g0, n, tpos, tvel, lim, lg, w, obstacles = _case(seed)
    costs, avoid, path, infl = _reference_batch(X, opt_idx, base, p0, c0, g0, n, tpos, tvel, lim, lg, w, obstacles)
    obs = obstacle_set(*obstacles[:5], obstacles[5])
    P, K = X.shape[0], obs.centers.shape[0]
    b = rollout_buffers(P + 3, 31, K)  # larger buffers than needed: only the first P are used
    evaluate_batch(X, opt_idx, base, RolloutProblem(p0, c0, g0, n, tpos, tvel, lim, lg, w, obs), b)
    np.testing.assert_allclose(b.costs[:P], costs, rtol=REL_TOL, atol=1e-12)
    np.testing.assert_allclose(b.avoid[:P], avoid, rtol=REL_TOL, atol=1e-12)
    np.testing.assert_allclose(b.path[:P, : n + 1], path, rtol=REL_TOL, atol=1e-9)
    np.testing.assert_allclose(b.infl[:P], infl, rtol=REL_TOL, atol=1e-12)


@pytest.mark.parametrize("seed", range(20))
def test_pointwise_flow_matches_ifds(seed):
    """Γ, n̂ and ū at random points (near, on, inside and far from the surfaces) equal
    planner/avoidance/ifds.py's logarithmic kernels to 1e-9."""
    rng = np.random.default_rng(1000 + seed)
    K = int(rng.integers(1, 6))
    centers, axes, exps, yaw, vel = _random_obstacles(rng, K)
    obs = obstacle_set(centers, axes, exps, yaw, vel)
    coeffs = np.column_stack([rng.uniform(0.1, 3, K), rng.uniform(0.05, 3, K), rng.uniform(-3, 3, K)])
    per, gam, omega = np.zeros((K, 3)), np.zeros(K), np.zeros(K)
    for _ in range(200):
        i = int(rng.integers(K))
        scale = rng.choice([0.0, 0.3, 0.99, 1.0, 1.01, 2.0, 30.0, 1e4])
        p = centers[i] + axes[i] * scale * rng.normal(size=3)
        u = rng.normal(size=3) * 20.0
        tp = rng.uniform(-300, 300, 3)
        g_ref, n_ref = ifds.gamma_normal(p, centers[i], axes[i], exps[i], yaw[i])
        lg, g, nx, ny, nz = gamma_normal_at(p[0], p[1], p[2], obstacle_at(obs, i, *centers[i]))
        assert g == pytest.approx(g_ref, rel=REL_TOL, abs=1e-300)
        np.testing.assert_allclose([nx, ny, nz], n_ref, rtol=REL_TOL, atol=1e-12)
        ref = ifds.modulated_velocity(p, u, tp, centers, axes, exps, yaw, vel, coeffs, np.ones(K, np.bool_))
        got = modulate_point(
            tuple(p),
            tuple(u),
            tuple(tp),
            centers,
            obs,
            (coeffs[:, 0].copy(), coeffs[:, 1].copy(), np.cos(coeffs[:, 2]), np.sin(coeffs[:, 2])),
            (per, gam, omega),
        )
        np.testing.assert_allclose(got, ref, rtol=REL_TOL, atol=1e-9)


def test_powers_beyond_the_product_range_take_the_log_path():
    """Power 80 far outside overflows as a product: the logarithmic form answers instead."""
    obs = obstacle_set(np.zeros((1, 3)), np.full((1, 3), 10.0), np.full((1, 3), 40.0), np.zeros(1), np.zeros((1, 3)))
    assert obs.ipow[0, 0] == -1
    p = np.array([1e5, 3e4, -2e4])
    lg, g, *n = gamma_normal_at(p[0], p[1], p[2], obstacle_at(obs, 0, 0.0, 0.0, 0.0))
    g_ref, n_ref = ifds.gamma_normal(p, np.zeros(3), np.full(3, 10.0), np.full(3, 40.0), 0.0)
    assert math.isfinite(lg) and g == g_ref
    np.testing.assert_allclose(n, n_ref, rtol=1e-12)
    box = obstacle_set(np.zeros((1, 3)), np.full((1, 3), 10.0), np.full((1, 3), 20.0), np.zeros(1), np.zeros((1, 3)))
    assert box.ipow[0, 0] == 40
    lg, g, *n = gamma_normal_at(p[0], p[1], p[2], obstacle_at(box, 0, 0.0, 0.0, 0.0))  # 1e4^40 overflows
    g_ref, n_ref = ifds.gamma_normal(p, np.zeros(3), np.full(3, 10.0), np.full(3, 20.0), 0.0)
    assert g == g_ref and math.isfinite(lg)
    np.testing.assert_allclose(n, n_ref, rtol=1e-12)


@pytest.mark.parametrize("seed", range(10))
def test_log_gamma_alone_and_the_lazy_form_give_the_same_bits(seed):
    """log_gamma_at and gamma_normal_lazy (planner/avoidance/gamma.py) skip work, not precision."""
    from flowtrack.planner.avoidance.gamma import gamma_normal_lazy, log_gamma_at

    rng = np.random.default_rng(seed)
    obs = obstacle_set(*_random_obstacles(rng, 6))
    for i in range(6):
        ob = obstacle_at(obs, i, *obs.centers[i])
        for p in rng.normal(0.0, 1.5, (40, 3)) * obs.axes[i] + obs.centers[i]:
            full = gamma_normal_at(*p, ob)
            lazy = gamma_normal_lazy(*p, ob)
            assert log_gamma_at(*p, ob) == full[0]
            assert lazy[1:] == full[1:]
            assert (math.log(lazy[1]) if math.isnan(lazy[0]) else lazy[0]) == full[0]


@pytest.mark.parametrize("seed", range(120))
def test_staged_rollout_gives_the_bits_of_the_scalar_one(seed):
    """evaluate_batch_staged (the obstacle evaluation in stages over the particles,
    planner/optimize/rollout.py; evaluate_batch takes it from STAGED_MIN_PARTICLES on) against
    evaluate_batch_scalar (one particle after another through modulated_one_at and
    _weights_column): the same operations per particle, so every output the same bits.  Half
    the cases start next to (or inside) a surrogate, so that the activation band, the inside
    weights and the logarithmic path are met, not only the far field."""
    from flowtrack.planner.optimize.rollout import evaluate_batch_scalar, evaluate_batch_staged

    X, opt_idx, base, p0, c0, g0, n, tpos, tvel, lim, lg, w, obstacles = _case(seed)
    rng = np.random.default_rng(5000 + seed)
    if seed % 2:
        i = int(rng.integers(obstacles[0].shape[0]))
        p0 = obstacles[0][i] + obstacles[1][i] * rng.uniform(0.7, 1.3) * rng.normal(size=3) / math.sqrt(3)
    obs = obstacle_set(*obstacles[:5], obstacles[5])
    P, K = X.shape[0], obs.centers.shape[0]
    a = rollout_buffers(P + 2, 31, K)
    b = rollout_buffers(P, 31, K)
    evaluate_batch_staged(X, opt_idx, base, RolloutProblem(p0, c0, g0, n, tpos, tvel, lim, lg, w, obs), a)
    evaluate_batch_scalar(X, opt_idx, base, RolloutProblem(p0, c0, g0, n, tpos, tvel, lim, lg, w, obs), b)
    for name in ("costs", "avoid", "track", "alt", "smooth"):
        np.testing.assert_array_equal(getattr(a, name)[:P], getattr(b, name), err_msg=name)
    np.testing.assert_array_equal(a.path[:P, : n + 1], b.path[:, : n + 1])
    np.testing.assert_array_equal(a.course[:P, : n + 1], b.course[:, : n + 1])
    np.testing.assert_array_equal(a.gamma[:P, : n + 1], b.gamma[:, : n + 1])
    np.testing.assert_array_equal(a.infl[:P], b.infl)
