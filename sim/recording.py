"""Rerun recordings of a run: the one module of flowtrack that imports ``rerun``.

A finished :class:`flowtrack.sim.results.RunResult` is turned into one ``.rrd`` file that shows the run in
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
    world/trace/uav, …/target       the whole flown path of UAV and target (static line strips)
    world/target/true               true target position
    world/target/estimate           EKF estimate (planner rate)
    world/target/estimate/covariance  3-σ covariance ellipsoid of the EKF position
    world/target/predicted          EKF-predicted target path of each planning cycle
    world/plan/path                 planned UAV path of each planning cycle
    world/plan/guidance             guidance velocity at the UAV (Arrows3D, planner rate)
    plots/...                       Scalars time series (SeriesLines styling static)
    events                          TextLog of result.events

Vehicle-rate data is decimated to ``log_rate_hz`` (the first tick of every ``1/log_rate_hz``
bin; clearance keeps the bin minimum so a near miss is never decimated away); planner-rate data
is written at its own rate, one row per planning cycle.
"""

from __future__ import annotations

import time
import uuid
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pyarrow as pa
import rerun as rr
import rerun.blueprint as rrb
from scipy.spatial.transform import Rotation

from flowtrack.planner.surrogate import superellipsoid_radial_points
from flowtrack.planner.types import ObstacleGeometry, Shape

from flowtrack.sim.results import EventKind, RunResult, Termination

APP_ID = "flowtrack"
TIMELINE = "sim_time"

# Recording ids are uuid5 of this namespace and "<scenario>/<model>/<seed>": the same run
# always gets the same id.  The model is part of the name because the viewer merges recordings
# that share an id, and the same scenario and seed flown point-mass and JSBSim are two runs.
_RECORDING_NAMESPACE = uuid.UUID("5f0c2a4e-8a63-4a5e-9d0b-2f6b7f1c3e11")

# Drawing sizes.  The airframe is drawn far larger than a real 3 m UAV so that its attitude can
# be read on a scene a kilometre across.
BODY_LENGTH_M = 20.0
GUIDANCE_ARROW_S = 2.0  # arrow = guidance velocity × this many seconds (so ~50 m at 25 m/s)
COVARIANCE_SIGMA = 3.0  # half-axes of the drawn covariance ellipsoid, in standard deviations
WIREFRAME_SEGMENTS = 32  # points per circle of a wireframe
SUPERELLIPSOID_LINES = 12  # meridians and parallels of a superellipsoid wireframe

_STATIC_COLOR = (200, 120, 60)
_MOVING_COLOR = (220, 60, 60)
_POPUP_COLOR = (230, 200, 40)
_UAV_COLOR = (40, 120, 240)
_TARGET_COLOR = (40, 200, 80)
_ESTIMATE_COLOR = (160, 60, 200)
_PLAN_COLOR = (80, 180, 240)

_EVENT_LEVELS = {
    EventKind.COLLISION: rr.TextLogLevel.ERROR,
    EventKind.SATURATION: rr.TextLogLevel.WARN,
    EventKind.TURN_GUARD: rr.TextLogLevel.WARN,
    EventKind.POPUP_APPEARS: rr.TextLogLevel.INFO,
    EventKind.POPUP_DISAPPEARS: rr.TextLogLevel.INFO,
}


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


def _durations(time_s) -> np.ndarray:
    """Seconds as nanosecond ``timedelta64``, rounded: Rerun truncates float seconds (2.05 s
    would be stored as 2.049999999 s)."""
    return np.round(np.asarray(time_s, dtype=float) * 1e9).astype(np.int64).astype("timedelta64[ns]")


def _bin_min(values: np.ndarray, starts: np.ndarray) -> np.ndarray:
    """NaN-ignoring minimum of ``values`` over the bins that begin at ``starts``."""
    if starts.size == 0:
        return np.zeros(0)
    return np.fmin.reduceat(values, starts)


# --------------------------------------------------------------------------------------------
# Geometry
# --------------------------------------------------------------------------------------------

