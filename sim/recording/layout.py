"""Layout of a run's Rerun recording: the default blueprint, series colours, event merging.

:mod:`flowtrack.sim.recording.writer` writes the data; this module decides how it is shown.  The
blueprint is built from the entities that were actually written, so a view whose data is absent
(no obstacles, a turn guard that never acted, a run that ended before the first planning cycle)
is left out instead of showing up empty.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
import rerun.blueprint as rrb

from flowtrack.sim.run.results import Event, EventKind

if TYPE_CHECKING:
    from rerun.encodings import EntityPathLike

TIMELINE = "sim_time"

# Series colours.  The viewer's default theme is dark, so every series gets an explicit colour
# that is light enough to read on it (Rerun draws an unset colour from its own palette, and an
# explicit (0, 0, 0) is invisible).
NEAREST_COLOR = (245, 245, 245)
MARGIN_COLOR = (255, 90, 90)
BOUND_COLOR = (255, 205, 60)
STANDOFF_COLOR = (80, 200, 255)
HEIGHT_COLOR = (255, 160, 70)
AIRSPEED_COLOR = (120, 230, 140)
BANK_COLOR = (200, 150, 255)
COURSE_COLOR = (255, 120, 200)
PLANNER_MS_COLOR = (150, 210, 255)
TURN_GUARD_COLOR = (255, 205, 60)
GUARD_FLOW_COLOR = (150, 210, 255)
# One colour per obstacle, the same in every plot (clearance, ρ0, σ0, θ).
OBSTACLE_PALETTE = (
    (255, 150, 60),
    (90, 200, 255),
    (180, 230, 80),
    (230, 120, 255),
    (255, 110, 130),
    (80, 230, 200),
    (255, 220, 90),
    (160, 170, 255),
)

# Consecutive events of one kind and message this close together are shown as one event that
# lasts from the first to the last (a limit that keeps being hit is one saturation, not one
# warning per planning cycle).
MERGE_GAP_S = 5.0

# Default 3-D eye of the view that follows the UAV: behind-left of and above it, this far away.
FOLLOW_EYE_OFFSET_M = (-260.0, -260.0, 180.0)


def obstacle_color(index: int) -> tuple[int, int, int]:
    """The series colour of the obstacle at ``index`` (cycles through OBSTACLE_PALETTE)."""
    return OBSTACLE_PALETTE[index % len(OBSTACLE_PALETTE)]


def luminance(color: Sequence[int]) -> float:
    """Relative luminance (0 black … 1 white) of an sRGB colour given as 0–255 integers."""
    c = np.asarray(color[:3], dtype=float) / 255.0
    lin = np.where(c <= 0.04045, c / 12.92, ((c + 0.055) / 1.055) ** 2.4)
    return float(lin @ np.array([0.2126, 0.7152, 0.0722]))


@dataclass(frozen=True, slots=True)
class MergedEvent:
    """One or more consecutive events of one kind and message, from ``time_s`` for ``duration_s``.

    ``count`` is how many raw events were merged (1: a single event, duration 0).
    """

    time_s: float
    kind: EventKind
    message: str
    count: int
    duration_s: float

    def text(self) -> str:
        """The event log line: tag, message and, for a merged event, its span."""
        span = "" if self.count == 1 else f" ({self.count}× over {self.duration_s:.1f} s)"
        return f"[{self.kind.value}] {self.message}{span}"


def merge_events(events: Iterable[Event], gap_s: float = MERGE_GAP_S) -> list[MergedEvent]:
    """Merge runs of events of the same kind and message that follow each other within ``gap_s``.

    Events are taken in time order; an event of another kind does not break a run (a pop-up
    appearing during a long saturation leaves the saturation one event).  Terminations and
    collisions are never merged: each one matters on its own.

    Parameters
    ----------
    events : the run's events, any order.
    gap_s : largest gap between two events of one run, s (>= 0).

    Returns
    -------
    MergedEvent list, in order of their start time.
    """
    if not gap_s >= 0.0:
        raise ValueError(f"gap_s must be >= 0, got {gap_s}")
    never = {EventKind.TERMINATION, EventKind.COLLISION}
    open_runs: dict[tuple[EventKind, str], list[float]] = {}
    done: list[tuple[EventKind, str, list[float]]] = []
    for e in sorted(events, key=lambda e: e.time_s):
        key = (e.kind, e.message)
        times = open_runs.get(key)
        if times is not None and e.kind not in never and e.time_s - times[-1] <= gap_s:
            times.append(e.time_s)
            continue
        if times is not None:
            done.append((*key, times))
        open_runs[key] = [e.time_s]
    done += [(*key, times) for key, times in open_runs.items()]
    merged = [MergedEvent(t[0], kind, msg, len(t), t[-1] - t[0]) for kind, msg, t in done]
    return sorted(merged, key=lambda m: m.time_s)


def series_view(
    name: str,
    entities: Sequence[str],
    written: set[str],
    span_s: tuple[float, float] | None,
    y_range: tuple[float, float] | None = None,
) -> rrb.TimeSeriesView | None:
    """A time series view of the written entities among ``entities`` (None when none was written),
    its time axis spanning ``span_s`` (the whole run) and its value axis ``y_range`` when given."""
    have = [e for e in entities if any(w == e or w.startswith(e + "/") for w in written)]
    if not have:
        return None
    axis = None
    if span_s is not None and span_s[1] > span_s[0]:
        axis = rrb.TimeAxis(
            view_range=rrb.TimeRange(
                start=rrb.TimeRangeBoundary.absolute(seconds=span_s[0]),
                end=rrb.TimeRangeBoundary.absolute(seconds=span_s[1]),
            )
        )
    return rrb.TimeSeriesView(
        origin="/",
        contents=[f"{e}/**" for e in have],
        name=name,
        axis_x=axis,
        plot_legend=rrb.Corner2D.RightTop,
        axis_y=None if y_range is None else rrb.ScalarAxis(range=y_range),
    )


def _stack(name: str, views: Sequence[rrb.TimeSeriesView | None]):
    """A tab of the given views stacked vertically (None when every view is absent)."""
    views = [v for v in views if v is not None]
    if not views:
        return None
    if len(views) == 1:
        return views[0]
    return rrb.Vertical(*views, name=name)


def _tabs(*tabs, **kw):
    shown = [t for t in tabs if t is not None]
    return rrb.Tabs(*shown, **kw) if shown else None


def follow_eye() -> rrb.EyeControls3D:
    """An orbital eye FOLLOW_EYE_OFFSET_M from the origin of the ``world/follow`` frame (the UAV)."""
    return rrb.EyeControls3D(
        kind=rrb.Eye3DKind.Orbital, position=FOLLOW_EYE_OFFSET_M, look_target=(0.0, 0.0, 0.0), eye_up=(0.0, 0.0, 1.0)
    )


def overview_eye(points_m: np.ndarray) -> rrb.EyeControls3D:
    """An orbital eye that frames ``points_m`` (the flown paths), looking down from the south-west."""
    pts = np.asarray(points_m, dtype=float).reshape(-1, 3)
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    centre = 0.5 * (lo + hi)
    size = max(float(np.linalg.norm(hi - lo)), 100.0)
    direction = np.array([-0.45, -0.75, 0.5])
    return rrb.EyeControls3D(
        kind=rrb.Eye3DKind.Orbital,
        position=centre + 0.95 * size * direction / np.linalg.norm(direction),
        look_target=centre,
        eye_up=(0.0, 0.0, 1.0),
    )


def build_blueprint(
    written: Iterable[str],
    *,
    span_s: tuple[float, float] | None = None,
    y_ranges: Mapping[str, tuple[float, float]] | None = None,
    overview_points_m: np.ndarray | None = None,
) -> rrb.Blueprint:
    """The default layout of a recording whose entities are ``written`` (paths without leading '/').

    Left: a 3-D view that follows the UAV and a tab with the whole run framed.  Right: the
    tracking, clearance and flight plots (one plot per unit), the planner's plots and the
    event log.  Views without data are left out.  ``y_ranges`` maps a plot's entity
    (``plots/clearance_m``) to the initial range of its value axis (automatic when absent).
    """
    w, span = set(written), span_s
    y = dict(y_ranges or {})
    grow = rrb.VisibleTimeRanges(
        timeline=TIMELINE,
        start=rrb.TimeRangeBoundary.infinite(),
        end=rrb.TimeRangeBoundary.cursor_relative(seconds=0.0),
    )
    # The flown traces are one segment per log tick; showing every segment up to the cursor
    # makes them grow as time is scrubbed.
    overrides: dict[EntityPathLike, rrb.VisibleTimeRanges] = {
        f"world/trace/{who}/flown": grow for who in ("uav", "target") if f"world/trace/{who}/flown" in w
    }
    # The follow view is expressed in world/follow, a frame that moves with the UAV but does not
    # turn with it: an eye fixed in that frame rides along without rolling with the airframe.
    follow = None
    if "world/follow" in w:
        follow = rrb.Spatial3DView(
            origin="world/follow",
            contents="/world/**",
            name="Follow UAV",
            overrides=overrides,
            eye_controls=follow_eye(),
        )
    overview = rrb.Spatial3DView(
        origin="world",
        name="Whole run",
        overrides=overrides,
        eye_controls=None if overview_points_m is None else overview_eye(overview_points_m),
    )
    main = _tabs(
        _stack(
            "Tracking",
            [
                series_view("Standoff error (m)", ["plots/standoff_error_m"], w, span, y.get("plots/standoff_error_m")),
                series_view("Height error (m)", ["plots/height_error_m"], w, span),
            ],
        ),
        series_view("Clearance (m)", ["plots/clearance_m"], w, span, y.get("plots/clearance_m")),
        _stack(
            "Flight",
            [
                series_view("Airspeed (m/s)", ["plots/airspeed_mps"], w, span),
                series_view("Bank (°)", ["plots/bank_deg"], w, span),
                series_view("Course error (°)", ["plots/course_error_deg"], w, span),
            ],
        ),
    )
    planner = _tabs(
        series_view("IFDS ρ0", ["plots/rho0"], w, span),
        series_view("IFDS σ0", ["plots/sigma0"], w, span),
        series_view("IFDS θ (°)", ["plots/theta_deg"], w, span),
        series_view("Planner (ms)", ["plots/planner_ms"], w, span),
        series_view("Turn guard", ["plots/turn_guard"], w, span),
        series_view("Guard margin (m)", ["plots/guard_margin_m"], w, span, y.get("plots/guard_margin_m")),
    )
    events = None
    if "events" in w:
        events = rrb.TextLogView(
            origin="events",
            name="Events",
            columns=rrb.TextLogColumns(timeline_columns=[TIMELINE], text_log_columns=["LogLevel", "Body"]),
        )
    right = [(c, s) for c, s in ((main, 3.0), (planner, 2.0), (events, 1.5)) if c is not None]
    parts = [_tabs(follow, overview, name="3-D")]
    if right:
        parts.append(rrb.Vertical(*[c for c, _ in right], row_shares=[s for _, s in right]))
    return rrb.Blueprint(
        rrb.Horizontal(*parts, column_shares=[3, 2][: len(parts)]),
        rrb.BlueprintPanel(state="collapsed"),
        rrb.SelectionPanel(state="collapsed"),
        rrb.TimePanel(state="collapsed", timeline=TIMELINE),
    )
