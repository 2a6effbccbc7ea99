"""The planner cycle's cheaper plumbing computes what the plainer calls did, bit for bit: the two
IFDS evaluations in one kernel, the field with its settings as a plain tuple, the guard's cycle
array, the beside kernel when the guard cannot meet anything, the guidance check's fast path and
the held re-score's refresh."""

from __future__ import annotations

import math

import numpy as np
import pytest

from flowtrack.planner.avoidance.guard import TurnGuard
from flowtrack.planner.avoidance.guard_kernel import GuardCycle, guard_choose_packed
from flowtrack.planner.avoidance.obstacles import PackedObstacles, obstacle_set
from flowtrack.planner.avoidance.surrogate import pack, surrogate_from_geometry
from flowtrack.planner.guidance.lgvf import LgvfField, lgvf_at, lgvf_kernel
from flowtrack.planner.types import Fluid, ObstacleGeometry, Shape, UavLimits

LIMITS = UavLimits(20.0, math.radians(30.0), math.radians(15.0), math.radians(15.0), -1e9, 1e9)
FIELD = (150.0, 100.0, 40.0, 0.27, 20.0, -1.0, 0)


def _random_obstacles(rng, K):
    centers = rng.uniform(-400.0, 400.0, (K, 3))
    axes = rng.uniform(20.0, 120.0, (K, 3))
    exps = rng.choice([1.0, 2.0, 5.0], (K, 3))
    yaw = rng.uniform(-np.pi, np.pi, K)
    vel = rng.normal(0.0, 3.0, (K, 3)) * (rng.uniform(size=(K, 1)) < 0.5)
    return PackedObstacles.of(obstacle_set(centers, axes, exps, yaw, vel))


def test_flow_now_and_ahead_is_the_two_kernels_it_replaced():
    """flow_now_and_ahead: ū of modulated_velocity, then flow_ahead with max(‖ū‖, 1e-12) as the
    planner computed the norm in Python (sqrt of numpy's dot), the same bits, the norm too."""
    from flowtrack.planner.avoidance.avoider import flow_ahead, flow_now_and_ahead
    from flowtrack.planner.avoidance.ifds import modulated_velocity

    rng = np.random.default_rng(5)
    for trial in range(300):
        K = int(rng.integers(1, 8))
        s = _random_obstacles(rng, K)
        coeffs = rng.uniform((0.1, 0.0, -3.0), (4.0, 3.0, 3.0), (K, 3))  # (ρ0, σ0, θ) rows
        active = rng.uniform(size=K) < 0.8
        p, tp = rng.uniform(-300.0, 300.0, (2, 3))  # the UAV, the target
        u, tv = rng.normal(0.0, 12.0, 3), rng.normal(0.0, 5.0, 3)  # the LGVF there, the target's velocity
        ubar = modulated_velocity(p, u, tp, s.vecs, s.ipow, s.scal, active, coeffs)
        norm = math.sqrt(float(ubar.dot(ubar)))
        ahead = flow_ahead(
            p, ubar, max(norm, 1e-12), tp, tv, 0.5, LgvfField(*FIELD), s.vecs, s.ipow, s.scal, active, coeffs
        )
        got = flow_now_and_ahead(p, u, tp, tv, 0.5, FIELD, s.vecs, s.ipow, s.scal, active, coeffs)
        assert tuple(got[:3]) == tuple(ubar)
        assert tuple(got[3:6]) == ahead
        assert got[6] == norm


def test_lgvf_at_is_the_kernel_with_its_named_settings():
    rng = np.random.default_rng(6)
    for _ in range(500):
        p, tp, tv = rng.uniform(-500.0, 500.0, 3), rng.uniform(-500.0, 500.0, 3), rng.normal(0.0, 6.0, 3)
        ref = lgvf_kernel(
            float(p[0]), float(p[1]), float(p[2]), (*(float(x) for x in tp), *(float(x) for x in tv)), LgvfField(*FIELD)
        )
        assert tuple(lgvf_at(p, tp, tv, FIELD)) == ref


def test_the_guard_job_holds_the_guard_cycle_in_its_field_order():
    """TurnGuard.prepare writes the cycle's scalars from a plain tuple: the array of the
    GuardCycle of the same values, field for field."""
    pk = pack([surrogate_from_geometry(ObstacleGeometry(Shape.SPHERE, (300.0, 0.0, 100.0), radius_m=30.0), 10.0)])
    g = TurnGuard(LIMITS, 10.0)
    g.prev_sign = -1
    rows = np.zeros((g.n_steps + 1, 3))
    p = (1.5, -2.25, 101.0)
    job = g.prepare(p, 0.3, -0.05, Fluid.LGVF, rows, rows, FIELD[:4] + FIELD[5:], pk, np.ones(1, np.bool_))
    ref = np.array(GuardCycle.of(p, 0.3, -0.05, -1, g.n_steps, int(Fluid.LGVF), g.tolerance_m), float)
    assert np.array_equal(job.head[0], ref)


