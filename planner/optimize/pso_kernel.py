"""The search of a full optimisation in one kernel call: the screen, the swarm and the compass
refinement (docs/method.md §6.6).

:func:`pso_swarm` is :func:`flowtrack.planner.optimize.pso.pso_minimize` with the rollout batch
as its cost: the same arithmetic in the same order, the random numbers drawn up front from the
same Generator in the same order (:func:`flowtrack.planner.optimize.pso.pso_start`), so both
give the same result bit for bit (tested).  :func:`search_packed` runs the screen, that swarm
and the compass refinement of one full optimisation, as the Python reference of them does
(tests/support/reference/search_reference.py: the same arithmetic in the same order; the screen's
points and the random numbers drawn by the caller, flowtrack.planner.optimize.search), while
Python is entered once per optimisation.  The entry kernels called from Python take their
arguments packed (flowtrack.planner.optimize.packed); the steps take records.

The steps that call the rollouts (the screen, the swarm, the compass) are ``inline="always"``:
numba re-optimises every kernel a compiled function calls inside it, so each step compiled
apart cost one more optimisation of the whole rollout (cold compile time, issue 29).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numba import njit

from flowtrack.planner.optimize.chunks import evaluate_chunks
from flowtrack.planner.optimize.packed import unpack_problem, workspace_of
from flowtrack.planner.optimize.pso import (
    EARLY_STOP_PATIENCE,
    EARLY_STOP_TOL,
    PSO_C1,
    PSO_C2,
    PSO_INERTIA,
    PSO_VMAX_FRACTION,
)
from flowtrack.planner.optimize.records import Bounds, SearchSettings, Swarm

REFINE_STARTS_MAX = 3
"""Rows of the refinement's starts the kernel holds (flowtrack.planner.optimize.screen.REFINE_STARTS)."""


class PsoOut(NamedTuple):
    """What :func:`pso_swarm` writes: the best point ``x`` (D,), the first costs of the seeds
    ``seed_costs`` (S,), every particle's best point ``pbest`` (P, D) and cost ``pcost`` (P,)."""

    x: np.ndarray
    seed_costs: np.ndarray
    pbest: np.ndarray
    pcost: np.ndarray


@njit(cache=True)
def _argmin(a):
    """np.argmin of a 1-D array (the first minimum; the first NaN if any)."""
    best = 0
    for k in range(a.shape[0]):
        if a[k] != a[k]:
            return k
        if a[k] < a[best]:
            best = k
    return best


@njit(cache=True, inline="always")
def pso_swarm(sw, bn, n_iterations, n_seed, stop_when_clear, pp, ws, res):
    """PSO over the rollout cost (flowtrack.planner.optimize.pso.pso_minimize, same order of
    operations) of the Swarm ``sw`` (its ``x``, ``v`` updated in place) in the Bounds ``bn``;
    candidates as in :func:`~flowtrack.planner.optimize.chunks.evaluate_chunks` for the
    PackedProblem ``pp`` on the Workspace ``ws``.  The early stop needs J_avoid = 0 at the
    last batch's best when ``stop_when_clear``.  Writes the PsoOut ``res`` (the first
    ``n_seed`` costs in its ``seed_costs``).

    Returns (best cost, evaluations, iterations).
    """
    x, v, rand = sw
    lower, upper, periodic = bn
    P, D = x.shape
    costs = ws.out[0]
    avoid = ws.out[1]
    span = upper - lower
    vmax = PSO_VMAX_FRACTION * span
    evaluate_chunks(x, pp, ws)
    for k in range(n_seed):
        res.seed_costs[k] = costs[k]
    evaluations = P
    pbest = x.copy()
    pcost = costs[:P].copy()
    g = _argmin(pcost)
    gbest = pbest[g].copy()
    gcost = pcost[g]
    stall = 0
    it = 1
    while it < n_iterations:
        r = rand[it - 1]
        for k in range(P):
            for d in range(D):
                dp = pbest[k, d] - x[k, d]
                dg = gbest[d] - x[k, d]
                if periodic[d]:
                    half = 0.5 * span[d]
                    dp = (dp + half) % span[d] - half
                    dg = (dg + half) % span[d] - half
                vk = PSO_INERTIA * v[k, d] + PSO_C1 * r[0, k, d] * dp + PSO_C2 * r[1, k, d] * dg
                vk = min(max(vk, -vmax[d]), vmax[d])
                xk = x[k, d] + vk
                if periodic[d]:
                    xk = lower[d] + (xk - lower[d]) % span[d]
                elif xk < lower[d] or xk > upper[d]:
                    vk = 0.0
                v[k, d] = vk
                x[k, d] = min(max(xk, lower[d]), upper[d])
        evaluate_chunks(x, pp, ws)
        evaluations += P
        it += 1
        for k in range(P):
            if costs[k] < pcost[k]:
                for d in range(D):
                    pbest[k, d] = x[k, d]
                pcost[k] = costs[k]
        g = _argmin(pcost)
        improvement = gcost - pcost[g]
        if pcost[g] < gcost:
            gbest = pbest[g].copy()
            gcost = pcost[g]
        if improvement < EARLY_STOP_TOL:
            stall += 1
        else:
            stall = 0
        if stall >= EARLY_STOP_PATIENCE and (not stop_when_clear or avoid[_argmin(costs[:P])] == 0.0):
            break
    for d in range(D):
        res.x[d] = gbest[d]
    for k in range(P):
        res.pcost[k] = pcost[k]
        for d in range(D):
            res.pbest[k, d] = pbest[k, d]
    return gcost, evaluations, it


