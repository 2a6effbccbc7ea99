"""Receding-horizon optimiser (planner/optimize/optimizer.py): cost terms, rollout limits, horizon rule,
PSO, determinism, and the "nothing to optimise" paths."""

import math
import threading
from pathlib import Path

import numba
import numpy as np
import pytest
from conftest import flown_velocity
from reference import search_reference

from flowtrack.planner.avoidance.ifds import modulate_point
from flowtrack.planner.avoidance.obstacles import gamma, obstacle_set
from flowtrack.planner.avoidance.surrogate import ObstaclePack
from flowtrack.planner.config import PlannerConfig
from flowtrack.planner.estimation.prediction import target_path
from flowtrack.planner.estimation.tracker import TargetTracker
from flowtrack.planner.guidance.lgvf import MODE_3D, LgvfField, lgvf_kernel
from flowtrack.planner.optimize.backend import RolloutBackend
from flowtrack.planner.optimize.chunks import MAX_KERNEL_THREADS
from flowtrack.planner.optimize.cost import (
    COLLISION_PENALTY,
    altitude_cost,
    avoidance_cost,
    smoothness_cost,
    tracking_cost,
)
from flowtrack.planner.optimize.horizon import encounter_horizon
from flowtrack.planner.optimize.optimizer import RecedingHorizonOptimizer
from flowtrack.planner.optimize.pso import PsoResult, pso_minimize

# private on purpose: the refinement's start selection, tested alone
from flowtrack.planner.optimize.pso_kernel import REFINE_STARTS_MAX, _refine_starts_into
from flowtrack.planner.optimize.records import Bounds
from flowtrack.planner.optimize.rollout import rollout_one
from flowtrack.planner.optimize.search import (
    FIXED_POINTS_FIT,
    MIN_PSO_ITERATIONS,
    REFINE_STARTS,
    REFINE_STEP,
    SCREEN_SAMPLES,
    SCREEN_SEEDS,
    Budget,
    search_start,
)
from flowtrack.planner.optimize.situation import gamma_safe_of
from flowtrack.planner.types import (
    CostWeights,
    Fix,
    LgvfParams,
    MotionModel,
    StepLimits,
    UavLimits,
    UavState,
)

R_D = 150.0
H_STAR = 100.0
H_S = 40.0
EXACT = 1e-12  # pure float arithmetic on hand-made inputs
ANGLE_TOL = 1e-9  # turn/climb limits are enforced by clipping: only rounding may exceed them
TOY_TOL = 0.05  # PSO on a smooth 2-D bowl: 16 x 30 evaluations land within 0.05 of the optimum

LIMITS = UavLimits(20.0, math.radians(30.0), math.radians(15.0), math.radians(15.0), 20.0, 3000.0)
CONFIG = PlannerConfig.from_keys(standoff_radius_m=R_D, standoff_height_m=H_STAR, height_scale_m=H_S)


def circle_path(n, z=H_STAR):
    a = np.linspace(0.0, 1.0, n + 1)
    return np.column_stack([R_D * np.cos(a), R_D * np.sin(a), np.full(n + 1, z)])


# -- cost terms --------------------------------------------------------------------------
def test_path_on_the_circle_has_zero_tracking_cost():
    n = 10
    assert tracking_cost(circle_path(n), np.zeros((n + 1, 3)), n, R_D, H_STAR) == pytest.approx(0.0, abs=EXACT)


def test_tracking_cost_of_radial_and_height_errors():
    n = 4
    path = circle_path(n) * np.array([2.0, 2.0, 1.0])  # twice the radius: error r_d
    path[:, 2] = H_STAR + 0.5 * R_D  # half a standoff radius too high
    # each row: ((2 r_d - r_d)/r_d)^2 + (r_d/2 / r_d)^2 = 1.25: a metre of height error costs
    # what a metre of radial error does; row 0 (the start) is not scored
    path[0] = (0.0, 0.0, 0.0)
    assert tracking_cost(path, np.zeros((n + 1, 3)), n, R_D, H_STAR) == pytest.approx(1.25, abs=EXACT)


def test_path_through_an_obstacle_gets_the_collision_penalty():
    gammas = np.array([[0.5, 9.0], [0.9, 9.0], [5.0, 9.0]])  # row 0 not scored; row 1 inside
    gs = np.array([1.5, 1.5])
    assert avoidance_cost(gammas, 2, 2, gs, COLLISION_PENALTY) == pytest.approx(COLLISION_PENALTY)


def test_avoidance_shell_penalty_and_clear_path():
    gs = np.array([2.0])
    shell = np.array([[1.0], [1.5], [1.0], [3.0]])
    # ((2 - 1.5)/1)^2 + ((2 - 1)/1)^2 + 0 = 1.25
    assert avoidance_cost(shell, 3, 1, gs, COLLISION_PENALTY) == pytest.approx(1.25, abs=EXACT)
    assert avoidance_cost(np.full((4, 1), 2.5), 3, 1, gs, COLLISION_PENALTY) == 0.0


def test_gamma_safe_is_the_shell_outside_a_sphere():
    R, shell = 100.0, 15.0
    gs = gamma_safe_of(np.array([[R, R, R]]), np.ones((1, 3)), shell)
    assert gs[0] == pytest.approx(((R + shell) / R) ** 2, rel=EXACT)


