"""``flowtrack ablate``: the obstacle scenarios in several planner modes over many seeds, with evidence.

Modes (each a set of ``--set`` overrides applied to every scenario, after the user's own ``--set``):

- ``none``: pure LGVF, no avoidance (``planner.avoidance = "none"``);
- ``fixed``: IFDS with the scenario's fixed coefficients (``planner.optimize = false``);
- ``optimised``: IFDS with the receding-horizon optimisation (``planner.optimize = true``);
- ``fixed-horizon``: ``optimised`` with a fixed horizon (``planner.horizon_mode = "fixed"``);
- ``2d-lgvf``: ``optimised`` with the planar LGVF (``planner.lgvf_mode = "2d"``);
- ``ifds-flow`` (not run by default): ``fixed`` without the turn guard (``planner.turn_guard = false``).

Every mode flies the same seeds of each scenario (flowtrack.sim.batch.plan derives them from the
scenario's own seed and the seed index only), so the runs of two modes pair by (scenario, seed).

Each mode is one batch in ``DIR/<mode>/``, so an interrupted ablation resumes with ``--resume``
and loses nothing.  Per scenario, mode and metric the ablation gives the mean with a 95 %
percentile-bootstrap interval; for optimised against fixed (and against fixed-horizon and
2d-lgvf when they were flown) the mean paired difference with its interval and a two-sided
Wilcoxon signed-rank p-value, per scenario and pooled over (scenario, seed) pairs.  Tracking is
``standoff_error_rms_settled_m``: the standoff error RMS from the run's own settle time on, so a
run that never settled has none; such runs are counted, never silently dropped.

Outputs: ``DIR/ablation.md`` (Markdown, headed by the command and the git commit),
``DIR/ablation.csv`` (every number, one per line) and ``DIR/ablation.json`` (the p-values).
"""

from __future__ import annotations

import csv
import json
import math
import sys
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

# The numbers and the tables live beside this module; their names are re-exported here.
from flowtrack.sim.batch.ablation_stats import (  # noqa: F401
    METRICS,
    POOLED,
    SETTLED_ONLY,
    AblationRow,
    Estimate,
    Metric,
    PairedTest,
    estimate,
    paired_test,
)
from flowtrack.sim.batch.ablation_tables import (  # noqa: F401
    csv_records,
    format_p,
    git_commit,
    json_document,
    markdown_table,
    ratio_text,
)
from flowtrack.sim.batch.engines import Runner, run_batch, run_from_file
from flowtrack.sim.batch.plan import BatchError, BatchPlan, plan_batch
from flowtrack.sim.batch.rows import MANIFEST_FILE, RESULTS_FILE, ResultRow
from flowtrack.sim.run.results import Termination
from flowtrack.sim.scenario.spec import ScenarioError


@dataclass(frozen=True, slots=True)
class Mode:
    """One planner mode of the ablation: the overrides it applies and what it means."""

    name: str
    sets: tuple[tuple[str, object], ...]
    about: str

    @property
    def planner_keys(self) -> tuple[str, ...]:
        """The ``[planner]`` keys this mode sets (flowtrack.planner.config.PLANNER_KEYS)."""
        return tuple(k.split(".", 1)[1] for k, _ in self.sets if k.startswith("planner."))


_OPT = (("planner.avoidance", "ifds"), ("planner.optimize", True))

MODES: dict[str, Mode] = {
    m.name: m
    for m in (
        Mode("none", (("planner.avoidance", "none"),), "pure LGVF, no avoidance"),
        Mode(
            "fixed",
            (("planner.avoidance", "ifds"), ("planner.optimize", False)),
            "IFDS with the scenario's fixed coefficients",
        ),
        Mode("optimised", _OPT, "IFDS with the receding-horizon optimisation"),
        Mode("fixed-horizon", _OPT + (("planner.horizon_mode", "fixed"),), "optimised, fixed horizon"),
        Mode("2d-lgvf", _OPT + (("planner.lgvf_mode", "2d"),), "optimised, planar LGVF"),
        Mode(
            "ifds-flow",
            (("planner.avoidance", "ifds"), ("planner.optimize", False), ("planner.turn_guard", False)),
            "fixed coefficients without the turn guard: the flow alone",
        ),
        Mode(
            "tight",
            _OPT + (("planner.profile", "tight"),),
            "optimised with the planner profile tight (flowtrack.planner.profiles): a 5 m avoidance shell, "
            "tracking weight 50, horizon 40 steps reaching 5 m past an encounter, a turn guard that models a "
            "1.5 s roll and holds the coefficients through its escapes, moving obstacles inflated 10 m more",
        ),
    )
}

#: The modes flown without ``--modes``.
DEFAULT_MODES: tuple[str, ...] = ("none", "fixed", "optimised", "fixed-horizon", "2d-lgvf")

