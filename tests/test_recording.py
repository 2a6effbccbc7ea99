"""Rerun recordings: written from fabricated RunResults and read back with rerun.chunk.RrdReader."""

from __future__ import annotations

import argparse
import math
from pathlib import Path

import numpy as np
import pyarrow as pa
import pytest
from rerun.chunk import RrdReader

from planner.types import ObstacleGeometry, Shape
from sim import recording
from sim.results import (
    Event, Metrics, ObstacleTrack, PlannerHistory, RunResult, Termination, VehicleHistory,
)

VEHICLE_HZ = 120
PLANNER_HZ = 10
DURATION_S = 20.0
STANDOFF_RADIUS_M = 100.0
STANDOFF_HEIGHT_M = 50.0
POPUP_APPEAR_S = 7.5
POPUP_DISAPPEAR_S = 15.0
# Rerun stores durations as integer nanoseconds: times agree to the nanosecond rounding.
TIME_TOL_S = 1e-8
# Tolerance for geometric checks on surfaces found by bisection (48 halvings of ~100 m).
SURFACE_TOL = 1e-6


def _metrics(duration_s: float) -> Metrics:
    return Metrics(
        collisions=0, min_clearance_m=None, min_clearance_by_obstacle_m={}, standoff_error_rms_m=None,
        standoff_error_max_m=None, height_error_rms_m=None, settle_time_s=None, path_length_m=0.0,
        target_estimate_rmse_m=None, planner_ms_mean=1.0, planner_ms_max=2.0, sim_time_s=duration_s,
        wall_time_s=1.0, real_time_factor=duration_s,
    )


OBSTACLES = (
    ("sphere", ObstacleGeometry(Shape.SPHERE, (150.0, 0.0, 60.0), radius_m=20.0)),
    ("ellipsoid", ObstacleGeometry(Shape.ELLIPSOID, (-150.0, 0.0, 60.0), semi_axes_m=(30.0, 15.0, 10.0))),
    ("cylinder", ObstacleGeometry(Shape.CYLINDER, (0.0, 150.0, 0.0), radius_m=15.0, height_m=120.0)),
    ("cone", ObstacleGeometry(Shape.CONE, (0.0, -150.0, 0.0), radius_m=25.0, height_m=90.0)),
    ("box", ObstacleGeometry(Shape.BOX, (200.0, 200.0, 0.0), size_m=(40.0, 20.0, 80.0), yaw_rad=0.6)),
    ("superellipsoid", ObstacleGeometry(Shape.SUPERELLIPSOID, (-200.0, -200.0, 60.0),
                                        semi_axes_m=(25.0, 20.0, 30.0), exponents=(2.0, 2.0, 1.0))),
)
MOVING = "mover"
POPUP = "popup"


