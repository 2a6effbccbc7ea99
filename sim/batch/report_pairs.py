"""The report's paired verdicts: each grid point against the batch's first, run by run.

The runs of one batch at different grid points fly the same seeds (common random numbers), so a
grid point pairs with the first grid point by (scenario, model, seed), and each metric gets the
verdict ``flowtrack compare`` would give the two (flowtrack.sim.batch.verdicts), with its evidence.
"""

from __future__ import annotations

from flowtrack.sim.batch.compare import DEFAULT_ALPHA, Pair, compare_scenario
from flowtrack.sim.batch.document import Para, Table
from flowtrack.sim.batch.rows import ResultRow


def _point(grid: tuple[tuple[str, str], ...]) -> str:
    return ", ".join(f"{k}={v}" for k, v in grid) or "-"


def grid_verdicts(rows: list[ResultRow], alpha: float = DEFAULT_ALPHA) -> list:
    """A paragraph and a table of verdicts (empty without a second grid point)."""
    points = list(dict.fromkeys(r.grid for r in sorted(rows, key=lambda r: r.index)))
    if len(points) < 2:
        return []
    first = points[0]
    base = {(r.scenario, r.model, r.seed): r for r in rows if r.grid == first}
    body = []
    for point in points[1:]:
        groups: dict[tuple[str, str], list[Pair]] = {}
        for r in sorted(rows, key=lambda r: r.index):
            b = base.get((r.scenario, r.model, r.seed))
            if r.grid == point and b is not None:
                groups.setdefault((r.scenario, r.model), []).append(Pair(b, r))
        for (scenario, model), pairs in sorted(groups.items()):
            for m in compare_scenario(scenario, model, pairs, alpha).metrics:
                diff = "-" if m.mean_diff is None else f"{m.mean_diff:.4g}"
                body.append((scenario, model, _point(point), m.metric, str(m.pairs), diff, m.verdict.value, m.why))
    return [
        Para(
            f"Each grid point against the first ({_point(first)}), paired by scenario, model and seed; "
            f"differences are this point - the first; verdicts as flowtrack compare gives them (alpha "
            f"{alpha:g}; regressed/improved: Wilcoxon p < alpha beyond the tolerance; equivalent: the "
            f"{100 * (1 - alpha):g} % t-interval inside ±tolerance; unchanged only when every difference "
            f"is 0)."
        ),
        Table(("scenario", "model", "grid point", "metric", "pairs", "mean diff", "verdict", "evidence"), tuple(body)),
    ]
