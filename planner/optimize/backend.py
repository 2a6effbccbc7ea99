"""What the receding-horizon optimiser asks of its rollout kernels (docs/method.md §6.6): the
:class:`Problem` record of one rollout problem and the :class:`RolloutBackend` protocol.
flowtrack.planner.optimize.batched.BatchedKernel is the planner's; a test may give the
optimiser another (tests/planner/test_optimize.py: a known cost)."""

from __future__ import annotations

from typing import NamedTuple, Protocol, runtime_checkable

import numpy as np

from flowtrack.planner.optimize.packed import PackedObstacles
from flowtrack.planner.optimize.search import SearchOutcome, SearchStart


class Problem(NamedTuple):
    """One rollout problem of a planning cycle, everything but the candidates X (P, 3M): their
    (ρ0, σ0, θ) replace those of the obstacles ``opt_idx`` (M,) int in ``base`` (K, 3);
    ``state`` (5,) = (x, y, z m ENU, course, climb rad) the UAV now; ``n_steps`` N;
    ``tpos``, ``tvel`` (≥ N+1, 3) the predicted target at t_j = j·dt (m, m/s ENU); ``sub`` the
    K obstacles (centres move as c + v t).  Its kernel form is packed.PackedProblem: the same
    six leading fields, then the rollout parameters and ``sub``'s arrays."""

    opt_idx: np.ndarray
    base: np.ndarray
    state: np.ndarray
    n_steps: int
    tpos: np.ndarray
    tvel: np.ndarray
    sub: PackedObstacles

    def with_base(self, base: np.ndarray, opt_idx: np.ndarray) -> "Problem":
        """This problem with other coefficients (``base``) and decision variables."""
        return Problem(opt_idx, base, self.state, self.n_steps, self.tpos, self.tvel, self.sub)


@runtime_checkable
class RolloutBackend(Protocol):
    """The optimiser's rollout kernels.

    ``threads``: the threads a batch is split over (the costs do not depend on it);
    ``runs_beside``: whether :meth:`run_beside` may be used (it then runs the turn guard on
    another thread).  :meth:`run` returns the costs J and J_avoid (P,) of the candidates X
    (views, valid until the next call) and keeps particle 0's path and influence
    (:meth:`path0` (N+1, 3), :meth:`infl0` (K,), copies); :meth:`run_beside` is run with the
    guard's job decided for the (K, 3) ``coeffs`` beside it (it sets ``job.result`` and
    ``job.key``); :meth:`search` is one full optimisation's screen, swarm and refinement.
    :meth:`warm_up` and :meth:`warm_up_beside` compile (or load) the kernels before a flight.
    """

    threads: int

    @property
    def runs_beside(self) -> bool: ...  # read-only: BatchedKernel's is a property

    def run(self, X: np.ndarray, prob: Problem) -> tuple[np.ndarray, np.ndarray]: ...

    def run_beside(self, X: np.ndarray, prob: Problem, job, coeffs: np.ndarray) -> tuple[np.ndarray, np.ndarray]: ...

    def search(self, start: SearchStart, prob: Problem) -> SearchOutcome: ...

    def path0(self, n_steps: int) -> np.ndarray: ...

    def infl0(self) -> np.ndarray: ...

    def warm_up(self) -> None: ...

    def warm_up_beside(self, job) -> None: ...
