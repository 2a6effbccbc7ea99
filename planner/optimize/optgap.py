"""How close the real-time optimiser gets to the best it could (docs/method.md §6, "Measuring
convergence: flowtrack optgap").

:class:`~flowtrack.planner.optimize.optimizer.RecedingHorizonOptimizer` keeps, when its ``problem_log``
is a list, one :class:`OptProblem` per full optimisation (a cycle that ran the PSO): everything
needed to evaluate its cost again, and what the real-time search returned.  :func:`solve_offline`
then minimises the same cost, on the same kernel, with a budget of at least 100 times the
real-time one: a Latin-hypercube sample over the bounds (with the default and the real-time
choice among the starts), then bounded Nelder-Mead from the best few starts.  J_best is the
lowest cost of everything tried, so J_best ≤ J_default and J_best ≤ J_realtime.

Attained fraction of one cycle: (J_default − J_realtime) / (J_default − J_best), and 1 when the
defaults are already best (J_default − J_best ≤ GAP_REL_TOL·|J_default| + GAP_ABS_TOL).  The raw
value is kept: it is negative if the real-time choice is worse than the defaults (which the
optimiser's guards rule out); :func:`summarize` clips it to [0, 1].

This module imports nothing from :mod:`flowtrack.planner.optimize.optimizer` (the optimiser imports it
when it records a problem): the bounds and the kernel parameters travel in the record.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np

from flowtrack.planner.optimize.chunks import evaluate_packed, kernel_threads
from flowtrack.planner.optimize.gap_summary import GapSummary, summarize
from flowtrack.planner.optimize.packed import PackedBuffers, PackedObstacles, pack_problem, rollout_params
from flowtrack.planner.optimize.pso import latin_hypercube

__all__ = [
    "GAP_ABS_TOL",
    "GAP_REL_TOL",
    "MIN_OFFLINE_EVALUATIONS",
    "OFFLINE_FACTOR",
    "CycleGap",
    "GapSummary",
    "OptProblem",
    "attained_fraction",
    "capture",
    "offline_budget",
    "solve_offline",
    "summarize",
]

OFFLINE_FACTOR = 100
"""The offline budget is this many times the real-time rollouts of the cycle ..."""
MIN_OFFLINE_EVALUATIONS = 3000
"""... and never fewer than this many rollouts."""
START_SHARE = 0.5
"""Share of the offline budget spent on the sample of starts; the rest refines the best few."""
N_REFINED = 4
"""Starts refined locally (the best of the sample, distinct)."""
BATCH = 256
"""Candidates per kernel call."""
GAP_REL_TOL = 1e-9
GAP_ABS_TOL = 1e-9


@dataclass(frozen=True, slots=True, eq=False)
class OptProblem:
    """One full optimisation of the real-time optimiser, as it saw it.

    ``state`` (5,) (x, y, z m ENU, course, climb rad) of the UAV; ``tpos``/``tvel`` (N+1, 3)
    the predicted target rows; ``obstacles`` the active obstacles (a copy); ``n_steps`` N_k;
    ``active_idx`` (A,) their indices in the planner's obstacle list; ``opt_local`` (M,) the
    rows of ``obstacles`` whose (ρ0, σ0, θ) are decision variables; ``lower``/``upper``/
    ``periodic`` (3M,) the bounds; ``defaults`` (A, 3) the default coefficients; ``params`` the
    kernel's limits, LGVF and weights (flowtrack.planner.optimize.packed.rollout_params);
    ``x_realtime`` (3M,) what the real-time search returned for the decision variables and
    ``cost_realtime`` its cost on the full active set; ``cost_default`` that of the defaults;
    ``evaluations``/``iterations`` the rollouts and PSO iterations of the cycle;
    ``guard_rejected`` whether the final check on the full set (docs/method.md §6.6) replaced
    the search's pick ``x_searched`` (cost ``cost_searched``) by the defaults (otherwise they
    are the returned choice); ``x_warm`` (3M,) the search's warm start and ``search_seed`` the
    optimiser's seed (flowtrack.planner.optimize.replay runs the search again from them).
    """

    time_s: float
    state: np.ndarray
    tpos: np.ndarray
    tvel: np.ndarray
    obstacles: PackedObstacles
    n_steps: int
    active_idx: np.ndarray
    opt_local: np.ndarray
    lower: np.ndarray
    upper: np.ndarray
    periodic: np.ndarray
    defaults: np.ndarray
    params: np.ndarray
    x_realtime: np.ndarray
    cost_realtime: float
    cost_default: float
    evaluations: int
    iterations: int
    x_searched: np.ndarray
    cost_searched: float
    guard_rejected: bool
    x_warm: np.ndarray
    search_seed: int

    @property
    def x_default(self) -> np.ndarray:
        """(3M,) the defaults of the decision variables."""
        return self.defaults[self.opt_local].ravel()


def capture(
    opt,
    time_s,
    prob,
    idx,
    bounds,
    returned,
    cost,
    default_cost,
    evaluations,
    iterations,
    searched=None,
    searched_cost=None,
) -> OptProblem:
    """The record of one full optimisation of ``opt`` (a RecedingHorizonOptimizer): copies of
    everything, so later cycles cannot change it.  ``prob`` the search's problem
    (flowtrack.planner.optimize.backend.Problem: the active obstacles, their defaults, the
    optimised ones), ``idx`` the active obstacles' indices, ``bounds`` the search box;
    ``returned`` (A, 3) the coefficients the cycle returned for the active obstacles, ``cost``
    their cost on the full active set; ``searched``, ``searched_cost`` the search's pick when
    the final check rejected it."""
    state, tpos, tvel, sub, n_steps = prob.state, prob.tpos, prob.tvel, prob.sub, prob.n_steps
    lower, upper, periodic = bounds
    defaults = prob.base
    opt_local = np.array(prob.opt_idx, np.int64)
    x_returned = np.asarray(returned, float)[opt_local].ravel().copy()
    rejected = searched is not None
    obstacles = PackedObstacles(sub.vecs.copy(), sub.ipow.copy(), sub.scal.copy(), sub.active.copy())
    # The warm start: the optimiser's last choice, which it updates only after this record.
    x_warm = np.array(opt._last[np.asarray(idx)][opt_local], float).ravel()
    return OptProblem(
        float(time_s),
        np.array(state, float),
        np.array(tpos[: n_steps + 1], float),
        np.array(tvel[: n_steps + 1], float),
        obstacles,
        int(n_steps),
        _planner_ids(opt, idx),
        opt_local,
        np.array(lower, float),
        np.array(upper, float),
        np.array(periodic, bool),
        np.array(defaults, float),
        rollout_params(opt.step_limits, opt.lgvf, opt.weights),
        x_returned,
        float(cost),
        float(default_cost),
        int(evaluations),
        int(iterations),
        np.asarray(searched, float)[opt_local].ravel().copy() if rejected else x_returned,
        float(searched_cost) if rejected else float(cost),
        rejected,
        x_warm,
        int(opt.seed),
    )


def _planner_ids(opt, idx) -> np.ndarray:
    """The situation's obstacles ``idx`` as indices in the planner's obstacle list."""
    idx = np.array(idx, np.int64)
    return idx if opt.obstacle_ids is None else opt.obstacle_ids[idx]


class _Evaluator:
    """The rollout cost of candidates X (P, 3M) for one problem, in batches of BATCH, counting
    rollouts and keeping the best point seen.  ``limit``: raise _BudgetSpent past this many."""

    def __init__(self, p: OptProblem, limit: int, cost=None):
        self.p = p
        self.cost = cost
        self.limit = int(limit)
        self.count = 0
        self.best_cost = math.inf
        self.best_x: np.ndarray | None = None
        self._buf = PackedBuffers(BATCH, p.n_steps + 1, p.obstacles.size, kernel_threads())
        self._problem = pack_problem(
            p.opt_local, np.ascontiguousarray(p.defaults), p.state, p.n_steps, p.tpos, p.tvel, p.params, p.obstacles
        )

    def __call__(self, X: np.ndarray) -> np.ndarray:
        X = np.ascontiguousarray(np.atleast_2d(np.asarray(X, float)))
        if self.count + X.shape[0] > self.limit:
            raise _BudgetSpent
        out = np.empty(X.shape[0])
        if self.cost is not None:
            out[:] = self.cost(X.copy())
        for a in range(0, X.shape[0] if self.cost is None else 0, BATCH):
            chunk = X[a : a + BATCH]
            evaluate_packed(chunk, self._problem, self._buf.data)
            out[a : a + chunk.shape[0]] = self._buf.costs[: chunk.shape[0]]
        self.count += X.shape[0]
        k = int(np.argmin(out))
        if out[k] < self.best_cost:
            self.best_cost = float(out[k])
            self.best_x = X[k].copy()
        return out


class _BudgetSpent(Exception):
    pass


def offline_budget(p: OptProblem) -> int:
    """Rollouts of the offline solve: max(OFFLINE_FACTOR × the cycle's, MIN_OFFLINE_EVALUATIONS)."""
    return max(OFFLINE_FACTOR * int(p.evaluations), MIN_OFFLINE_EVALUATIONS)


def wrap_theta(x: np.ndarray, p: OptProblem) -> np.ndarray:
    """θ back into [lower, upper) (the cost sees only cos θ, sin θ)."""
    x = np.array(x, float)
    span = p.upper - p.lower
    per = p.periodic
    x[per] = p.lower[per] + (x[per] - p.lower[per]) % span[per]
    return x


@dataclass(frozen=True, slots=True)
class CycleGap:
    """One cycle's offline solve: costs of the defaults, of the real-time choice (both
    re-evaluated offline) and the best found; rollouts real-time and offline; seconds (wall
    and this thread's CPU) of the solve; the raw attained fraction; the decision variables
    of the best point and of the real-time choice (θ wrapped)."""

    time_s: float
    n_steps: int
    n_obstacles: int
    n_variables: int
    cost_default: float
    cost_realtime: float
    cost_best: float
    evaluations_realtime: int
    evaluations_offline: int
    solve_wall_s: float
    solve_cpu_s: float
    attained_fraction: float
    guard_rejected: bool
    x_best: tuple[float, ...]
    x_realtime: tuple[float, ...] = ()


def attained_fraction(cost_default: float, cost_realtime: float, cost_best: float) -> float:
    """(J_default − J_realtime) / (J_default − J_best), 1 when the defaults are already best
    (within GAP_REL_TOL relative + GAP_ABS_TOL); not clipped."""
    gap = cost_default - cost_best
    if gap <= GAP_REL_TOL * abs(cost_default) + GAP_ABS_TOL:
        return 1.0
    return (cost_default - cost_realtime) / gap


def solve_offline(
    p: OptProblem, seed: int = 0, budget: int | None = None, cost=None, starts: np.ndarray | None = None
) -> CycleGap:
    """Minimise the problem's rollout cost with ``budget`` rollouts (default
    :func:`offline_budget`): a Latin-hypercube sample (START_SHARE of the budget, the default
    and the real-time choice first, and the search's pick if the final check rejected it), then bounded Nelder-Mead (θ unbounded: the cost is
    periodic in it) from the best distinct starts in order, the first N_REFINED sharing the
    rest equally and any a converged search leaves going to the next; exactly ``budget``
    rollouts in all.
    Deterministic for a given ``seed``.

    ``cost`` (tests): a function of X (P, 3M) → (P,) instead of the rollout cost; ``starts``
    (S, 3M): these starts instead of the Latin-hypercube sample.
    """
    from scipy.optimize import Bounds, minimize

    budget = offline_budget(p) if budget is None else int(budget)
    w0, c0 = time.perf_counter(), time.thread_time()
    ev = _Evaluator(p, budget, cost)
    rng = np.random.default_rng([int(seed), int(round(p.time_s * 1000.0))])
    fixed = np.stack([p.x_default, p.x_realtime, p.x_searched])
    fixed_costs = ev(fixed)
    cost_default, cost_realtime = float(fixed_costs[0]), float(fixed_costs[1])
    if starts is None:
        starts = latin_hypercube(rng, max(int(START_SHARE * budget) - 3, 0), p.lower, p.upper)
    X = np.concatenate([fixed, starts])
    costs = np.concatenate([fixed_costs, ev(starts)])
    order = np.argsort(costs, kind="stable")
    lo = np.where(p.periodic, -np.inf, p.lower)
    hi = np.where(p.periodic, np.inf, p.upper)
    bounds = Bounds(lo, hi)
    D = p.lower.shape[0]
    picked: list[int] = []
    for k in order:
        remaining = budget - ev.count
        if remaining < D + 2:
            break
        if any(np.allclose(X[k], X[j], rtol=0.0, atol=1e-9) for j in picked):
            continue
        picked.append(int(k))
        # The N_REFINED best share the rest equally; a search that converges early leaves its
        # share to the next starts, so the whole budget is spent.
        share = remaining // max(N_REFINED - len(picked) + 1, 1)
        stop = ev.count + share

        def f(x, stop=stop):
            if ev.count >= stop:
                raise _BudgetSpent
            return float(ev(x[None, :])[0])

        # An initial simplex of 10 % of each range: the default simplex (5 % of x) is tiny for
        # ρ0 near its lower bound and degenerate for θ = 0.
        simplex = np.tile(X[k], (D + 1, 1))
        step = 0.1 * (p.upper - p.lower)
        for d in range(D):
            simplex[d + 1, d] += step[d] if X[k, d] + step[d] <= hi[d] else -step[d]
        try:
            minimize(
                f,
                X[k],
                method="Nelder-Mead",
                bounds=bounds,
                options={"maxfev": share, "initial_simplex": simplex, "xatol": 1e-6, "fatol": 1e-12},
            )
        except _BudgetSpent:
            pass
    if budget > ev.count:  # the last few rollouts, too few for a simplex: more samples
        ev(latin_hypercube(rng, budget - ev.count, p.lower, p.upper))
    if ev.best_x is None:
        raise ValueError("optgap: no candidate had a finite cost")
    x_best = wrap_theta(ev.best_x, p)
    cost_best = min(ev.best_cost, cost_default, cost_realtime)
    return CycleGap(
        p.time_s,
        p.n_steps,
        p.obstacles.size,
        p.lower.shape[0],
        cost_default,
        cost_realtime,
        cost_best,
        p.evaluations,
        ev.count,
        time.perf_counter() - w0,
        time.thread_time() - c0,
        attained_fraction(cost_default, cost_realtime, cost_best),
        p.guard_rejected,
        tuple(float(v) for v in x_best),
        tuple(float(v) for v in p.x_realtime),
    )
