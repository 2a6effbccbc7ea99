"""Planning a batch: which runs make it, their seeds, ids and overrides.

A batch is the cross product ``scenarios x models x grid values x seeds``.  Every run is described
by a small picklable :class:`RunSpec` (the scenario *path*, the overrides, model and seed); each
worker loads the scenario and builds its own simulator, so nothing unpicklable (a JSBSim
``FGFDMExec``, a Rerun stream) ever crosses a process boundary, and a run's result does not depend
on where or next to what it ran.

Seeds
-----
Seed index 0 is the scenario's own ``seed`` (so a one-seed batch reproduces ``flowtrack run``);
index k >= 1 is ``SeedSequence(entropy=scenario_seed, spawn_key=(k,))`` folded to 31 bits, which
is numpy's ``SeedSequence(scenario_seed).spawn(k + 1)[k]``.  The same seeds are used for every
grid point and model of a scenario (common random numbers: grid points differ by the grid value
only).
"""

from __future__ import annotations

import os
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from flowtrack.planner.registry import DEFAULT_KIND
from flowtrack.sim.batch.rows import result_columns
from flowtrack.sim.scenario.overrides import format_value

MANIFEST_FORMAT = 1


class BatchError(ValueError):
    """A user mistake in a batch request (bad --set/--grid, resume mismatch, ...)."""


def derive_seed(base_seed: int, index: int) -> int:
    """Seed number ``index`` of a scenario whose own seed is ``base_seed`` (see module docstring)."""
    if index == 0:
        return int(base_seed)
    state = np.random.SeedSequence(entropy=int(base_seed), spawn_key=(int(index),)).generate_state(1, np.uint32)
    return int(state[0]) & 0x7FFFFFFF


# ----------------------------------------------------------------------------------------------
# The plan: which runs make a batch
# ----------------------------------------------------------------------------------------------
@dataclass(frozen=True, slots=True)
class ScenarioIdentity:
    """What the planner of a batch needs to know about one scenario file (after ``--set``)."""

    path: str
    name: str
    seed: int
    model: str
    warnings: tuple[str, ...] = ()  # flowtrack.sim.scenario.flight_check.scenario_warnings
    planner: str = DEFAULT_KIND  # [planner] kind after the overrides


@dataclass(frozen=True, slots=True)
class RunSpec:
    """One run of a batch; small and picklable, sent to a worker.

    ``overrides`` are the ``--set`` values followed by this run's grid values (grid wins).
    ``model`` is None when the scenario's own ``uav.model`` is flown.
    """

    index: int
    run_id: str
    scenario_path: str
    scenario_name: str
    seed_index: int
    seed: int
    model: str | None
    model_name: str
    overrides: tuple[tuple[str, Any], ...]
    grid: tuple[tuple[str, Any], ...]
    planner: str = DEFAULT_KIND  # the planner kind this run flies (a grid value wins)


@dataclass(frozen=True, slots=True)
class BatchPlan:
    specs: tuple[RunSpec, ...]
    grid_keys: tuple[str, ...]
    manifest: dict = field(hash=False)
    warnings: tuple[str, ...] = ()

    @property
    def columns(self) -> tuple[str, ...]:
        return result_columns(self.grid_keys)


def make_run_id(scenario: str, seed: int, grid: Iterable[tuple[str, Any]], model: str) -> str:
    """``tower-and-dome/seed=3/planner.rho0=1.5/point-mass``: scenario + seed + grid + model."""
    parts = [scenario, f"seed={seed}"] + [f"{k}={format_value(v)}" for k, v in grid] + [model]
    return "/".join(parts)


def expand_scenarios(paths: Iterable[str | os.PathLike]) -> list[Path]:
    """Files as given, directories expanded to their ``*.toml`` files (sorted)."""
    out: list[Path] = []
    for p in map(Path, paths):
        if p.is_dir():
            found = sorted(p.glob("*.toml"))
            if not found:
                raise BatchError(f"{p}: no *.toml scenario files in this directory")
            out.extend(found)
        elif p.is_file():
            out.append(p)
        else:
            raise BatchError(f"{p}: no such scenario file or directory")
    return [q.resolve() for q in out]


