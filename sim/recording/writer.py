"""Rerun recordings of a run: what is written (:mod:`.layout` says how it is shown, :mod:`.series`
writes the time series, :mod:`.stream` holds the writer).

The modules of this package (flowtrack.sim.recording) are the only code of flowtrack that
imports ``rerun``.

A finished :class:`flowtrack.sim.run.results.RunResult` is turned into one ``.rrd`` file that shows the run in
3-D and over time on the ``sim_time`` timeline (a duration, seconds of simulated time).  Nothing
is logged while the run is flying: the histories are already numpy arrays, so every temporal
entity is written in one ``send_columns`` call at the end (a per-step ``rr.log`` would cost
ten times a JSBSim step).

Entity tree (all positions ENU, metres; see docs/recording.md for what each one shows)::

    world                           ViewCoordinates RIGHT_HAND_Z_UP (static)
    world/obstacles/<name>          Transform3D of the true anchor (static, or over time if moving)
    world/obstacles/<name>/shape    true geometry relative to the anchor (static; pop-ups from
                                    their appear time, cleared when they disappear)
    world/uav                       Transform3D: position and attitude (roll, pitch, yaw)
    world/uav/body                  small airframe wireframe in body axes (static)
    world/follow                    Transform3D: UAV position only (frame of the follow view)
    world/trace/uav, …/target       the whole path of UAV and target (faint static line strips)
    world/trace/uav/flown, …        one segment per log tick, shown up to the time cursor
    world/target/true               true target position
    world/target/estimate           EKF estimate (planner rate)
    world/target/estimate/covariance  3-σ covariance ellipsoid of the EKF position, at the estimate
    world/target/predicted          EKF-predicted target path of each planning cycle
    world/plan/path                 planned UAV path of each planning cycle
    world/plan/guidance             guidance velocity at the UAV (Arrows3D, planner rate)
    plots/...                       Scalars time series (SeriesLines styling static)
    plots/<plot>/bounds/...         bound lines: safety margin, [expect] bounds
    events                          TextLog of result.events, runs of one event merged

Vehicle-rate data is decimated to ``log_rate_hz`` (the first tick of every ``1/log_rate_hz``
bin; clearance keeps the bin minimum so a near miss is never decimated away); planner-rate data
is written at its own rate, one row per planning cycle.
"""

from __future__ import annotations

import time
import uuid
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Protocol

import numpy as np
import rerun as rr
from scipy.spatial.transform import Rotation

from flowtrack.sim.recording import layout
from flowtrack.sim.recording.layout import build_blueprint
from flowtrack.sim.recording.series import initial_y_ranges, write_bounds, write_events, write_series

# The drawings are part of this module's interface (tests and callers use recording.obstacle_archetype).
from flowtrack.sim.recording.shapes import BODY_LENGTH_M, airframe_strips, obstacle_archetype, superellipsoid_strips  # noqa: F401
from flowtrack.sim.recording.stream import Writer, duration, strips_column
from flowtrack.sim.run.results import ObstacleTrack, RunResult
from flowtrack.sim.scenario.spec import Expectations

APP_ID = "flowtrack"
TIMELINE = layout.TIMELINE

# Recording ids are uuid5 of this namespace and "<scenario>/<model>/<seed>": the same run
# always gets the same id.  The model is part of the name because the viewer merges recordings
# that share an id, and the same scenario and seed flown point-mass and JSBSim are two runs.
_RECORDING_NAMESPACE = uuid.UUID("5f0c2a4e-8a63-4a5e-9d0b-2f6b7f1c3e11")

GUIDANCE_ARROW_S = 2.0  # arrow = guidance velocity × this many seconds (so ~50 m at 25 m/s)
COVARIANCE_SIGMA = 3.0  # half-axes of the drawn covariance ellipsoid, in standard deviations

_STATIC_COLOR = (200, 120, 60)
_MOVING_COLOR = (220, 60, 60)
_POPUP_COLOR = (230, 200, 40)
_UAV_COLOR = (70, 150, 255)
_BODY_COLOR = (255, 255, 255)  # the airframe stands out from its own trace
_TARGET_COLOR = (60, 220, 100)
_ESTIMATE_COLOR = (210, 120, 255)
_PLAN_COLOR = (0, 230, 230)
_EXTRA_TRACE_COLOR = (170, 170, 170)
_FAINT_ALPHA = 70  # alpha of the static whole-run traces under the growing ones


