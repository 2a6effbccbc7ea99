"""One full optimisation's search, the Python side (docs/method.md §6.6): its budget, its
screen's points and every random number it uses, drawn before the one kernel call that runs
it (flowtrack.planner.optimize.pso_kernel.search_packed).

A Latin-hypercube screen (``optimizer_screen_samples`` points) and the fixed points of every
optimised obstacle (flowtrack.planner.optimize.screen) seeds a warm-started PSO with its best
``optimizer_screen_seeds`` (beside the warm start and the defaults), whose best, warm and
other-side particles a compass search refines.  A swarm of 16 starting points and a few iterations misses narrow basins
(σ0 ≈ 0.25 beside a tower, ``flowtrack optgap``); a wider first look is cheap next to the
iterations it would take, and the refinement takes the basins to the bottom, which the
swarm's last iterations approach only slowly.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from flowtrack.planner.config import OptimiserConfig, PlannerConfig
from flowtrack.planner.optimize.pso import latin_hypercube, pso_start
from flowtrack.planner.optimize.records import Bounds, SearchSettings, Swarm
from flowtrack.planner.optimize.screen import FIXED_POINTS_PER_OBSTACLE, compass_directions, fixed_points

# The defaults of the planner keys the search reads (the optimiser block of the configuration):
MIN_PSO_ITERATIONS = PlannerConfig.key_default("pso_min_iterations")
SCREEN_SAMPLES = PlannerConfig.key_default("optimizer_screen_samples")
SCREEN_SEEDS = PlannerConfig.key_default("optimizer_screen_seeds")
"""The swarm's particles seeded from the best of the screen (besides the warm start and the
defaults): with 4, circle-cutter's search kept one basin too often (``flowtrack optgap``)."""
FIXED_POINTS_FIT = PlannerConfig.key_default("optimizer_fixed_points_fit")
"""The screen's fixed points beyond the corners are scored while the least a full optimisation
then flies stays within this many of its budgets (:func:`fixed_points_fit`)."""
REFINE_STEP = PlannerConfig.key_default("optimizer_refine_step")
"""First step of the compass search after the swarm, as a fraction of each variable's range."""
REFINE_BUDGET_FACTOR = PlannerConfig.key_default("optimizer_budget_factor")
"""A full optimisation (swarm and refinement) spends at most this many times the swarm's work
budget, plus one refinement iteration of the swarm's best."""
REFINE_STARTS = 3
"""Starts of the compass refinement at most: the swarm's best, the warm start's personal best
and the best particle turning the other way round some optimised obstacle
(flowtrack.planner.optimize.pso_kernel._refine_starts_into)."""


class Budget(NamedTuple):
    """What one full optimisation may spend: ``iterations`` of the swarm; ``per_rollout`` work
    units of one rollout; ``refine_budget`` work units of the whole search and
    ``budget_rollouts`` the rollouts they pay for."""

    iterations: int
    per_rollout: int
    refine_budget: int
    budget_rollouts: int


def search_budget(n_steps: int, n_obstacles: int, work_budget: int, n_particles: int, o: OptimiserConfig) -> Budget:
    """The :class:`Budget` of a search over N = ``n_steps`` with K = ``n_obstacles`` carried:
    one unit is one rollout step of one obstacle or of the UAV itself; the swarm's iterations
    are cut to ``work_budget`` units (at least ``o.pso_min_iterations``, at most
    ``o.pso_iterations``), the whole search to ``o.budget_factor`` times that."""
    per_rollout = max(n_steps, 1) * (n_obstacles + 1)
    iterations = int(min(o.pso_iterations, max(o.pso_min_iterations, work_budget // (n_particles * per_rollout))))
    refine_budget = work_budget * o.budget_factor
    return Budget(iterations, per_rollout, refine_budget, refine_budget // per_rollout)


def fixed_points_fit(M: int, budget_rollouts: int, n_particles: int, o: OptimiserConfig) -> bool:
    """Whether the screen may score every fixed point of its M optimised obstacles (else the
    corners only): only if the least a full optimisation then flies (the default and warm
    rollouts, the whole screen, the swarm's ``o.pso_min_iterations`` and one refinement
    iteration from one start) stays within ``o.fixed_points_fit`` of its budget of
    ``budget_rollouts``.  A lone tower affords them many times over; ten obstacles with
    three optimised do not, and the points would take those cycles, already the slowest,
    further past their budget (``flowtrack bench``: a worst cycle of 6.7–8.1 ms with them
    in every cycle; with this rule the slowest cycle, 3 of 10 obstacles optimised, takes
    about 4.4 ms, README speed table)."""
    least = (
        2
        + o.screen_samples
        + FIXED_POINTS_PER_OBSTACLE * M
        + n_particles * (o.pso_min_iterations + 1)
        + compass_directions(3 * M).shape[0]
    )
    return least <= o.fixed_points_fit * budget_rollouts


class SearchStart(NamedTuple):
    """Everything a search takes but the rollout problem: ``screen`` (n, D) the screen's points
    (fixed points, then the Latin hypercube), ``seeds`` (2, D) the warm and default candidates,
    the ``swarm`` (its first 2 + SCREEN_SEEDS rows to be overwritten by the seeds), the
    ``bounds``, the ``settings`` and ``dirs`` the compass directions."""

    screen: np.ndarray
    seeds: np.ndarray
    swarm: Swarm
    bounds: Bounds
    settings: SearchSettings
    dirs: np.ndarray


class SearchOutcome(NamedTuple):
    """A search's refined best point ``x`` (D,) and its ``cost``; the rollouts of the screen,
    the swarm and the refinement; the swarm's iterations; the first costs of the warm and
    default candidates."""

    x: np.ndarray
    cost: float
    screened: int
    swarm_evaluations: int
    swarm_iterations: int
    refined: int
    warm_cost: float
    default_cost: float

    @property
    def evaluations(self) -> int:
        return self.screened + self.swarm_evaluations + self.refined


def search_start(
    seeds: np.ndarray, bounds: Bounds, budget: Budget, rng: np.random.Generator, n_particles: int, o: OptimiserConfig
) -> SearchStart:
    """The screen's points and the swarm's random numbers, drawn from ``rng`` in the order the
    search's Python reference draws them (tests/support/reference/search_reference.py: the Latin
    hypercube, then the PSO's), so both choose the same bits (tested).  No screen at all with
    ``o.screen_samples`` 0 (neither the fixed points nor the hypercube)."""
    lower, upper, _ = bounds
    if o.screen_samples > 0:
        full = fixed_points_fit(seeds.shape[1] // 3, budget.budget_rollouts, n_particles, o)
        X = np.concatenate(
            [fixed_points(seeds[0], lower, upper, full), latin_hypercube(rng, o.screen_samples, lower, upper)]
        )
    else:
        X = np.zeros((0, lower.size))
    n_seed = 2 + min(o.screen_seeds, X.shape[0])
    swarm = pso_start(lower, upper, n_particles, budget.iterations, rng, np.zeros((n_seed, lower.size)))
    settings = SearchSettings(
        int(o.screen_seeds),
        budget.iterations,
        budget.refine_budget,
        budget.per_rollout,
        int(o.refine_iterations),
        REFINE_STARTS,
        float(o.refine_step),
    )
    return SearchStart(X, seeds, Swarm(*swarm), bounds, settings, compass_directions(lower.size))
