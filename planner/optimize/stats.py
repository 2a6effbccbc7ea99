"""What the optimiser's kernels did: the counters ``flowtrack bench`` reads."""

from __future__ import annotations

import time
from dataclasses import dataclass, field


@dataclass(slots=True)
class KernelStats:
    """What the optimiser's kernel did since the last reset: seconds inside the batch kernel,
    obstacle evaluations made there (particles × steps × obstacles), and (evaluations,
    iterations) of every full optimisation (a cycle that ran the PSO)."""

    kernel_s: float = 0.0
    obstacle_evals: int = 0
    full: list = field(default_factory=list)
    choose_s: float = 0.0  # wall time inside choose(), every cycle
    full_s: float = 0.0  # ... of it, in the cycles that ran a full optimisation
    beside_s: float = 0.0  # seconds in calls that also decided the turn guard (not in kernel_s)
    beside_calls: int = 0  # those calls (their rollouts are not in obstacle_evals)


class TimedBackend:
    """A rollout backend (flowtrack.planner.optimize.backend.RolloutBackend) whose calls are timed
    into ``stats``: :meth:`run` and :meth:`search` into ``kernel_s`` and ``obstacle_evals``
    (rollouts × steps × obstacles), :meth:`run_beside` into ``beside_s`` and ``beside_calls``
    (it lasts as long as the longer of the rollout and the turn guard's decision)."""

    __slots__ = ("backend", "stats")

    def __init__(self, backend):
        self.backend = backend
        self.stats = KernelStats()

    def run(self, X, prob):
        t0 = time.perf_counter()
        out = self.backend.run(X, prob)
        st = self.stats
        st.kernel_s += time.perf_counter() - t0
        st.obstacle_evals += X.shape[0] * prob.n_steps * prob.sub.size
        return out

    def run_beside(self, X, prob, job, coeffs):
        t0 = time.perf_counter()
        out = self.backend.run_beside(X, prob, job, coeffs)
        st = self.stats
        st.beside_s += time.perf_counter() - t0
        st.beside_calls += 1
        return out

    def search(self, start, prob):
        t0 = time.perf_counter()
        out = self.backend.search(start, prob)
        st = self.stats
        st.kernel_s += time.perf_counter() - t0
        st.obstacle_evals += out.evaluations * prob.n_steps * prob.sub.size
        return out
