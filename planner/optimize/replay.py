"""The real-time search again, on recorded full optimisations (``flowtrack optgap --replay``;
docs/method.md §6.8).

A full optimisation's :class:`~flowtrack.planner.optimize.optgap.OptProblem` holds everything
its search saw: the rollout problem, the warm start, the search's seed.  :func:`replay_search`
runs the search the optimiser runs (flowtrack.planner.optimize.search and the search kernel,
through the planner's own backend) on it with an optimiser block that may differ in its
search keys, then the optimiser's hysteresis and its never-worse-than-the-defaults check, and
returns what the cycle would have chosen.  With the recorded configuration that is the recorded
choice, bit for bit (tested).  The rollout problems themselves stay the recorded ones: a key
that changes the cost, the horizon or which obstacles are optimised needs a new flight.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from flowtrack.planner.config import OptimiserConfig
from flowtrack.planner.optimize.backend import Problem
from flowtrack.planner.optimize.batched import BatchedKernel
from flowtrack.planner.optimize.optgap import CycleGap, OptProblem, attained_fraction, wrap_theta
from flowtrack.planner.optimize.records import Bounds
from flowtrack.planner.optimize.rules import hysteresis_choice
from flowtrack.planner.optimize.search import search_budget, search_start

SEARCH_KEYS = (
    "pso_particles",
    "pso_iterations",
    "optimizer_work_budget",
    "optimizer_refine_iterations",
    "optimizer_hysteresis_share",
    "optimizer_screen_samples",
    "optimizer_screen_seeds",
    "optimizer_fixed_points_fit",
    "pso_min_iterations",
    "optimizer_refine_step",
    "optimizer_budget_factor",
)
"""The ``[planner]`` keys a replay may change: they shape the search, not the problems it
solves."""


class Replayed(NamedTuple):
    """One replayed full optimisation: the cycle's choice ``x`` (3M,) of the decision
    variables, its ``cost`` (the defaults' when the check rejected the search's pick), the
    search's rollouts, and whether the check ``rejected`` it."""

    x: np.ndarray
    cost: float
    evaluations: int
    rejected: bool


def replay_search(p: OptProblem, o: OptimiserConfig) -> Replayed:
    """The search, hysteresis and check of the optimiser with the optimiser block ``o`` on the
    recorded problem ``p``, seeded as the flight seeded it (its search seed and time)."""
    n_particles = max(int(o.pso_particles), 2)
    kernel = BatchedKernel(p.params, n_particles, p.n_steps + 1)
    prob = Problem(p.opt_local, p.defaults, p.state, p.n_steps, p.tpos, p.tvel, p.obstacles)
    bounds = Bounds(p.lower, p.upper, p.periodic)
    budget = search_budget(p.n_steps, p.obstacles.size, int(o.work_budget), n_particles, o)
    rng = np.random.default_rng([p.search_seed, int(round(p.time_s * 1000.0))])
    start = search_start(np.stack([p.x_warm, p.x_default]), bounds, budget, rng, n_particles, o)
    found = kernel.search(start, prob)
    x, _ = hysteresis_choice(found, p.x_warm, o.hysteresis_share)
    costs, _ = kernel.run(np.ascontiguousarray(x[None, :]), prob)
    cost = float(costs[0])
    if cost > p.cost_default:
        return Replayed(p.x_default.copy(), p.cost_default, found.evaluations, True)
    return Replayed(np.array(x, float), cost, found.evaluations, False)


def replayed_gap(p: OptProblem, solved: CycleGap, r: Replayed) -> CycleGap:
    """The recorded cycle's offline result ``solved`` with the replayed choice in place of the
    real-time one: J_best lowered to the replay's cost if that is lower."""
    best = min(solved.cost_best, r.cost)
    x = wrap_theta(r.x, p)
    return CycleGap(
        solved.time_s,
        solved.n_steps,
        solved.n_obstacles,
        solved.n_variables,
        solved.cost_default,
        r.cost,
        best,
        r.evaluations,  # the search's own (the cycle adds its 2-3 default, warm and confirming rollouts)
        solved.evaluations_offline,
        solved.solve_wall_s,  # the recorded offline solve, whose J_best this is
        solved.solve_cpu_s,
        attained_fraction(solved.cost_default, r.cost, best),
        r.rejected,
        solved.x_best if best == solved.cost_best else tuple(float(v) for v in x),
        tuple(float(v) for v in x),
    )
