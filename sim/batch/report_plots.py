"""The plots of ``flowtrack report`` (matplotlib's Agg backend, headless): a metric's distribution
per scenario with its bound, and the metrics against each grid key."""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Protocol

import numpy as np

from flowtrack.sim.batch.rows import column
from flowtrack.sim.scenario.overrides import OverrideError, parse_value


class _Bounded(Protocol):
    """What a plot reads of a scenario's facts (report.ScenarioFacts): its bound per metric."""

    @property
    def bounds(self) -> Mapping[str, float]: ...


#: Metrics plotted against every grid key.
GRID_METRICS: tuple[str, ...] = ("min_clearance_m", "standoff_error_rms_m", "height_error_rms_m")


def pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def group_label(groups, key: tuple[str, str, str]) -> str:
    """``scenario (model)``, with the planner kind too when the groups fly more than one."""
    s, m, p = key
    return f"{s} ({m}, {p})" if len({k[2] for k in groups}) > 1 else f"{s} ({m})"


def plot_distribution(
    groups,
    key: str,
    xlabel: str,
    path: Path,
    title: str,
    facts: Mapping[tuple[str, str], _Bounded | str] | None = None,
) -> tuple[bool, list[str]]:
    """Histogram of ``key`` per (scenario, model, planner), each scenario's bound as a dashed line.

    Returns (written, notes): a note for every group left out of the plot, and why.
    """
    from matplotlib.ticker import MaxNLocator

    notes: list[str] = []
    data = {}
    bounds = {}
    for (s, m, p), rs in groups.items():
        name = group_label(groups, (s, m, p))
        v = column(rs, key)
        v = v[np.isfinite(v)]
        if not v.size:
            notes.append(
                f"{name} is not in this plot: none of its {len(rs)} runs has a {key} value"
                + (" (no settled samples)" if "standoff" in key or "height" in key else "")
            )
            continue
        data[name] = v
        f = (facts or {}).get((s, m))
        if f is not None and not isinstance(f, str) and key in f.bounds:  # a str: the scenario's load error
            bounds[name] = f.bounds[key]
    if not data:
        return False, notes
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(7, 3.8), dpi=100)
    allv = np.concatenate(list(data.values()) + [np.array(list(bounds.values()), float)])
    lo, hi = float(allv.min()), float(allv.max())
    bins = np.linspace(lo, hi if hi > lo else lo + 1.0, 25)
    for i, (label, v) in enumerate(data.items()):
        color = f"C{i % 10}"
        ax.hist(v, bins=bins, histtype="step", linewidth=1.5, color=color, label=f"{label}, n={v.size}")
        if label in bounds:
            ax.axvline(
                bounds[label], color=color, linestyle="--", linewidth=1.2, label=f"{label} bound {bounds[label]:g}"
            )
    ax.set_title(title)
    ax.set_xlabel(xlabel)
    ax.set_ylabel("runs")
    ax.yaxis.set_major_locator(MaxNLocator(integer=True))
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
    return True, notes


def _grid_number(text: str) -> float:
    """A grid value (TOML literal text) as a number for the x axis; NaN if it is no int or float."""
    try:
        value = parse_value(text)
    except OverrideError:
        return float("nan")
    return float(value) if isinstance(value, (int, float)) and not isinstance(value, bool) else float("nan")


def plot_against_grid(groups, grid_key: str, path: Path) -> bool:
    plt = pyplot()
    fig, axes = plt.subplots(1, len(GRID_METRICS), figsize=(4.2 * len(GRID_METRICS), 3.4), dpi=100)
    any_data = False
    labels_all = sorted(
        {r.grid_value(grid_key) for rs in groups.values() for r in rs}, key=lambda s: (_grid_number(s), s)
    )
    numeric = all(np.isfinite(_grid_number(s)) for s in labels_all)
    for ax, metric in zip(np.atleast_1d(axes), GRID_METRICS):
        for color_index, (group, rs) in enumerate(groups.items()):
            color = f"C{color_index % 10}"
            xs_text = [r.grid_value(grid_key) for r in rs]
            x = np.array([_grid_number(t) if numeric else labels_all.index(t) for t in xs_text], dtype=float)
            y = column(rs, metric)
            ok = np.isfinite(y)
            if not ok.any():
                continue
            any_data = True
            ax.plot(x[ok], y[ok], "o", color=color, alpha=0.35, markersize=4)
            ux = np.unique(x[ok])
            med = [np.median(y[ok][x[ok] == u]) for u in ux]
            ax.plot(ux, med, "-", color=color, linewidth=1.5, label=f"{group_label(groups, group)} median")
        ax.set_title(f"{metric} against {grid_key}", fontsize=9)
        ax.set_xlabel(grid_key)
        ax.set_ylabel(metric)
        if not numeric:
            ax.set_xticks(range(len(labels_all)), labels_all, rotation=30, fontsize=7)
        ax.grid(alpha=0.3)
    first = np.atleast_1d(axes)[0]
    if first.get_legend_handles_labels()[0]:
        first.legend(fontsize=7)
    fig.tight_layout()
    if any_data:
        fig.savefig(path)
    plt.close(fig)
    return any_data


# ----------------------------------------------------------------------------------------------
# The report
# ----------------------------------------------------------------------------------------------
