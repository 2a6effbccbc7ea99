"""The oracle's independent check: replay its controls at the vehicle tick and test the path.

Nothing here trusts the solver.  :func:`replay` integrates the controls (held per interval)
from the start state with the point-mass vehicle's own step (sim/vehicles/pointmass.py:
mid-step heading, ground velocity = air velocity + wind) at ``uav.rate_hz``.  :func:`check_path`
then looks only at the resulting positions: turn rate and climb angle of the air velocity
between ticks, airspeed, the altitude band, and the exact clearance of sim/world/clearance.py
against every obstacle's true shape where and when it exists.  A path that fails any test is
not a bound.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from flowtrack.planner.types import GRAVITY_MPS2, UavLimits
from flowtrack.sim.run.histories import obstacle_tracks
from flowtrack.sim.run.results import ObstacleTrack, PlannerHistory, VehicleHistory
from flowtrack.sim.world.truth import ObstacleTruth, TargetTruth

# Tolerances of the replay checks (stated in docs/method.md).
TURN_RATE_TOL_RAD_S = 1e-6
CLIMB_TOL_RAD = 1e-6
ALTITUDE_TOL_M = 1e-6
AIRSPEED_TOL_MPS = 1e-6
CLEARANCE_TOL_M = 1e-3


@dataclass(frozen=True, slots=True)
class PathCheck:
    """Result of :func:`check_path`: the worst value of each test and what failed."""

    max_turn_rate_rad_s: float
    max_climb_rad: float
    max_dive_rad: float
    min_altitude_m: float
    max_altitude_m: float
    max_airspeed_error_mps: float
    min_margin_clearance_m: float  # min over obstacles of clearance − safety margin (inf without)
    failures: tuple[str, ...]

    @property
    def passed(self) -> bool:
        return not self.failures


def replay(
    start_state: np.ndarray,
    controls: np.ndarray,
    ticks_per_interval: int,
    rate_hz: int,
    n_ticks: int,
    speed_mps: float,
    wind_mps,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Positions (n_ticks, 3), heading, heading rate and climb angle (n_ticks,) of the controls.

    ``controls`` (N, 2) holds (heading rate, flight-path angle) per interval of
    ``ticks_per_interval`` ticks; the last tick's rate and climb repeat the previous one's.
    """
    dt = 1.0 / rate_hz
    steps = n_ticks - 1
    interval = np.minimum(np.arange(steps) // ticks_per_interval, len(controls) - 1)
    r = controls[interval, 0]
    g = controls[interval, 1]
    psi = start_state[3] + np.concatenate([[0.0], np.cumsum(r * dt)])
    mid = psi[:-1] + 0.5 * r * dt
    step_len = speed_mps * dt
    w = np.asarray(wind_mps, float)
    d = np.column_stack(
        [
            step_len * np.cos(g) * np.cos(mid) + w[0] * dt,
            step_len * np.cos(g) * np.sin(mid) + w[1] * dt,
            step_len * np.sin(g) + w[2] * dt,
        ]
    )
    pos = np.asarray(start_state[:3], float) + np.vstack([np.zeros(3), np.cumsum(d, axis=0)])
    return pos, psi, np.append(r, r[-1] if steps else 0.0), np.append(g, g[-1] if steps else 0.0)


def check_path(
    position_m: np.ndarray,
    rate_hz: int,
    limits: UavLimits,
    wind_mps,
    tracks: tuple[ObstacleTrack, ...],
    safety_margin_m: float,
) -> PathCheck:
    """Test a path sampled at the vehicle tick against the point-mass limits and the clearance.

    Turn rate and climb are those of the air velocity (ground step / dt − wind) between ticks,
    so the test needs no heading or control from whoever made the path.
    """
    dt = 1.0 / rate_hz
    air = np.diff(position_m, axis=0) / dt - np.asarray(wind_mps, float)
    speed = np.linalg.norm(air, axis=1)
    heading = np.unwrap(np.arctan2(air[:, 1], air[:, 0]))
    climb = np.arcsin(np.clip(air[:, 2] / np.maximum(speed, 1e-12), -1.0, 1.0))
    turn = np.abs(np.diff(heading)) / dt if heading.size > 1 else np.zeros(1)
    margins = [float(np.min(t.clearance_m[t.present])) - safety_margin_m for t in tracks if np.any(t.present)]
    chk = dict(
        max_turn_rate_rad_s=float(turn.max(initial=0.0)),
        max_climb_rad=float(climb.max(initial=-math.inf)),
        max_dive_rad=float(-climb.min(initial=math.inf)),
        min_altitude_m=float(position_m[:, 2].min()),
        max_altitude_m=float(position_m[:, 2].max()),
        max_airspeed_error_mps=float(np.abs(speed - limits.speed_mps).max(initial=0.0)),
        min_margin_clearance_m=min(margins, default=math.inf),
    )
    failures = []
    if chk["max_turn_rate_rad_s"] > limits.max_turn_rate_rad_s + TURN_RATE_TOL_RAD_S:
        failures.append(f"turn rate {chk['max_turn_rate_rad_s']:.6f} rad/s > {limits.max_turn_rate_rad_s:.6f}")
    if chk["max_climb_rad"] > limits.max_climb_rad + CLIMB_TOL_RAD:
        failures.append(f"climb {chk['max_climb_rad']:.6f} rad > {limits.max_climb_rad:.6f}")
    if chk["max_dive_rad"] > limits.max_dive_rad + CLIMB_TOL_RAD:
        failures.append(f"dive {chk['max_dive_rad']:.6f} rad > {limits.max_dive_rad:.6f}")
    if chk["min_altitude_m"] < limits.min_altitude_m - ALTITUDE_TOL_M:
        failures.append(f"altitude {chk['min_altitude_m']:.3f} m < {limits.min_altitude_m:g}")
    if chk["max_altitude_m"] > limits.max_altitude_m + ALTITUDE_TOL_M:
        failures.append(f"altitude {chk['max_altitude_m']:.3f} m > {limits.max_altitude_m:g}")
    if chk["max_airspeed_error_mps"] > AIRSPEED_TOL_MPS * max(1.0, limits.speed_mps):
        failures.append(f"airspeed off V0 by {chk['max_airspeed_error_mps']:.2e} m/s")
    for t in tracks:
        if np.any(t.present):
            worst = float(np.min(t.clearance_m[t.present]))
            if worst < safety_margin_m - CLEARANCE_TOL_M:
                failures.append(f"clearance to {t.name} {worst:.3f} m < safety margin {safety_margin_m:g} m")
    return PathCheck(**chk, failures=tuple(failures))


def histories(
    position_m: np.ndarray,
    heading_rad: np.ndarray,
    rate_rad_s: np.ndarray,
    climb_rad: np.ndarray,
    rate_hz: int,
    speed_mps: float,
    wind_mps,
    target: TargetTruth,
    obstacles: list[ObstacleTruth],
):
    """VehicleHistory, an empty PlannerHistory and the exact obstacle tracks of a replayed path."""
    n = len(position_m)
    t = np.arange(n) / rate_hz
    w = np.asarray(wind_mps, float)
    cg = np.cos(climb_rad)
    vel = (
        np.column_stack(
            [speed_mps * cg * np.cos(heading_rad), speed_mps * cg * np.sin(heading_rad), speed_mps * np.sin(climb_rad)]
        )
        + w
    )
    course = np.arctan2(vel[:, 1], vel[:, 0])
    ground_climb = np.arctan2(vel[:, 2], np.hypot(vel[:, 0], vel[:, 1]))
    roll = -np.arctan(speed_mps * rate_rad_s / GRAVITY_MPS2)
    yaw = (heading_rad + np.pi) % (2 * np.pi) - np.pi
    states = [target.state(float(x)) for x in t]
    tpos = np.array([s[0] for s in states])
    tvel = np.array([s[1] for s in states])
    # The oracle knows the truth: its "estimate" is the true target.
    vehicle = VehicleHistory(
        t,
        position_m,
        vel,
        np.full(n, speed_mps),
        course,
        ground_climb,
        np.column_stack([roll, climb_rad, yaw]),
        tpos,
        tvel,
        tpos.copy(),
    )
    names = tuple(o.spec.name for o in obstacles)
    planner = PlannerHistory(
        np.zeros(0),
        np.zeros((0, 3)),
        np.zeros(0),
        np.zeros(0),
        np.zeros(0),
        np.zeros((0, 3)),
        np.zeros((0, 3, 3)),
        np.zeros(0),
        np.zeros(0, int),
        np.zeros((0, len(names), 3)),
        names,
        [],
        [],
        np.zeros(0, int),
    )
    events: list = []
    tracks, collisions = obstacle_tracks(obstacles, vehicle, events)
    return vehicle, planner, tracks, collisions, events
