"""The records between the optimiser's steps (flowtrack.planner.optimize.optimizer): a cycle's
inputs, what its default rollouts selected, and its choice."""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from flowtrack.planner.optimize.backend import Problem


@dataclass(frozen=True, slots=True, eq=False)
class OptimizerChoice:
    """One cycle's choice.

    ``coefficients`` (K, 3) (ρ0, σ0, θ) for every obstacle (defaults where not optimised);
    ``planned_path_m`` (N+1, 3) ENU m, the chosen rollout (row 0 = the UAV now);
    ``horizon_steps`` N_k; ``optimised`` (K,) bool, whose coefficients were decision variables;
    ``cost`` / ``default_cost`` the rollout cost of the choice and of the defaults;
    ``evaluations`` rollouts run this cycle; ``iterations`` PSO iterations (0 = no PSO).
    """

    coefficients: np.ndarray
    planned_path_m: np.ndarray
    horizon_steps: int
    optimised: np.ndarray
    cost: float
    default_cost: float
    evaluations: int
    iterations: int


class Cycle(NamedTuple):
    """One planning cycle as the optimiser's steps see it: the time, the (K,) ``active`` mask and
    ``idx`` its indices, the (K, 3) default ``coeffs`` and ``base_def`` those of the active
    obstacles, ``state`` (5,) the UAV now, the predicted target rows over the longest horizon,
    and the turn guard's job to decide beside the cycle's last rollout (or None)."""

    time_s: float
    active: np.ndarray
    idx: np.ndarray
    coeffs: np.ndarray
    base_def: np.ndarray
    state: np.ndarray
    tpos_max: np.ndarray
    tvel_max: np.ndarray
    beside: object

    def choice(
        self, path, n_steps, table, cost, default_cost, evaluations, iterations, opt_local=None
    ) -> OptimizerChoice:
        """The OptimizerChoice of the (K, 3) ``table`` (None: the defaults), ``opt_local`` the
        optimised among the active obstacles (None: none)."""
        optimised = np.zeros(self.active.shape[0], bool)
        if opt_local is not None:
            optimised[self.idx[opt_local]] = True
        return OptimizerChoice(
            self.coeffs.copy() if table is None else table,
            path,
            n_steps,
            optimised,
            cost,
            default_cost,
            evaluations,
            iterations,
        )


class Selection(NamedTuple):
    """What the default (and warm) rollouts of a full optimisation decided: the problem of the
    horizon N_k chosen (``prob``: the defaults, no decision variable), the warm start
    ``base_warm`` (A, 3), the default cost and path, the rollouts run, the optimised obstacles
    ``opt_local`` (among the active ones) and those a held choice re-scores (``keep``)."""

    prob: Problem
    base_warm: np.ndarray
    default_cost: float
    default_path: np.ndarray
    evaluations: int
    opt_local: np.ndarray
    keep: np.ndarray