def _circle(radius_m: float, z_m: float, n: int = WIREFRAME_SEGMENTS) -> np.ndarray:
    a = np.linspace(0.0, 2.0 * np.pi, n + 1)
    return np.column_stack([radius_m * np.cos(a), radius_m * np.sin(a), np.full_like(a, z_m)])


def _cone_strips(radius_m: float, height_m: float) -> list[np.ndarray]:
    """Wireframe of a cone, base centre at the origin, apex at (0, 0, height)."""
    strips = [_circle(radius_m * (1.0 - f), f * height_m) for f in (0.0, 0.25, 0.5, 0.75)]
    apex = np.array([0.0, 0.0, height_m])
    for a in np.linspace(0.0, 2.0 * np.pi, 12, endpoint=False):
        strips.append(np.array([[radius_m * np.cos(a), radius_m * np.sin(a), 0.0], apex]))
    return strips


def _superellipsoid_strips(geometry: ObstacleGeometry) -> list[np.ndarray]:
    n = SUPERELLIPSOID_LINES
    lon = np.linspace(0.0, 2.0 * np.pi, WIREFRAME_SEGMENTS + 1)
    lat = np.linspace(-np.pi / 2.0, np.pi / 2.0, WIREFRAME_SEGMENTS + 1)
    rings = []
    for phi in np.linspace(-np.pi / 2.0, np.pi / 2.0, n + 1)[1:-1]:  # parallels
        rings.append(np.column_stack([np.cos(phi) * np.cos(lon), np.cos(phi) * np.sin(lon), np.full_like(lon, np.sin(phi))]))
    for lam in np.linspace(0.0, np.pi, n // 2, endpoint=False):  # full meridian circles
        half = np.column_stack([np.cos(lat) * np.cos(lam), np.cos(lat) * np.sin(lam), np.sin(lat)])
        other = np.column_stack([np.cos(lat) * np.cos(lam + np.pi), np.cos(lat) * np.sin(lam + np.pi), np.sin(lat)])[::-1]
        rings.append(np.vstack([half, other]))
    return [superellipsoid_radial_points(geometry.semi_axes_m, geometry.exponents, d) for d in rings]


def obstacle_archetype(geometry: ObstacleGeometry, color: tuple[int, int, int]):
    """The Rerun archetype of one obstacle's true shape, relative to its anchor (ENU, m)."""
    wire = rr.components.FillMode.MajorWireframe
    if geometry.shape is Shape.SPHERE:
        r = geometry.radius_m
        return rr.Ellipsoids3D(half_sizes=[[r, r, r]], centers=[[0, 0, 0]], colors=[color], fill_mode=wire)
    if geometry.shape is Shape.ELLIPSOID:
        return rr.Ellipsoids3D(half_sizes=[geometry.semi_axes_m], centers=[[0, 0, 0]], colors=[color], fill_mode=wire)
    if geometry.shape is Shape.CYLINDER:
        h = geometry.height_m
        return rr.Cylinders3D(lengths=[h], radii=[geometry.radius_m], centers=[[0, 0, h / 2.0]], colors=[color], fill_mode=wire)
    if geometry.shape is Shape.CONE:
        return rr.LineStrips3D(_cone_strips(geometry.radius_m, geometry.height_m), colors=[color])
    if geometry.shape is Shape.BOX:
        lx, ly, lz = geometry.size_m
        return rr.Boxes3D(
            half_sizes=[[lx / 2.0, ly / 2.0, lz / 2.0]], centers=[[0, 0, lz / 2.0]],
            rotation_axis_angles=[rr.RotationAxisAngle(axis=[0, 0, 1], radians=geometry.yaw_rad)],
            colors=[color], fill_mode=wire,
        )
    if geometry.shape is Shape.SUPERELLIPSOID:
        return rr.LineStrips3D(_superellipsoid_strips(geometry), colors=[color])
    raise ValueError(f"no drawing for obstacle shape {geometry.shape}")


def _airframe_strips() -> list[np.ndarray]:
    """Body axes x forward, y left, z up: fuselage, wing, tailplane and fin (fin shows 'up')."""
    L = BODY_LENGTH_M
    return [
        np.array([[-0.5 * L, 0, 0], [0.5 * L, 0, 0]]),
        np.array([[0.05 * L, -0.6 * L, 0], [0.05 * L, 0.6 * L, 0]]),
        np.array([[-0.45 * L, -0.2 * L, 0], [-0.45 * L, 0.2 * L, 0]]),
        np.array([[-0.45 * L, 0, 0], [-0.5 * L, 0, 0.25 * L]]),
    ]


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

class _Writer:
    """Accumulates what goes into one recording, then sends it (counts rows per entity)."""

    def __init__(self, rec: rr.RecordingStream):
        self.rec = rec
        self.rows: dict[str, int] = {}

    def static(self, entity: str, archetype) -> None:
        self.rec.log(entity, archetype, static=True)
        self.rows[entity] = self.rows.get(entity, 0) + 1

    def columns(self, entity: str, time_s: np.ndarray, columns) -> None:
        time_s = np.asarray(time_s, dtype=float)
        if time_s.size == 0:
            return
        self.rec.send_columns(entity, indexes=[rr.TimeColumn(TIMELINE, duration=_durations(time_s))], columns=columns)
        self.rows[entity] = self.rows.get(entity, 0) + int(time_s.size)

    def scalars(self, entity: str, time_s: np.ndarray, values: np.ndarray, name: str, color=None) -> None:
        values = np.asarray(values, dtype=float)
        keep = np.isfinite(values)
        if not keep.any():
            return
        self.static(entity, rr.SeriesLines(names=[name], colors=None if color is None else [color]))
        self.columns(entity, np.asarray(time_s)[keep], rr.Scalars.columns(scalars=values[keep]))


def _strips_column(paths: list, time_s: np.ndarray) -> tuple[np.ndarray, object]:
    """One LineStrips3D row per cycle (an empty row where the path has fewer than 2 points).

    The Arrow array is built here in one piece: Rerun's own conversion goes strip by strip and
    took 0.5 s for the 12 k strips of a 600 s run.
    """
    strips = [np.asarray(p, dtype=np.float32).reshape(-1, 3) for p in paths]
    kept = [s for s in strips if len(s) >= 2]
    if not kept:
        return np.zeros(0), None
    lengths = np.array([1 if len(s) >= 2 else 0 for s in strips], dtype=np.int64)
    offsets = np.concatenate([[0], np.cumsum([len(s) for s in kept])]).astype(np.int32)
    flat = pa.array(np.concatenate(kept).reshape(-1), type=pa.float32())
    dtype = rr.components.LineStrip3DBatch._ARROW_DATATYPE
    points = pa.FixedSizeListArray.from_arrays(flat, type=dtype.value_type)
    array = pa.ListArray.from_arrays(pa.array(offsets, type=pa.int32()), points, type=dtype)
    return np.asarray(time_s, dtype=float), rr.LineStrips3D.columns(strips=array).partition(lengths)


def build_blueprint() -> rrb.Blueprint:
    """The default layout: the 3-D world on the left, time series and events on the right."""
    def series(name: str, *entities: str) -> rrb.TimeSeriesView:
        return rrb.TimeSeriesView(origin="plots", contents=[f"{e}/**" for e in entities], name=name)

    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Spatial3DView(origin="world", name="World (ENU)"),
            rrb.Vertical(
                rrb.Tabs(
                    series("Tracking", "plots/standoff_error_m", "plots/height_error_m"),
                    series("Clearance", "plots/clearance_m"),
                    series("Flight", "plots/airspeed_mps", "plots/bank_deg", "plots/course_error_deg"),
                ),
                rrb.Tabs(
                    series("IFDS ρ0", "plots/rho0"),
                    series("IFDS σ0", "plots/sigma0"),
                    series("IFDS θ", "plots/theta_deg"),
                    series("Planner ms", "plots/planner_ms"),
                    series("Turn guard", "plots/turn_guard"),
                ),
                rrb.TextLogView(origin="events", name="Events"),
            ),
            column_shares=[3, 2],
        ),
        collapse_panels=False,
    )