def test_altitude_term():
    path = np.zeros((4, 3))
    path[:, 2] = [0.0, 25.0, 200.0, 2995.0]
    # band [20, 3000] with a 10 m margin: (30 - 25)^2 + 0 + (2995 - 2990)^2, over H_s^2
    assert altitude_cost(path, 3, 20.0, 3000.0, H_S, 10.0) == pytest.approx(50.0 / H_S**2, abs=EXACT)
    path[:, 2] = 200.0
    assert altitude_cost(path, 3, 20.0, 3000.0, H_S, 10.0) == 0.0


def test_smoothness_term():
    courses = np.array([0.0, 0.1, 0.3, 0.3])
    climbs = np.array([0.0, 0.0, 0.0, 0.2])
    # ((0.1/0.1)^2 + (0.2/0.1)^2 + (0.2/0.2)^2) / 3
    assert smoothness_cost(courses, climbs, 3, 0.1, 0.2) == pytest.approx(6.0 / 3.0, abs=EXACT)
    # wrapping: a turn across ±π is a small turn
    assert smoothness_cost(np.array([math.pi - 0.05, -math.pi + 0.05]), np.zeros(2), 1, 0.1, 1.0) == pytest.approx(
        1.0, rel=1e-9
    )


# -- rollout -----------------------------------------------------------------------------
def _rollout(
    p0, course0, n, centers, axes, exps, coeffs, tpos=None, tvel=None, limits=LIMITS, dt=0.5, h_min=None, h_max=None
):
    K = centers.shape[0]
    tpos = np.zeros((n + 1, 3)) if tpos is None else tpos
    tvel = np.zeros((n + 1, 3)) if tvel is None else tvel
    lim = StepLimits(
        limits.speed_mps,
        dt,
        limits.max_turn_rate_rad_s * dt,
        limits.max_climb_rad,
        limits.max_dive_rad,
        limits.min_altitude_m if h_min is None else h_min,
        limits.max_altitude_m if h_max is None else h_max,
    )
    lg = LgvfParams(R_D, H_STAR, H_S, math.tan(limits.max_climb_rad), 1.0)
    obs = obstacle_set(centers, axes, exps, np.zeros(K), np.zeros((K, 3)))
    path, courses, climbs, gammas, infl, _ = rollout_one(
        p0, course0, 0.0, n, tpos, tvel, lim, lg, CostWeights(1.0, 1.0, 1.0, 1.0, 1.0), obs, coeffs
    )
    return path, courses, climbs, gammas, infl


def test_rollout_obeys_turn_rate_climb_and_speed():
    # Start far above and pointing away from the target: the field wants a U-turn and a dive.
    n = 40
    far = np.array([[5000.0, 5000.0, 0.0]])
    path, courses, climbs, _, _ = _rollout(
        (600.0, 0.0, 500.0), 0.0, n, far, np.full((1, 3), 10.0), np.ones((1, 3)), np.array([[1.0, 1.0, 0.0]])
    )
    dpsi = np.abs((np.diff(courses) + math.pi) % (2 * math.pi) - math.pi)
    assert dpsi.max() <= LIMITS.max_turn_rate_rad_s * 0.5 + ANGLE_TOL
    assert dpsi.max() == pytest.approx(LIMITS.max_turn_rate_rad_s * 0.5, rel=1e-9)  # saturated
    assert climbs.min() >= -LIMITS.max_dive_rad - ANGLE_TOL
    assert climbs.min() == pytest.approx(-LIMITS.max_dive_rad)  # saturated
    steps = np.linalg.norm(np.diff(path, axis=0), axis=1)
    np.testing.assert_allclose(steps, LIMITS.speed_mps * 0.5, rtol=1e-12)


def test_rollout_keeps_the_altitude_band():
    n = 30
    far = np.array([[5000.0, 5000.0, 0.0]])
    path, _, _, _, _ = _rollout(
        (600.0, 0.0, 500.0),
        0.0,
        n,
        far,
        np.full((1, 3), 10.0),
        np.ones((1, 3)),
        np.array([[1.0, 1.0, 0.0]]),
        h_min=450.0,
    )
    assert path[:, 2].min() >= 450.0 - 1e-9


