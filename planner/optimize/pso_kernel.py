"""The optimiser's entry kernels: one batched rollout, or a whole PSO, per call from Python
(docs/method.md §6.6).

:func:`evaluate_packed` is :func:`flowtrack.planner.optimize.rollout.evaluate_batch` on packed
arguments (flowtrack.planner.optimize.packed).  :func:`pso_packed` is
:func:`flowtrack.planner.optimize.pso.pso_minimize` with the rollout batch as its cost, in one kernel:
the same arithmetic in the same order, the random numbers drawn up front from the same
Generator in the same order (:func:`pso_start`), so both give the same result bit for bit
(tested) while Python is entered once per optimisation instead of once per iteration.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

from flowtrack.planner.avoidance.guard import GuardJob, guard_choose_packed
from flowtrack.planner.optimize.packed import (
    PackedBuffers, PackedObstacles, evaluate_chunk0, evaluate_chunks, kernel_threads,
    rollout_params, unpack_obstacles, unpack_params,
)
from flowtrack.planner.optimize.pso import (
    EARLY_STOP_PATIENCE, EARLY_STOP_TOL, PSO_C1, PSO_C2, PSO_INERTIA, PSO_VMAX_FRACTION, PsoResult,
)


@njit(cache=True)
def evaluate_packed(X, opt_idx, base, state, n_steps, tpos, tvel, params, ovecs, oipow, oscal,
                    oactive, kp, cols, centers, path, angles, gamma, infl, work, out):
    """evaluate_batch of X (P, 3·M) with ``state`` = (x, y, z, course, climb), ``params`` a
    flowtrack.planner.optimize.packed.rollout_params array, the obstacles and buffers packed (the
    costs in ``out``, the rows split over the buffers' chunks: flowtrack.planner.optimize.packed)."""
    lim, lgvf, w = unpack_params(params)
    obs = unpack_obstacles(ovecs, oipow, oscal, oactive)
    evaluate_chunks(X, opt_idx, base, state[0:3], state[3], state[4], n_steps, tpos, tvel, lim,
                    lgvf, w, obs, kp, cols, centers, path, angles, gamma, infl, work, out)


@njit(cache=True, parallel=True)
def evaluate_beside_guard(X, opt_idx, base, state, n_steps, tpos, tvel, params, ovecs, oipow,
                          oscal, oactive, kp, cols, centers, path, angles, gamma, infl, work,
                          out, g_cycle, g_tpos, g_tvel, g_params, g_vecs, g_ipow, g_scal,
                          g_active, g_coeffs, g_s3, g_s1, g_escape, g_result):
    """:func:`evaluate_packed` of a batch that fits chunk 0 on one thread, and the turn guard's
    decision (flowtrack.planner.avoidance.guard.guard_choose_packed, the ``g_*`` arguments) on another,
    at the same time; the guard's (sign, turn steps, flow margin, chosen margin) go to
    ``g_result``.  Each is the computation it is alone, so both give the same bits as when
    called one after the other."""
    for task in prange(2):
        if task == 0:
            lim, lgvf, w = unpack_params(params)
            obs = unpack_obstacles(ovecs, oipow, oscal, oactive)
            evaluate_chunk0(X, opt_idx, base, state[0:3], state[3], state[4], n_steps, tpos,
                            tvel, lim, lgvf, w, obs, kp, cols, centers, path, angles, gamma,
                            infl, work, out)
        else:
            sign, steps, flow, best = guard_choose_packed(g_cycle, g_tpos, g_tvel, g_params,
                                                          g_vecs, g_ipow, g_scal, g_active,
                                                          g_coeffs, g_s3, g_s1, g_escape)
            g_result[0] = sign
            g_result[1] = steps
            g_result[2] = flow
            g_result[3] = best


def pso_start(lower: np.ndarray, upper: np.ndarray, n_particles: int, n_iterations: int,
              rng: np.random.Generator, seeds: np.ndarray):
    """Initial swarm and every random number of :func:`pso_packed`, drawn from ``rng`` in the
    order :func:`flowtrack.planner.optimize.pso.pso_minimize` draws them.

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


@njit(cache=True)
def pso_packed(x, v, rand, lower, upper, periodic, n_iterations, n_seed, stop_when_clear, out_x,
               seed_costs, out_pbest, out_pcost, opt_idx, base, state, n_steps, tpos, tvel, params, ovecs, oipow, oscal,
               oactive, kp, cols, centers, path, angles, gamma, infl, work, out):
    """PSO over the rollout cost (flowtrack.planner.optimize.pso.pso_minimize, same order of operations).

    ``x``, ``v`` (P, D) and ``rand`` from :func:`pso_start` (``x``, ``v`` are updated in place);
    ``periodic`` (D,) bool; the early stop needs J_avoid = 0 at the last batch's best when
    ``stop_when_clear``.  Writes the best point to ``out_x`` (D,) and the first ``n_seed``
    costs to ``seed_costs`` and every particle's best point and cost to ``out_pbest`` (P, D),
    ``out_pcost`` (P,); the remaining arguments are those of :func:`evaluate_packed`.

    Returns (best cost, evaluations, iterations).
    """
    lim, lgvf, w = unpack_params(params)
    obs = unpack_obstacles(ovecs, oipow, oscal, oactive)
    p0 = state[0:3]
    P, D = x.shape
    costs = out[0]
    avoid = out[1]
    span = upper - lower
    vmax = PSO_VMAX_FRACTION * span
    evaluate_chunks(x, opt_idx, base, p0, state[3], state[4], n_steps, tpos, tvel, lim, lgvf, w,
                    obs, kp, cols, centers, path, angles, gamma, infl, work, out)
    for k in range(n_seed):
        seed_costs[k] = costs[k]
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
        evaluate_chunks(x, opt_idx, base, p0, state[3], state[4], n_steps, tpos, tvel, lim, lgvf,
                        w, obs, kp, cols, centers, path, angles, gamma, infl, work, out)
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
        out_x[d] = gbest[d]
    for k in range(P):
        out_pcost[k] = pcost[k]
        for d in range(D):
            out_pbest[k, d] = pbest[k, d]
    return gcost, evaluations, it


MAX_BATCH = 128
"""Most candidates one call of :meth:`BatchedKernel.run` takes (the screen, 2 + 32 fixed points
per optimised obstacle and a Latin hypercube, and a refinement iteration go in one call each,
not in calls of one swarm's size: fewer Python round trips, and each thread's share of the
batch long enough for the staged kernel; the costs do not depend on how candidates are
batched)."""


class BatchedKernel:
    """The optimiser's evaluator on the batched kernels, with its buffers, one set per obstacle
    count K (every array keeps one numba type).  ``state`` = (x, y, z, course, climb) (5,);
    ``sub`` a :class:`~flowtrack.planner.optimize.packed.PackedObstacles`."""

    one_call_pso = True  # minimize() is one kernel call (timed as a whole by the optimiser)
    one_call_search = True  # search(): the screen, the swarm and the refinement in one call
    max_batch = MAX_BATCH

    def __init__(self, opt):
        self.opt = opt
        self._cache: dict[int, PackedBuffers] = {}
        self._last: PackedBuffers | None = None
        self.params = rollout_params(opt.step_limits, opt.lgvf, opt.weights)
        # Chunks per batch, fixed for the optimiser's life (the costs do not depend on it).
        self.chunks = kernel_threads()

    def _buffers(self, K: int) -> PackedBuffers:
        b = self._cache.get(K)
        if b is None:
            opt = self.opt
            b = PackedBuffers(max(opt.n_particles, self.max_batch),
                              int(opt.config.optimiser.horizon_max_steps) + 1, K, self.chunks)
            self._cache[K] = b
        self._last = b
        return b

    def run(self, X, opt_idx, base, state, n_steps, tpos, tvel, sub: PackedObstacles):
        """Costs and J_avoid (P,) of the candidates X (P, 3·M) (views into the buffers)."""
        b = self._buffers(sub.size)
        evaluate_packed(X, opt_idx, base, state, n_steps, tpos, tvel, self.params, sub.vecs,
                        sub.ipow, sub.scal, sub.active, *b.arrays)
        P = X.shape[0]
        return b.costs[:P], b.avoid[:P]

    @property
    def runs_beside(self) -> bool:
        """Whether :meth:`run_beside` may be used: with at least two kernel threads (on one it
        would only add a parallel launch)."""
        return self.chunks > 1

    def run_beside(self, X, opt_idx, base, state, n_steps, tpos, tvel, sub: PackedObstacles,
                   job: GuardJob, coeffs: np.ndarray):
        """:meth:`run` of at most one chunk's candidates, with the turn guard's ``job`` for the
        (K, 3) ``coeffs`` decided beside it (:func:`evaluate_beside_guard`); sets
        ``job.result`` and ``job.key``."""
        b = self._buffers(sub.size)
        coeffs = np.ascontiguousarray(coeffs, float)
        evaluate_beside_guard(X, opt_idx, base, state, n_steps, tpos, tvel, self.params,
                              sub.vecs, sub.ipow, sub.scal, sub.active, *b.arrays, *job.head,
                              coeffs, *job.tail, job.result)
        job.key = coeffs.tobytes()
        P = X.shape[0]
        return b.costs[:P], b.avoid[:P]

    def minimize(self, lower, upper, periodic, n_iterations, rng, seeds, opt_idx, base, state,
                 n_steps, tpos, tvel, sub: PackedObstacles) -> PsoResult:
        """pso_minimize of the rollout cost, stopping early only once J_avoid = 0."""
        b = self._buffers(sub.size)
        x, v, rand = pso_start(lower, upper, self.opt.n_particles, n_iterations, rng, seeds)
        out_x = np.empty(lower.shape[0])
        seed_costs = np.empty(len(seeds))
        pbest = np.empty_like(x)
        pcost = np.empty(x.shape[0])
        cost, evaluations, it = pso_packed(
            x, v, rand, lower, upper, periodic, n_iterations, len(seeds), True, out_x, seed_costs,
            pbest, pcost, opt_idx, base, state, n_steps, tpos, tvel, self.params, sub.vecs, sub.ipow, sub.scal,
            sub.active, *b.arrays)
        # Particle 0 (the warm seed) keeps its own rollout only after the first batch; the
        # optimiser re-runs the chosen set, so path0/infl0 are not read after a PSO.
        return PsoResult(out_x, float(cost), int(evaluations), int(it), seed_costs, pbest, pcost)

    def search(self, X_screen, seeds0, n_screen_seeds, x, v, rand, lower, upper, periodic,
               n_iterations, dirs, refine_budget, per_rollout, max_refine_iterations,
               refine_starts, refine_step, opt_idx, base, state, n_steps, tpos, tvel,
               sub: PackedObstacles):
        """:func:`search_packed` on this kernel's buffers: (best x, best cost, screened, swarm
        evaluations, swarm iterations, refinement rollouts, warm cost, default cost)."""
        b = self._buffers(sub.size)
        out_x = np.empty(lower.shape[0])
        seed_costs = np.empty(2)
        cost, n_screen, n_pso, iterations, n_refine = search_packed(
            X_screen, seeds0, n_screen_seeds, x, v, rand, lower, upper, periodic, n_iterations,
            dirs, refine_budget, per_rollout, max_refine_iterations, refine_starts, refine_step,
            out_x, seed_costs, opt_idx, base, state, n_steps, tpos, tvel, self.params, sub.vecs,
            sub.ipow, sub.scal, sub.active, *b.arrays)
        return (out_x, float(cost), int(n_screen), int(n_pso), int(iterations), int(n_refine),
                float(seed_costs[0]), float(seed_costs[1]))

    def path0(self, n_steps: int) -> np.ndarray:
        return self._last.path0[: n_steps + 1].copy()

    def infl0(self) -> np.ndarray:
        return self._last.infl0.copy()


# --------------------------------------------------------------------------------------
# The whole search of a full optimisation in one call: screen, swarm, refinement
# (flowtrack.planner.optimize.optimizer: _screen, _minimize, _refine_starts, _refine, the same
# arithmetic in the same order; the random numbers drawn by the caller up front, in the order
# those draw them).
# --------------------------------------------------------------------------------------
REFINE_STARTS_MAX = 3
"""Rows of the refinement's starts the kernel holds (flowtrack.planner.optimize.optimizer.REFINE_STARTS)."""