@dataclass(frozen=True, slots=True)
class RecordingStats:
    """What :func:`write_recording` wrote.

    ``rows_per_entity`` maps each entity path to the number of rows sent to it (static rows
    included); ``seconds`` is the wall time of the whole write.
    """

    path: Path
    rows_per_entity: dict[str, int]
    seconds: float


def recording_id_for(result: RunResult) -> str:
    """The fixed recording id of a run (uuid5 of scenario name, model and seed)."""
    return str(uuid.uuid5(_RECORDING_NAMESPACE, f"{result.scenario_name}/{result.model}/{result.seed}"))


def decimation_indices(time_s: np.ndarray, log_rate_hz: float) -> np.ndarray:
    """Indices of the first sample in each ``1 / log_rate_hz`` bin of ``time_s``.

    Parameters
    ----------
    time_s : (N,) increasing sample times, s.
    log_rate_hz : target rate, Hz (> 0).  A rate above the sample rate keeps every sample.

    Returns
    -------
    (M,) int indices into ``time_s``, increasing, starting at 0 when N > 0.
    """
    if not log_rate_hz > 0.0:
        raise ValueError(f"log_rate_hz must be > 0, got {log_rate_hz}")
    t = np.asarray(time_s, dtype=float)
    if t.size == 0:
        return np.zeros(0, dtype=np.int64)
    # The tiny offset keeps ticks that sit exactly on a bin edge (k/120 s at 20 Hz) in their
    # own bin despite rounding of k/120.
    bins = np.floor((t - t[0]) * log_rate_hz + 1e-6).astype(np.int64)
    return np.flatnonzero(np.diff(bins, prepend=bins[0] - 1) > 0)


# --------------------------------------------------------------------------------------------
# Geometry
# --------------------------------------------------------------------------------------------


def attitude_quaternions_xyzw(attitude_rad: np.ndarray) -> np.ndarray:
    """Body→ENU rotations of (roll, pitch, yaw) rows, as (x, y, z, w) quaternions.

    Body axes are x forward, y left, z up, so R = Rz(yaw)·Ry(−pitch)·Rx(roll): positive pitch
    lifts the nose, positive roll lowers the right (−y) wing, yaw is the ENU yaw (0 = east).

    Parameters
    ----------
    attitude_rad : (N, 3) roll, pitch, yaw in rad.

    Returns
    -------
    (N, 4) unit quaternions, scalar last (Rerun's order).
    """
    att = np.asarray(attitude_rad, dtype=float).reshape(-1, 3)
    euler = np.column_stack([att[:, 2], -att[:, 1], att[:, 0]])
    return Rotation.from_euler("ZYX", euler).as_quat()


def covariance_ellipsoids(cov_m2: np.ndarray, sigma: float = COVARIANCE_SIGMA) -> tuple[np.ndarray, np.ndarray]:
    """Half-axes (N, 3) m and (x, y, z, w) quaternions (N, 4) of σ-ellipsoids of (N, 3, 3) covariances."""
    cov = np.asarray(cov_m2, dtype=float)[:, :3, :3]
    cov = 0.5 * (cov + np.swapaxes(cov, 1, 2))
    eigval, eigvec = np.linalg.eigh(cov)
    # eigh may return a reflection; flip one axis so that the eigenvectors form a rotation.
    flip = np.linalg.det(eigvec) < 0.0
    eigvec[flip, :, 0] *= -1.0
    half = sigma * np.sqrt(np.clip(eigval, 0.0, None))
    return half, Rotation.from_matrix(eigvec).as_quat()


# --------------------------------------------------------------------------------------------
# Writing
# --------------------------------------------------------------------------------------------


