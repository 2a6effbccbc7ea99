"""The flights behind ``flowtrack compare BASE NEW --record K``: which pairs, and flying them again.

A batch folder keeps each run's metrics, not its trajectory, so a recorded pair is flown again from
its rows (scenario file, overrides, model and seed).  By default both sides fly in this process,
with this code: right when BASE and NEW differ by their settings (``--set``, grid values, scenario
files), not when they were flown by two versions of the code.  For that, ``--base-flowtrack EXE``
and ``--new-flowtrack EXE`` fly a side with another checkout's ``flowtrack`` (``EXE run FILE
--seed S --model M --set K=V ... --no-rrd --out TMP``; its ``trajectory.csv`` and
``metrics.json`` are read back).  Each flight flown again is checked against its batch row: when
its minimum clearance or collision count differ, the recording and the command say so.

The regressed pairs, worst first: a new collision, then a run that no longer completes, then the
largest loss of minimum clearance beyond 1 m, then the largest rise of the standoff RMS error
beyond 5 % (the tolerances of :data:`flowtrack.sim.batch.compare.METRICS`).
"""

from __future__ import annotations

import json
import math
import subprocess
import tempfile
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from flowtrack.sim.batch.rows import ResultRow
from flowtrack.sim.scenario.overrides import format_value


class RecordError(ValueError):
    """A pair that cannot be flown again (the message is one line)."""


def _tolerance(name: str) -> tuple[float, float]:
    from flowtrack.sim.batch.compare import METRICS

    rule = next(r for r in METRICS if r.name == name)
    return rule.abs_tol, rule.rel_tol


def _collided(row: ResultRow) -> bool:
    return (row.collisions or 0) > 0


def regression(base: ResultRow, new: ResultRow) -> tuple | None:
    """Sort key of a regressed pair (smaller is worse), None when ``new`` is no worse than ``base``."""
    clear_abs, _ = _tolerance("min_clearance_m")
    _, sto_rel = _tolerance("standoff_error_rms_m")
    lost = base.value("min_clearance_m") - new.value("min_clearance_m")
    lost = lost if math.isfinite(lost) else 0.0
    rise = new.value("standoff_error_rms_m") - base.value("standoff_error_rms_m")
    rise = rise if math.isfinite(rise) else 0.0
    sto_tol = (
        sto_rel * abs(base.value("standoff_error_rms_m"))
        if math.isfinite(base.value("standoff_error_rms_m"))
        else math.inf
    )
    if _collided(new) and not _collided(base):
        kind = 0
    elif base.completed and not new.completed:
        kind = 1
    elif lost > clear_abs:
        kind = 2
    elif rise > sto_tol:
        kind = 3
    else:
        return None
    return (kind, -lost, -rise, new.index)


def worst_pairs(comparison, k: int) -> list:
    """The ``k`` worst regressed pairs of a :class:`flowtrack.sim.batch.compare.Comparison`."""
    ranked = []
    for sc in comparison.scenarios:
        for pair in sc.pair_rows:
            key = regression(pair.base, pair.new)
            if key is not None:
                ranked.append((key, pair))
    return [p for _, p in sorted(ranked, key=lambda kp: kp[0])[:k]]


@dataclass
class Flight:
    """One side of a pair, flown again: its samples at the vehicle ticks and its metrics."""

    label: str
    row: ResultRow
    time_s: np.ndarray
    uav_m: np.ndarray
    target_m: np.ndarray
    clearance_m: dict[str, np.ndarray]
    metrics: dict
    passed: bool
    termination: str
    notes: list[str] = field(default_factory=list)

    @property
    def nearest_m(self) -> np.ndarray:
        if not self.clearance_m:
            return np.full(self.time_s.shape, np.nan)
        with np.errstate(invalid="ignore"):
            return np.fmin.reduce(np.vstack(list(self.clearance_m.values())), axis=0)


def _from_result(label: str, row: ResultRow, result) -> Flight:
    v = result.vehicle
    return Flight(
        label,
        row,
        np.asarray(v.time_s, float),
        np.asarray(v.uav_position_m, float),
        np.asarray(v.target_position_m, float),
        {t.name: np.asarray(t.clearance_m, float) for t in result.obstacles},
        result.metrics.as_dict(),
        bool(result.passed),
        result.termination.value,
    )


def _from_files(label: str, row: ResultRow, out_dir: Path) -> Flight:
    meta = json.loads((out_dir / "metrics.json").read_text(encoding="utf-8"))
    with open(out_dir / "trajectory.csv", encoding="utf-8") as fh:
        names = fh.readline().strip().split(",")
    data = np.loadtxt(out_dir / "trajectory.csv", delimiter=",", skiprows=1, ndmin=2)
    col = {n: data[:, i] for i, n in enumerate(names)}
    xyz = lambda p: np.column_stack([col[f"{p}_{a}_m"] for a in "xyz"])
    clear = {n[len("clearance_") : -len("_m")]: col[n] for n in names if n.startswith("clearance_")}
    return Flight(
        label,
        row,
        col["time_s"],
        xyz("uav"),
        xyz("target"),
        clear,
        meta["metrics"],
        bool(meta["passed"]),
        str(meta["termination"]),
    )


def fly(label: str, row: ResultRow, exe: str | None = None) -> Flight:
    """Fly ``row`` again (in this process, or with the ``flowtrack`` executable ``exe``)."""
    if exe is None:
        from flowtrack.sim.run.loop import run_scenario
        from flowtrack.sim.scenario.loader import load_scenario

        flight = _from_result(
            label,
            row,
            run_scenario(load_scenario(row.scenario_path, overrides=row.overrides, model=row.model, seed=row.seed)),
        )
    else:
        args = [exe, "run", row.scenario_path, "--seed", str(row.seed), "--model", row.model, "--no-rrd"]
        for key, value in row.overrides.items():
            args += ["--set", f"{key}={format_value(value)}"]
        with tempfile.TemporaryDirectory(prefix="flowtrack-record-") as tmp:
            proc = subprocess.run([*args, "--out", tmp], capture_output=True, text=True)
            if proc.returncode not in (0, 1):
                last = (proc.stderr.strip().splitlines() or ["no message"])[-1]
                raise RecordError(f"{exe}: could not fly {row.run_id} (exit {proc.returncode}): {last}")
            flight = _from_files(label, row, Path(tmp))
    _check_reproduced(flight)
    return flight


def _check_reproduced(f: Flight) -> None:
    """Note where the flight flown again does not give its batch row's numbers."""
    for key in ("min_clearance_m", "collisions"):
        mine, theirs = f.metrics.get(key), getattr(f.row, key)
        if mine is None and theirs is None:
            continue
        same = (
            mine is not None
            and theirs is not None
            and math.isclose(float(mine), float(theirs), rel_tol=1e-6, abs_tol=1e-3)
        )
        if not same:
            f.notes.append(
                f"{f.label} {f.row.run_id} flown again gives {key} {mine}, its batch row {theirs}: "
                f"this is not the code that flew it (see --{f.label}-flowtrack)"
            )
