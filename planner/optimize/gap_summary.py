"""The summary of ``flowtrack optgap``'s per-cycle results (flowtrack.planner.optimize.optgap.CycleGap):
the attained fraction's median, 10th percentile and share >= 0.9, the rollouts, costs and
solve times (docs/method.md §6.8)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True, slots=True)
class GapSummary:
    """Over the cycles: attained fraction (clipped to [0, 1]) median, 10th percentile and the
    share ≥ 0.9; cycles whose raw fraction was below 0 (real-time worse than the defaults), and
    whose search pick the final check replaced by the defaults; rollouts; mean costs; offline
    solve seconds (wall, CPU)."""

    cycles: int
    attained_fraction_median: float | None
    attained_fraction_p10: float | None
    share_attained_ge_0_9: float | None
    cycles_realtime_worse_than_default: int
    cycles_guard_rejected: int
    realtime_evaluations: int
    offline_evaluations: int
    offline_over_realtime_evaluations: float | None
    mean_cost_default: float | None
    mean_cost_realtime: float | None
    mean_cost_best: float | None
    offline_solve_wall_s: float
    offline_solve_cpu_s: float

    def as_dict(self) -> dict:
        return {f: getattr(self, f) for f in self.__slots__}


def summarize(gaps: list) -> GapSummary:
    """The summary of :func:`solve_offline` results; None for the statistics of 0 cycles."""
    n = len(gaps)
    rt = sum(g.evaluations_realtime for g in gaps)
    off = sum(g.evaluations_offline for g in gaps)
    wall = float(sum(g.solve_wall_s for g in gaps))
    cpu = float(sum(g.solve_cpu_s for g in gaps))
    if n == 0:
        return GapSummary(0, None, None, None, 0, 0, 0, 0, None, None, None, None, wall, cpu)
    raw = np.array([g.attained_fraction for g in gaps])
    frac = np.clip(raw, 0.0, 1.0)
    return GapSummary(
        n,
        float(np.median(frac)),
        float(np.percentile(frac, 10)),
        float(np.mean(frac >= 0.9)),
        int(np.sum(raw < 0.0)),
        sum(g.guard_rejected for g in gaps),
        rt,
        off,
        off / rt if rt else None,
        float(np.mean([g.cost_default for g in gaps])),
        float(np.mean([g.cost_realtime for g in gaps])),
        float(np.mean([g.cost_best for g in gaps])),
        wall,
        cpu,
    )
