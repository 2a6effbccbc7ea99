"""`flowtrack bench --only kernels`: the optimiser's rollout kernel on one real problem of the
cluttered scenario, µs per call by batch size (one particle after another, in stages over the
particles, and the planner's own call)."""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from flowtrack.sim.scenario.paths import SCENARIOS_DIR

CLUTTERED_SCENARIO = SCENARIOS_DIR / "obstacle-field.toml"
"""The planner and kernel benches' scenario: the bundled obstacle field."""

KERNEL_BATCHES = (1, 2, 8, 16, 64, 128)


def bench_kernels(path: Path = CLUTTERED_SCENARIO) -> dict[str, float]:
    """The optimiser's rollout kernel on one real problem, batch by batch (µs per call): the
    heaviest full optimisation (obstacles × steps) of the first 80 s of the cluttered
    scenario, candidates drawn in its bounds; ``kernel_us_scalar_P{n}`` one particle after
    another (evaluate_batch_scalar), ``kernel_us_staged_P{n}`` in stages over the particles
    (evaluate_batch_staged), both on one thread, and ``kernel_us_P{n}`` the planner's own call
    (evaluate_packed: staged from STAGED_MIN_PARTICLES on, split over ``kernel_threads``);
    ``kernel_costs_identical`` 1 when all of them gave the same costs bit for bit."""
    import numba

    from flowtrack.planner.optimize.batched import MAX_BATCH
    from flowtrack.planner.optimize.chunks import evaluate_packed, kernel_threads
    from flowtrack.planner.optimize.packed import PackedBuffers, pack_problem
    from flowtrack.planner.optimize.records import RolloutProblem, rollout_buffers
    from flowtrack.planner.optimize.rollout import evaluate_batch_scalar, evaluate_batch_staged
    from flowtrack.sim.run.loop import run_scenario
    from flowtrack.sim.scenario.loader import load_scenario

    opts = []

    def keep(planner):
        opt = planner.avoid.optimizer
        opt.problem_log = []
        opts.append(opt)

    run_scenario(
        load_scenario(path, model="point-mass", overrides={"planner.optimize": True, "duration_s": 80.0}),
        on_planner=keep,
    )
    opt = opts[0]
    p = max(opt.problem_log, key=lambda q: q.obstacles.size * q.n_steps)
    obs = p.obstacles.as_set()
    state, n, K = p.state, p.n_steps, p.obstacles.size
    rng = np.random.default_rng(0)
    out: dict[str, float] = {"kernel_problem_obstacles": float(K), "kernel_problem_steps": float(n)}
    identical = True
    threads = kernel_threads()
    for P in KERNEL_BATCHES:
        X = np.ascontiguousarray(p.lower + rng.random((P, p.lower.size)) * (p.upper - p.lower))
        b = rollout_buffers(P, n + 1, K)
        pb = PackedBuffers(max(P, MAX_BATCH), n + 1, K, threads)  # as the optimiser's own
        o = p.obstacles
        prob = RolloutProblem(
            state[:3], state[3], state[4], n, p.tpos, p.tvel, opt.step_limits, opt.lgvf, opt.weights, obs
        )

        def scalar():
            evaluate_batch_scalar(X, p.opt_local, p.defaults, prob, b)
            return b.costs.copy()

        def staged():
            evaluate_batch_staged(X, p.opt_local, p.defaults, prob, b)
            return b.costs.copy()

        packed = pack_problem(p.opt_local, p.defaults, state, n, p.tpos, p.tvel, p.params, o)

        def planner_call():
            evaluate_packed(X, packed, pb.data)
            return pb.costs[:P].copy()

        before = numba.get_num_threads()
        costs = []
        for name, fn, nthreads in (("scalar", scalar, 1), ("staged", staged, 1), ("", planner_call, before)):
            numba.set_num_threads(nthreads)
            try:
                costs.append(fn())
                out[f"kernel_us_{name + '_' if name else ''}P{P}"] = median_call_us(fn)
            finally:
                numba.set_num_threads(before)
        identical &= all(np.array_equal(costs[0], c) for c in costs[1:])
    out["kernel_costs_identical"] = float(identical)
    out["kernel_threads"] = float(threads)
    return out


def median_call_us(fn, repeats: int = 7, min_s: float = 0.02) -> float:
    """Median over ``repeats`` of the mean time of one call (µs), each repeat at least min_s."""
    n = 1
    while True:
        t0 = time.perf_counter()
        for _ in range(n):
            fn()
        if time.perf_counter() - t0 >= min_s / 4:
            break
        n *= 2
    per = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        for _ in range(n):
            fn()
        per.append((time.perf_counter() - t0) / n * 1e6)
    return float(np.median(per))