@njit(cache=True)
def pso_packed(swarm, bounds, n_iterations, n_seed, stop_when_clear, problem, data, out):
    """:func:`pso_swarm` called from Python: ``swarm`` a plain (x, v, rand) tuple (Swarm
    order), ``bounds`` (lower, upper, periodic), ``problem`` a flowtrack.planner.optimize.packed.
    pack_problem tuple, ``data`` a PackedBuffers array, ``out`` the PsoOut arrays as a plain
    tuple.  Returns (best cost, evaluations, iterations)."""
    return pso_swarm(
        Swarm(swarm[0], swarm[1], swarm[2]),
        Bounds(bounds[0], bounds[1], bounds[2]),
        n_iterations,
        n_seed,
        stop_when_clear,
        unpack_problem(problem),
        workspace_of(data),
        PsoOut(out[0], out[1], out[2], out[3]),
    )


# --------------------------------------------------------------------------------------
# The steps of the search
# --------------------------------------------------------------------------------------
@njit(cache=True, inline="always")
def _screen_costs(X_screen, pp, ws):
    """Costs (n,) of the screen's points, in batches the buffers hold (the costs do not depend
    on it)."""
    n = X_screen.shape[0]
    cap = ws.out.shape[1]  # the buffers' capacity
    costs = np.empty(n)
    for a in range(0, n, cap):
        b = min(a + cap, n)
        evaluate_chunks(X_screen[a:b], pp, ws)
        for k in range(b - a):
            costs[a + k] = ws.out[0, k]
    return costs


@njit(cache=True)
def _seed_swarm(x, seeds0, X_screen, order, n_seed, bn):
    """pso_start's seeded rows: the warm and default candidates ``seeds0`` (2, D), then the
    screened points in ``order``, clipped to the bounds (their velocities are already 0)."""
    for k in range(n_seed):
        for d in range(x.shape[1]):
            s_ = seeds0[k, d] if k < 2 else X_screen[order[k - 2], d]
            x[k, d] = min(max(s_, bn.lower[d]), bn.upper[d])