@njit(cache=True)
def _refine_starts_into(gbest, gcost, pbest, pcost, refine_starts, X0, f0):
    """flowtrack.planner.optimize.optimizer._refine_starts into X0 (≥ 3, D), f0; returns the count."""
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
def search_packed(X_screen, seeds0, n_screen_seeds, x, v, rand, lower, upper, periodic,
                  n_iterations, dirs, refine_budget, per_rollout, max_refine_iterations,
                  refine_starts, refine_step, out_x, seed_costs, opt_idx, base, state, n_steps,
                  tpos, tvel, params, ovecs, oipow, oscal, oactive, kp, cols, centers, path,
                  angles, gamma, infl, work, out):
    """The screen, the swarm and the compass refinement of one full optimisation.

    ``X_screen`` (n, D) the screen's points (fixed points, then the Latin hypercube);
    ``seeds0`` (2, D) the warm and default candidates; the best ``n_screen_seeds`` screened
    points follow them as the swarm's seeds.  ``x``, ``v``, ``rand`` from
    :func:`pso_start` (its first rows are overwritten by the seeds, as pso_start would write
    them); ``dirs`` the compass directions (flowtrack.planner.optimize.optimizer._compass_directions);
    ``refine_budget`` work units of the whole search (WORK_BUDGET × REFINE_BUDGET_FACTOR),
    ``per_rollout`` those of one rollout.  Writes the refined best point to ``out_x`` and the
    warm and default costs to ``seed_costs`` (2,).

    Returns (best cost, screened, swarm evaluations, swarm iterations, refinement rollouts).
    """
    lim, lgvf, w = unpack_params(params)
    obs = unpack_obstacles(ovecs, oipow, oscal, oactive)
    p0 = state[0:3]
    n, D = X_screen.shape
    cap = out.shape[1]  # the buffers' capacity
    # Screen (optimize._screen): in batches the buffers hold (the costs do not depend on it).
    costs = np.empty(n)
    for a in range(0, n, cap):
        b = min(a + cap, n)
        evaluate_chunks(X_screen[a:b], opt_idx, base, p0, state[3], state[4], n_steps, tpos,
                        tvel, lim, lgvf, w, obs, kp, cols, centers, path, angles, gamma, infl,
                        work, out)
        for k in range(b - a):
            costs[a + k] = out[0, k]
    order = np.argsort(costs, kind="mergesort")
    n_best = min(n_screen_seeds, n)
    n_seed = min(2 + n_best, x.shape[0])
    # pso_start's seeded rows: the seeds clipped to the bounds (velocities already 0).
    for k in range(n_seed):
        for d in range(D):
            s_ = seeds0[k, d] if k < 2 else X_screen[order[k - 2], d]
            x[k, d] = min(max(s_, lower[d]), upper[d])
    P = x.shape[0]
    sc = np.empty(n_seed)
    pbest = np.empty((P, D))
    pcost = np.empty(P)
    gbest = np.empty(D)
    gcost, evaluations, iterations = pso_packed(
        x, v, rand, lower, upper, periodic, n_iterations, n_seed, True, gbest, sc, pbest, pcost,
        opt_idx, base, state, n_steps, tpos, tvel, params, ovecs, oipow, oscal, oactive, kp, cols,
        centers, path, angles, gamma, infl, work, out)
    seed_costs[0] = sc[0]
    seed_costs[1] = sc[1]
    # Refinement starts and budget (optimize._choose, _refine_starts).
    X0 = np.empty((REFINE_STARTS_MAX, D))
    f0 = np.empty(REFINE_STARTS_MAX)
    n_x0 = _refine_starts_into(gbest, gcost, pbest, pcost, refine_starts, X0, f0)
    left = max(refine_budget - (evaluations + n) * per_rollout, 0)
    M = dirs.shape[0]
    per_start = M * per_rollout
    S = min(n_x0, max(1, left // per_start))
    iters = min(max_refine_iterations, max(1, left // (S * per_start)))
    # Compass search (optimize._refine).
    X = X0[:S].copy()
    f = f0[:S].copy()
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
            evaluate_chunks(cand[a:b], opt_idx, base, p0, state[3], state[4], n_steps, tpos,
                            tvel, lim, lgvf, w, obs, kp, cols, centers, path, angles, gamma,
                            infl, work, out)
            for k in range(b - a):
                rc[a + k] = out[0, k]
        refined += S * M
        for s_ in range(S):
            km = _argmin(rc[s_ * M: (s_ + 1) * M])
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
    return f[kb], n, evaluations, iterations, refined