def test_rollout_flow_is_the_planner_flow():
    """The rollouts' allocation-free modulation equals flowtrack.planner.avoidance.ifds.modulated_velocity."""
    rng = np.random.default_rng(3)
    K = 3
    centers = rng.uniform(-200, 200, (K, 3))
    axes = rng.uniform(20, 80, (K, 3))
    exps = np.array([[1.0, 1.0, 1.0], [1.0, 1.0, 4.0], [2.0, 2.0, 2.0]])
    yaw = rng.uniform(-1, 1, K)
    vel = rng.uniform(-3, 3, (K, 3))
    coeffs = np.column_stack([rng.uniform(0.2, 3, K), rng.uniform(0.2, 3, K), rng.uniform(-3, 3, K)])
    active = np.ones(K, np.bool_)
    for _ in range(50):
        p = rng.uniform(-300, 300, 3)
        u = np.array(
            lgvf_kernel(
                p[0], p[1], p[2], (0.0, 0.0, 0.0, 1.0, 0.0, 0.0), LgvfField(R_D, H_STAR, H_S, 0.27, 20.0, 1.0, MODE_3D)
            )
        )
        out = modulate_point(
            tuple(p),
            tuple(u),
            (0.0, 0.0, 0.0),
            centers,
            obstacle_set(centers, axes, exps, yaw, vel),
            (coeffs[:, 0].copy(), coeffs[:, 1].copy(), np.cos(coeffs[:, 2]), np.sin(coeffs[:, 2])),
            (np.zeros((K, 3)), np.zeros(K), np.zeros(K)),
        )
        ref = flown_velocity(p, u, np.zeros(3), centers, axes, exps, yaw, vel, coeffs, active)
        assert out == tuple(ref)  # the same helpers in the same order: the same bits


def test_rollout_records_gamma_at_its_own_points():
    """gammas[j] is Γ of each obstacle at path[j] (the avoidance cost scores the real path)."""
    n = 25
    centers = np.array([[200.0, 20.0, 0.0], [-100.0, 250.0, 0.0]])
    axes = np.array([[50.0, 50.0, 200.0], [40.0, 60.0, 150.0]])
    exps = np.array([[1.0, 1.0, 4.0], [2.0, 2.0, 2.0]])
    path, _, _, gammas, infl = _rollout(
        (-100.0, 0.0, H_STAR), 0.0, n, centers, axes, exps, np.tile([1.0, 1.0, 0.0], (2, 1))
    )
    for j in range(n + 1):
        for i in range(2):
            assert gammas[j, i] == pytest.approx(gamma(path[j], centers[i], axes[i], exps[i], 0.0), rel=1e-12)
    assert gammas.min() > 1.0  # IFDS keeps the rollout outside both surrogates
    assert infl[0] > infl[1] >= 0.0  # the obstacle in the way bends the flow most


# -- horizon -----------------------------------------------------------------------------
def straight_path(n, speed=20.0, dt=0.5, z=100.0):
    """(n+1, 3): east along y = 0 at height z, one row per step."""
    return np.column_stack([speed * dt * np.arange(n + 1), np.zeros(n + 1), np.full(n + 1, z)])


def encounter(path, centers, axes, vel=None, n_min=5, n_max=30, gap=15.0):
    centers = np.asarray(centers, float).reshape(-1, 3)
    vel = np.zeros_like(centers) if vel is None else np.asarray(vel, float).reshape(-1, 3)
    return encounter_horizon(path, centers, vel, np.asarray(axes, float).reshape(-1, 3), 0.5, 20.0, n_min, n_max, gap)


def test_horizon_runs_past_the_obstacle_the_path_meets():
    # Tower 300 m ahead, 20 m beside the track, R* = 40 m: closest approach at step 30 (300 m);
    # passing it needs (40 + 15)/10 -> 6 steps more
    path = straight_path(60)
    assert encounter(path, [[300.0, 20.0, 100.0]], [[40.0, 40.0, 150.0]], n_max=60) == 36
    # the same tower 200 m ahead: 20 + 6
    assert encounter(path, [[200.0, 20.0, 100.0]], [[40.0, 40.0, 150.0]], n_max=60) == 26


def test_horizon_is_short_when_nothing_is_met_and_clipped_at_n_max():
    path = straight_path(30)
    # 200 m beside the track: beyond R* + gap = 55 m of it at every step -> N_min
    assert encounter(path, [[150.0, 200.0, 100.0]], [[40.0, 40.0, 150.0]]) == 5
    # met at the last row: N_max
    assert encounter(path, [[300.0, 0.0, 100.0]], [[40.0, 40.0, 150.0]]) == 30
    # below the path by more than its height + reach: not met
    assert encounter(path, [[150.0, 0.0, -200.0]], [[40.0, 40.0, 50.0]]) == 5
    # of two obstacles the later encounter sets the horizon
    assert (
        encounter(
            straight_path(60),
            [[100.0, 0.0, 100.0], [250.0, 30.0, 100.0]],
            [[20.0, 20.0, 150.0], [20.0, 20.0, 150.0]],
            n_max=60,
        )
        == 25 + 4
    )


def test_horizon_of_a_moving_threat_follows_its_motion():
    path = straight_path(60)
    # Static 400 m ahead: met at step 40 (N = 40 + 6).  Head-on at 10 m/s it meets the UAV
    # (closing at 30 m/s) after 400/30 = 13.3 s: step 27 (the nearest row), N = 27 + 6.
    axes = [[40.0, 40.0, 150.0]]
    assert encounter(path, [[400.0, 0.0, 100.0]], axes, n_max=60) == 46
    assert encounter(path, [[400.0, 0.0, 100.0]], axes, vel=[[-10.0, 0.0, 0.0]], n_max=60) == 27 + 6
    # moving away faster than the UAV: never met
    assert encounter(path, [[400.0, 0.0, 100.0]], axes, vel=[[30.0, 0.0, 0.0]], n_max=60) == 5