@pytest.mark.parametrize("far", [True, False])
def test_the_beside_kernel_out_of_the_guards_reach_decides_as_the_guard_alone(far, monkeypatch):
    """evaluate_beside_guard when no surrogate is within the guard's reach (the UAV 5 km
    away): the batch runs alone, the guard's result is the one it gives alone (follow the flow,
    infinite margins), and the costs are those of the rollout alone; within reach, the same."""
    from flowtrack.planner.config import PlannerConfig
    from flowtrack.planner.optimize import cores
    from flowtrack.planner.optimize.backend import Problem
    from flowtrack.planner.optimize.optimizer import RecedingHorizonOptimizer
    from flowtrack.planner.optimize.situation import gamma_safe_of

    monkeypatch.setattr(cores, "_MONITOR", cores.Pinned(True))
    pk = pack([surrogate_from_geometry(ObstacleGeometry(Shape.SPHERE, (300.0, 0.0, 100.0), radius_m=30.0), 10.0)])
    C = np.array([[2.0, 2.0, 0.0]])
    start = np.array([-5000.0, 0.0, 100.0]) if far else np.array([150.0, 5.0, 100.0])
    g = TurnGuard(LIMITS)
    goal = np.array([1500.0, 0.0, 100.0])
    rows = np.tile(goal, (g.n_steps + 1, 1))
    job = g.prepare(start, 0.0, 0.0, Fluid.SINK, rows, rows, (0.0, 0.0, 1.0, 0.0, 1.0, 0), pk, np.ones(1, np.bool_))
    alone = guard_choose_packed(*job.head, C, *job.tail)
    if far:
        assert (alone[0], alone[2], alone[3]) == (0, np.inf, np.inf)
    else:
        assert alone[2] < np.inf  # a rollout was flown
    opt = RecedingHorizonOptimizer(PlannerConfig.from_keys(standoff_radius_m=150.0, standoff_height_m=100.0), LIMITS)
    sub = PackedObstacles.of(
        obstacle_set(pk.centers, pk.axes, pk.exps, pk.yaw, pk.velocities, gamma_safe_of(pk.axes, pk.exps))
    )
    n = 12
    prob = Problem(
        np.array([0], np.int64),
        C,
        np.array([*start, 0.0, 0.0]),
        n,
        np.tile(goal, (n + 1, 1)),
        np.zeros((n + 1, 3)),
        sub,
    )
    X = np.array([[1.0, 0.5, 0.3], [3.0, 1.5, -2.0]])
    costs_alone = opt._kernel.run(X, prob)[0].copy()
    costs = opt._kernel.run_beside(X, prob, job, C)[0]
    assert np.array_equal(costs, costs_alone)
    if opt.kernel_threads > 1:
        assert tuple(job.result) == tuple(float(v) for v in alone)
    d = g.decide(job, C)
    assert (int(d.turn), d.flow_margin, d.margin) == (alone[0], float(alone[2]), float(alone[3]))


def test_the_guidance_check_fast_path_refuses_what_the_general_one_does():
    """guidance_problem's fast path (a tuple of three floats) passes only finite ones: a
    non-finite component in a tuple still gets the general message."""
    from flowtrack.planner.interface import guidance_problem
    from flowtrack.planner.types import Guidance

    def g(v):
        return Guidance(1.0, v, 0.0, 0.0, 0.0, 20.0)

    assert guidance_problem(g((1.0, 2.0, 3.0))) is None
    assert guidance_problem(g((1.0, math.inf, 3.0))) == "Guidance.velocity_mps is not finite: (1.0, inf, 3.0)"
    assert guidance_problem(g((1.0, 2.0))) == "Guidance.velocity_mps has 2 components, not 3"
    assert guidance_problem(g(np.array([1.0, 2.0, 3.0]))) is None
    assert guidance_problem(Guidance(math.nan, (1.0, 2.0, 3.0), 0.0, 0.0, 0.0, 20.0)) == (
        "Guidance.time_s is nan, not a finite number"
    )


def test_the_held_refresh_rewrites_centres_only_for_another_pack():
    """SituationObstacles.refresh: the same pack as last time leaves the subset as it is (its
    centres are those already there); a moved pack (a new object) rewrites them."""
    from flowtrack.planner.optimize.situation import SituationObstacles

    geoms = [ObstacleGeometry(Shape.SPHERE, (100.0 * i, 0.0, 50.0), radius_m=20.0) for i in range(4)]
    situation = pack([surrogate_from_geometry(x, 5.0) for x in geoms])
    so = SituationObstacles(25.0)
    idx = np.array([1, 3])
    sub = so.subset(situation, idx)
    assert so.refresh(sub, situation, idx) is sub
    assert so.refresh(sub, situation, idx) is sub
    assert np.array_equal(sub.vecs[0], situation.centers[idx])
    moved = situation.moved(situation.centers + 7.0, situation.velocities + 1.0)
    assert so.refresh(sub, moved, idx) is sub
    assert np.array_equal(sub.vecs[0], moved.centers[idx]) and np.array_equal(sub.vecs[3], moved.velocities[idx])
