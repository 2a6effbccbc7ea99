"""planner/avoidance/avoider.py: which obstacles are active."""

from __future__ import annotations

import numpy as np
from conftest import flown_velocity


def test_within_range_is_the_numpy_range_test():
    """planner/avoidance.within_range (the active mask's range test) is the numpy expression
    it replaced, on every point: ‖c − p‖ − extent ≤ range."""
    from flowtrack.planner.avoidance.avoider import within_range

    rng = np.random.default_rng(8)
    centers = rng.uniform(-2000.0, 2000.0, (40, 3))
    extent = rng.uniform(5.0, 300.0, 40)
    out = np.empty(40, np.bool_)
    hits = 0
    for _ in range(2000):
        p = rng.uniform(-2500.0, 2500.0, 3)
        r = float(rng.uniform(100.0, 1500.0))
        d = centers - p[None, :]
        ref = np.sqrt((d * d).sum(axis=1)) - extent
        within_range(centers, float(p[0]), float(p[1]), float(p[2]), extent, r, out)
        assert np.array_equal(out, ref <= r)
        # and on the boundary itself (the distance is the range): the same rounding
        within_range(centers, float(p[0]), float(p[1]), float(p[2]), extent, float(ref[0]), out)
        assert np.array_equal(out, ref <= ref[0])
        hits += int(out.sum())
    assert hits > 1000


def test_flow_ahead_is_the_array_form():
    """flow_ahead (the course-rate feed-forward's ū ahead, one kernel) is the numpy form the
    planner computed it with, bit for bit: the step down ū, the target and the obstacles
    advanced, the LGVF there and its IFDS deformation."""
    from flowtrack.planner.avoidance.avoider import flow_ahead
    from flowtrack.planner.avoidance.obstacles import PackedObstacles, obstacle_set
    from flowtrack.planner.guidance.lgvf import LgvfField, lgvf_kernel

    rng = np.random.default_rng(21)
    K = 6
    axes = rng.uniform(20.0, 120.0, (K, 3))
    exps = rng.choice([1.0, 2.0, 5.0], (K, 3))
    yaw = rng.uniform(-np.pi, np.pi, K)
    args = (150.0, 100.0, 40.0, 0.27, 20.0, -1.0, 0)
    for trial in range(300):
        centers = rng.uniform(-400.0, 400.0, (K, 3))
        vel = rng.normal(0.0, 3.0, (K, 3)) * (rng.uniform(size=(K, 1)) < 0.5)
        coeffs = np.column_stack([rng.uniform(0.1, 4, K), rng.uniform(0, 3, K), rng.uniform(-3, 3, K)])
        active = rng.uniform(size=K) < 0.8
        p = rng.uniform(-300.0, 300.0, 3)
        ubar = rng.normal(0.0, 12.0, 3)
        tp = rng.uniform(-200.0, 200.0, 3)
        tv = rng.normal(0.0, 5.0, 3)
        scale = max(float(np.sqrt(ubar.dot(ubar))), 1e-12)
        dt = 0.5
        pos = p + ubar / scale * args[4] * dt
        tgt = tp + tv * dt
        u = np.array(
            lgvf_kernel(
                float(pos[0]),
                float(pos[1]),
                float(pos[2]),
                (float(tgt[0]), float(tgt[1]), float(tgt[2]), float(tv[0]), float(tv[1]), float(tv[2])),
                LgvfField(*args),
            )
        )
        ref = flown_velocity(pos, u, tgt, centers + vel * dt, axes, exps, yaw, vel, coeffs, active)
        packed = PackedObstacles.of(obstacle_set(centers, axes, exps, yaw, vel))
        got = flow_ahead(
            p, ubar, scale, tp, tv, dt, LgvfField(*args), packed.vecs, packed.ipow, packed.scal, active, coeffs
        )
        assert tuple(ref) == got