# -- target prediction -------------------------------------------------------------------
@pytest.mark.parametrize("model", list(MotionModel))
def test_target_path_matches_the_tracker(model):
    trk = TargetTracker(model, 2.0, 0.5)
    for k in range(60):
        t = 0.2 * k
        trk.update(Fix(t, (50.0 * math.cos(0.05 * t), 50.0 * math.sin(0.05 * t), 0.0)))
    pos, vel = target_path(trk.estimate_at(12.3), 20, 0.5)
    ref_p, ref_v = trk.predict_path(12.3, 20, 0.5, include_start=True)
    np.testing.assert_allclose(pos, ref_p, rtol=0, atol=1e-9)
    np.testing.assert_allclose(vel, ref_v, rtol=0, atol=1e-9)


# -- PSO ---------------------------------------------------------------------------------
def test_pso_finds_the_optimum_of_a_toy_cost():
    opt = np.array([1.7, -2.5])

    def bowl(X):
        d = X - opt
        d[:, 1] = (d[:, 1] + math.pi) % (2 * math.pi) - math.pi  # periodic second variable
        return (d**2).sum(axis=1)

    res = pso_minimize(
        bowl,
        np.array([0.1, -math.pi]),
        np.array([3.0, math.pi]),
        np.array([False, True]),
        16,
        30,
        np.random.default_rng(1),
        tol=0.0,
    )
    np.testing.assert_allclose(res.x, opt, atol=TOY_TOL)
    assert res.evaluations == 16 * 30


def test_pso_seed_particles_are_evaluated_and_never_beaten_by_worse():
    def cost(X):
        return np.abs(X[:, 0] - 0.5)

    res = pso_minimize(
        cost,
        np.array([0.0]),
        np.array([1.0]),
        np.array([False]),
        4,
        1,
        np.random.default_rng(0),
        seeds=np.array([[0.5], [0.9]]),
    )
    assert res.cost == 0.0 and res.x[0] == 0.5
    np.testing.assert_allclose(res.seed_costs, [0.0, 0.4])


# -- the optimiser -----------------------------------------------------------------------
def _encounter():
    """UAV flying north-east towards a tower that stands on its way to the loiter circle."""
    trk = TargetTracker(MotionModel.CONSTANT_VELOCITY, 2.0, 0.5)
    for k in range(30):
        trk.update(Fix(0.2 * k, (0.0, 0.0, 0.0)))
    K = 3
    centers = np.array([[-200.0, -160.0, 0.0], [900.0, 900.0, 0.0], [-150.0, 200.0, 0.0]])
    pack = ObstaclePack(
        centers, np.tile([45.0, 45.0, 220.0], (K, 1)), np.tile([1.0, 1.0, 4.0], (K, 1)), np.zeros(K), np.zeros((K, 3))
    )
    uav = UavState(6.0, (-420.0, -330.0, 100.0), (14.1, 14.1, 0.0), 20.0, math.radians(40.0), 0.0)
    coeffs = np.tile([CONFIG.avoidance.rho0, CONFIG.avoidance.sigma0, CONFIG.avoidance.theta_rad], (K, 1))
    return trk, pack, uav, coeffs


def test_same_seed_same_inputs_same_choice():
    trk, pack, uav, coeffs = _encounter()
    active = np.array([True, False, True])
    a = RecedingHorizonOptimizer(CONFIG, LIMITS).choose(6.0, uav, trk, pack, active, coeffs)
    b = RecedingHorizonOptimizer(CONFIG, LIMITS).choose(6.0, uav, trk, pack, active, coeffs)
    assert a.iterations > 0, "the encounter must actually be optimised"
    np.testing.assert_array_equal(a.coefficients, b.coefficients)
    np.testing.assert_array_equal(a.planned_path_m, b.planned_path_m)
    assert a.horizon_steps == b.horizon_steps


class _Recording:
    """A rollout backend that hands every call to another and records it."""

    def __init__(self, inner):
        self.inner, self.calls = inner, []
        self.threads, self.runs_beside = inner.threads, inner.runs_beside

    def run(self, X, prob):
        self.calls.append(("run", X.shape[0], prob.opt_idx.size, prob.n_steps))
        return self.inner.run(X, prob)

    def run_beside(self, X, prob, job, coeffs):
        self.calls.append(("run_beside", X.shape[0], prob.opt_idx.size, prob.n_steps))
        return self.inner.run_beside(X, prob, job, coeffs)

    def search(self, start, prob):
        self.calls.append(("search", start.screen.shape[0], prob.opt_idx.size, prob.n_steps))
        return self.inner.search(start, prob)

    def path0(self, n_steps):
        return self.inner.path0(n_steps)

    def infl0(self):
        return self.inner.infl0()

    def warm_up(self):
        self.calls.append(("warm_up",))

    def warm_up_beside(self, job):
        self.calls.append(("warm_up_beside",))


