"""Particle swarm minimiser of the receding-horizon optimiser (docs/method.md §6.6)."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

PSO_INERTIA = 0.729
PSO_C1 = 1.494
PSO_C2 = 1.494
"""Clerc's constriction coefficients (the swarm contracts; the compass refinement of
flowtrack.planner.optimize.optimizer takes its best to the bottom of the basin)."""

PSO_VMAX_FRACTION = 0.5
"""Velocity clamp, fraction of each variable's range."""

EARLY_STOP_TOL = 1e-3
EARLY_STOP_PATIENCE = 2
"""Stop when the best cost improved by < tol for this many iterations (and J_avoid = 0)."""


# --------------------------------------------------------------------------------------
# PSO
# --------------------------------------------------------------------------------------
@dataclass(frozen=True, slots=True, eq=False)
class PsoResult:
    """Best point ``x`` (D,), its ``cost``, the ``evaluations`` made and ``iterations`` run;
    the seeds' first costs; every particle's best point ``pbest`` (P, D) and cost ``pcost``."""

    x: np.ndarray
    cost: float
    evaluations: int
    iterations: int
    seed_costs: np.ndarray
    pbest: np.ndarray | None = None
    pcost: np.ndarray | None = None


def latin_hypercube(rng: np.random.Generator, n: int, lower: np.ndarray, upper: np.ndarray) -> np.ndarray:
    """(n, D) points, one in each of n strata of every variable's range [lower, upper]."""
    D = lower.shape[0]
    strata = (rng.permuted(np.tile(np.arange(n), (D, 1)), axis=1).T + rng.random((n, D))) / n
    return lower + strata * (upper - lower)


def pso_minimize(
    cost_batch: Callable[[np.ndarray], np.ndarray],
    lower: np.ndarray,
    upper: np.ndarray,
    periodic: np.ndarray,
    n_particles: int,
    n_iterations: int,
    rng: np.random.Generator,
    seeds: np.ndarray | None = None,
    can_stop: Callable[[int], bool] | None = None,
    tol: float = EARLY_STOP_TOL,
    patience: int = EARLY_STOP_PATIENCE,
) -> PsoResult:
    """Particle swarm minimisation of a batched cost (constriction PSO, Clerc & Kennedy).

    Parameters
    ----------
    cost_batch : X (P, D) → costs (P,).
    lower, upper : (D,) bounds; periodic (D,) bool: those variables wrap in [lower, upper).
    n_particles, n_iterations : swarm size and iteration budget (iteration 0 = initial swarm).
    rng : the only source of randomness.
    seeds : (S, D) points placed as the first S particles (warm start, defaults).
    can_stop : called with the index of the best particle of the last batch; early stop
        (improvement < ``tol`` for ``patience`` iterations) only if it returns True.

    Returns
    -------
    PsoResult; ``seed_costs`` (S,) the costs of the seed particles.
    """
    lower = np.asarray(lower, float)
    upper = np.asarray(upper, float)
    periodic = np.asarray(periodic, bool)
    span = upper - lower
    D = lower.shape[0]
    P = int(n_particles)
    x = np.empty((P, D))
    # Latin hypercube for the random particles: every variable's range is covered evenly.
    n_seed = 0 if seeds is None else min(len(seeds), P)
    n_rand = P - n_seed
    if n_rand > 0:
        strata = (rng.permuted(np.tile(np.arange(n_rand), (D, 1)), axis=1).T + rng.random((n_rand, D))) / n_rand
        x[n_seed:] = lower + strata * span
    if n_seed:
        x[:n_seed] = np.clip(np.asarray(seeds, float)[:n_seed], lower, upper)
    vmax = PSO_VMAX_FRACTION * span
    v = (rng.random((P, D)) - 0.5) * vmax
    if n_seed:
        v[:n_seed] = 0.0
    cost = np.asarray(cost_batch(x), float).copy()
    seed_costs = cost[:n_seed].copy()
    evaluations = P
    pbest = x.copy()
    pcost = cost.copy()
    g = int(np.argmin(pcost))
    gbest, gcost = pbest[g].copy(), float(pcost[g])
    stall = 0
    it = 1
    while it < n_iterations:
        r1 = rng.random((P, D))
        r2 = rng.random((P, D))
        dp = pbest - x
        dg = gbest[None, :] - x
        if periodic.any():
            half = 0.5 * span[periodic]
            dp[:, periodic] = (dp[:, periodic] + half) % span[periodic] - half
            dg[:, periodic] = (dg[:, periodic] + half) % span[periodic] - half
        v = PSO_INERTIA * v + PSO_C1 * r1 * dp + PSO_C2 * r2 * dg
        np.clip(v, -vmax, vmax, out=v)
        x = x + v
        if periodic.any():
            x[:, periodic] = lower[periodic] + (x[:, periodic] - lower[periodic]) % span[periodic]
        hit = ~periodic & ((x < lower) | (x > upper))
        v[hit] = 0.0
        np.clip(x, lower, upper, out=x)
        cost = np.asarray(cost_batch(x), float)
        evaluations += P
        it += 1
        better = cost < pcost
        pbest[better] = x[better]
        pcost[better] = cost[better]
        g = int(np.argmin(pcost))
        improvement = gcost - float(pcost[g])
        if float(pcost[g]) < gcost:
            gbest, gcost = pbest[g].copy(), float(pcost[g])
        if improvement < tol:
            stall += 1
        else:
            stall = 0
        if stall >= patience and (can_stop is None or can_stop(int(np.argmin(cost)))):
            break
    return PsoResult(gbest, gcost, evaluations, it, seed_costs, pbest, pcost)


def pso_start(
    lower: np.ndarray,
    upper: np.ndarray,
    n_particles: int,
    n_iterations: int,
    rng: np.random.Generator,
    seeds: np.ndarray,
):
    """Initial swarm and every random number of the search kernel's PSO
    (flowtrack.planner.optimize.pso_kernel.pso_swarm), drawn from ``rng`` in the order
    :func:`pso_minimize` draws them.

    Returns (x (P, D), v (P, D), rand (max(n_iterations − 1, 0), 2, P, D)): r1, r2 of each
    iteration after the first.
    """
    span = upper - lower
    D = lower.shape[0]
    P = int(n_particles)
    x = np.empty((P, D))
    n_seed = min(len(seeds), P)
    n_rand = P - n_seed
    perm = rng.permuted(np.tile(np.arange(n_rand), (D, 1)), axis=1).T if n_rand > 0 else None
    # Generator.random fills in C order from one stream: one draw split into the strata
    # jitter (n_rand, D), the velocities (P, D) and r1, r2 of every later iteration
    # (I − 1, 2, P, D) is the same numbers as those successive draws, for one call's cost.
    n_it = max(int(n_iterations) - 1, 0)
    a = n_rand * D
    b = a + P * D
    flat = rng.random(b + n_it * 2 * P * D)
    if n_rand > 0:
        strata = (perm + flat[:a].reshape(n_rand, D)) / n_rand
        x[n_seed:] = lower + strata * span
    if n_seed:
        x[:n_seed] = np.clip(np.asarray(seeds, float)[:n_seed], lower, upper)
    vmax = PSO_VMAX_FRACTION * span
    v = (flat[a:b].reshape(P, D) - 0.5) * vmax
    if n_seed:
        v[:n_seed] = 0.0
    rand = flat[b:].reshape(n_it, 2, P, D)
    return x, v, rand
