"""The planner's rollout backend: the optimiser's :class:`~flowtrack.planner.optimize.backend.RolloutBackend`
on the batched kernels, with their buffers (docs/method.md §6.6)."""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from flowtrack.planner.avoidance.obstacles import obstacle_set
from flowtrack.planner.config import OptimiserConfig
from flowtrack.planner.optimize.backend import Problem
from flowtrack.planner.optimize.beside import evaluate_beside_guard
from flowtrack.planner.optimize.chunks import evaluate_packed, kernel_threads
from flowtrack.planner.optimize.cores import monitor
from flowtrack.planner.optimize.packed import PackedBuffers, PackedObstacles, pack_problem
from flowtrack.planner.optimize.pso_kernel import search_packed
from flowtrack.planner.optimize.records import Bounds
from flowtrack.planner.optimize.search import SearchOutcome, SearchStart, search_budget, search_start

MAX_BATCH = 128
"""Most candidates one call of :meth:`BatchedKernel.run` takes, and the batches the search
kernel scores its screen and each refinement iteration in (the screen, 2 + 32 fixed points
per optimised obstacle and a Latin hypercube, in one batch: fewer calls, and each thread's
share of the batch long enough for the staged kernel; the costs do not depend on how
candidates are batched)."""


class BatchedKernel:
    """The optimiser's rollouts on the batched kernels (flowtrack.planner.optimize.chunks,
    .pso_kernel, .beside), with their buffers, one set per obstacle count K (every array keeps
    one numba type).  ``params`` a flowtrack.planner.optimize.packed.rollout_params array;
    buffers for the larger of ``n_particles`` and ``max_batch`` candidates of ``rows`` rows
    (the longest horizon + 1)."""

    max_batch = MAX_BATCH

    def __init__(self, params: np.ndarray, n_particles: int, rows: int):
        self.params = params
        self.n_particles = int(n_particles)
        self.rows = int(rows)
        # Buffers by (K, chunks): split over ``threads`` chunks, or one (serial).
        self._cache: dict[tuple[int, int], PackedBuffers] = {}
        self._last: PackedBuffers | None = None
        # Chunks per batch, fixed for the backend's life (the costs do not depend on it).
        self.threads = kernel_threads()
        self.calls = 0  # calls of run, run_beside and search
        self.serial_calls = 0  # ... of them on one thread because the other cores were busy

    def _buffers(self, K: int, split: bool = True) -> PackedBuffers:
        C = self.threads if split else 1
        b = self._cache.get((K, C))
        if b is None:
            b = PackedBuffers(max(self.n_particles, self.max_batch), self.rows, K, C)
            self._cache[(K, C)] = b
        self._last = b
        return b

    def _split(self) -> bool:
        """Whether this call's batches are split over the threads (flowtrack.planner.optimize.
        cores: not while other processes keep the other cores busy)."""
        self.calls += 1
        if self.threads <= 1:
            return False
        if monitor().allows(self.threads):
            return True
        self.serial_calls += 1
        return False

    def _packed(self, p: Problem) -> tuple:
        return pack_problem(p.opt_idx, p.base, p.state, p.n_steps, p.tpos, p.tvel, self.params, p.sub)

    def run(self, X, prob: Problem):
        """Costs and J_avoid (P,) of the candidates X (P, 3·M) (views into the buffers)."""
        return self._run(X, prob, self._split())

    def _run(self, X, prob: Problem, split: bool):
        b = self._buffers(prob.sub.size, split)
        evaluate_packed(X, self._packed(prob), b.data)
        P = X.shape[0]
        return b.costs[:P], b.avoid[:P]

    @property
    def runs_beside(self) -> bool:
        """Whether :meth:`run_beside` may be used: with at least two kernel threads (on one it
        would only add a parallel launch)."""
        return self.threads > 1

    def run_beside(self, X, prob: Problem, job, coeffs: np.ndarray):
        """:meth:`run` of at most one chunk's candidates, with the turn guard's ``job`` for the
        (K, 3) ``coeffs`` decided beside it (flowtrack.planner.optimize.beside.
        evaluate_beside_guard); sets ``job.result`` and ``job.key``.  While the other cores
        are busy (:meth:`_split`) only the rollout runs, and the guard decides on its own
        (``job.key`` None), the same bits."""
        if self._split() or self.threads <= 1:
            return self._beside(X, prob, job, coeffs)
        job.key = None
        return self._run(X, prob, False)

    def _beside(self, X, prob: Problem, job, coeffs: np.ndarray):
        b = self._buffers(prob.sub.size)
        coeffs = np.ascontiguousarray(coeffs, float)
        evaluate_beside_guard(X, self._packed(prob), b.data, job.head, coeffs, job.tail, job.result)
        job.key = coeffs.tobytes()
        P = X.shape[0]
        return b.costs[:P], b.avoid[:P]

    def search(self, start: SearchStart, prob: Problem) -> SearchOutcome:
        """flowtrack.planner.optimize.pso_kernel.search_packed on this backend's buffers."""
        b = self._buffers(prob.sub.size, self._split())
        out_x = np.empty(start.bounds.lower.shape[0])
        seed_costs = np.empty(2)
        cost, n_screen, n_pso, iterations, n_refine = search_packed(
            start.screen,
            start.seeds,
            tuple(start.swarm),
            tuple(start.bounds),
            tuple(start.settings),
            start.dirs,
            self._packed(prob),
            b.data,
            (out_x, seed_costs),
        )
        return SearchOutcome(
            out_x,
            float(cost),
            int(n_screen),
            int(n_pso),
            int(iterations),
            int(n_refine),
            float(seed_costs[0]),
            float(seed_costs[1]),
        )

    def _last_buffers(self) -> PackedBuffers:
        if self._last is None:
            raise RuntimeError("BatchedKernel: no batch run yet")
        return self._last

    def path0(self, n_steps: int) -> np.ndarray:
        return self._last_buffers().path0[: n_steps + 1].copy()

    def infl0(self) -> np.ndarray:
        return self._last_buffers().infl0.copy()

    # -- warm-up: the kernels compiled (or loaded) before the flight --------------------------
    def warm_up(self) -> None:
        """Every kernel :meth:`run` and :meth:`search` call, on a small problem (one tower)."""
        prob = _warm_up_problem()
        X = np.tile(prob.base.ravel(), (2, 1))
        self._run(X, prob.with_base(prob.base, np.array([0], np.int64)), True)
        self._run(X[:, :0], prob, True)
        bounds = Bounds(np.array([0.1, 0.05, -np.pi]), np.array([3.0, 3.0, np.pi]), np.array([False, False, True]))
        # A short search (two swarm iterations, one refinement): the kernel's types, not its work.
        o = replace(OptimiserConfig(), pso_iterations=2, refine_iterations=1)
        budget = search_budget(prob.n_steps, 1, 4 * self.n_particles, self.n_particles, o)
        start = search_start(X, bounds, budget, np.random.default_rng(0), self.n_particles, o)
        self.search(start, prob.with_base(prob.base, np.array([0], np.int64)))

    def warm_up_beside(self, job) -> None:
        """The kernel of :meth:`run_beside` for the turn guard's ``job`` (nothing without it)."""
        if job is None:
            return
        prob = _warm_up_problem()
        coeffs = np.tile(prob.base, (job.head[4].shape[1], 1))
        X = np.tile(prob.base.ravel(), (2, 1))
        self._beside(X, prob.with_base(prob.base, np.array([0], np.int64)), job, coeffs)
        self._beside(X[:, :0], prob, job, coeffs)


def _warm_up_problem() -> Problem:
    """One tower ahead of the UAV, three steps, the target standing still."""
    axes = np.array([[40.0, 40.0, 150.0]])
    exps = np.ones((1, 3))
    # Γ_safe as flowtrack.planner.optimize.situation.gamma_safe_of for a 25 m shell.
    sub = PackedObstacles.of(
        obstacle_set(
            np.array([[200.0, 0.0, 0.0]]),
            axes,
            exps,
            np.zeros(1),
            np.zeros((1, 3)),
            (1.0 + 25.0 / 40.0) ** 2 * np.ones(1),
        )
    )
    rows = np.zeros((4, 3))
    return Problem(
        np.zeros(0, np.int64), np.array([[1.0, 1.0, 0.0]]), np.array([0.0, -150.0, 100.0, 0.0, 0.0]), 3, rows, rows, sub
    )
