"""The packed entry kernels (planner/optimize/chunks.py, planner/optimize/pso_kernel.py) against the
unpacked ones: the same rollout costs, and the one-call PSO equal bit for bit to pso_minimize
over the same rollouts; the packed layouts (planner/optimize/packed.py) against their
records."""

from __future__ import annotations

import math

import numpy as np
import pytest
from test_rollout_batch import _case

from flowtrack.planner.avoidance.obstacles import obstacle_set
from flowtrack.planner.optimize.chunks import MIN_CHUNK_PARTICLES, evaluate_chunk0, evaluate_packed
from flowtrack.planner.optimize.packed import (
    PARAMS,
    PackedBuffers,
    PackedObstacles,
    Workspace,
    pack_problem,
    rollout_params,
    unpack_params,
    unpack_problem,
    workspace_of,
)
from flowtrack.planner.optimize.pso import pso_minimize, pso_start
from flowtrack.planner.optimize.pso_kernel import pso_packed
from flowtrack.planner.optimize.records import RolloutProblem, rollout_buffers
from flowtrack.planner.optimize.rollout import evaluate_batch
from flowtrack.planner.optimize.rules import RHO0_BOUNDS, SIGMA0_BOUNDS, THETA_BOUNDS
from flowtrack.planner.types import CostWeights, LgvfParams, StepLimits


def _packed_case(seed):
    X, opt_idx, base, p0, c0, g0, n, tpos, tvel, lim, lg, w, obstacles = _case(seed)
    obs = obstacle_set(*obstacles[:5], obstacles[5])
    state = np.array([*p0, c0, g0])
    return X, opt_idx, base, p0, c0, g0, state, n, tpos, tvel, lim, lg, w, obs


def _problem(opt_idx, base, state, n, tpos, tvel, lim, lg, w, obs) -> tuple:
    return pack_problem(opt_idx, base, state, n, tpos, tvel, rollout_params(lim, lg, w), PackedObstacles.of(obs))


