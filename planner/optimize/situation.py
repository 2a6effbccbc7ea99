"""The situation's obstacles as the optimiser's kernels take them (docs/method.md §6.5): packed,
with their Γ_safe, the static parts built once per obstacle pack."""

from __future__ import annotations

import numpy as np

from flowtrack.planner.avoidance.obstacles import obstacle_set
from flowtrack.planner.optimize.horizon import AVOID_SHELL_M
from flowtrack.planner.optimize.packed import PackedObstacles


def gamma_safe_of(axes: np.ndarray, exps: np.ndarray, shell_m: float = AVOID_SHELL_M) -> np.ndarray:
    """Γ_safe,i = (1 + δ/min(a_i, b_i))^(2 min(p_i, q_i)), (K,): Γ of the shell δ outside."""
    axes = np.asarray(axes, float).reshape(-1, 3)
    exps = np.asarray(exps, float).reshape(-1, 3)
    a = np.minimum(axes[:, 0], axes[:, 1])
    e = 2.0 * np.minimum(exps[:, 0], exps[:, 1])
    return (1.0 + shell_m / np.maximum(a, 1e-9)) ** e


class SituationObstacles:
    """Subsets of a situation's obstacles (flowtrack.planner.avoidance.surrogate.ObstaclePack) at
    their current centres and velocities; the static parts (axes, exponents, yaw and what
    follows from them, Γ_safe for the shell ``shell_m``) are built once per pack (keyed on its
    shape version)."""

    def __init__(self, shell_m: float):
        self.shell_m = float(shell_m)
        self._key = None
        self._static: PackedObstacles | None = None
        self._fresh: tuple | None = None  # (situation, sub) of the last refresh

    def subset(self, situation, idx: np.ndarray) -> PackedObstacles:
        """The obstacles ``idx`` now (a new pack)."""
        if self._key != situation.shape_version:
            gs = gamma_safe_of(situation.axes, situation.exps, self.shell_m)
            self._static = PackedObstacles.of(
                obstacle_set(situation.centers, situation.axes, situation.exps, situation.yaw, situation.velocities, gs)
            )
            self._key = situation.shape_version
        assert self._static is not None  # made above for this shape version
        sub = self._static.subset(idx)
        sub.vecs[0] = situation.centers[idx]
        sub.vecs[3] = situation.velocities[idx]
        return sub

    def refresh(self, sub: PackedObstacles, situation, idx: np.ndarray) -> PackedObstacles:
        """``sub``, the obstacles ``idx`` of an earlier cycle, now: its centres and velocities
        rewritten in place while the pack is the same, else :meth:`subset`; nothing to rewrite
        when ``situation`` is the very pack ``sub`` was last refreshed from (a situation is never
        changed in place: ObstaclePack.moved makes a new one)."""
        if self._key != situation.shape_version:
            return self.subset(situation, idx)
        fresh = self._fresh
        if fresh is not None and fresh[0] is situation and fresh[1] is sub:
            return sub  # the same pack as last cycle (nothing moves): its centres are already there
        sub.vecs[0] = situation.centers[idx]
        sub.vecs[3] = situation.velocities[idx]
        self._fresh = (situation, sub)
        return sub