def write_recording(
    result: RunResult,
    path: Path,
    *,
    log_rate_hz: float = 20.0,
    standoff_radius_m: float,
    standoff_height_m: float,
    safety_margin_m: float | None = None,
    expect: Expectations | None = None,
    extra_traces: dict[str, np.ndarray] | None = None,
) -> RecordingStats:
    """Write the recording of one run to ``path`` (an ``.rrd`` file; parents are created).

    Parameters
    ----------
    result : the finished run.
    path : output file.
    log_rate_hz : rate of the vehicle-rate entities in the file, Hz; planner-rate entities keep
        one row per planning cycle.
    standoff_radius_m, standoff_height_m : r_d and h* of the scenario's planner, for the
        standoff and height error series.
    safety_margin_m : the planner's safety margin, drawn as a line on the clearance plot (none
        when None).
    expect : the scenario's ``[expect]`` bounds; those on clearance, standoff and height error
        are drawn as lines on their plots (none when None).
    extra_traces : more whole paths to draw beside the UAV's, name → (N, 3) positions at the
        run's ticks, as static ``world/trace/<name>`` (the oracle draws the planner's path so).

    Returns
    -------
    RecordingStats with the rows sent per entity and the wall time of the write.
    """
    started = time.perf_counter()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    veh, plan = result.vehicle, result.planner
    t_all = np.asarray(veh.time_s, dtype=float)
    idx = decimation_indices(t_all, log_rate_hz)
    t = t_all[idx]

    rec = rr.RecordingStream(APP_ID, recording_id=recording_id_for(result), send_properties=False)
    rec.set_log_time_enabled(False)
    rec.set_log_tick_enabled(False)
    w = Writer(rec)

    w.static("world", rr.ViewCoordinates.RIGHT_HAND_Z_UP)
    write_obstacles(w, result, t_all, idx)

    # UAV pose, traces and body.
    uav_p = np.asarray(veh.uav_position_m, dtype=float)
    tgt_p = np.asarray(veh.target_position_m, dtype=float)
    w.static(
        "world/uav/body", rr.LineStrips3D(airframe_strips(), colors=[_BODY_COLOR], radii=rr.Radius.ui_points([2.5]))
    )
    w.columns(
        "world/uav",
        t,
        rr.Transform3D.columns(
            translation=uav_p[idx], quaternion=attitude_quaternions_xyzw(np.asarray(veh.attitude_rad)[idx])
        ),
    )
    if idx.size >= 2:
        for who, p, color in (("uav", uav_p[idx], _UAV_COLOR), ("target", tgt_p[idx], _TARGET_COLOR)):
            # The whole path as a faint static layer, and the path flown so far as one segment
            # per log tick that the blueprint shows up to the time cursor.
            w.static(
                f"world/trace/{who}",
                rr.LineStrips3D([p], colors=[(*color, _FAINT_ALPHA)], radii=rr.Radius.ui_points([1.0])),
            )
            segments = [np.zeros((0, 3))] + [p[i - 1 : i + 1] for i in range(1, len(p))]
            times, column = strips_column(segments, t)
            w.columns(f"world/trace/{who}/flown", times, column)
            w.static(
                f"world/trace/{who}/flown",
                rr.LineStrips3D.from_fields(colors=[color], radii=rr.Radius.ui_points([2.0])),
            )
        for name, trace in (extra_traces or {}).items():
            trace = np.asarray(trace, dtype=float)
            w.static(
                f"world/trace/{name}",
                rr.LineStrips3D(
                    [trace[idx[idx < len(trace)]]], colors=[_EXTRA_TRACE_COLOR], radii=rr.Radius.ui_points([1.5])
                ),
            )
    w.columns("world/follow", t, rr.Transform3D.columns(translation=uav_p[idx]))
    w.columns("world/target/true", t, rr.Points3D.columns(positions=tgt_p[idx]))
    w.static("world/target/true", rr.Points3D.from_fields(colors=[_TARGET_COLOR], radii=rr.Radius.ui_points([6.0])))

    # Planner-rate entities.
    tp = np.asarray(plan.time_s, dtype=float)
    if tp.size:
        est = np.asarray(plan.target_estimate_m, dtype=float)
        w.columns("world/target/estimate", tp, rr.Points3D.columns(positions=est))
        w.static(
            "world/target/estimate", rr.Points3D.from_fields(colors=[_ESTIMATE_COLOR], radii=rr.Radius.ui_points([5.0]))
        )
        half, quat = covariance_ellipsoids(np.asarray(plan.target_cov_m2))
        # The ellipsoid is centred on the estimate it belongs to (an Ellipsoids3D without a
        # centre is drawn at the origin of its entity's frame, which here is the world origin).
        w.columns(
            "world/target/estimate/covariance",
            tp,
            rr.Ellipsoids3D.columns(centers=est, half_sizes=half, quaternions=quat),
        )
        w.static(
            "world/target/estimate/covariance",
            rr.Ellipsoids3D.from_fields(colors=[_ESTIMATE_COLOR], fill_mode=rr.components.FillMode.MajorWireframe),
        )
        for entity, paths, color in (
            ("world/target/predicted", plan.predicted_target_m, _ESTIMATE_COLOR),
            ("world/plan/path", plan.planned_paths_m, _PLAN_COLOR),
        ):
            times, column = strips_column(paths, tp)
            if column is not None:
                w.columns(entity, times, column)
                w.static(entity, rr.LineStrips3D.from_fields(colors=[color], radii=rr.Radius.ui_points([2.0])))
        # Guidance arrows start where the UAV was at the cycle (the last tick at or before it).
        at = np.clip(np.searchsorted(t_all, tp, side="right") - 1, 0, max(t_all.size - 1, 0))
        if t_all.size:
            w.columns(
                "world/plan/guidance",
                tp,
                rr.Arrows3D.columns(
                    origins=uav_p[at], vectors=GUIDANCE_ARROW_S * np.asarray(plan.guidance_velocity_mps, dtype=float)
                ),
            )
            w.static("world/plan/guidance", rr.Arrows3D.from_fields(colors=[_PLAN_COLOR]))

    nearest_min = write_series(w, result, t_all, idx, standoff_radius_m, standoff_height_m)
    write_bounds(w, t, safety_margin_m, expect)
    write_events(w, result)

    # The data above waits in the stream's buffer until a sink is set; the blueprint is built
    # from what was written, so that no view of it is empty.
    rec.save(
        path,
        default_blueprint=build_blueprint(
            w.rows,
            span_s=(float(t_all[0]), float(t_all[-1])) if t_all.size else None,
            y_ranges=initial_y_ranges(standoff_radius_m, safety_margin_m, expect, nearest_min),
            overview_points_m=np.vstack([uav_p, tgt_p]) if t_all.size else None,
        ),
    )
    rec.flush()
    rec.disconnect()
    return RecordingStats(path=path, rows_per_entity=dict(w.rows), seconds=time.perf_counter() - started)