#: The paired comparisons (first, second): Δ = first − second, run when both modes were flown.
COMPARISONS: tuple[tuple[str, str], ...] = (
    ("optimised", "fixed"),
    ("optimised", "fixed-horizon"),
    ("optimised", "2d-lgvf"),
    ("tight", "optimised"),
)

DEFAULT_SEEDS = 20


def mode_of(name: str) -> Mode:
    """The mode ``name``: one of :data:`MODES`, else a planner kind flown at its settings
    (``planner.kind = name``; flowtrack.planner.registry); BatchError when it is neither."""
    if name in MODES:
        return MODES[name]
    from flowtrack.planner.registry import PlannerKindError, resolve

    try:
        resolve(name)
    except PlannerKindError as exc:
        raise BatchError(
            f"--modes: unknown mode {name!r} (known: {', '.join(MODES)}; or a planner kind: {exc.message})"
        ) from None
    return Mode(name, (("planner.kind", name),), f"planner kind {name}")


def select_modes(text: str | None) -> tuple[str, ...]:
    """The modes of ``--modes a,b,...`` (None: :data:`DEFAULT_MODES`): :data:`MODES` or planner
    kinds; BatchError for one that is neither."""
    if text is None:
        return DEFAULT_MODES
    names = tuple(dict.fromkeys(n.strip() for n in text.split(",") if n.strip()))
    if not names:
        raise BatchError(f"--modes {text!r}: names no mode (known: {', '.join(MODES)})")
    for n in names:
        mode_of(n)
    return names


def comparisons(modes) -> list[tuple[str, str]]:
    """:data:`COMPARISONS`, then optimised (lgvf-ifds as configured) against every planner-kind mode."""
    kinds = [m for m in modes if m not in MODES]
    return list(COMPARISONS) + [("optimised", k) for k in kinds]


def oracle_values(rows: list[ResultRow]) -> dict[str, float]:
    """The oracle's settled standoff RMS per scenario (file seed; cached by flowtrack oracle)."""
    from flowtrack.sim.oracle.command import OracleFailed, oracle_standoff_rms

    out: dict[str, float] = {}
    for r in rows:
        if r.scenario not in out:
            try:
                out[r.scenario] = oracle_standoff_rms(r.scenario_path)
            except OracleFailed:
                out[r.scenario] = math.nan
    return out


def _values(rows: Sequence[ResultRow], key: str) -> np.ndarray:
    return np.array([math.nan if r.error else r.value(key) for r in rows], dtype=float)


def summarise_rows(scenario: str, mode: str, rows: Sequence[ResultRow], oracle_m: float = math.nan) -> AblationRow:
    ok = [r for r in rows if not r.error]
    clear = _values(ok, "min_clearance_m")
    coll = _values(ok, "collisions")
    return AblationRow(
        scenario,
        mode,
        len(rows),
        len(rows) - len(ok),
        sum(r.termination is not Termination.COMPLETED for r in ok),
        int(np.sum(~np.isfinite(_values(ok, "settle_time_s")))),
        int(np.sum(coll > 0)),
        float(np.nanmin(clear)) if np.isfinite(clear).any() else math.nan,
        {m.key: estimate(_values(ok, m.key)) for m in METRICS},
        oracle_m,
    )


def summarise(rows_by_mode: dict[str, list[ResultRow]], oracle: dict[str, float] | None = None) -> list[AblationRow]:
    """Per scenario and mode, then per mode pooled over every scenario (:data:`POOLED`)."""
    scenarios = sorted({r.scenario for rows in rows_by_mode.values() for r in rows})
    out = []
    for scenario in scenarios:
        for mode, rows in rows_by_mode.items():
            mine = [r for r in rows if r.scenario == scenario]
            if mine:
                out.append(summarise_rows(scenario, mode, mine, (oracle or {}).get(scenario, math.nan)))
    if len(scenarios) > 1:
        out += [summarise_rows(POOLED, mode, rows) for mode, rows in rows_by_mode.items() if rows]
    return out


def _paired_arrays(
    first: list[ResultRow], second: list[ResultRow], key: str, scenario: str | None
) -> tuple[np.ndarray, np.ndarray]:
    """Values of both modes paired by (scenario, seed); a run missing in one mode has no pair."""

    def by_key(rows):
        return {(r.scenario, r.seed): r for r in rows if scenario is None or r.scenario == scenario}

    a, b = by_key(first), by_key(second)
    common = sorted(set(a) & set(b))
    return _values([a[k] for k in common], key), _values([b[k] for k in common], key)


def compare_modes(rows_by_mode: dict[str, list[ResultRow]]) -> list[PairedTest]:
    """Every comparison of :data:`COMPARISONS` whose two modes were flown: per scenario and pooled."""
    out = []
    scenarios = sorted({r.scenario for rows in rows_by_mode.values() for r in rows})
    for first, second in comparisons(rows_by_mode):
        if first not in rows_by_mode or second not in rows_by_mode:
            continue
        for scenario in scenarios + ([POOLED] if len(scenarios) > 1 else []):
            which = None if scenario == POOLED else scenario
            for m in METRICS:
                a, b = _paired_arrays(rows_by_mode[first], rows_by_mode[second], m.key, which)
                out.append(paired_test(scenario, first, second, m.key, a, b))
    return out


