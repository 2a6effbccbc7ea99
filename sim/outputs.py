"""What a run leaves on disk: metrics.json and trajectory.csv (``flowtrack run`` and ``flowtrack oracle``)."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

from flowtrack.sim.results import RunResult


def write_outputs(result: RunResult, out_dir: Path) -> None:
    """metrics.json and trajectory.csv (named columns) in ``out_dir``."""
    out_dir.mkdir(parents=True, exist_ok=True)
    payload = {
        "scenario": result.scenario_name, "model": result.model, "seed": result.seed,
        "termination": result.termination.value, "termination_message": result.termination_message,
        "metrics": result.metrics.as_dict(),
        "expect": [{"key": e.key, "bound": e.bound, "value": e.value, "passed": e.passed}
                   for e in result.expectations],
        "passed": result.passed,
    }
    (out_dir / "metrics.json").write_text(json.dumps(payload, indent=2, allow_nan=False,
                                                     default=_json_default) + "\n")
    v = result.vehicle
    columns = {"time_s": v.time_s}
    for prefix, arr in (("uav", v.uav_position_m), ("uav_v", v.uav_velocity_mps),
                        ("target", v.target_position_m), ("target_v", v.target_velocity_mps),
                        ("estimate", v.target_estimate_m)):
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
    np.savetxt(out_dir / "trajectory.csv", table, delimiter=",", fmt="%.6g", header=",".join(names), comments="")


def _json_default(value):
    if isinstance(value, float) and not math.isfinite(value):
        return None
    raise TypeError(type(value))
