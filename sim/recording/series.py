"""The time series of a recording: the plots' scalars, their bound lines, their opening y ranges
and the event log."""

from __future__ import annotations

import numpy as np
import rerun as rr

from flowtrack.planner.avoidance.guard import GRAZE_FRACTION
from flowtrack.sim.recording import layout
from flowtrack.sim.recording.layout import merge_events
from flowtrack.sim.recording.stream import Writer

# The drawings are part of this module's interface (tests and callers use recording.obstacle_archetype).
from flowtrack.sim.run.results import EventKind, RunResult, Termination
from flowtrack.sim.scenario.spec import Expectations

CLEARANCE_VIEW_MIN_M = 200.0  # the clearance plot opens showing at least 0 … this


_EVENT_LEVELS = {
    EventKind.COLLISION: rr.TextLogLevel.ERROR,
    EventKind.SATURATION: rr.TextLogLevel.WARN,
    EventKind.TURN_GUARD: rr.TextLogLevel.WARN,
    EventKind.POPUP_APPEARS: rr.TextLogLevel.INFO,
    EventKind.POPUP_DISAPPEARS: rr.TextLogLevel.INFO,
}


def write_series(w: Writer, result: RunResult, t_all, idx, standoff_radius_m, standoff_height_m) -> float | None:
    """Write the plots; returns the smallest logged nearest-obstacle clearance (None if none)."""
    veh, plan = result.vehicle, result.planner
    t = t_all[idx]
    uav_p = np.asarray(veh.uav_position_m, dtype=float)[idx]
    tgt_p = np.asarray(veh.target_position_m, dtype=float)[idx]
    horiz = np.hypot(uav_p[:, 0] - tgt_p[:, 0], uav_p[:, 1] - tgt_p[:, 1])
    w.scalars("plots/standoff_error_m", t, horiz - standoff_radius_m, "standoff error (m)", layout.STANDOFF_COLOR)
    w.scalars(
        "plots/height_error_m",
        t,
        (uav_p[:, 2] - tgt_p[:, 2]) - standoff_height_m,
        "height error (m)",
        layout.HEIGHT_COLOR,
    )
    w.scalars(
        "plots/airspeed_mps", t, np.asarray(veh.airspeed_mps, dtype=float)[idx], "airspeed (m/s)", layout.AIRSPEED_COLOR
    )
    w.scalars(
        "plots/bank_deg",
        t,
        np.degrees(np.asarray(veh.attitude_rad, dtype=float)[idx, 0]),
        "bank (°)",
        layout.BANK_COLOR,
    )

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
        w.scalars("plots/clearance_m/nearest", t, bin_min(nearest, idx), "nearest (m)", layout.NEAREST_COLOR, 5.0)
        for o, row in zip(result.obstacles, clear):
            w.scalars(f"plots/clearance_m/{o.name}", t, bin_min(row, idx), f"{o.name} (m)", color_of[o.name])

    coeff = np.asarray(plan.coefficients, dtype=float)
    if tp.size and coeff.ndim == 3:
        for j, name in enumerate(plan.obstacle_names):
            color = color_of.get(name, layout.obstacle_color(j))
            w.scalars(f"plots/rho0/{name}", tp, coeff[:, j, 0], f"ρ0 {name}", color)
            w.scalars(f"plots/sigma0/{name}", tp, coeff[:, j, 1], f"σ0 {name}", color)
            w.scalars(f"plots/theta_deg/{name}", tp, np.degrees(coeff[:, j, 2]), f"θ {name} (°)", color)
    w.scalars("plots/planner_ms", tp, np.asarray(plan.planner_ms, dtype=float), "planner (ms)", layout.PLANNER_MS_COLOR)
    if tp.size and plan.escape_turn is not None and np.any(plan.escape_turn):
        w.scalars(
            "plots/turn_guard",
            tp,
            np.asarray(plan.escape_turn, dtype=float),
            "escape turn (+1 left, −1 right)",
            layout.TURN_GUARD_COLOR,
        )
    if tp.size and plan.guard_flow_margin_m is not None and plan.guard_margin_m is not None:
        # The guard's look-ahead margins to the inflated surrogates (finite only with an obstacle
        # in reach): below the graze-tolerance line (write_bounds) the flow does not count as clear.
        w.scalars("plots/guard_margin_m/flow", tp, plan.guard_flow_margin_m, "flow (m)", layout.GUARD_FLOW_COLOR)
        w.scalars(
            "plots/guard_margin_m/chosen", tp, plan.guard_margin_m, "flown manoeuvre (m)", layout.TURN_GUARD_COLOR
        )
    if result.obstacles and idx.size and np.isfinite(nearest).any():
        return float(np.nanmin(nearest))
    return None