def make_result(duration_s: float = DURATION_S, vehicle_hz: int = VEHICLE_HZ, planner_hz: int = PLANNER_HZ,
                *, path_points: int = 20, scenario: str = "synthetic", seed: int = 7) -> RunResult:
    """A RunResult of a UAV circling a slowly moving target among one obstacle of each shape,
    one moving sphere and one pop-up cylinder (present from POPUP_APPEAR_S to POPUP_DISAPPEAR_S)."""
    n = int(round(duration_s * vehicle_hz))
    t = np.arange(n) / vehicle_hz
    omega = 25.0 / STANDOFF_RADIUS_M
    tgt = np.column_stack([2.0 * t, np.zeros(n), np.zeros(n)])
    ang = omega * t
    uav = tgt + np.column_stack([STANDOFF_RADIUS_M * np.cos(ang), STANDOFF_RADIUS_M * np.sin(ang), np.full(n, 50.0)])
    vel = np.gradient(uav, axis=0) * vehicle_hz if n > 1 else np.zeros((n, 3))
    course = np.arctan2(vel[:, 1], vel[:, 0])
    att = np.column_stack([np.full(n, math.radians(25.0)), np.full(n, 0.02), course])
    veh = VehicleHistory(
        time_s=t, uav_position_m=uav, uav_velocity_mps=vel, airspeed_mps=np.full(n, 25.0), course_rad=course,
        climb_rad=np.zeros(n), attitude_rad=att, target_position_m=tgt, target_velocity_mps=np.tile([2.0, 0, 0], (n, 1)),
        target_estimate_m=tgt + 1.0,
    )

    tracks = []
    for name, g in OBSTACLES:
        d = np.linalg.norm(uav - np.asarray(g.anchor_m), axis=1) - 20.0
        tracks.append(ObstacleTrack(name, g, False, np.tile(g.anchor_m, (n, 1)), np.ones(n, bool), d))
    mover_anchor = np.column_stack([-100.0 + 3.0 * t, 50.0 * np.ones(n), 60.0 * np.ones(n)])
    tracks.append(ObstacleTrack(MOVING, ObstacleGeometry(Shape.SPHERE, tuple(mover_anchor[0]), radius_m=10.0), True,
                                mover_anchor, np.ones(n, bool), np.linalg.norm(uav - mover_anchor, axis=1) - 10.0))
    present = (t >= POPUP_APPEAR_S) & (t < POPUP_DISAPPEAR_S)
    g = ObstacleGeometry(Shape.CYLINDER, (50.0, -50.0, 0.0), radius_m=10.0, height_m=100.0)
    clear = np.where(present, np.hypot(uav[:, 0] - 50.0, uav[:, 1] + 50.0) - 10.0, np.nan)
    tracks.append(ObstacleTrack(POPUP, g, False, np.tile(g.anchor_m, (n, 1)), present, clear))

    m = int(round(duration_s * planner_hz))
    tp = np.arange(m) / planner_hz
    k = np.minimum(np.searchsorted(t, tp), n - 1)
    names = tuple(tr.name for tr in tracks)
    coeff = np.full((m, len(names), 3), np.nan)
    coeff[:, 0, :] = np.column_stack([1.0 + 0.1 * np.sin(tp), 1.0 + 0.1 * np.cos(tp), 0.1 * np.sin(tp)])
    cov = np.tile(np.diag([4.0, 9.0, 1.0]), (m, 1, 1))
    lead = np.linspace(0.0, 1.0, path_points)[:, None]
    planned = [uav[i] + lead * vel[i] * 5.0 for i in k]
    predicted = [tgt[i] + lead * np.array([2.0, 0.0, 0.0]) * 5.0 for i in k]
    planned[0] = np.zeros((0, 3))  # the first cycle has no plan yet
    plan = PlannerHistory(
        time_s=tp, guidance_velocity_mps=vel[k], course_cmd_rad=course[k] + 0.05, climb_cmd_rad=np.zeros(m),
        course_rate_cmd_rad_s=np.full(m, omega), target_estimate_m=tgt[k] + 1.0, target_cov_m2=cov,
        planner_ms=np.full(m, 3.0), horizon_steps=np.full(m, 10), coefficients=coeff, obstacle_names=names,
        planned_paths_m=planned, predicted_target_m=predicted,
    )
    events = (
        Event(POPUP_APPEAR_S, "popup-appears", f"{POPUP} appears"),
        Event(POPUP_DISAPPEAR_S, "popup-disappears", f"{POPUP} disappears"),
        Event(12.0, "saturation", "bank limit reached"),
        Event(float(t[-1]), "termination", "completed"),
    )
    return RunResult(scenario, "point-mass", seed, Termination.COMPLETED, "", _metrics(duration_s), (), veh, plan,
                     tuple(tracks), events)


def write(result: RunResult, path: Path, **kw) -> recording.RecordingStats:
    return recording.write_recording(result, path, standoff_radius_m=STANDOFF_RADIUS_M,
                                     standoff_height_m=STANDOFF_HEIGHT_M, **kw)


def read_chunks(path: Path) -> dict[str, list]:
    by_entity: dict[str, list] = {}
    for chunk in RrdReader(path).stream():
        by_entity.setdefault(chunk.entity_path, []).append(chunk)
    return by_entity


def temporal_rows(chunks) -> int:
    return sum(c.num_rows for c in chunks if not c.is_static)


def times_s(chunks) -> np.ndarray:
    out = []
    for c in chunks:
        if c.is_static:
            continue
        col = c.to_record_batch().column(recording.TIMELINE)
        out.append(col.cast(pa.int64()).to_numpy() * 1e-9)
    return np.sort(np.concatenate(out)) if out else np.zeros(0)


@pytest.fixture(scope="module")
def written(tmp_path_factory):
    result = make_result()
    path = tmp_path_factory.mktemp("rec") / "run.rrd"
    stats = write(result, path)
    return result, path, stats, read_chunks(path)
