"""``flowtrack compare BASE NEW --record K``: one ``.rrd`` per worst-K regressed pair, both flights in it.

Each file holds the base flight and the new one on one ``sim_time`` timeline and in one 3-D view:
the base trace in :data:`BASE_COLOR`, the new one in :data:`NEW_COLOR`, the obstacles (true
shapes, moving ones moving, pop-ups from when they appear), the target, and the two runs'
clearance, standoff and height error plotted over each other, with an event log that says what
regressed and where a flight collides.  ``flowtrack view FILE`` opens it.  Which pairs, and how
they are flown again: :mod:`flowtrack.sim.search.diff_flights` (this module sits beside the
run's recording, :mod:`flowtrack.sim.recording.writer`, as the recording modules own rerun).

Entities: ``world/obstacles/<name>`` (as in a run's recording), ``world/target``,
``world/{base,new}/uav`` (the position over time), ``world/{base,new}/trace`` (the whole path,
faint) and ``.../trace/flown`` (one segment per log tick, shown up to the time cursor),
``plots/{clearance_m,standoff_error_m,height_error_m}/{base,new}``, ``events``.
"""

from __future__ import annotations

import sys
import uuid
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import rerun as rr
import rerun.blueprint as rrb

from flowtrack.sim.recording.layout import MARGIN_COLOR, overview_eye, series_view
from flowtrack.sim.recording.series import CLEARANCE_VIEW_MIN_M
from flowtrack.sim.recording.stream import Writer, strips_column
from flowtrack.sim.recording.writer import APP_ID, TIMELINE, decimation_indices, write_obstacles
from flowtrack.sim.run.results import ObstacleTrack
from flowtrack.sim.search.diff_flights import Flight, RecordError, fly, worst_pairs

if TYPE_CHECKING:
    from rerun.encodings import EntityPathLike

BASE_COLOR = (70, 150, 255)  # blue
NEW_COLOR = (235, 70, 235)  # magenta (obstacles are orange, red and yellow)
TARGET_COLOR = (60, 220, 100)
LOG_RATE_HZ = 20.0
_NAMESPACE = uuid.UUID("0b5c7c52-3f8e-4f0f-9a3c-6a3f1d2e9b41")
RECORD_DIR = "recordings"


def _scenario(row):
    from flowtrack.sim.scenario.loader import load_scenario

    return load_scenario(row.scenario_path, overrides=row.overrides, model=row.model, seed=row.seed)


def _planner_value(scenario, block: str, key: str) -> float:
    """A planner setting, from its block (``config.tracking.standoff_radius_m``) or, in a flat
    configuration, from the configuration itself."""
    cfg = scenario.planner
    part = getattr(cfg, block, None)
    return float(getattr(part, key) if hasattr(part, key) else getattr(cfg, key))


class _Obstacles:
    """The obstacle tracks of the scenario at the given ticks, as :func:`recording.write_obstacles` wants them."""

    def __init__(self, scenario, time_s: np.ndarray, clearance: dict[str, np.ndarray]):
        from flowtrack.sim.world.truth import ObstacleTruth

        self.obstacles: list[ObstacleTrack] = []
        for spec in scenario.obstacles:
            truth = ObstacleTruth(spec)
            self.obstacles.append(
                ObstacleTrack(
                    spec.name,
                    spec.geometry,
                    spec.moving,
                    truth.anchors(time_s),
                    truth.presence(time_s),
                    clearance.get(spec.name, np.full(time_s.shape, np.nan)),
                )
            )