def initial_y_ranges(
    standoff_radius_m: float, safety_margin_m: float | None, expect: Expectations | None, nearest_min_m: float | None
) -> dict[str, tuple[float, float]]:
    """Value ranges the clearance and standoff plots open with: near the bounds, where the run is
    judged, rather than the kilometre-wide approach (the viewer zooms out on request)."""
    limits = [b for b in (safety_margin_m, expect and expect.min_clearance_m) if b]
    top = max([CLEARANCE_VIEW_MIN_M] + [4.0 * b for b in limits])
    low = min(0.0, nearest_min_m if nearest_min_m is not None else 0.0)
    ranges = {"plots/clearance_m": (low - 0.05 * top, top)}
    standoff = [b for b in (expect and expect.standoff_error_rms_m, expect and expect.standoff_error_max_m) if b]
    half = max([standoff_radius_m] + [2.0 * b for b in standoff])
    ranges["plots/standoff_error_m"] = (-half, half)
    if safety_margin_m:
        ranges["plots/guard_margin_m"] = (-2.0 * safety_margin_m, 4.0 * safety_margin_m)
    return ranges


def write_bounds(w: Writer, t: np.ndarray, safety_margin_m: float | None, expect: Expectations | None) -> None:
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
            line(
                "plots/clearance_m/bounds/safety_margin",
                safety_margin_m,
                f"safety margin {safety_margin_m:g} m",
                layout.MARGIN_COLOR,
            )
        if expect is not None and expect.min_clearance_m is not None:
            line(
                "plots/clearance_m/bounds/expect_min",
                expect.min_clearance_m,
                f"[expect] min {expect.min_clearance_m:g} m",
                layout.BOUND_COLOR,
            )
    if "plots/guard_margin_m/flow" in w.rows and safety_margin_m:
        graze = GRAZE_FRACTION * safety_margin_m
        line("plots/guard_margin_m/bounds/graze", -graze, f"graze tolerance −{graze:g} m", layout.MARGIN_COLOR)
    if expect is None:
        return
    scored_from = max(float(t[0]), expect.settle_s or 0.0)
    for plot, key, label in (
        ("standoff_error_m", "standoff_error_max_m", "max"),
        ("standoff_error_m", "standoff_error_rms_m", "rms"),
        ("height_error_m", "height_error_rms_m", "rms"),
    ):
        bound = getattr(expect, key)
        if bound is None or f"plots/{plot}" not in w.rows:
            continue
        for sign, side in ((1.0, "hi"), (-1.0, "lo")):
            line(
                f"plots/{plot}/bounds/{label}_{side}",
                sign * bound,
                f"[expect] {label} ±{bound:g} m",
                layout.BOUND_COLOR if label == "rms" else layout.MARGIN_COLOR,
                scored_from,
            )


def write_events(w: Writer, result: RunResult) -> None:
    events = merge_events(result.events)
    if not events:
        return
    levels = []
    for e in events:
        level = _EVENT_LEVELS.get(e.kind, rr.TextLogLevel.INFO)
        if e.kind is EventKind.TERMINATION and result.termination is not Termination.COMPLETED:
            level = rr.TextLogLevel.ERROR
        levels.append(level)
    w.columns(
        "events",
        np.array([e.time_s for e in events]),
        rr.TextLog.columns(text=[e.text() for e in events], level=levels),
    )


def bin_min(values: np.ndarray, starts: np.ndarray) -> np.ndarray:
    """NaN-ignoring minimum of ``values`` over the bins that begin at ``starts``."""
    if starts.size == 0:
        return np.zeros(0)
    return np.fmin.reduceat(values, starts)
