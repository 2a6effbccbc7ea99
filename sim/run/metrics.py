"""The contract's metrics of a run and the ``[expect]`` evaluation."""

from __future__ import annotations

import math

import numpy as np

from flowtrack.sim.run.results import ExpectationResult, Metrics, ObstacleTrack, PlannerHistory, VehicleHistory
from flowtrack.sim.scenario.spec import Expectations

SETTLE_BAND_FRACTION = 0.10  # settle_time_s: standoff error stays within 10 % of r_d (contract)


def standoff_error_m(vehicle: VehicleHistory, standoff_radius_m: float) -> np.ndarray:
    """|horizontal distance UAV–true target − r_d| at every tick (N,)."""
    rel = vehicle.uav_position_m[:, :2] - vehicle.target_position_m[:, :2]
    return np.abs(np.hypot(rel[:, 0], rel[:, 1]) - standoff_radius_m)


def height_error_m(vehicle: VehicleHistory, standoff_height_m: float) -> np.ndarray:
    """|height above the true target − h*| at every tick (N,)."""
    return np.abs(vehicle.uav_position_m[:, 2] - vehicle.target_position_m[:, 2] - standoff_height_m)


def settle_time_s(time_s: np.ndarray, error_m: np.ndarray, band_m: float) -> float | None:
    """First time after which ``error_m`` stays within ``band_m`` to the end (None if it never does)."""
    outside = np.flatnonzero(error_m > band_m)
    if outside.size == 0:
        return float(time_s[0])
    last = int(outside[-1])
    return None if last + 1 >= len(time_s) else float(time_s[last + 1])


def _rms(x: np.ndarray) -> float | None:
    return float(np.sqrt(np.mean(x * x))) if x.size else None


def compute_metrics(
    vehicle: VehicleHistory,
    planner: PlannerHistory,
    obstacles: tuple[ObstacleTrack, ...],
    *,
    standoff_radius_m: float,
    standoff_height_m: float,
    settle_s: float | None,
    collisions: int,
    wall_time_s: float,
) -> Metrics:
    t = vehicle.time_s
    standoff = standoff_error_m(vehicle, standoff_radius_m)
    height = height_error_m(vehicle, standoff_height_m)
    after = t >= (settle_s or 0.0)
    by_obstacle: dict[str, float] = {}
    for track in obstacles:
        # Every tick the obstacle exists counts: a clearance that could not be computed there
        # (NaN) makes the minimum NaN, and a UAV infinitely deep inside (-inf) is the minimum.
        # Neither is dropped, so the metric can never look better than the flight was.
        present = track.present
        if present.any():
            values = track.clearance_m[present]
            by_obstacle[track.name] = math.nan if np.isnan(values).any() else float(np.min(values))
    # Estimate error at each planning cycle against the truth at that tick.
    est_err = None
    if planner.time_s.size:
        idx = np.clip(np.rint(planner.time_s / (t[1] - t[0] if t.size > 1 else 1.0)).astype(int), 0, t.size - 1)
        diff = planner.target_estimate_m - vehicle.target_position_m[idx]
        ok = np.all(np.isfinite(diff), axis=1)
        if ok.any():
            est_err = float(np.sqrt(np.mean(np.sum(diff[ok] ** 2, axis=1))))
    sim_time = float(t[-1] - t[0]) if t.size > 1 else 0.0
    path = float(np.sum(np.linalg.norm(np.diff(vehicle.uav_position_m, axis=0), axis=1))) if t.size > 1 else 0.0
    ms = planner.planner_ms
    clearances = list(by_obstacle.values())
    settled_at = settle_time_s(t, standoff, SETTLE_BAND_FRACTION * standoff_radius_m) if t.size else None
    return Metrics(
        collisions=collisions,
        min_clearance_m=(math.nan if any(math.isnan(c) for c in clearances) else min(clearances))
        if clearances
        else None,
        min_clearance_by_obstacle_m=by_obstacle,
        standoff_error_rms_m=_rms(standoff[after]),
        standoff_error_max_m=float(np.max(standoff[after])) if after.any() else None,
        height_error_rms_m=_rms(height[after]),
        settle_time_s=settled_at,
        path_length_m=path,
        target_estimate_rmse_m=est_err,
        planner_ms_mean=float(np.mean(ms)) if ms.size else 0.0,
        planner_ms_max=float(np.max(ms)) if ms.size else 0.0,
        sim_time_s=sim_time,
        wall_time_s=wall_time_s,
        real_time_factor=sim_time / wall_time_s if wall_time_s > 0 else math.inf,
        # The run's own settling, not the scenario's settle_s: the tracking the ablation compares.
        standoff_error_rms_settled_m=None if settled_at is None else _rms(standoff[t >= settled_at]),
    )


def evaluate(expect: Expectations, metrics: Metrics) -> tuple[ExpectationResult, ...]:
    """Check every bound that ``expect`` sets; a metric that is null or not finite fails its bound."""
    out = []
    for key in ("collisions", "min_clearance_m", "standoff_error_rms_m", "standoff_error_max_m", "height_error_rms_m"):
        bound = getattr(expect, key)
        if bound is None:
            continue
        value = getattr(metrics, key)
        if value is None or not math.isfinite(value):
            passed = False
        elif key == "min_clearance_m":
            passed = value >= bound
        else:
            passed = value <= bound
        out.append(ExpectationResult(key, float(bound), None if value is None else float(value), passed))
    return tuple(out)
