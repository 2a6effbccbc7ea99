"""The optimiser's held choice between full optimisations (docs/method.md §6.6, "Real-time
budget"): the last optimised coefficients are re-scored against the defaults on the current
situation, carrying only the obstacles that bent the default or warm rollout, and kept while
not worse."""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from flowtrack.planner.optimize.backend import Problem
from flowtrack.planner.optimize.packed import PackedObstacles


@dataclass(frozen=True, slots=True, eq=False)
class Held:
    """The last optimised choice: when, its horizon, for which active set (``active_key``),
    the (K, 3) ``coefficients``, which active obstacles were optimised (``opt_local``), which
    are kept in the re-score (``keep``; ``r_opt`` the optimised among them), the defaults
    (``base_key``) the two candidates ``X`` and their base ``base_keep`` were built on, and the
    kept obstacles (``keep_idx`` in the situation, ``sub_keep``: their centres and velocities
    rewritten every held cycle)."""

    time_s: float
    n_steps: int
    active_key: bytes
    coefficients: np.ndarray
    opt_local: np.ndarray
    keep: np.ndarray
    r_opt: np.ndarray
    base_key: bytes
    X: np.ndarray
    base_keep: np.ndarray
    keep_idx: np.ndarray
    sub_keep: PackedObstacles

    @classmethod
    def of(
        cls,
        time_s: float,
        n_steps: int,
        active: np.ndarray,
        out: np.ndarray,
        idx: np.ndarray,
        opt_local: np.ndarray,
        keep: np.ndarray,
        base_def: np.ndarray,
        sub_keep: PackedObstacles,
    ) -> "Held":
        """The hold of a full optimisation that chose the (K, 3) ``out`` for the active
        obstacles ``idx`` on their defaults ``base_def``; ``sub_keep`` the obstacles idx[keep]."""
        return cls(
            float(time_s),
            n_steps,
            active.tobytes(),
            out.copy(),
            opt_local,
            keep,
            np.searchsorted(keep, opt_local).astype(np.int64),
            base_def.tobytes(),
            np.stack([out[idx][opt_local].ravel(), base_def[opt_local].ravel()]),
            np.ascontiguousarray(base_def[keep]),
            idx[keep],
            sub_keep,
        )

    def holds(self, time_s: float, period_s: float, active: np.ndarray) -> bool:
        """Whether this choice is re-scored instead of a full optimisation: within
        ``period_s`` of it and for the same active set."""
        return time_s - self.time_s < period_s - 1e-9 and active.tobytes() == self.active_key

    def rescore(
        self,
        idx: np.ndarray,
        base_def: np.ndarray,
        state: np.ndarray,
        tpos_max: np.ndarray,
        tvel_max: np.ndarray,
        sub_keep: PackedObstacles,
    ) -> tuple[np.ndarray, Problem]:
        """The candidates (held choice, defaults) (2, D) and their problem on the kept
        obstacles ``sub_keep`` (refreshed by the caller), for the defaults ``base_def`` now."""
        if base_def.tobytes() == self.base_key:
            X, base_keep = self.X, self.base_keep
        else:
            X = np.stack([self.coefficients[idx][self.opt_local].ravel(), base_def[self.opt_local].ravel()])
            base_keep = np.ascontiguousarray(base_def[self.keep])
        n = self.n_steps
        return X, Problem(self.r_opt, base_keep, state, n, tpos_max[: n + 1], tvel_max[: n + 1], sub_keep)

    def rebased(self, old_ids: np.ndarray, new_ids: np.ndarray, default: np.ndarray) -> "Held | None":
        """This hold over the situation's obstacles ``new_ids`` instead of ``old_ids`` (sorted
        indices in the planner's obstacle list; RecedingHorizonOptimizer.rebase), or None when
        one of its active obstacles is not among them (it could not hold: the active set now
        lies within ``new_ids``).  Rows of obstacles that were not active hold ``default``, as
        every held table does there."""
        was = np.frombuffer(self.active_key, dtype=np.bool_)
        ids = old_ids[was]
        pos = np.searchsorted(new_ids, ids)
        if pos.size and (pos[-1] >= new_ids.size or not np.array_equal(new_ids[pos], ids)):
            return None
        active = np.zeros(new_ids.size, np.bool_)
        active[pos] = True
        table = np.tile(np.asarray(default, float), (new_ids.size, 1))
        table[pos] = self.coefficients[was]
        keep_idx = np.searchsorted(new_ids, old_ids[self.keep_idx]).astype(self.keep_idx.dtype)
        return replace(self, active_key=active.tobytes(), coefficients=table, keep_idx=keep_idx)


def rebase(last: np.ndarray, held: Held | None, old_ids: np.ndarray, new_ids: np.ndarray, store: np.ndarray, default):
    """The optimiser's memory when the situation's obstacles become the planner's obstacles
    ``new_ids`` instead of ``old_ids`` (sorted indices; flowtrack.planner.avoidance.nearby): the
    last chosen coefficients ``last`` (K, 3) go into ``store`` (N, 3), the caller's table of
    every obstacle's (its rows start as ``default`` (3,), those of an obstacle never chosen
    for), and come back for ``new_ids``; the held choice follows its obstacles.  So every choice is the
    one a situation of all obstacles would give.  ``last`` of another length than ``old_ids``
    is the optimiser's empty start: it stays.  Returns the new (last, held, new_ids as int64)."""
    if last.shape[0] == old_ids.size:
        store[old_ids] = last
        last = store[new_ids].copy()
    if held is not None:
        held = held.rebased(old_ids, new_ids, default)
    return last, held, np.asarray(new_ids, np.int64)