def _side(w: Writer, f: Flight, color, r_d: float, h: float) -> None:
    idx = decimation_indices(f.time_s, LOG_RATE_HZ)
    t, p = f.time_s[idx], f.uav_m[idx]
    base = f"world/{f.label}"
    w.columns(f"{base}/uav", t, rr.Points3D.columns(positions=p))
    w.static(f"{base}/uav", rr.Points3D.from_fields(colors=[color], radii=rr.Radius.ui_points([7.0])))
    if idx.size >= 2:
        w.static(f"{base}/trace", rr.LineStrips3D([p], colors=[(*color, 90)], radii=rr.Radius.ui_points([1.0])))
        segments = [np.zeros((0, 3))] + [p[i - 1 : i + 1] for i in range(1, len(p))]
        times, column = strips_column(segments, t)
        w.columns(f"{base}/trace/flown", times, column)
        w.static(f"{base}/trace/flown", rr.LineStrips3D.from_fields(colors=[color], radii=rr.Radius.ui_points([2.5])))
    near = f.nearest_m
    starts = idx
    with np.errstate(invalid="ignore"):
        binned = np.fmin.reduceat(near, starts) if starts.size else near[:0]
    w.scalars(f"plots/clearance_m/{f.label}", t, binned, f"{f.label} nearest clearance (m)", color, 2.5)
    tgt = f.target_m[idx]
    horiz = np.hypot(p[:, 0] - tgt[:, 0], p[:, 1] - tgt[:, 1])
    w.scalars(f"plots/standoff_error_m/{f.label}", t, horiz - r_d, f"{f.label} standoff error (m)", color, 2.0)
    w.scalars(f"plots/height_error_m/{f.label}", t, p[:, 2] - tgt[:, 2] - h, f"{f.label} height error (m)", color, 2.0)


def _events(f: Flight) -> list[tuple[float, str, rr.TextLogLevel]]:
    out: list[tuple[float, str, rr.TextLogLevel]] = []
    inside = np.flatnonzero(f.nearest_m < 0.0)
    if inside.size:
        out.append((float(f.time_s[inside[0]]), f"[{f.label}] enters an obstacle (collision)", rr.TextLogLevel.ERROR))
    out.append(
        (
            float(f.time_s[-1]),
            f"[{f.label}] {f.termination}: collisions {f.metrics.get('collisions')}, "
            f"min clearance {_m(f.metrics.get('min_clearance_m'))}, standoff RMS "
            f"{_m(f.metrics.get('standoff_error_rms_m'))}, {'passed' if f.passed else 'FAILED'}",
            rr.TextLogLevel.INFO,
        )
    )
    out += [(0.0, note, rr.TextLogLevel.WARN) for note in f.notes]
    return out


def _m(x) -> str:
    return "null" if x is None else f"{float(x):.1f} m"


def blueprint(written: set[str], points: np.ndarray, span_s: tuple[float, float], lowest_m: float) -> rrb.Blueprint:
    """The 3-D view of both flights beside the overlaid plots over the whole run and the event log."""
    grow = rrb.VisibleTimeRanges(
        timeline=TIMELINE,
        start=rrb.TimeRangeBoundary.infinite(),
        end=rrb.TimeRangeBoundary.cursor_relative(seconds=0.0),
    )
    overrides: dict[EntityPathLike, rrb.VisibleTimeRanges] = {
        f"world/{s}/trace/flown": grow for s in ("base", "new") if f"world/{s}/trace/flown" in written
    }
    view = rrb.Spatial3DView(
        origin="world", name="Base (blue) and new (magenta)", overrides=overrides, eye_controls=overview_eye(points)
    )
    top = CLEARANCE_VIEW_MIN_M
    plots = [
        v
        for v in (
            series_view(
                "Clearance to the nearest obstacle (m)",
                ["plots/clearance_m"],
                written,
                span_s,
                (min(0.0, lowest_m) - 0.05 * top, top),
            ),
            series_view("Standoff error (m)", ["plots/standoff_error_m"], written, span_s),
            series_view("Height error (m)", ["plots/height_error_m"], written, span_s),
        )
        if v is not None
    ]
    right = [*plots, rrb.TextLogView(origin="events", name="What differs")]
    return rrb.Blueprint(
        rrb.Horizontal(view, rrb.Vertical(*right), column_shares=[3, 2]),
        rrb.BlueprintPanel(state="collapsed"),
        rrb.SelectionPanel(state="collapsed"),
        rrb.TimePanel(state="collapsed", timeline=TIMELINE),
    )