def describe_scenario(path: Path, overrides: dict[str, Any]) -> ScenarioIdentity:
    """Name, seed and model of a scenario with ``overrides`` applied (validated by the loader).

    Raises ``sim.scenario.ScenarioError`` for a bad scenario (the batch then does not start).
    """
    from flowtrack.sim.scenario.loader import load_scenario

    scenario = load_scenario(path, overrides=dict(overrides))
    from flowtrack.sim.scenario.flight_check import scenario_warnings

    return ScenarioIdentity(
        str(path),
        scenario.name,
        int(scenario.seed),
        str(scenario.uav.model),
        scenario_warnings(scenario),
        str(scenario.planner_kind),
    )


def plan_batch(
    scenarios: Sequence[str | os.PathLike],
    *,
    seeds: int = 1,
    sets: Sequence[tuple[str, Any]] = (),
    grid: Sequence[tuple[str, Sequence[Any]]] = (),
    models: Sequence[str | None] = (None,),
    describe: Callable[[Path, dict[str, Any]], ScenarioIdentity] = describe_scenario,
) -> BatchPlan:
    """The runs of ``scenarios x models x grid x seeds``, in that nesting order (seeds innermost).

    Parameters
    ----------
    scenarios : scenario files or directories of them.
    seeds : seeds per (scenario, model, grid point), derived by :func:`derive_seed`.
    sets : ``--set`` overrides applied to every run (before the grid values).
    grid : ``(key, values)`` pairs; several keys give their cross product.
    models : ``uav.model`` values to fly; ``None`` means the scenario's own model.
    """
    if seeds < 1:
        raise BatchError("--seeds must be >= 1")
    grid_keys = tuple(k for k, _ in grid)
    if len(set(grid_keys)) != len(grid_keys):
        raise BatchError(f"a grid key is given twice: {grid_keys}")
    files = expand_scenarios(scenarios)
    base_overrides = dict(sets)
    grid_points: list[tuple[tuple[str, Any], ...]] = [()]
    for key, values in grid:
        grid_points = [point + ((key, v),) for point in grid_points for v in values]
    specs: list[RunSpec] = []
    seen: set[str] = set()
    warnings: list[str] = []
    for path in files:
        # Every model the batch flies is validated with it (the file's own model only when it is
        # flown): a model that cannot fly stops the batch here, before any run.
        idents = {m: describe(path, {**base_overrides, **({"uav.model": m} if m else {})}) for m in models}
        ident = next(iter(idents.values()))
        warnings.extend(dict.fromkeys(w for i in idents.values() for w in i.warnings))
        for point_model in sorted({str(v) for k, v in (kv for p in grid_points for kv in p) if k == "uav.model"}):
            if point_model not in {i.model for i in idents.values()}:
                describe(path, {**base_overrides, "uav.model": point_model})
        for model in models:
            for point in grid_points:
                point_overrides = {**base_overrides, **dict(point)}
                model_name = model or str(point_overrides.get("uav.model", idents[model].model))
                for k in range(seeds):
                    seed = derive_seed(ident.seed, k)
                    run_id = make_run_id(ident.name, seed, point, model_name)
                    if run_id in seen:
                        raise BatchError(f"two runs would have the same id {run_id!r} (same scenario name twice?)")
                    seen.add(run_id)
                    specs.append(
                        RunSpec(
                            index=len(specs),
                            run_id=run_id,
                            scenario_path=str(path),
                            scenario_name=ident.name,
                            seed_index=k,
                            seed=seed,
                            model=model,
                            model_name=model_name,
                            overrides=tuple(point_overrides.items()),
                            grid=point,
                            planner=str(dict(point).get("planner.kind", idents[model].planner)),
                        )
                    )
    manifest = {
        "format": MANIFEST_FORMAT,
        "scenarios": [str(p) for p in files],
        "seeds": seeds,
        "sets": [[k, v] for k, v in sets],
        "grid": [[k, list(vs)] for k, vs in grid],
        "models": list(models),
        "runs": len(specs),
    }
    return BatchPlan(tuple(specs), grid_keys, manifest, tuple(warnings))
