"""The search's table of flown candidates (planner/optimize/memo.py): a batch with repeated
candidates gets the costs a plain batch gets, bit for bit, and flies each new candidate once."""

from __future__ import annotations

import numpy as np
import pytest
from numba import njit
from test_pso_kernel import _packed_case, _problem

from flowtrack.planner.optimize.chunks import evaluate_packed
from flowtrack.planner.optimize.memo import MEMO_SLOTS, evaluate_memo, memo_begin, memo_table
from flowtrack.planner.optimize.packed import PackedBuffers, unpack_problem, workspace_of


@njit(cache=True)
def _memo_packed(X, problem, data, memo):
    evaluate_memo(X, unpack_problem(problem), workspace_of(data), memo)


def _plain(X, problem, K):
    pb = PackedBuffers(X.shape[0], 31, K, 1)
    evaluate_packed(np.ascontiguousarray(X), problem, pb.data)
    return pb.costs[: X.shape[0]].copy(), pb.avoid[: X.shape[0]].copy()


@pytest.mark.parametrize("chunks", [1, 2])
@pytest.mark.parametrize("seed", range(6))
def test_repeated_candidates_get_the_plain_costs(seed, chunks):
    X, opt_idx, base, p0, c0, g0, state, n, tpos, tvel, lim, lg, w, obs = _packed_case(seed)
    if opt_idx.shape[0] == 0:  # a case without decision variables: optimise obstacle 0
        opt_idx = np.array([0], np.int64)
        X = np.column_stack([np.linspace(0.2, 2.8, X.shape[0]), np.full(X.shape[0], 1.5), np.zeros(X.shape[0])])
    K = obs.centers.shape[0]
    problem = _problem(opt_idx, base, state, n, tpos, tvel, lim, lg, w, obs)
    P = X.shape[0]
    cap = 2 * P
    pb = PackedBuffers(cap, 31, K, chunks)
    memo = memo_table(X.shape[1], cap)
    memo_begin(memo)
    # First batch: X twice over (each row's second copy within the same batch).
    twice = np.ascontiguousarray(np.concatenate([X, X[::-1]]))
    _memo_packed(twice, problem, pb.data, memo)
    costs, avoid = _plain(twice, problem, K)
    np.testing.assert_array_equal(pb.costs[: 2 * P], costs)
    np.testing.assert_array_equal(pb.avoid[: 2 * P], avoid)
    distinct = len({r.tobytes() for r in X})
    assert memo[5][2] == distinct  # the filled slots: each distinct candidate kept once
    # Second batch: the old rows (from the table) between new ones (θ moved by a step).
    moved = X.copy()
    moved[:, 2] += 0.125
    mixed = np.ascontiguousarray(np.stack([moved, X], axis=1).reshape(2 * P, -1))
    _memo_packed(mixed, problem, pb.data, memo)
    costs, avoid = _plain(mixed, problem, K)
    np.testing.assert_array_equal(pb.costs[: 2 * P], costs)
    np.testing.assert_array_equal(pb.avoid[: 2 * P], avoid)
    assert memo[5][2] == distinct + len({r.tobytes() for r in moved})


def test_a_new_search_forgets_the_last_ones_candidates():
    X, opt_idx, base, p0, c0, g0, state, n, tpos, tvel, lim, lg, w, obs = _packed_case(1)
    K = obs.centers.shape[0]
    problem = _problem(opt_idx, base, state, n, tpos, tvel, lim, lg, w, obs)
    other = _problem(opt_idx, base, state, max(n - 3, 1), tpos, tvel, lim, lg, w, obs)
    X = np.ascontiguousarray(X)
    P = X.shape[0]
    pb = PackedBuffers(P, 31, K, 1)
    memo = memo_table(X.shape[1], P)
    memo_begin(memo)
    _memo_packed(X, problem, pb.data, memo)
    memo_begin(memo)  # another search: another problem, the same candidates flown afresh
    _memo_packed(X, other, pb.data, memo)
    costs, _ = _plain(X, other, K)
    np.testing.assert_array_equal(pb.costs[:P], costs)


def test_a_full_table_flies_the_rest_unkept():
    X, opt_idx, base, p0, c0, g0, state, n, tpos, tvel, lim, lg, w, obs = _packed_case(2)
    K = obs.centers.shape[0]
    problem = _problem(opt_idx, base, state, n, tpos, tvel, lim, lg, w, obs)
    X = np.ascontiguousarray(X)
    P = X.shape[0]
    pb = PackedBuffers(P, 31, K, 1)
    memo = memo_table(X.shape[1], P)
    memo_begin(memo)
    memo[5][2] = MEMO_SLOTS // 2  # as if half the slots were filled: no room left
    _memo_packed(X, problem, pb.data, memo)
    costs, avoid = _plain(X, problem, K)
    np.testing.assert_array_equal(pb.costs[:P], costs)
    np.testing.assert_array_equal(pb.avoid[:P], avoid)
    assert memo[5][2] == MEMO_SLOTS // 2