@njit(cache=True)
def _refine_starts_into(gbest, gcost, pbest, pcost, refine_starts, X0, f0):
    """flowtrack.planner.optimize.screen.refine_starts into X0 (≥ 3, D), f0; returns the count."""
    P, D = pbest.shape
    X0[0, :] = gbest
    f0[0] = gcost
    n = 1
    if refine_starts >= 2:
        same = True
        for d in range(D):
            if not (abs(pbest[0, d] - gbest[d]) <= 1e-9):
                same = False
        if not same:
            X0[n, :] = pbest[0]
            f0[n] = pcost[0]
            n += 1
    if n < refine_starts:
        best = -1
        for k in range(1, P):
            other = False
            for o in range(D // 3):
                if (abs(pbest[k, 3 * o + 2]) > 0.5 * math.pi) != (abs(gbest[3 * o + 2]) > 0.5 * math.pi):
                    other = True
            if other:
                # np.argmin over the others: the first minimum (the first NaN if any).
                if best < 0 or pcost[best] != pcost[best]:
                    if best < 0:
                        best = k
                elif pcost[k] != pcost[k] or pcost[k] < pcost[best]:
                    best = k
        if best >= 0:
            X0[n, :] = pbest[best]
            f0[n] = pcost[best]
            n += 1
    return n


@njit(cache=True)
def _refine_plan(n_starts, spent, n_dirs, st):
    """(starts, iterations) of the refinement: cut to what is left of the budget after
    ``spent`` rollouts (at least one iteration from the swarm's best)."""
    left = max(st.refine_budget - spent * st.per_rollout, 0)
    per_start = n_dirs * st.per_rollout
    S = min(n_starts, max(1, left // per_start))
    iters = min(st.max_refine_iterations, max(1, left // (S * per_start)))
    return S, iters


@njit(cache=True, inline="always")
def _compass(X, f, iters, dirs, bn, refine_step, pp, ws, out_x):
    """Compass search (tests/support/reference/search_reference.py refine) from the starts X (S, D) with
    costs f (S,), in place; writes the best point to ``out_x``.  Returns (its cost, rollouts)."""
    lower, upper, periodic = bn
    S, D = X.shape
    M = dirs.shape[0]
    cap = ws.out.shape[1]
    steps = np.empty((S, D))
    for s_ in range(S):
        for d in range(D):
            steps[s_, d] = refine_step * (upper[d] - lower[d])
    cand = np.empty((S * M, D))
    rc = np.empty(S * M)
    refined = 0
    for _ in range(iters):
        for s_ in range(S):
            for m in range(M):
                r = s_ * M + m
                for d in range(D):
                    c = dirs[m, d] * steps[s_, d]
                    c += X[s_, d]
                    if periodic[d]:
                        c = (c + math.pi) % (2.0 * math.pi) - math.pi
                    else:
                        c = min(max(c, lower[d]), upper[d])
                    cand[r, d] = c
        for a in range(0, S * M, cap):
            b = min(a + cap, S * M)
            evaluate_chunks(cand[a:b], pp, ws)
            for k in range(b - a):
                rc[a + k] = ws.out[0, k]
        refined += S * M
        for s_ in range(S):
            km = _argmin(rc[s_ * M : (s_ + 1) * M])
            if rc[s_ * M + km] < f[s_]:
                for d in range(D):
                    X[s_, d] = cand[s_ * M + km, d]
                f[s_] = rc[s_ * M + km]
            else:
                for d in range(D):
                    steps[s_, d] *= 0.5
    kb = _argmin(f)
    for d in range(D):
        out_x[d] = X[kb, d]
    return f[kb], refined


@njit(cache=True)
def search_packed(X_screen, seeds0, swarm, bounds, settings, dirs, problem, data, out):
    """The screen, the swarm and the compass refinement of one full optimisation.

    ``X_screen`` (n, D) the screen's points (fixed points, then the Latin hypercube);
    ``seeds0`` (2, D) the warm and default candidates; the best ``n_screen_seeds`` screened
    points follow them as the swarm's seeds.  ``swarm`` (x, v, rand) from pso_start (its first
    rows are overwritten by the seeds, as pso_start would write them); ``bounds`` (lower,
    upper, periodic); ``settings`` a SearchSettings as a plain tuple; ``dirs`` the compass
    directions (flowtrack.planner.optimize.screen.compass_directions); ``problem`` and ``data``
    as in :func:`pso_packed`.  Writes the refined best point and the warm and default costs to
    ``out`` = (x (D,), seed costs (2,)).

    Returns (best cost, screened, swarm evaluations, swarm iterations, refinement rollouts).
    """
    pp = unpack_problem(problem)
    ws = workspace_of(data)
    sw = Swarm(swarm[0], swarm[1], swarm[2])
    bn = Bounds(bounds[0], bounds[1], bounds[2])
    st = SearchSettings(settings[0], settings[1], settings[2], settings[3], settings[4], settings[5], settings[6])
    out_x, seed_costs = out
    n = X_screen.shape[0]
    costs = _screen_costs(X_screen, pp, ws)
    order = np.argsort(costs, kind="mergesort")
    n_seed = min(2 + min(st.n_screen_seeds, n), sw.x.shape[0])
    _seed_swarm(sw.x, seeds0, X_screen, order, n_seed, bn)
    P, D = sw.x.shape
    res = PsoOut(np.empty(D), np.empty(n_seed), np.empty((P, D)), np.empty(P))
    gcost, evaluations, iterations = pso_swarm(sw, bn, st.n_iterations, n_seed, True, pp, ws, res)
    seed_costs[0] = res.seed_costs[0]
    seed_costs[1] = res.seed_costs[1]
    X0 = np.empty((REFINE_STARTS_MAX, D))
    f0 = np.empty(REFINE_STARTS_MAX)
    n_x0 = _refine_starts_into(res.x, gcost, res.pbest, res.pcost, st.refine_starts, X0, f0)
    S, iters = _refine_plan(n_x0, evaluations + n, dirs.shape[0], st)
    cost, refined = _compass(X0[:S].copy(), f0[:S].copy(), iters, dirs, bn, st.refine_step, pp, ws, out_x)
    return cost, n, evaluations, iterations, refined
