"""Rerun recordings of a run: what is written (``recording_layout`` says how it is shown).

With ``recording_layout`` and ``recording_shapes`` this is the only code of flowtrack that
imports ``rerun``.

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
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pyarrow as pa
import rerun as rr
from scipy.spatial.transform import Rotation

from flowtrack.sim import recording_layout as layout
from flowtrack.sim.recording_layout import build_blueprint, merge_events
# The drawings are part of this module's interface (tests and callers use recording.obstacle_archetype).
from flowtrack.sim.recording_shapes import BODY_LENGTH_M, _airframe_strips, _superellipsoid_strips, obstacle_archetype  # noqa: F401
from flowtrack.sim.results import EventKind, RunResult, Termination
from flowtrack.sim.scenario_types import Expectations

APP_ID = "flowtrack"
TIMELINE = layout.TIMELINE

# Recording ids are uuid5 of this namespace and "<scenario>/<model>/<seed>": the same run
# always gets the same id.  The model is part of the name because the viewer merges recordings
# that share an id, and the same scenario and seed flown point-mass and JSBSim are two runs.
_RECORDING_NAMESPACE = uuid.UUID("5f0c2a4e-8a63-4a5e-9d0b-2f6b7f1c3e11")

GUIDANCE_ARROW_S = 2.0  # arrow = guidance velocity × this many seconds (so ~50 m at 25 m/s)
CLEARANCE_VIEW_MIN_M = 200.0  # the clearance plot opens showing at least 0 … this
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

    def scalars(self, entity: str, time_s: np.ndarray, values: np.ndarray, name: str, color,
                width: float = 1.5) -> None:
        values = np.asarray(values, dtype=float)
        keep = np.isfinite(values)
        if not keep.any():
            return
        self.static(entity, rr.SeriesLines(names=[name], colors=[color], widths=[width]))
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
    w = _Writer(rec)

    w.static("world", rr.ViewCoordinates.RIGHT_HAND_Z_UP)
    _write_obstacles(w, result, t_all, idx)

    # UAV pose, traces and body.
    uav_p = np.asarray(veh.uav_position_m, dtype=float)
    tgt_p = np.asarray(veh.target_position_m, dtype=float)
    w.static("world/uav/body", rr.LineStrips3D(_airframe_strips(), colors=[_BODY_COLOR], radii=[rr.Radius.ui_points(2.5)]))
    w.columns("world/uav", t, rr.Transform3D.columns(
        translation=uav_p[idx], quaternion=attitude_quaternions_xyzw(np.asarray(veh.attitude_rad)[idx])))
    if idx.size >= 2:
        for who, p, color in (("uav", uav_p[idx], _UAV_COLOR), ("target", tgt_p[idx], _TARGET_COLOR)):
            # The whole path as a faint static layer, and the path flown so far as one segment
            # per log tick that the blueprint shows up to the time cursor.
            w.static(f"world/trace/{who}", rr.LineStrips3D([p], colors=[(*color, _FAINT_ALPHA)],
                                                           radii=[rr.Radius.ui_points(1.0)]))
            segments = [np.zeros((0, 3))] + [p[i - 1:i + 1] for i in range(1, len(p))]
            times, column = _strips_column(segments, t)
            w.columns(f"world/trace/{who}/flown", times, column)
            w.static(f"world/trace/{who}/flown", rr.LineStrips3D.from_fields(
                colors=[color], radii=[rr.Radius.ui_points(2.0)]))
        for name, trace in (extra_traces or {}).items():
            trace = np.asarray(trace, dtype=float)
            w.static(f"world/trace/{name}", rr.LineStrips3D([trace[idx[idx < len(trace)]]], colors=[_EXTRA_TRACE_COLOR],
                                                            radii=[rr.Radius.ui_points(1.5)]))
    w.columns("world/follow", t, rr.Transform3D.columns(translation=uav_p[idx]))
    w.columns("world/target/true", t, rr.Points3D.columns(positions=tgt_p[idx]))
    w.static("world/target/true", rr.Points3D.from_fields(colors=[_TARGET_COLOR], radii=[rr.Radius.ui_points(6.0)]))

    # Planner-rate entities.
    tp = np.asarray(plan.time_s, dtype=float)
    if tp.size:
        est = np.asarray(plan.target_estimate_m, dtype=float)
        w.columns("world/target/estimate", tp, rr.Points3D.columns(positions=est))
        w.static("world/target/estimate", rr.Points3D.from_fields(colors=[_ESTIMATE_COLOR], radii=[rr.Radius.ui_points(5.0)]))
        half, quat = covariance_ellipsoids(np.asarray(plan.target_cov_m2))
        # The ellipsoid is centred on the estimate it belongs to (an Ellipsoids3D without a
        # centre is drawn at the origin of its entity's frame, which here is the world origin).
        w.columns("world/target/estimate/covariance", tp, rr.Ellipsoids3D.columns(
            centers=est, half_sizes=half, quaternions=quat))
        w.static("world/target/estimate/covariance", rr.Ellipsoids3D.from_fields(
            colors=[_ESTIMATE_COLOR], fill_mode=rr.components.FillMode.MajorWireframe))
        for entity, paths, color in (("world/target/predicted", plan.predicted_target_m, _ESTIMATE_COLOR),
                                     ("world/plan/path", plan.planned_paths_m, _PLAN_COLOR)):
            times, column = _strips_column(paths, tp)
            if column is not None:
                w.columns(entity, times, column)
                w.static(entity, rr.LineStrips3D.from_fields(colors=[color], radii=[rr.Radius.ui_points(2.0)]))
        # Guidance arrows start where the UAV was at the cycle (the last tick at or before it).
        at = np.clip(np.searchsorted(t_all, tp, side="right") - 1, 0, max(t_all.size - 1, 0))
        if t_all.size:
            w.columns("world/plan/guidance", tp, rr.Arrows3D.columns(
                origins=uav_p[at], vectors=GUIDANCE_ARROW_S * np.asarray(plan.guidance_velocity_mps, dtype=float)))
            w.static("world/plan/guidance", rr.Arrows3D.from_fields(colors=[_PLAN_COLOR]))

    nearest_min = _write_series(w, result, t_all, idx, standoff_radius_m, standoff_height_m)
    _write_bounds(w, t, safety_margin_m, expect)
    _write_events(w, result)

    # The data above waits in the stream's buffer until a sink is set; the blueprint is built
    # from what was written, so that no view of it is empty.
    rec.save(path, default_blueprint=build_blueprint(
        w.rows, span_s=(float(t_all[0]), float(t_all[-1])) if t_all.size else None,
        y_ranges=_initial_y_ranges(standoff_radius_m, safety_margin_m, expect, nearest_min),
        overview_points_m=np.vstack([uav_p, tgt_p]) if t_all.size else None))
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


def _write_series(w: _Writer, result: RunResult, t_all, idx, standoff_radius_m, standoff_height_m) -> float | None:
    """Write the plots; returns the smallest logged nearest-obstacle clearance (None if none)."""
    veh, plan = result.vehicle, result.planner
    t = t_all[idx]
    uav_p = np.asarray(veh.uav_position_m, dtype=float)[idx]
    tgt_p = np.asarray(veh.target_position_m, dtype=float)[idx]
    horiz = np.hypot(uav_p[:, 0] - tgt_p[:, 0], uav_p[:, 1] - tgt_p[:, 1])
    w.scalars("plots/standoff_error_m", t, horiz - standoff_radius_m, "standoff error (m)", layout.STANDOFF_COLOR)
    w.scalars("plots/height_error_m", t, (uav_p[:, 2] - tgt_p[:, 2]) - standoff_height_m, "height error (m)",
              layout.HEIGHT_COLOR)
    w.scalars("plots/airspeed_mps", t, np.asarray(veh.airspeed_mps, dtype=float)[idx], "airspeed (m/s)",
              layout.AIRSPEED_COLOR)
    w.scalars("plots/bank_deg", t, np.degrees(np.asarray(veh.attitude_rad, dtype=float)[idx, 0]), "bank (°)",
              layout.BANK_COLOR)

    tp = np.asarray(plan.time_s, dtype=float)
    if tp.size and t.size:
        # Zero-order hold of the course command, as the vehicle flies it; NaN before the first cycle.
        k = np.searchsorted(tp, t, side="right") - 1
        cmd = np.where(k >= 0, np.asarray(plan.course_cmd_rad, dtype=float)[np.clip(k, 0, None)], np.nan)
        err = (cmd - np.asarray(veh.course_rad, dtype=float)[idx] + np.pi) % (2.0 * np.pi) - np.pi
        w.scalars("plots/course_error_deg", t, np.degrees(err), "course cmd − course (°)", layout.COURSE_COLOR)

    color_of = {o.name: layout.obstacle_color(i) for i, o in enumerate(result.obstacles)}
    if result.obstacles and idx.size:
        clear = np.vstack([np.asarray(o.clearance_m, dtype=float) for o in result.obstacles])
        with np.errstate(invalid="ignore"):
            nearest = np.fmin.reduce(clear, axis=0)
        w.scalars("plots/clearance_m/nearest", t, _bin_min(nearest, idx), "nearest (m)", layout.NEAREST_COLOR, 5.0)
        for o, row in zip(result.obstacles, clear):
            w.scalars(f"plots/clearance_m/{o.name}", t, _bin_min(row, idx), f"{o.name} (m)", color_of[o.name])

    coeff = np.asarray(plan.coefficients, dtype=float)
    if tp.size and coeff.ndim == 3:
        for j, name in enumerate(plan.obstacle_names):
            color = color_of.get(name, layout.obstacle_color(j))
            w.scalars(f"plots/rho0/{name}", tp, coeff[:, j, 0], f"ρ0 {name}", color)
            w.scalars(f"plots/sigma0/{name}", tp, coeff[:, j, 1], f"σ0 {name}", color)
            w.scalars(f"plots/theta_deg/{name}", tp, np.degrees(coeff[:, j, 2]), f"θ {name} (°)", color)
    w.scalars("plots/planner_ms", tp, np.asarray(plan.planner_ms, dtype=float), "planner (ms)", layout.PLANNER_MS_COLOR)
    if tp.size and plan.escape_turn is not None and np.any(plan.escape_turn):
        w.scalars("plots/turn_guard", tp, np.asarray(plan.escape_turn, dtype=float),
                  "escape turn (+1 left, −1 right)", layout.TURN_GUARD_COLOR)
    if result.obstacles and idx.size and np.isfinite(nearest).any():
        return float(np.nanmin(nearest))
    return None


def _initial_y_ranges(standoff_radius_m: float, safety_margin_m: float | None, expect: Expectations | None,
                      nearest_min_m: float | None) -> dict[str, tuple[float, float]]:
    """Value ranges the clearance and standoff plots open with: near the bounds, where the run is
    judged, rather than the kilometre-wide approach (the viewer zooms out on request)."""
    limits = [b for b in (safety_margin_m, expect and expect.min_clearance_m) if b]
    top = max([CLEARANCE_VIEW_MIN_M] + [4.0 * b for b in limits])
    low = min(0.0, nearest_min_m if nearest_min_m is not None else 0.0)
    ranges = {"plots/clearance_m": (low - 0.05 * top, top)}
    standoff = [b for b in (expect and expect.standoff_error_rms_m, expect and expect.standoff_error_max_m) if b]
    half = max([standoff_radius_m] + [2.0 * b for b in standoff])
    ranges["plots/standoff_error_m"] = (-half, half)
    return ranges


def _write_bounds(w: _Writer, t: np.ndarray, safety_margin_m: float | None, expect: Expectations | None) -> None:
    """Horizontal lines where a plot has a bound: the planner's safety margin and the
    ``[expect]`` bounds.  Standoff and height bounds are on |error| after ``settle_s`` (as the
    metrics score them), so they are drawn at ± the bound from that time."""
    if t.size < 2:
        return

    def line(entity: str, value: float, name: str, color, start_s: float = float(t[0])) -> None:
        if start_s < t[-1]:
            w.scalars(entity, np.array([start_s, t[-1]]), np.array([value, value]), name, color, 1.0)

    if "plots/clearance_m/nearest" in w.rows:
        if safety_margin_m is not None:
            line("plots/clearance_m/bounds/safety_margin", safety_margin_m, f"safety margin {safety_margin_m:g} m",
                 layout.MARGIN_COLOR)
        if expect is not None and expect.min_clearance_m is not None:
            line("plots/clearance_m/bounds/expect_min", expect.min_clearance_m,
                 f"[expect] min {expect.min_clearance_m:g} m", layout.BOUND_COLOR)
    if expect is None:
        return
    scored_from = max(float(t[0]), expect.settle_s or 0.0)
    for plot, key, label in (("standoff_error_m", "standoff_error_max_m", "max"),
                             ("standoff_error_m", "standoff_error_rms_m", "rms"),
                             ("height_error_m", "height_error_rms_m", "rms")):
        bound = getattr(expect, key)
        if bound is None or f"plots/{plot}" not in w.rows:
            continue
        for sign, side in ((1.0, "hi"), (-1.0, "lo")):
            line(f"plots/{plot}/bounds/{label}_{side}", sign * bound, f"[expect] {label} ±{bound:g} m",
                 layout.BOUND_COLOR if label == "rms" else layout.MARGIN_COLOR, scored_from)


def _write_events(w: _Writer, result: RunResult) -> None:
    events = merge_events(result.events)
    if not events:
        return
    levels = []
    for e in events:
        level = _EVENT_LEVELS.get(e.kind, rr.TextLogLevel.INFO)
        if e.kind is EventKind.TERMINATION and result.termination is not Termination.COMPLETED:
            level = rr.TextLogLevel.ERROR
        levels.append(level)
    w.columns("events", np.array([e.time_s for e in events]), rr.TextLog.columns(
        text=[e.text() for e in events], level=levels))

