"""The histories a run assembles after its flight: the planner's record of each cycle (guidance,
estimate, coefficients, planned paths) and each obstacle's exact clearance track (with the
collisions it counts)."""

from __future__ import annotations

import numpy as np

from flowtrack.planner.types import Guidance
from flowtrack.sim.run.results import (
    Event,
    EventKind,
    ObstacleTrack,
    PlannerHistory,
    VehicleHistory,
)
from flowtrack.sim.scenario.spec import POINT_MASS, POINT_MASS_DEFAULTS, Scenario  # noqa: F401 (re-exported)
from flowtrack.sim.world.clearance import count_entries, signed_distance
from flowtrack.sim.world.truth import ObstacleTruth


def planner_history(rows: list[tuple[float, Guidance, float]], names: tuple[str, ...]) -> PlannerHistory:
    n = len(rows)
    coeffs = np.full((n, len(names), 3), np.nan)
    index = {name: i for i, name in enumerate(names)}
    est = np.full((n, 3), np.nan)
    cov = np.full((n, 3, 3), np.nan)
    horizon = np.zeros(n, int)
    escape = np.zeros(n, int)
    guard = np.full((n, 2), np.nan)
    paths, predicted = [], []
    for r, (_, g, _) in enumerate(rows):
        d = g.diagnostics
        if d is None:
            paths.append(np.zeros((0, 3)))
            predicted.append(np.zeros((0, 3)))
            continue
        est[r] = d.target_position_m
        cov[r] = d.target_position_cov_m2
        horizon[r] = d.horizon_steps
        escape[r] = d.escape_turn
        guard[r] = (d.guard_flow_margin_m, d.guard_margin_m)
        for c in d.coefficients:
            coeffs[r, index[c.name]] = (c.rho0, c.sigma0, c.theta_rad)
        paths.append(d.planned_path_m)
        predicted.append(d.predicted_target_m)
    return PlannerHistory(
        time_s=np.array([r[0] for r in rows]),
        guidance_velocity_mps=np.array([r[1].velocity_mps for r in rows]).reshape(n, 3),
        course_cmd_rad=np.array([r[1].course_rad for r in rows]),
        climb_cmd_rad=np.array([r[1].climb_rad for r in rows]),
        course_rate_cmd_rad_s=np.array([r[1].course_rate_rad_s for r in rows]),
        target_estimate_m=est,
        target_cov_m2=cov,
        planner_ms=np.array([r[2] for r in rows]),
        horizon_steps=horizon,
        coefficients=coeffs,
        obstacle_names=names,
        planned_paths_m=paths,
        predicted_target_m=predicted,
        escape_turn=escape,
        guard_flow_margin_m=guard[:, 0],
        guard_margin_m=guard[:, 1],
    )


def obstacle_tracks(
    obstacles: list[ObstacleTruth], vehicle: VehicleHistory, events: list[Event]
) -> tuple[tuple[ObstacleTrack, ...], int]:
    """Exact clearance of the whole trajectory to every true surface (vectorised, after the run)."""
    t = vehicle.time_s
    tracks = []
    collisions = 0
    for o in obstacles:
        anchors = o.anchors(t)
        present = o.presence(t)
        if o.fixed and present.all():
            # Never moves, always there (a town's buildings): the frame at t = 0 is the world's
            # (x − 0.0 is x) and no tick is masked, the same bits as below without its copies.
            clearance = signed_distance(o.spec.geometry, vehicle.uav_position_m)
            entries = count_entries(clearance, present)
        else:
            # Distance is shape-relative: move the points into the obstacle's frame at t = 0.
            rel = vehicle.uav_position_m - (anchors - np.asarray(o.spec.geometry.anchor_m))
            clearance = np.full(t.shape, np.nan)
            if present.any():
                clearance[present] = signed_distance(o.spec.geometry, rel[present])
            entries = count_entries(np.where(present, clearance, np.inf), present)
        if entries:
            inside = np.flatnonzero(present & (clearance < 0))
            events.append(Event(float(t[inside[0]]), EventKind.COLLISION, f"entered {o.spec.name} ({entries}x)"))
        collisions += entries
        tracks.append(ObstacleTrack(o.spec.name, o.spec.geometry, o.spec.moving, anchors, present, clearance))
    return tuple(tracks), collisions