def write_pair(base: Flight, new: Flight, path: Path, why: str = "") -> Path:
    """Write the recording of one pair to ``path``."""
    rid = str(uuid.uuid5(_NAMESPACE, f"{base.row.run_id}|{new.row.run_id}"))
    rec = rr.RecordingStream(APP_ID, recording_id=rid, send_properties=False)
    rec.set_log_time_enabled(False)
    rec.set_log_tick_enabled(False)
    w = Writer(rec)
    w.static("world", rr.ViewCoordinates.RIGHT_HAND_Z_UP)
    longer = base if base.time_s.size >= new.time_s.size else new
    idx = decimation_indices(longer.time_s, LOG_RATE_HZ)
    scenarios = {f.label: _scenario(f.row) for f in (base, new)}
    write_obstacles(w, _Obstacles(scenarios["base"], longer.time_s, base.clearance_m), longer.time_s, idx)
    w.columns("world/target", longer.time_s[idx], rr.Points3D.columns(positions=longer.target_m[idx]))
    w.static("world/target", rr.Points3D.from_fields(colors=[TARGET_COLOR], radii=rr.Radius.ui_points([6.0])))
    for f, color in ((base, BASE_COLOR), (new, NEW_COLOR)):
        sc = scenarios[f.label]
        _side(
            w,
            f,
            color,
            _planner_value(sc, "tracking", "standoff_radius_m"),
            _planner_value(sc, "tracking", "standoff_height_m"),
        )
    margin = _planner_value(scenarios["base"], "avoidance", "safety_margin_m")
    t_end = float(longer.time_s[-1])
    w.scalars(
        "plots/clearance_m/bound_safety_margin",
        np.array([0.0, t_end]),
        np.array([margin, margin]),
        f"safety margin {margin:g} m",
        MARGIN_COLOR,
        1.0,
    )
    events = sorted(
        [(0.0, f"{new.row.scenario} seed {new.row.seed} [{new.row.model}]: {why}", rr.TextLogLevel.WARN)]
        + _events(base)
        + _events(new),
        key=lambda e: e[0],
    )
    w.columns(
        "events",
        np.array([e[0] for e in events]),
        rr.TextLog.columns(text=[e[1] for e in events], level=[e[2] for e in events]),
    )
    path.parent.mkdir(parents=True, exist_ok=True)
    lowest = float(np.nanmin(np.r_[base.nearest_m, new.nearest_m, 0.0]))
    rec.save(
        path,
        default_blueprint=blueprint(
            set(w.rows), np.vstack([base.uav_m, new.uav_m, longer.target_m]), (float(longer.time_s[0]), t_end), lowest
        ),
    )
    rec.flush()
    rec.disconnect()
    return path


def _why(base, new) -> str:
    return (
        f"collisions {base.collisions} -> {new.collisions}, min clearance {_m(base.min_clearance_m)} -> "
        f"{_m(new.min_clearance_m)}, standoff RMS {_m(base.standoff_error_rms_m)} -> {_m(new.standoff_error_rms_m)}"
    )


def record(comparison, k: int, out_dir: Path, base_exe: str | None = None, new_exe: str | None = None) -> list[Path]:
    """One recording per worst-``k`` regressed pair in ``out_dir/recordings/``; returns the files."""
    files = []
    for i, pair in enumerate(worst_pairs(comparison, k), 1):
        base, new = fly("base", pair.base, base_exe), fly("new", pair.new, new_exe)
        for note in base.notes + new.notes:
            print(f"flowtrack compare: warning: {note}", file=sys.stderr)
        name = f"{i:02d}-{pair.new.scenario}-seed{pair.new.seed}-{pair.new.model}.rrd"
        files.append(write_pair(base, new, out_dir / RECORD_DIR / name, _why(pair.base, pair.new)))
    return files


def record_handler(c, args, out_dir: Path) -> int:
    """``--record K`` of ``flowtrack compare``: 0 when written (or nothing regressed), 2 for bad input."""
    say = sys.stderr if args.json else sys.stdout
    try:
        if args.record < 1:
            raise RecordError(f"--record must be >= 1, got {args.record}")
        files = record(c, args.record, out_dir, args.base_flowtrack, args.new_flowtrack)
    except RecordError as exc:
        print(f"flowtrack compare: error: {exc}", file=sys.stderr)
        return 2
    if not files:
        print("--record: no pair regressed, nothing recorded", file=say)
    for f in files:
        print(f"recorded {f}; view it with: flowtrack view {f}", file=say)
    return 0
