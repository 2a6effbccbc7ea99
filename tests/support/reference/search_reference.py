"""The search of a full optimisation in Python, step by step: the reference the search kernel
(flowtrack.planner.optimize.pso_kernel.search_packed) is tested against, bit for bit (the same
arithmetic in the same order, the random numbers drawn from the same Generator in the same
order: the screen's Latin hypercube, then the PSO's own draws in pso_minimize).  Used only by
tests.

``run`` is any X (P, D) → (costs, J_avoid) (P,) of at most ``max_batch`` candidates.
"""

from __future__ import annotations

import math

import numpy as np

from flowtrack.planner.optimize.pso import PsoResult, latin_hypercube, pso_minimize
from flowtrack.planner.optimize.screen import compass_directions, fixed_points
from flowtrack.planner.optimize.search import REFINE_STARTS, SearchOutcome, fixed_points_fit, search_budget


def _costs(run, X, max_batch):
    costs = np.empty(X.shape[0])
    for a in range(0, X.shape[0], max_batch):
        b = min(a + max_batch, X.shape[0])
        costs[a:b] = run(X[a:b])[0]
    return costs


def screen(run, seeds, X, max_batch, n_seeds):
    """Seeds of the swarm: ``seeds`` (warm, defaults) and the ``n_seeds`` best of the screen's
    points X; and the points scored."""
    best = np.argsort(_costs(run, X, max_batch), kind="stable")[:n_seeds]
    return np.concatenate([seeds, X[best]]), X.shape[0]


def screen_points(seeds, bounds, budget_rollouts, n_particles, rng, o):
    """The screen's points: the fixed points of every optimised obstacle (beyond the corners
    when they fit the budget), then a Latin hypercube of ``o.screen_samples`` drawn from
    ``rng``; none without those samples."""
    lower, upper, _ = bounds
    if o.screen_samples <= 0:
        return np.zeros((0, lower.size))
    full = fixed_points_fit(seeds.shape[1] // 3, budget_rollouts, n_particles, o)
    return np.concatenate(
        [fixed_points(seeds[0], lower, upper, full), latin_hypercube(rng, o.screen_samples, lower, upper)]
    )


def minimize(run, bounds, n_particles, n_iterations, rng, seeds) -> PsoResult:
    """pso_minimize over ``run``, stopping early only once J_avoid = 0 at the last batch's best."""
    lower, upper, periodic = bounds
    avoid_best = {"v": np.inf}

    def batch(X):
        costs, avoid = run(np.ascontiguousarray(X))
        avoid_best["v"] = float(avoid[int(np.argmin(costs))])
        return costs

    return pso_minimize(
        batch,
        lower,
        upper,
        periodic,
        n_particles,
        n_iterations,
        rng,
        seeds=seeds,
        can_stop=lambda k: avoid_best["v"] == 0.0,
    )


def refine_starts(res: PsoResult) -> tuple[np.ndarray, np.ndarray]:
    """Starts of the refinement, at most REFINE_STARTS: the swarm's best; the warm start's
    personal best (particle 0), if it is elsewhere; and the best particle whose coefficients
    turn the other way round some optimised obstacle (θ on the other side of ±π/2)."""
    x = np.asarray(res.x, float)
    X, f = [x], [float(res.cost)]
    if res.pbest is None:
        return np.stack(X), np.array(f)
    if REFINE_STARTS >= 2 and not bool((np.abs(res.pbest[0] - x) <= 1e-9).all()):
        X.append(res.pbest[0])
        f.append(float(res.pcost[0]))
    side = np.abs(res.pbest[:, 2::3]) > 0.5 * math.pi
    other = np.any(side != (np.abs(x[2::3]) > 0.5 * math.pi), axis=1)
    other[0] = False
    if len(X) < REFINE_STARTS and other.any():
        k = np.flatnonzero(other)[int(np.argmin(res.pcost[other]))]
        X.append(res.pbest[k])
        f.append(float(res.pcost[k]))
    return np.stack(X), np.array(f)


def refine(run, X0, f0, bounds, iterations, max_batch, step):
    """Compass search from each start X0 (S, D) with costs f0 (S,): each iteration scores
    x + s ⊙ u for every direction u and every start, moves a start to its best candidate if
    that is lower, else halves its steps; s starts at ``step`` of each variable's range (θ
    wraps, the others are clipped).  Returns (best x, its cost, rollouts)."""
    lower, upper, periodic = bounds
    X = np.array(X0, float).reshape(-1, np.shape(X0)[-1])
    f = np.array(f0, float).reshape(-1)
    S, D = X.shape
    if iterations <= 0 or D == 0:
        k = int(np.argmin(f))
        return X[k], float(f[k]), 0
    steps = np.tile(step * (upper - lower), (S, 1))
    dirs = compass_directions(D)
    M = dirs.shape[0]
    lo = np.where(periodic, -np.inf, lower)
    hi = np.where(periodic, np.inf, upper)
    cand = np.empty((S, M, D))
    flat = cand.reshape(S * M, D)
    evaluations = 0
    for _ in range(iterations):
        np.multiply(dirs[None, :, :], steps[:, None, :], out=cand)
        cand += X[:, None, :]
        flat[:, periodic] = (flat[:, periodic] + math.pi) % (2.0 * math.pi) - math.pi
        np.clip(flat, lo, hi, out=flat)
        per = _costs(run, flat, max_batch).reshape(S, M)
        evaluations += S * M
        k = np.argmin(per, axis=1)
        better = per[np.arange(S), k] < f
        X[better] = cand[np.flatnonzero(better), k[better]]
        f[better] = per[better, k[better]]
        steps[~better] *= 0.5
    k = int(np.argmin(f))
    return X[k].copy(), float(f[k]), evaluations


def search(
    run, x_warm, x_def, bounds, n_steps, n_obstacles, work_budget, n_particles, o, rng, max_batch
) -> SearchOutcome:
    """The screen, the swarm and the refinement of one full optimisation, step by step in
    Python, with the optimiser block ``o`` of the configuration (the search kernel's result,
    bit for bit)."""
    budget = search_budget(n_steps, n_obstacles, work_budget, n_particles, o)
    seeds0 = np.stack([x_warm, x_def])
    X = screen_points(seeds0, bounds, budget.budget_rollouts, n_particles, rng, o)
    seeds, n_screen = screen(run, seeds0, X, max_batch, o.screen_seeds)
    res = minimize(run, bounds, n_particles, budget.iterations, rng, seeds)
    X0, f0 = refine_starts(res)
    # The refinement's starts and then its iterations are cut to what is left of the budget
    # (at least one iteration from the swarm's best, so a large problem still gets a step).
    left = max(budget.refine_budget - (res.evaluations + n_screen) * budget.per_rollout, 0)
    per_start = compass_directions(X0.shape[1]).shape[0] * budget.per_rollout
    n_starts = int(min(X0.shape[0], max(1, left // per_start)))
    iterations = int(min(o.refine_iterations, max(1, left // (n_starts * per_start))))
    x, cost, n_refine = refine(run, X0[:n_starts], f0[:n_starts], bounds, iterations, max_batch, o.refine_step)
    return SearchOutcome(
        x, cost, n_screen, res.evaluations, res.iterations, n_refine, float(res.seed_costs[0]), float(res.seed_costs[1])
    )
