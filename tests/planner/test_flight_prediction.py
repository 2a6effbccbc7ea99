"""The planner predicts exactly what the UAV flies: the optimiser's rollouts (one particle at a
time and in stages over the particles) and the turn guard take their first step along the very
velocity the flight's IFDS kernel returns, bit for bit, for every obstacle shape.

flowtrack.planner.avoidance.ifds.modulated_one_at is the one IFDS formula; a rollout that
evaluated it differently (another form of Γ, another order of the operations) would agree only to
rounding and fail here."""

from __future__ import annotations

import math

import numpy as np
import pytest

from flowtrack.planner.avoidance.ifds import modulate_point, modulated_velocity
from flowtrack.planner.avoidance.obstacles import PackedObstacles, obstacle_set
from flowtrack.planner.avoidance.surrogate import pack, surrogate_from_geometry
from flowtrack.planner.guidance.lgvf import lgvf_field, lgvf_kernel
from flowtrack.planner.optimize.records import RolloutProblem, rollout_buffers
from flowtrack.planner.optimize.rollout import (
    evaluate_batch_scalar,
    evaluate_batch_staged,
    vehicle_step,
)
from flowtrack.planner.types import CostWeights, LgvfParams, ObstacleGeometry, Shape, StepLimits

LIM = StepLimits(V0=20.0, dt=0.5, dpsi_max=0.2, gam_climb=0.25, gam_dive=0.25, h_min=20.0, h_max=900.0)
LGVF = LgvfParams(r_d=150.0, h_star=100.0, H_s=40.0, tan_gc=math.tan(0.25), orbit_sign=1.0, mode=0)
WEIGHTS = CostWeights(10.0, 10.0, 10.0, 0.1, 0.5)
SHAPES = {
    Shape.SPHERE: ObstacleGeometry(Shape.SPHERE, (0.0, 0.0, 100.0), radius_m=60.0),
    Shape.ELLIPSOID: ObstacleGeometry(Shape.ELLIPSOID, (0.0, 0.0, 100.0), semi_axes_m=(80.0, 40.0, 60.0)),
    Shape.CYLINDER: ObstacleGeometry(Shape.CYLINDER, (0.0, 0.0, 0.0), radius_m=50.0, height_m=250.0),
    Shape.CONE: ObstacleGeometry(Shape.CONE, (0.0, 0.0, 0.0), radius_m=80.0, height_m=200.0),
    Shape.BOX: ObstacleGeometry(Shape.BOX, (0.0, 0.0, 0.0), size_m=(90.0, 50.0, 180.0), yaw_rad=0.4),
    Shape.SUPERELLIPSOID: ObstacleGeometry(
        Shape.SUPERELLIPSOID, (0.0, 0.0, 100.0), semi_axes_m=(70.0, 50.0, 60.0), exponents=(2.0, 2.0, 1.5)
    ),
}
N_STEPS = 4
N_STARTS = 40
N_CANDIDATES = 8  # ≥ STAGED_MIN_PARTICLES, so evaluate_batch_staged's stages all run


def _case(shape: Shape, seed: int):
    """The shape's surrogate (and a second, moving sphere beside it), UAV starts around it."""
    rng = np.random.default_rng(seed)
    main = surrogate_from_geometry(SHAPES[shape], 10.0)
    other = surrogate_from_geometry(
        ObstacleGeometry(Shape.SPHERE, (170.0, -60.0, 110.0), radius_m=30.0), 10.0, (-3.0, 1.0, 0.0)
    )
    pk = pack([main, other])
    obs = obstacle_set(pk.centers, pk.axes, pk.exps, pk.yaw, pk.velocities)
    starts = []
    for _ in range(N_STARTS):
        direction = rng.normal(size=3)
        direction /= np.linalg.norm(direction)
        r = rng.choice([0.9, 1.02, 1.3, 2.0, 4.0]) * float(np.max(pk.axes[0]))
        p0 = pk.centers[0] + r * direction
        p0[2] = min(max(p0[2], LIM.h_min + 1.0), LIM.h_max - 1.0)
        starts.append(p0)
    return obs, starts, rng


@pytest.mark.parametrize("shape", list(SHAPES), ids=lambda s: s.value)
def test_rollouts_and_guard_step_along_the_flown_velocity(shape):
    obs, starts, rng = _case(shape, 7)
    packed = PackedObstacles.of(obs)
    K = obs.centers.shape[0]
    field = lgvf_field(LGVF, LIM.V0)
    for p0 in starts:
        course0 = float(rng.uniform(-math.pi, math.pi))
        climb0 = float(rng.uniform(-0.2, 0.2))
        target = np.array([rng.uniform(-400, 400), rng.uniform(-400, 400), 0.0])
        tvel = np.tile(rng.normal(0.0, 4.0, 3) * [1.0, 1.0, 0.0], (N_STEPS + 1, 1))
        tpos = target + tvel * (LIM.dt * np.arange(N_STEPS + 1))[:, None]
        X = np.column_stack(
            [
                rng.uniform(0.05, 4.0, N_CANDIDATES),
                rng.uniform(0.05, 4.0, N_CANDIDATES),
                rng.uniform(-math.pi, math.pi, N_CANDIDATES),
            ]
        )
        base = np.tile([1.0, 1.0, 0.0], (K, 1))
        opt_idx = np.array([0], np.int64)
        prob = RolloutProblem(p0, course0, climb0, N_STEPS, tpos, tvel, LIM, LGVF, WEIGHTS, obs)
        staged = rollout_buffers(N_CANDIDATES, N_STEPS + 1, K)
        scalar = rollout_buffers(N_CANDIDATES, N_STEPS + 1, K)
        evaluate_batch_staged(X, opt_idx, base, prob, staged)
        evaluate_batch_scalar(X, opt_idx, base, prob, scalar)
        u = np.array(lgvf_kernel(p0[0], p0[1], p0[2], (*tpos[0], *tvel[0]), field))
        for k in range(N_CANDIDATES):
            coeffs = base.copy()
            coeffs[0] = X[k]
            flown = modulated_velocity(p0, u, tpos[0], packed.vecs, packed.ipow, packed.scal, obs.active, coeffs)
            # The guard's per-point evaluation (what its rollouts call each step).
            guard = modulate_point(
                tuple(p0),
                tuple(u),
                tuple(tpos[0]),
                obs.centers,
                obs,
                (coeffs[:, 0].copy(), coeffs[:, 1].copy(), np.cos(coeffs[:, 2]), np.sin(coeffs[:, 2])),
                (np.zeros((K, 3)), np.zeros(K), np.zeros(K)),
            )
            assert guard == tuple(flown)
            step = vehicle_step(p0[0], p0[1], p0[2], course0, climb0, flown[0], flown[1], flown[2], 0.0, LIM)
            for name, b in (("staged", staged), ("scalar", scalar)):
                got = (b.path[k, 1, 0], b.path[k, 1, 1], b.path[k, 1, 2], b.course[k, 1], b.climb[k, 1])
                assert got == step, (shape, name, k, np.subtract(got, step))