def test_the_optimiser_reaches_its_kernels_only_through_the_backend_protocol():
    trk, pack, uav, coeffs = _encounter()
    active = np.array([True, False, True])
    planner = RecedingHorizonOptimizer(CONFIG, LIMITS)
    rec = _Recording(planner._kernel)
    assert isinstance(rec, RolloutBackend) and isinstance(planner._kernel, RolloutBackend)
    opt = RecedingHorizonOptimizer(CONFIG, LIMITS, backend=rec)
    assert rec.calls == [] and opt.kernel_threads == planner.kernel_threads  # built, not compiled
    opt.warm_up()
    assert rec.calls == [("warm_up",)]
    a = opt.choose(6.0, uav, trk, pack, active, coeffs)
    b = planner.choose(6.0, uav, trk, pack, active, coeffs)
    np.testing.assert_array_equal(a.coefficients, b.coefficients)
    np.testing.assert_array_equal(a.planned_path_m, b.planned_path_m)
    # The horizon rule's default rollout over N_max, the warm one if it differs (not here: the
    # first cycle), one search of the optimised obstacles and the chosen rollout over N_k.
    n_max, n = CONFIG.optimiser.horizon_max_steps, a.horizon_steps
    calls = rec.calls[1:]
    assert calls[0] == ("run", 1, 0, n_max) and calls[-1] == ("run", 1, 0, n)
    assert [c[0] for c in calls] == ["run"] * (len(calls) - 2) + ["search", "run"]
    assert calls[-2][2] == a.optimised.sum() and calls[-2][3] == n
    with pytest.raises(TypeError, match="^RecedingHorizonOptimizer: backend object is not a RolloutBackend$"):
        RecedingHorizonOptimizer(CONFIG, LIMITS, backend=object())


class _Alternating:
    """A core monitor (flowtrack.planner.optimize.cores) that splits every other call."""

    def __init__(self):
        self.n = 0

    def allows(self, threads):
        self.n += 1
        return self.n % 2 == 0