def write_recording(
    result: RunResult,
    path: Path,
    *,
    log_rate_hz: float = 20.0,
    standoff_radius_m: float,
    standoff_height_m: float,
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
    rec.save(path, default_blueprint=build_blueprint())
    w = _Writer(rec)

    w.static("world", rr.ViewCoordinates.RIGHT_HAND_Z_UP)
    _write_obstacles(w, result, t_all, idx)

    # UAV pose, trace and body.
    uav_p = np.asarray(veh.uav_position_m, dtype=float)
    tgt_p = np.asarray(veh.target_position_m, dtype=float)
    w.static("world/uav/body", rr.LineStrips3D(_airframe_strips(), colors=[_UAV_COLOR]))
    w.columns("world/uav", t, rr.Transform3D.columns(
        translation=uav_p[idx], quaternion=attitude_quaternions_xyzw(np.asarray(veh.attitude_rad)[idx])))
    if idx.size >= 2:
        w.static("world/trace/uav", rr.LineStrips3D([uav_p[idx]], colors=[_UAV_COLOR]))
        w.static("world/trace/target", rr.LineStrips3D([tgt_p[idx]], colors=[_TARGET_COLOR]))
    w.columns("world/target/true", t, rr.Points3D.columns(positions=tgt_p[idx]))
    w.static("world/target/true", rr.Points3D.from_fields(colors=[_TARGET_COLOR], radii=[3.0]))

    # Planner-rate entities.
    tp = np.asarray(plan.time_s, dtype=float)
    if tp.size:
        est = np.asarray(plan.target_estimate_m, dtype=float)
        w.columns("world/target/estimate", tp, rr.Points3D.columns(positions=est))
        w.static("world/target/estimate", rr.Points3D.from_fields(colors=[_ESTIMATE_COLOR], radii=[2.5]))
        half, quat = covariance_ellipsoids(np.asarray(plan.target_cov_m2))
        w.columns("world/target/estimate/covariance", tp, rr.Ellipsoids3D.columns(half_sizes=half, quaternions=quat))
        w.static("world/target/estimate/covariance", rr.Ellipsoids3D.from_fields(
            colors=[_ESTIMATE_COLOR], fill_mode=rr.components.FillMode.MajorWireframe))
        for entity, paths, color in (("world/target/predicted", plan.predicted_target_m, _ESTIMATE_COLOR),
                                     ("world/plan/path", plan.planned_paths_m, _PLAN_COLOR)):
            times, column = _strips_column(paths, tp)
            if column is not None:
                w.columns(entity, times, column)
                w.static(entity, rr.LineStrips3D.from_fields(colors=[color]))
        # Guidance arrows start where the UAV was at the cycle (the last tick at or before it).
        at = np.clip(np.searchsorted(t_all, tp, side="right") - 1, 0, max(t_all.size - 1, 0))
        if t_all.size:
            w.columns("world/plan/guidance", tp, rr.Arrows3D.columns(
                origins=uav_p[at], vectors=GUIDANCE_ARROW_S * np.asarray(plan.guidance_velocity_mps, dtype=float)))
            w.static("world/plan/guidance", rr.Arrows3D.from_fields(colors=[_PLAN_COLOR]))

    _write_series(w, result, t_all, idx, standoff_radius_m, standoff_height_m)
    _write_events(w, result)

    rec.flush()
    rec.disconnect()
    return RecordingStats(path=path, rows_per_entity=dict(w.rows), seconds=time.perf_counter() - started)


def _write_obstacles(w: _Writer, result: RunResult, t_all: np.ndarray, idx: np.ndarray) -> None:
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
            w.rec.set_time(TIMELINE, duration=_durations(t_on)[()])
            w.rec.log(f"{base}/shape", shape)
            w.rows[f"{base}/shape"] = w.rows.get(f"{base}/shape", 0) + 1
        for t_off in t_all[edges < 0]:
            w.rec.set_time(TIMELINE, duration=_durations(t_off)[()])
            w.rec.log(f"{base}/shape", rr.Clear(recursive=False))
            w.rows[f"{base}/shape"] = w.rows.get(f"{base}/shape", 0) + 1
        w.rec.reset_time()


def _write_series(w: _Writer, result: RunResult, t_all, idx, standoff_radius_m, standoff_height_m) -> None:
    veh, plan = result.vehicle, result.planner
    t = t_all[idx]
    uav_p = np.asarray(veh.uav_position_m, dtype=float)[idx]
    tgt_p = np.asarray(veh.target_position_m, dtype=float)[idx]
    horiz = np.hypot(uav_p[:, 0] - tgt_p[:, 0], uav_p[:, 1] - tgt_p[:, 1])
    w.scalars("plots/standoff_error_m", t, horiz - standoff_radius_m, "standoff error (m)")
    w.scalars("plots/height_error_m", t, (uav_p[:, 2] - tgt_p[:, 2]) - standoff_height_m, "height error (m)")
    w.scalars("plots/airspeed_mps", t, np.asarray(veh.airspeed_mps, dtype=float)[idx], "airspeed (m/s)")
    w.scalars("plots/bank_deg", t, np.degrees(np.asarray(veh.attitude_rad, dtype=float)[idx, 0]), "bank (deg)")

    tp = np.asarray(plan.time_s, dtype=float)
    if tp.size and t.size:
        # Zero-order hold of the course command, as the vehicle flies it; NaN before the first cycle.
        k = np.searchsorted(tp, t, side="right") - 1
        cmd = np.where(k >= 0, np.asarray(plan.course_cmd_rad, dtype=float)[np.clip(k, 0, None)], np.nan)
        err = (cmd - np.asarray(veh.course_rad, dtype=float)[idx] + np.pi) % (2.0 * np.pi) - np.pi
        w.scalars("plots/course_error_deg", t, np.degrees(err), "course cmd − course (deg)")

    if result.obstacles and idx.size:
        clear = np.vstack([np.asarray(o.clearance_m, dtype=float) for o in result.obstacles])
        with np.errstate(invalid="ignore"):
            nearest = np.fmin.reduce(clear, axis=0)
        w.scalars("plots/clearance_m/nearest", t, _bin_min(nearest, idx), "nearest (m)", (0, 0, 0))
        for o, row in zip(result.obstacles, clear):
            w.scalars(f"plots/clearance_m/{o.name}", t, _bin_min(row, idx), f"{o.name} (m)")

    coeff = np.asarray(plan.coefficients, dtype=float)
    if tp.size and coeff.ndim == 3:
        for j, name in enumerate(plan.obstacle_names):
            w.scalars(f"plots/rho0/{name}", tp, coeff[:, j, 0], f"ρ0 {name}")
            w.scalars(f"plots/sigma0/{name}", tp, coeff[:, j, 1], f"σ0 {name}")
            w.scalars(f"plots/theta_deg/{name}", tp, np.degrees(coeff[:, j, 2]), f"θ {name} (deg)")
    w.scalars("plots/planner_ms", tp, np.asarray(plan.planner_ms, dtype=float), "planner (ms)")
    if tp.size and plan.escape_turn is not None and np.any(plan.escape_turn):
        w.scalars("plots/turn_guard", tp, np.asarray(plan.escape_turn, dtype=float),
                  "escape turn (+1 left, -1 right)")


def _write_events(w: _Writer, result: RunResult) -> None:
    events = sorted(result.events, key=lambda e: e.time_s)
    if not events:
        return
    levels = []
    for e in events:
        level = _EVENT_LEVELS.get(e.kind, rr.TextLogLevel.INFO)
        if e.kind is EventKind.TERMINATION and result.termination is not Termination.COMPLETED:
            level = rr.TextLogLevel.ERROR
        levels.append(level)
    w.columns("events", np.array([e.time_s for e in events]), rr.TextLog.columns(
        text=[f"[{e.kind.value}] {e.message}" for e in events], level=levels))


# --------------------------------------------------------------------------------------------
# Viewing and cost
# --------------------------------------------------------------------------------------------