# ----------------------------------------------------------------------------------------------
# Running
# ----------------------------------------------------------------------------------------------
@dataclass(frozen=True, slots=True)
class AblationOutcome:
    rows: list[AblationRow]
    tests: list[PairedTest]
    failed: list[tuple[str, ResultRow]]  # (mode, row) of every run that raised
    interrupted: bool = False


def plan_modes(
    scenarios: Sequence[Path],
    modes: Sequence[str],
    *,
    seeds: int,
    sets: Sequence[tuple[str, object]],
    model: str | None,
) -> dict[str, BatchPlan]:
    """One batch plan per mode; every scenario is loaded with every mode before anything flies."""
    mode_keys = {k for name in modes for k, _ in mode_of(name).sets}
    clash = sorted(k for k, _ in sets if k in mode_keys)
    if clash:
        raise BatchError(f"--set {', '.join(clash)}: set by the modes themselves; an ablation cannot override it")
    try:
        return {
            name: plan_batch(scenarios, seeds=seeds, sets=tuple(sets) + mode_of(name).sets, models=(model,))
            for name in modes
        }
    except ScenarioError as exc:
        raise BatchError(str(exc)) from None


def run_ablation(
    out_dir: Path,
    scenarios: list[Path],
    *,
    seeds: int = DEFAULT_SEEDS,
    model: str | None = "point-mass",
    modes: Sequence[str] = DEFAULT_MODES,
    sets: Sequence[tuple[str, object]] = (),
    workers: int | None = None,
    dask: str | None = None,
    resume: bool = False,
    progress: bool = True,
    oracle: bool = False,
    command: str = "",
    commit: str | None = None,
    runner: Runner = run_from_file,
) -> AblationOutcome:
    """Fly every mode (one batch each in ``out_dir/<mode>/``) and write the three outputs.

    ``runner`` flies one run (flowtrack.sim.batch.engines.Runner; tests put a failing one here).

    A run that raises is a row like any other (reported in ``failed``); the others go on.  An
    interrupted batch stops the ablation with ``interrupted`` set and writes nothing.
    """
    commit = git_commit() if commit is None else commit
    plans = plan_modes(scenarios, modes, seeds=seeds, sets=sets, model=model)
    for w in dict.fromkeys(w for plan in plans.values() for w in plan.warnings):
        print(f"flowtrack ablate: warning: {w}", file=sys.stderr)
    if not resume:
        for name in modes:
            for f in (RESULTS_FILE, MANIFEST_FILE):
                if (out_dir / name / f).exists():
                    raise BatchError(f"{out_dir / name}: already holds {f}; use --resume or another --out")
    rows_by_mode: dict[str, list[ResultRow]] = {}
    failed: list[tuple[str, ResultRow]] = []
    for name, plan in plans.items():
        mode_dir = out_dir / name
        if progress:
            print(
                f"flowtrack ablate: mode {name}: {len(plan.specs)} runs -> {mode_dir / RESULTS_FILE}", file=sys.stderr
            )
        # A mode that never started has nothing to resume: start it.
        outcome = run_batch(
            plan,
            mode_dir,
            workers=workers,
            dask=dask,
            resume=resume and (mode_dir / MANIFEST_FILE).exists(),
            progress=progress,
            runner=runner,
        )
        if outcome.interrupted:
            return AblationOutcome([], [], failed, interrupted=True)
        rows_by_mode[name] = outcome.rows
        failed += [(name, r) for r in outcome.rows if r.error]
    all_rows = [r for rows in rows_by_mode.values() for r in rows]
    rows = summarise(rows_by_mode, oracle_values(all_rows) if oracle else None)
    tests = compare_modes(rows_by_mode)
    out_dir.mkdir(parents=True, exist_ok=True)
    (out_dir / "ablation.md").write_text(markdown_table(rows, tests, command=command, commit=commit), encoding="utf-8")
    records = csv_records(rows, tests)
    with open(out_dir / "ablation.csv", "w", newline="", encoding="utf-8") as fh:
        writer = csv.DictWriter(fh, fieldnames=list(records[0]) if records else ["kind"], lineterminator="\n")
        writer.writeheader()
        writer.writerows({k: (repr(v) if isinstance(v, float) else v) for k, v in rec.items()} for rec in records)
    doc = json_document(rows, tests, command=command, commit=commit, modes=modes, seeds=seeds)
    (out_dir / "ablation.json").write_text(json.dumps(doc, indent=2, allow_nan=False) + "\n", encoding="utf-8")
    return AblationOutcome(rows, tests, failed)