@pytest.mark.skipif(numba.config.NUMBA_NUM_THREADS < 2, reason="needs numba's thread pool of >= 2")
@pytest.mark.parametrize("monitor", ["split", "alternating"])
def test_the_choice_is_the_same_bits_on_one_thread_or_two(monitor, monkeypatch):
    # The batches of rollouts are split over numba's threads (flowtrack.planner.optimize.packed) and
    # sized by MAX_BATCH: each particle's rollout is computed alone, so a whole optimisation
    # (screen, swarm, refinement, hysteresis) must choose the same bits on any thread count
    # and any batching; and so when the backend of two threads runs some calls on one
    # because the machine is busy (flowtrack.planner.optimize.cores), here every other call.
    from flowtrack.planner.optimize import cores

    trk, pack, uav, coeffs = _encounter()
    active = np.array([True, False, True])
    two = RecedingHorizonOptimizer(CONFIG, LIMITS)
    before = numba.get_num_threads()
    numba.set_num_threads(1)
    try:
        one = RecedingHorizonOptimizer(CONFIG, LIMITS)
    finally:
        numba.set_num_threads(before)
    assert (one.kernel_threads, two.kernel_threads) == (1, min(before, MAX_KERNEL_THREADS))
    assert two.kernel_threads >= 2
    # And batched as one swarm at a time (the screen and each refinement iteration in calls
    # of 16, as before MAX_BATCH) against all in one call.
    one._kernel.max_batch = CONFIG.optimiser.pso_particles
    monkeypatch.setattr(cores, "_MONITOR", cores.Pinned(True) if monitor == "split" else _Alternating())
    for t in (6.0, 6.1, 6.2, 7.5):  # a full optimisation, held cycles, and another full one
        a = one.choose(t, uav, trk, pack, active, coeffs)
        b = two.choose(t, uav, trk, pack, active, coeffs)
        assert a.iterations == b.iterations and a.evaluations == b.evaluations
        np.testing.assert_array_equal(a.coefficients, b.coefficients)
        np.testing.assert_array_equal(a.planned_path_m, b.planned_path_m)
        assert (a.cost, a.default_cost) == (b.cost, b.default_cost)
    assert one.stats.full == two.stats.full and len(two.stats.full) >= 2
    k = two._kernel
    assert k.calls >= 8 and k.serial_calls == (0 if monitor == "split" else (k.calls + 1) // 2)


def test_without_a_fast_threading_layer_the_batches_keep_to_one_thread(monkeypatch):
    import flowtrack.planner.optimize.chunks as chunks

    monkeypatch.setattr(chunks, "_fast_threading_layer", lambda: False)
    assert RecedingHorizonOptimizer(CONFIG, LIMITS).kernel_threads == 1


def test_an_optimiser_made_off_the_main_thread_keeps_to_one():
    # A thread pool's task (a Dask worker's, say) must not share numba's thread pool.
    out = []
    t = threading.Thread(target=lambda: out.append(RecedingHorizonOptimizer(CONFIG, LIMITS).kernel_threads))
    t.start()
    t.join()
    assert out == [1]


def test_choice_is_never_worse_than_the_defaults_and_inactive_keep_them():
    trk, pack, uav, coeffs = _encounter()
    active = np.array([True, False, True])
    ch = RecedingHorizonOptimizer(CONFIG, LIMITS).choose(6.0, uav, trk, pack, active, coeffs)
    assert ch.cost <= ch.default_cost
    np.testing.assert_array_equal(ch.coefficients[1], coeffs[1])
    assert not ch.optimised[1]
    assert ch.planned_path_m.shape == (ch.horizon_steps + 1, 3)
    np.testing.assert_allclose(ch.planned_path_m[0], uav.position_m)
    lo = np.array([0.1, 0.05, -math.pi])
    hi = np.array([3.0, 3.0, math.pi])
    assert np.all(ch.coefficients[ch.optimised] >= lo) and np.all(ch.coefficients[ch.optimised] <= hi)


def test_no_active_obstacle_nothing_is_optimised():
    trk, pack, uav, coeffs = _encounter()
    ch = RecedingHorizonOptimizer(CONFIG, LIMITS).choose(6.0, uav, trk, pack, np.zeros(3, bool), coeffs)
    np.testing.assert_array_equal(ch.coefficients, coeffs)
    assert (ch.horizon_steps, ch.evaluations, ch.iterations) == (0, 0, 0)
    assert ch.planned_path_m.shape == (0, 3)
    assert not ch.optimised.any()


def test_far_obstacle_without_influence_is_not_optimised():
    trk, pack, uav, coeffs = _encounter()
    # IFDS influence decays only as a power of Γ (1.3 km away it still bends the flow by ~8 %
    # of V0, and is optimised); 60 km away it cannot bend the flow over the horizon.
    pack.centers[1] = (60e3, 60e3, 0.0)
    ch = RecedingHorizonOptimizer(CONFIG, LIMITS).choose(6.0, uav, trk, pack, np.array([False, True, False]), coeffs)
    assert ch.iterations == 0 and not ch.optimised.any()
    np.testing.assert_array_equal(ch.coefficients, coeffs)


# -- the search's steps (tests/support/reference/search_reference.py, the search kernel's reference) --
class _Bowl:
    """A rollout cost replaced by a bowl at x_star (θ periodic), counting the batches."""

    def __init__(self, x_star):
        self.x_star = np.asarray(x_star, float)
        self.calls = []

    def __call__(self, X):
        self.calls.append(X.shape[0])
        d = X - self.x_star
        d[:, 2::3] = 2.0 * np.sin(0.5 * d[:, 2::3])
        return (d * d).sum(axis=1), np.zeros(X.shape[0])


class _TwoBasins(_Bowl):
    """A bowl at x_star (θ near 0) and a shallower one at θ = π (0.1 higher at its bottom)."""

    def __call__(self, X):
        near, _ = super().__call__(X)
        far = X.copy()
        far[:, 2] = far[:, 2] - math.pi
        d = far - np.array([2.5, 0.5, 0.0])
        d[:, 2] = 2.0 * np.sin(0.5 * d[:, 2])
        return np.minimum(near, 0.1 + (d * d).sum(axis=1)), np.zeros(X.shape[0])


def _bounds_of(m):
    lo = np.tile([0.1, 0.05, -math.pi], m)
    hi = np.tile([3.0, 3.0, math.pi], m)
    return lo, hi, np.tile([False, False, True], m)


MAX_BATCH = 128


def test_compass_refinement_descends_to_the_bottom_of_the_basin():
    x_star = [0.7, 1.9, math.pi - 0.05, 2.2, 0.4, -1.0]  # θ near the seam
    run = _Bowl(x_star)
    x0 = np.array([1.0, 1.6, -math.pi + 0.1, 2.0, 0.6, -0.8])
    f0 = float(run(x0[None])[0][0])
    run.calls.clear()
    x, f, n = search_reference.refine(run, x0[None], [f0], _bounds_of(2), 30, MAX_BATCH, REFINE_STEP)
    assert f < 1e-4 * f0
    d = x - np.asarray(x_star)
    d[2::3] = (d[2::3] + math.pi) % (2 * math.pi) - math.pi
    assert np.max(np.abs(d)) < 0.01
    # 2 axis moves per variable and 4 diagonal (ρ0, σ0) moves per obstacle, each iteration in
    # one batch (at most max_batch)
    assert n == 30 * (12 + 8) and sum(run.calls) == n
    assert run.calls == [12 + 8] * 30


def test_compass_refinement_stays_in_bounds_and_never_climbs():
    run = _Bowl([5.0, -1.0, 0.0])  # the minimum lies outside the box
    lo, hi, per = _bounds_of(1)
    x0 = np.array([2.9, 0.1, 0.5])
    f0 = float(run(x0[None])[0][0])
    x, f, _ = search_reference.refine(run, x0[None], [f0], (lo, hi, per), 20, MAX_BATCH, REFINE_STEP)
    assert f <= f0 and np.all(x >= lo) and np.all(x <= hi)
    assert x[0] == pytest.approx(3.0) and x[1] == pytest.approx(0.05)
    x, f, n = search_reference.refine(run, x0[None], [f0], (lo, hi, per), 0, MAX_BATCH, REFINE_STEP)
    assert (x.tolist(), f, n) == (x0.tolist(), f0, 0)


def test_refinement_from_both_sides_finds_the_deeper_basin():
    run = _TwoBasins([1.2, 0.8, 0.1])
    bounds = _bounds_of(1)
    in_far = np.array([2.4, 0.6, math.pi - 0.2])  # the swarm's best, in the shallow basin
    in_near = np.array([1.0, 1.0, 0.4])  # a particle on the other side
    f = run(np.stack([in_far, in_near]))[0]
    assert f[0] < f[1]  # the swarm would refine the wrong one
    x1, f1, _ = search_reference.refine(run, in_far[None], f[:1], bounds, 12, MAX_BATCH, REFINE_STEP)
    assert 0.1 <= f1 < f[0]  # alone it stays in its basin
    x2, f2, n = search_reference.refine(run, np.stack([in_far, in_near]), f, bounds, 12, MAX_BATCH, REFINE_STEP)
    assert f2 < 1e-3 and n == 12 * 2 * (6 + 4)


def test_refinement_starts_the_best_the_warm_and_the_best_turning_the_other_way():
    pbest = np.array([[1.5, 1.0, 0.2], [1.0, 1.0, 0.1], [1.0, 1.0, 3.0], [2.0, 1.0, -2.9], [1.0, 2.0, 0.3]])
    pcost = np.array([1.2, 1.0, 3.0, 2.0, 1.5])
    X, f = search_reference.refine_starts(PsoResult(pbest[1], 1.0, 80, 4, np.zeros(2), pbest, pcost))
    np.testing.assert_array_equal(X, pbest[[1, 0, 3]])
    np.testing.assert_array_equal(f, [1.0, 1.2, 2.0])
    # the warm start is the best and nothing turns the other way: one start
    same_side = pbest.copy()
    same_side[:, 2] = 0.2
    X, f = search_reference.refine_starts(PsoResult(same_side[0], 1.2, 80, 4, np.zeros(2), same_side, pcost))
    assert X.shape == (1, 3)


def test_the_kernels_refinement_starts_are_the_references():
    # pso_kernel._refine_starts_into against the reference on random swarms (NaN costs too).
    rng = np.random.default_rng(5)
    for trial in range(200):
        P, M = int(rng.integers(2, 17)), int(rng.integers(1, 4))
        pbest = rng.uniform(-math.pi, math.pi, (P, 3 * M))
        pcost = rng.uniform(0.0, 2.0, P)
        pcost[rng.random(P) < 0.1] = np.nan
        g = int(rng.integers(0, P))
        gbest = pbest[g].copy() if trial % 3 else pbest[0] + 1e-10
        want_X, want_f = search_reference.refine_starts(PsoResult(gbest, 0.5, 0, 0, np.zeros(2), pbest, pcost))
        X0, f0 = np.empty((REFINE_STARTS_MAX, 3 * M)), np.empty(REFINE_STARTS_MAX)
        n = _refine_starts_into(gbest, 0.5, pbest, pcost, REFINE_STARTS, X0, f0)
        np.testing.assert_array_equal(X0[:n], want_X)
        np.testing.assert_array_equal(f0[:n], want_f)


def test_screen_seeds_the_swarm_with_the_best_of_a_latin_hypercube():
    run = _Bowl([2.6, 0.3, 2.0])
    lo, hi, per = _bounds_of(1)
    given = np.array([[1.0, 1.0, 0.0], [1.2, 0.9, 0.1]])
    X = search_reference.screen_points(
        given, (lo, hi, per), 10_000, CONFIG.optimiser.pso_particles, np.random.default_rng(3), CONFIG.optimiser
    )
    seeds, n = search_reference.screen(run, given, X, MAX_BATCH, SCREEN_SEEDS)
    assert n == SCREEN_SAMPLES + 32 and seeds.shape == (2 + SCREEN_SEEDS, 3)  # + the fixed points
    np.testing.assert_array_equal(seeds[:2], given)
    f = run(seeds)[0]
    # the screened seeds are better than the given ones and sorted, and every screened point is
    # inside the bounds
    assert np.all(f[2:] < f[:2].min()) and np.all(np.diff(f[2:]) >= 0)
    assert np.all(seeds >= lo) and np.all(seeds <= hi)


def test_screen_scores_only_the_corners_when_the_budget_is_small():
    bounds = _bounds_of(2)
    given = np.array([[1.0, 1.0, 0.0, 1.0, 1.0, 0.0], [1.2, 0.9, 0.1, 1.0, 1.0, 0.0]])
    P, o = CONFIG.optimiser.pso_particles, CONFIG.optimiser
    # default + warm, the screen, the swarm's least iterations, one refinement iteration (20 moves)
    least = 2 + SCREEN_SAMPLES + 2 * 32 + P * (MIN_PSO_ITERATIONS + 1) + 20
    enough = math.ceil(least / FIXED_POINTS_FIT)
    for budget, fixed in ((enough, 64), (enough - 1, 16)):
        X = search_reference.screen_points(given, bounds, budget, P, np.random.default_rng(3), o)
        assert X.shape[0] == SCREEN_SAMPLES + fixed
        start = search_start(given, Bounds(*bounds), Budget(3, 10, 10 * budget, budget), np.random.default_rng(3), P, o)
        np.testing.assert_array_equal(start.screen, X)  # the kernel's screen: the same points


def test_fixed_points_move_one_obstacle_at_a_time():
    from flowtrack.planner.optimize.screen import (
        EDGE_RHO_FRACTIONS,
        EDGE_SIGMA_FRACTIONS,
        VALLEY_RHO_FRACTIONS,
        VALLEY_SIGMAS,
        fixed_points,
    )

    lo, hi, _ = _bounds_of(2)
    x = np.array([1.0, 1.0, 0.5, 2.0, 0.5, -1.0])
    corners_only = fixed_points(x, lo, hi, full=False)
    assert corners_only.shape == (16, 6)
    c = fixed_points(x, lo, hi)
    n = 32
    assert c.shape == (2 * n, 6)
    np.testing.assert_array_equal(c[:n, 3:], np.tile(x[3:], (n, 1)))  # the other one kept
    np.testing.assert_array_equal(c[n:, :3], np.tile(x[:3], (n, 1)))
    both = (0.0, -math.pi)
    corners = {(a, b, t) for a in (0.1, 3.0) for b in (0.05, 3.0) for t in both}
    rho_max = {(3.0, 0.05 + f * 2.95, t) for f in EDGE_SIGMA_FRACTIONS for t in both}
    sigma_max = {(0.1 + f * 2.9, 3.0, t) for f in EDGE_RHO_FRACTIONS for t in both}
    valley = {(0.1 + f * 2.9, s, 0.0) for f in VALLEY_RHO_FRACTIONS for s in VALLEY_SIGMAS}
    want = corners | rho_max | sigma_max | valley
    assert len(want) == n
    assert {tuple(r) for r in c[:n, :3]} == want
    assert {tuple(r) for r in c[n:, 3:]} == want
    assert {tuple(r) for r in corners_only[:8, :3]} == corners


def test_stats_time_every_cycle_and_the_full_optimisations_inside_the_planner_cycle():
    from flowtrack.sim.run.loop import run_scenario
    from flowtrack.sim.scenario.loader import load_scenario

    scenario = load_scenario(
        Path(__file__).resolve().parents[2] / "scenarios" / "circle-cutter.toml",
        model="point-mass",
        overrides={"duration_s": 20.0},
    )
    opts = []
    result = run_scenario(scenario, on_planner=lambda p: opts.append(p.avoid.optimizer))
    st = opts[0].stats
    assert len(st.full) >= 2
    assert 0.0 < st.kernel_s < st.choose_s
    assert 0.0 < st.full_s < st.choose_s
    assert st.choose_s <= result.planner.planner_ms.sum() / 1e3


@pytest.mark.parametrize(
    "name, extra",
    [
        ("obstacle-field", {}),
        ("circle-cutter", {}),
        ("moving-threat", {}),
        # 5 optimised: a screen of 192 points, over MAX_BATCH
        ("obstacle-field", {"planner.max_active_obstacles": 5}),
    ],
)
def test_the_one_call_search_chooses_the_bits_of_the_python_search(name, extra, monkeypatch):
    # flowtrack.planner.optimize.pso_kernel.search_packed runs the screen, the swarm and the compass
    # refinement in one kernel call; tests/support/reference/search_reference.py runs them step by step
    # in Python over the same rollouts (pso_minimize for the swarm): the same flight, cycle for
    # cycle.
    from flowtrack.sim.run.loop import run_scenario
    from flowtrack.sim.scenario.loader import load_scenario
    from flowtrack.sim.scenario.paths import SCENARIOS_DIR

    def python_search(self, x_warm, x_def, bounds, prob, time_s):
        return search_reference.search(
            lambda X: self._calls.run(X, prob),
            x_warm,
            x_def,
            bounds,
            prob.n_steps,
            prob.sub.size,
            self.work_budget,
            self.n_particles,
            self.config.optimiser,
            self._rng.seeded((self.seed, int(round(time_s * 1000.0)))),
            self._kernel.max_batch,
        )

    sc = load_scenario(
        SCENARIOS_DIR / f"{name}.toml",
        model="point-mass",
        overrides={"planner.optimize": True, "duration_s": 60.0, **extra},
    )
    flights = {}
    for one_call in (True, False):
        if not one_call:
            monkeypatch.setattr(RecedingHorizonOptimizer, "_search", python_search)
        opts = []
        r = run_scenario(sc, on_planner=lambda pl: opts.append(pl.avoid.optimizer))
        flights[one_call] = (r, opts[0].stats.full)
    (a, fa), (b, fb) = flights[True], flights[False]
    assert len(fa) > 5 and fa == fb, "the same rollouts and swarm iterations in every full optimisation"
    np.testing.assert_array_equal(a.vehicle.uav_position_m, b.vehicle.uav_position_m)
    np.testing.assert_array_equal(a.planner.coefficients, b.planner.coefficients)
    np.testing.assert_array_equal(a.planner.horizon_steps, b.planner.horizon_steps)


def test_the_backend_has_no_default_path_before_its_first_batch():
    from flowtrack.planner.optimize.batched import BatchedKernel

    kernel = BatchedKernel(np.zeros(8), 4, 11)
    with pytest.raises(RuntimeError, match=r"^BatchedKernel: no batch run yet$"):
        kernel.path0(10)
    with pytest.raises(RuntimeError, match=r"^BatchedKernel: no batch run yet$"):
        kernel.infl0()
