"""The receding-horizon optimiser's fixed rules: the search box of (ρ0, σ0, θ), the thresholds
that decide which obstacles are optimised or re-scored, the work budget, and the hysteresis that
keeps last cycle's optimum unless clearly beaten (docs/method.md §6)."""

from __future__ import annotations

import math

import numpy as np

from flowtrack.planner.config import PlannerConfig
from flowtrack.planner.optimize.records import Bounds
from flowtrack.planner.optimize.search import SearchOutcome

RHO0_BOUNDS = (0.1, 3.0)
SIGMA0_BOUNDS = (0.05, 3.0)
THETA_BOUNDS = (-math.pi, math.pi)

INFLUENCE_EPS = PlannerConfig.key_default("optimizer_influence_min")  # the planner key's default
"""An obstacle bending the default rollout's flow by less than 2 % of V0 is not optimised."""

HYSTERESIS_SHARE = PlannerConfig.key_default("optimizer_hysteresis_share")  # the planner key's default
"""Last cycle's optimum is kept unless the new best improves on it by more than this share of
the whole improvement over the defaults (J_warm − J_best > 0.05 (J_default − J_best) + abs):
a relative-to-J rule kept the warm start (often the defaults themselves) where the search had
found most of the possible gain, which is a few per cent of J."""
HYSTERESIS_ABS = 1e-5

DEFAULT_SEED = 20150937

RELEVANCE_EPS = PlannerConfig.key_default("optimizer_relevance_min")  # the planner key's default
"""Obstacles bending the default/warm rollouts by less than 0.5 % of V0 are left out of the
re-scoring of a held choice between full optimisations (the search carries them all)."""

WORK_BUDGET = PlannerConfig.key_default("optimizer_work_budget")
"""Default of the planner key ``optimizer_work_budget``: work units per optimisation, one unit = one rollout step of one obstacle or of the UAV
itself (LGVF, limits, costs): bounds the PSO iterations so the slowest cycle stays inside the
15 ms budget (measured ≈ 1–1.5 µs per unit on the 2-core machine)."""


def hysteresis_choice(found: SearchOutcome, x_warm: np.ndarray, share: float) -> tuple[np.ndarray, float]:
    """Last cycle's optimum ``x_warm`` unless clearly beaten by more than ``share`` of the gain
    over the defaults (key ``optimizer_hysteresis_share``; and not worse than the defaults),
    else the search's best; and its cost."""
    warm, default, best = found.warm_cost, found.default_cost, found.cost
    if warm <= default and warm - best <= share * (default - best) + HYSTERESIS_ABS:
        return x_warm, warm
    return found.x, best


def with_rows(base: np.ndarray, opt_local: np.ndarray, x: np.ndarray) -> np.ndarray:
    """``base`` (K, 3) with the rows ``opt_local`` set to x (3M,), θ wrapped to [−π, π)."""
    chosen = base.copy()
    chosen[opt_local] = np.asarray(x, float).reshape(-1, 3)
    chosen[:, 2] = (chosen[:, 2] + math.pi) % (2.0 * math.pi) - math.pi
    return np.ascontiguousarray(chosen)


SEARCH_BOXES: dict[int, Bounds] = {}


def search_box(m: int) -> Bounds:
    """The search box of m optimised obstacles (shared: never written)."""
    b = SEARCH_BOXES.get(m)
    if b is None:
        b = SEARCH_BOXES[m] = Bounds(
            np.tile([RHO0_BOUNDS[0], SIGMA0_BOUNDS[0], THETA_BOUNDS[0]], m),
            np.tile([RHO0_BOUNDS[1], SIGMA0_BOUNDS[1], THETA_BOUNDS[1]], m),
            np.tile([False, False, True], m),
        )
    return b


def optimised_and_relevant(influence: np.ndarray, o) -> tuple[np.ndarray, np.ndarray]:
    """The active obstacles to optimise (the ``max_active_obstacles`` most influential ones at or
    above ``optimizer_influence_min``, in index order) and those a held choice re-scores (at or
    above ``optimizer_relevance_min``, and the optimised ones), from each obstacle's influence
    on the default and warm rollouts (× V0); ``o`` the optimiser block of the configuration."""
    order = np.argsort(-influence, kind="stable")
    opt_local = np.sort(order[influence[order] >= o.influence_min][: o.max_active_obstacles])
    # The search carries every active obstacle: a candidate that swings wide meets obstacles
    # the default and warm rollouts never came near (a reduced set chose paths into them on
    # demo, ``flowtrack optgap``).  The held choice is re-scored on the relevant ones only.
    relevant = influence >= o.relevance_min
    relevant[opt_local] = True
    return opt_local, np.flatnonzero(relevant)