class HasObstacles(Protocol):
    """What :func:`write_obstacles` reads: a :class:`RunResult`, or a diff's tracks of its scenario."""

    @property
    def obstacles(self) -> Sequence[ObstacleTrack]: ...


def write_obstacles(w: Writer, result: HasObstacles, t_all: np.ndarray, idx: np.ndarray) -> None:
    for track in result.obstacles:
        base = f"world/obstacles/{track.name}"
        present = np.asarray(track.present, dtype=bool)
        popup = present.size > 0 and not present.all()
        color = _POPUP_COLOR if popup else (_MOVING_COLOR if track.moving else _STATIC_COLOR)
        anchor = np.asarray(track.anchor_m, dtype=float).reshape(-1, 3)
        if track.moving and anchor.shape[0] == t_all.size and t_all.size:
            w.columns(base, t_all[idx], rr.Transform3D.columns(translation=anchor[idx]))
        else:
            a0 = anchor[0] if anchor.shape[0] else np.asarray(track.geometry.anchor_m, dtype=float)
            w.static(base, rr.Transform3D(translation=a0))
        shape = obstacle_archetype(track.geometry, color)
        if not popup:
            w.static(f"{base}/shape", shape)
            continue
        # A pop-up's shape is logged at each tick it appears and cleared at each tick it goes:
        # before the first appearance the entity has no data, so the viewer draws nothing.
        edges = np.diff(present.astype(np.int8), prepend=np.int8(0))
        for t_on in t_all[edges > 0]:
            w.rec.set_time(TIMELINE, duration=duration(t_on))
            w.rec.log(f"{base}/shape", shape)
            w.rows[f"{base}/shape"] = w.rows.get(f"{base}/shape", 0) + 1
        for t_off in t_all[edges < 0]:
            w.rec.set_time(TIMELINE, duration=duration(t_off))
            w.rec.log(f"{base}/shape", rr.Clear(recursive=False))
            w.rows[f"{base}/shape"] = w.rows.get(f"{base}/shape", 0) + 1
        w.rec.reset_time()
