"""Named records the optimiser's kernels take (numba types a NamedTuple field by field, so a
kernel reads ``prob.lim.V0`` at the cost of a local variable, and no kernel needs a long list
of positional parameters)."""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from flowtrack.planner.types import CostWeights, LgvfParams, ObstacleSet, StepLimits


class RolloutProblem(NamedTuple):
    """One rollout batch's problem, everything but the candidates (docs/method.md §6.4).

    ``p0`` (3,) m ENU, ``course0``, ``climb0`` rad: the UAV now; ``n_steps``: N;
    ``tpos``, ``tvel`` (≥ N+1, 3): the predicted target at t_j = j·dt (m, m/s ENU);
    ``lim``: the vehicle model; ``lgvf``: the field; ``w``: the cost weights;
    ``obs``: the obstacle surrogates (centres move as c + v t).
    """

    p0: np.ndarray
    course0: float
    climb0: float
    n_steps: int
    tpos: np.ndarray
    tvel: np.ndarray
    lim: StepLimits
    lgvf: LgvfParams
    w: CostWeights
    obs: ObstacleSet
