"""A rollout batch and the turn guard's decision at the same time, on two threads (docs/method.md
§6.6, "The guard beside the last rollout")."""

from __future__ import annotations

import numpy as np
from numba import njit, prange

from flowtrack.planner.avoidance.guard_kernel import guard_choose_packed, guard_reaches_packed
from flowtrack.planner.optimize.chunks import check_chunk0, chunk0_unchecked
from flowtrack.planner.optimize.packed import unpack_problem, workspace_of


@njit(cache=True, parallel=True)
def evaluate_beside_guard(X, problem, data, g_head, g_coeffs, g_tail, g_result):
    """flowtrack.planner.optimize.chunks.evaluate_packed of a batch that fits chunk 0 on one
    thread, and the turn guard's decision on another (flowtrack.planner.avoidance.guard.
    guard_choose_packed of ``g_head`` (its arguments before the coefficients, a plain tuple:
    GuardJob.head), ``g_coeffs`` and ``g_tail`` (those after: GuardJob.tail)); the guard's
    (sign, turn steps, flow margin, chosen margin) go to ``g_result``.  Each is the
    computation it is alone, so both give the same bits as when called one after the other.
    When the guard's rollout cannot meet any surrogate (guard_reaches_packed: its decision is
    to follow the flow without a rollout) the batch runs alone on this thread, without a
    parallel launch."""
    check_chunk0(X, workspace_of(data))
    if not guard_reaches_packed(g_head[0], g_head[3], g_head[4], g_head[5], g_head[6], g_head[7]):
        chunk0_unchecked(X, unpack_problem(problem), workspace_of(data))
        g_result[0] = 0.0
        g_result[1] = 0.0
        g_result[2] = np.inf
        g_result[3] = np.inf
        return
    for task in prange(2):
        if task == 0:
            chunk0_unchecked(X, unpack_problem(problem), workspace_of(data))
        else:
            sign, steps, flow, best = guard_choose_packed(
                g_head[0],
                g_head[1],
                g_head[2],
                g_head[3],
                g_head[4],
                g_head[5],
                g_head[6],
                g_head[7],
                g_coeffs,
                g_tail[0],
                g_tail[1],
                g_tail[2],
            )
            g_result[0] = sign
            g_result[1] = steps
            g_result[2] = flow
            g_result[3] = best
