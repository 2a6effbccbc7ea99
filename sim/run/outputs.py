"""What a run leaves on disk: metrics.json and trajectory.csv (``flowtrack run`` and ``flowtrack oracle``)."""

from __future__ import annotations

import csv
import io
import json
import math
import os
from pathlib import Path

import numpy as np

from flowtrack.sim.run.results import RunResult


def _atomic_write(path: Path, text: str) -> None:
    """Write ``text`` to a temporary file next to ``path`` and rename it: a reader never sees a
    torn file, and a failed write leaves the previous file."""
    tmp = path.with_name(f".{path.name}.tmp")
    try:
        with open(tmp, "w", encoding="utf-8", newline="") as fh:
            fh.write(text)
        os.replace(tmp, path)
    finally:
        if tmp.exists():
            tmp.unlink()


def _finite_or_none(value):
    """JSON has no NaN or infinity: such a metric is written as null (as a missing one is)."""
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, dict):
        return {k: _finite_or_none(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_finite_or_none(v) for v in value]
    return value


def write_outputs(result: RunResult, out_dir: Path) -> None:
    """metrics.json and trajectory.csv (named columns) in ``out_dir``."""
    out_dir.mkdir(parents=True, exist_ok=True)
    payload = _finite_or_none(
        {
            "scenario": result.scenario_name,
            "model": result.model,
            "seed": result.seed,
            "termination": result.termination.value,
            "termination_message": result.termination_message,
            "metrics": result.metrics.as_dict(),
            "expect": [
                {"key": e.key, "bound": e.bound, "value": e.value, "passed": e.passed} for e in result.expectations
            ],
            "passed": result.passed,
        }
    )
    _atomic_write(out_dir / "metrics.json", json.dumps(payload, indent=2, allow_nan=False) + "\n")
    v = result.vehicle
    columns = {"time_s": v.time_s}
    for prefix, arr in (
        ("uav", v.uav_position_m),
        ("uav_v", v.uav_velocity_mps),
        ("target", v.target_position_m),
        ("target_v", v.target_velocity_mps),
        ("estimate", v.target_estimate_m),
    ):
        unit = "m" if prefix in ("uav", "target", "estimate") else "mps"
        for i, axis in enumerate("xyz"):
            name = f"{prefix}_{axis}_{unit}" if unit == "m" else f"{prefix.split('_')[0]}_v{axis}_{unit}"
            columns[name] = arr[:, i]
    columns["airspeed_mps"] = v.airspeed_mps
    columns["course_rad"] = v.course_rad
    columns["climb_rad"] = v.climb_rad
    for i, axis in enumerate(("roll", "pitch", "yaw")):
        columns[f"{axis}_rad"] = v.attitude_rad[:, i]
    for track in result.obstacles:
        columns[f"clearance_{track.name}_m"] = track.clearance_m
    names = list(columns)
    table = np.column_stack([columns[n] for n in names])
    text = io.StringIO()
    # The header goes through the csv module (a name that needed quoting would be quoted); the
    # cells are numbers, which never need it.
    csv.writer(text, lineterminator="\n").writerow(names)
    row = ",".join(["%.6g"] * len(names)) + "\n"
    text.writelines(row % tuple(r) for r in table)
    _atomic_write(out_dir / "trajectory.csv", text.getvalue())