def _rows(chunked: np.ndarray, P: int) -> np.ndarray:
    """Rows 0..P−1 of a (C, Pc, ...) buffer whose batch of P was split evenly over
    min(C, P // MIN_CHUNK_PARTICLES) chunks (all in chunk 0 when that is below 2)."""
    C, Pc = chunked.shape[0], chunked.shape[1]
    used = max(1, min(C, P // MIN_CHUNK_PARTICLES), -(-P // Pc))
    h = -(-P // used)
    return np.concatenate([chunked[c, : min(P, (c + 1) * h) - c * h] for c in range(used)])


@pytest.mark.parametrize("spare", [0, 2])
@pytest.mark.parametrize("chunks", [1, 2, 3])
@pytest.mark.parametrize("seed", range(20))
def test_packed_rollout_equals_the_unpacked_one(seed, chunks, spare):
    # Split over 1, 2 or 3 threads' chunks, every particle's rollout is the same bits; with
    # buffers just large enough (spare = 0) a batch too small for the threads still takes as
    # many chunks as its rows need (a chunk holds only ⌈capacity / chunks⌉).
    X, opt_idx, base, p0, c0, g0, state, n, tpos, tvel, lim, lg, w, obs = _packed_case(seed)
    P, K = X.shape[0], obs.centers.shape[0]
    b = rollout_buffers(P, 31, K)
    evaluate_batch(X, opt_idx, base, RolloutProblem(p0, c0, g0, n, tpos, tvel, lim, lg, w, obs), b)
    pb = PackedBuffers(P + spare, 31, K, chunks)
    assert pb.chunks == min(chunks, P + spare)
    evaluate_packed(X, _problem(opt_idx, base, state, n, tpos, tvel, lim, lg, w, obs), pb.data)
    np.testing.assert_array_equal(pb.costs[:P], b.costs)
    np.testing.assert_array_equal(pb.avoid[:P], b.avoid)
    np.testing.assert_array_equal(_rows(pb.arrays.path, P), b.path)
    np.testing.assert_array_equal(_rows(pb.arrays.infl, P), b.infl)
    np.testing.assert_array_equal(_rows(pb.arrays.gamma, P), b.gamma)
    np.testing.assert_array_equal(pb.path0, b.path[0])
    np.testing.assert_array_equal(pb.infl0, b.infl[0])


@pytest.mark.parametrize("chunks", [1, 2, 3])
def test_a_batch_larger_than_the_buffers_is_refused(chunks):
    # Capacity 4 on 3 chunks holds 3 × 2 rows in its chunks but 4 costs: 5 is refused.
    X, opt_idx, base, p0, c0, g0, state, n, tpos, tvel, lim, lg, w, obs = _packed_case(3)
    K = obs.centers.shape[0]
    X = np.ascontiguousarray(np.resize(X, (5, X.shape[1])))
    pb = PackedBuffers(4, 31, K, chunks)
    with pytest.raises(ValueError, match="more candidates than the buffers hold"):
        evaluate_packed(X, _problem(opt_idx, base, state, n, tpos, tvel, lim, lg, w, obs), pb.data)


@pytest.mark.parametrize("chunks", [1, 2])
@pytest.mark.parametrize("seed", range(12))
@pytest.mark.parametrize("iterations", [2, 12])
def test_one_call_pso_equals_pso_minimize(seed, iterations, chunks):
    X, opt_idx, base, p0, c0, g0, state, n, tpos, tvel, lim, lg, w, obs = _packed_case(seed)
    K, M = obs.centers.shape[0], opt_idx.shape[0]
    if M == 0:
        opt_idx = np.array([0], np.int64)
        M = 1
    P = 16
    lower = np.tile([RHO0_BOUNDS[0], SIGMA0_BOUNDS[0], THETA_BOUNDS[0]], M)
    upper = np.tile([RHO0_BOUNDS[1], SIGMA0_BOUNDS[1], THETA_BOUNDS[1]], M)
    periodic = np.tile([False, False, True], M)
    seeds = np.stack([base[opt_idx].ravel(), np.tile([1.0, 1.0, 0.0], M)])
    b = rollout_buffers(P, 31, K)
    last_avoid = {"v": np.inf}

    def batch(Xc):
        evaluate_batch(
            np.ascontiguousarray(Xc), opt_idx, base, RolloutProblem(p0, c0, g0, n, tpos, tvel, lim, lg, w, obs), b
        )
        last_avoid["v"] = float(b.avoid[int(np.argmin(b.costs))])
        return b.costs

    ref = pso_minimize(
        batch,
        lower,
        upper,
        periodic,
        P,
        iterations,
        np.random.default_rng([seed, 7]),
        seeds=seeds,
        can_stop=lambda k: last_avoid["v"] == 0.0,
    )
    pb = PackedBuffers(P, 31, K, chunks)
    swarm = pso_start(lower, upper, P, iterations, np.random.default_rng([seed, 7]), seeds)
    out_x, seed_costs = np.empty(3 * M), np.empty(2)
    pbest, pcost = np.empty((P, 3 * M)), np.empty(P)
    cost, evaluations, it = pso_packed(
        swarm,
        (lower, upper, periodic),
        iterations,
        2,
        True,
        _problem(opt_idx, base, state, n, tpos, tvel, lim, lg, w, obs),
        pb.data,
        (out_x, seed_costs, pbest, pcost),
    )
    assert (evaluations, it) == (ref.evaluations, ref.iterations)
    assert cost == ref.cost
    np.testing.assert_array_equal(out_x, ref.x)
    np.testing.assert_array_equal(seed_costs, ref.seed_costs)
    np.testing.assert_array_equal(pbest, ref.pbest)
    np.testing.assert_array_equal(pcost, ref.pcost)
    assert math.isfinite(cost)


def test_a_batch_larger_than_chunk_zero_is_refused_on_one_thread():
    # evaluate_chunk0 (the rollout beside the turn guard) runs on chunk 0 alone: capacity 4 on
    # 2 chunks holds 2 rows there, so 3 are refused.
    X, opt_idx, base, p0, c0, g0, state, n, tpos, tvel, lim, lg, w, obs = _packed_case(3)
    K = obs.centers.shape[0]
    X = np.ascontiguousarray(np.resize(X, (3, X.shape[1])))
    pb = PackedBuffers(4, 31, K, 2)
    pp = unpack_problem(_problem(opt_idx, base, state, n, tpos, tvel, lim, lg, w, obs))
    with pytest.raises(ValueError, match="^evaluate_chunk0: more candidates than a chunk holds$"):
        evaluate_chunk0(X, pp, pb.arrays)
    evaluate_chunk0(X[:2], pp, pb.arrays)
    assert np.isfinite(pb.costs[:2]).all()


@pytest.mark.parametrize("P, N1, K, chunks", [(16, 31, 3, 2), (5, 4, 1, 3), (128, 61, 10, 4)])
def test_the_packed_buffers_are_disjoint_views_of_one_array(P, N1, K, chunks):
    # Each Workspace array its own aligned stretch of one array, in the field order, the
    # shapes of the layout; every float of the array but the header and the padding is in
    # exactly one of them.
    pb = PackedBuffers(P, N1, K, chunks)
    C, Pc = pb.chunks, -(-P // pb.chunks)
    ws = pb.arrays
    again = workspace_of(pb.data)
    assert isinstance(ws, Workspace) and all(a.ctypes.data == b.ctypes.data for a, b in zip(ws, again))
    assert [a.shape for a in ws] == [
        (C, 9, K, Pc),
        (C, 13, Pc),
        (C, K, 3),
        (C, Pc, N1, 3),
        (C, 2, Pc, N1),
        (C, Pc, N1, K),
        (C, Pc, K),
        (C, 15, Pc),
        (2, P),
    ]
    base = pb.data.ctypes.data
    starts = [(a.ctypes.data - base) // 8 for a in ws]
    assert starts == sorted(starts) and all(s % 8 == 0 for s in starts)
    owner = np.zeros(pb.data.size, int)
    for k, a in enumerate(ws, 1):
        assert a.flags.c_contiguous and np.shares_memory(a, pb.data)
        owner[starts[k - 1] : starts[k - 1] + a.size] += k
        a[...] = k
    assert set(np.unique(owner)) <= set(range(len(ws) + 1))  # no float in two arrays
    np.testing.assert_array_equal(pb.data[owner > 0], owner[owner > 0])


def test_the_params_array_is_the_records_fields_in_order():
    # The packed offsets come from the records' fields: every field round-trips.
    lim = StepLimits(*np.arange(1.0, 8.0))
    lg = LgvfParams(8.0, 9.0, 10.0, 11.0, 12.0, 13)
    w = CostWeights(14.0, 15.0, 16.0, 17.0, 18.0)
    p = rollout_params(lim, lg, w)
    assert p.shape == (len(PARAMS),) and list(p) == list(np.arange(1.0, 19.0))
    assert unpack_params(p) == (lim, lg, w) and isinstance(unpack_params(p)[1].mode, int)
