"""Results of a run: termination, metrics and histories (objects, not string-keyed dicts), and
the check every command makes of the folder it will write them into."""

from __future__ import annotations

import math
import os
from dataclasses import dataclass
from enum import Enum
from pathlib import Path

import numpy as np

from flowtrack.planner.types import ObstacleGeometry


class OutputError(Exception):
    """An output path that cannot be used or written; the message is meant for the user."""

    def __init__(self, message: str):
        message = " ".join(str(message).splitlines())
        super().__init__(message)
        self.message = message


def check_output_dir(path: Path, option: str = "--out") -> Path:
    """Refuse an output folder that cannot be one: the filesystem root, an existing file, or a
    path below a file.  Nothing is created here."""
    resolved = Path(os.path.abspath(path))
    if resolved == Path(resolved.anchor):
        raise OutputError(f"{option} {path}: refusing to write into the filesystem root")
    if resolved.exists() and not resolved.is_dir():
        raise OutputError(f"{option} {path}: is an existing file, not a folder")
    for parent in resolved.parents:
        if parent.exists():
            if not parent.is_dir():
                raise OutputError(f"{option} {path}: {parent} is a file, not a folder")
            break
    return path


class Termination(Enum):
    COMPLETED = "completed"
    DIVERGED_NAN = "diverged-nan"
    STALL = "stall"
    DEPARTURE = "departure"
    GROUND_IMPACT = "ground-impact"
    ERROR = "error"
    #: The planner raised, or returned guidance that cannot be flown (flowtrack.planner.interface.guidance_problem).
    PLANNER_ERROR = "planner-error"
    #: Its caller ended the run (flowtrack.sim.run.loop.StopFlight: a Gymnasium episode that terminated).
    STOPPED = "stopped"


@dataclass(frozen=True, slots=True, eq=False)
class VehicleHistory:
    """Samples at every vehicle tick.  Arrays have shape (N,) or (N, 3) (ENU, SI).

    ``target_estimate_m`` holds the planner's latest target estimate at each tick.
    ``attitude_rad`` columns are (roll, pitch, yaw) with yaw in the ENU convention.
    """

    time_s: np.ndarray
    uav_position_m: np.ndarray
    uav_velocity_mps: np.ndarray
    airspeed_mps: np.ndarray
    course_rad: np.ndarray
    climb_rad: np.ndarray
    attitude_rad: np.ndarray
    target_position_m: np.ndarray
    target_velocity_mps: np.ndarray
    target_estimate_m: np.ndarray


@dataclass(frozen=True, slots=True, eq=False)
class PlannerHistory:
    """One row per planning cycle.

    ``coefficients`` has shape (N, K, 3): (ρ0, σ0, θ) per obstacle in ``obstacle_names`` order
    (NaN where an obstacle was not active).  ``planned_paths_m`` and ``predicted_target_m`` are
    lists of (M_i, 3) arrays, one per cycle.  ``escape_turn`` (N,) int: the turn guard's
    decision (+1 left, -1 right, 0 none; flowtrack.planner.avoidance.guard);
    ``guard_flow_margin_m``, ``guard_margin_m`` (N,) its look-ahead margins of the flow and of the
    chosen manoeuvre (m; +inf with nothing in reach, NaN without a guard or a planner record).
    """

    time_s: np.ndarray
    guidance_velocity_mps: np.ndarray
    course_cmd_rad: np.ndarray
    climb_cmd_rad: np.ndarray
    course_rate_cmd_rad_s: np.ndarray
    target_estimate_m: np.ndarray
    target_cov_m2: np.ndarray
    planner_ms: np.ndarray
    horizon_steps: np.ndarray
    coefficients: np.ndarray
    obstacle_names: tuple[str, ...]
    planned_paths_m: list
    predicted_target_m: list
    escape_turn: np.ndarray | None = None
    guard_flow_margin_m: np.ndarray | None = None
    guard_margin_m: np.ndarray | None = None


@dataclass(frozen=True, slots=True, eq=False)
class ObstacleTrack:
    """Ground truth of one obstacle over the run, sampled at the vehicle ticks.

    ``anchor_m`` (N, 3): the true anchor (see flowtrack.planner.types.ObstacleGeometry) at each tick;
    ``present`` (N,) bool: whether the obstacle exists (pop-ups exist from ``appear_s`` to
    ``disappear_s``); ``clearance_m`` (N,): signed distance from the UAV to the true surface
    (negative inside, NaN while absent).
    """

    name: str
    geometry: ObstacleGeometry
    moving: bool
    anchor_m: np.ndarray
    present: np.ndarray
    clearance_m: np.ndarray


class EventKind(Enum):
    """What happened at an :class:`Event` (the value is the tag shown in recordings)."""

    POPUP_APPEARS = "popup-appears"
    POPUP_DISAPPEARS = "popup-disappears"
    COLLISION = "collision"
    SATURATION = "saturation"
    TURN_GUARD = "turn-guard"
    TERMINATION = "termination"


@dataclass(frozen=True, slots=True)
class Event:
    time_s: float
    kind: EventKind
    message: str


@dataclass(frozen=True, slots=True)
class Metrics:
    """The contract's "metrics every run reports" (names are part of the contract)."""

    collisions: int
    min_clearance_m: float | None
    min_clearance_by_obstacle_m: dict[str, float]
    standoff_error_rms_m: float | None
    standoff_error_max_m: float | None
    height_error_rms_m: float | None
    settle_time_s: float | None
    path_length_m: float
    target_estimate_rmse_m: float | None
    planner_ms_mean: float
    planner_ms_max: float
    sim_time_s: float
    wall_time_s: float
    real_time_factor: float
    #: Standoff error RMS over the ticks from ``settle_time_s`` on (None when the run never settled).
    #: Last and with a default, so a Metrics built by name without it stays valid.
    standoff_error_rms_settled_m: float | None = None

    def as_dict(self) -> dict:
        return {name: getattr(self, name) for name in self.__slots__}

    def non_finite(self) -> tuple[str, ...]:
        """The flight metrics that have a value that is not a finite number (NaN or ±inf).

        The clock metrics (``wall_time_s``, ``real_time_factor``, planner times) are not flight
        metrics: a run that took no measurable time has an infinite real-time factor.
        """
        out = [
            name
            for name in _FLIGHT_METRICS
            if getattr(self, name) is not None and not math.isfinite(getattr(self, name))
        ]
        out += [
            f"min_clearance_by_obstacle_m[{k}]"
            for k, v in self.min_clearance_by_obstacle_m.items()
            if not math.isfinite(v)
        ]
        return tuple(out)


#: The metrics that describe the flight (see :meth:`Metrics.non_finite`).
_FLIGHT_METRICS = (
    "collisions",
    "min_clearance_m",
    "standoff_error_rms_m",
    "standoff_error_max_m",
    "height_error_rms_m",
    "settle_time_s",
    "standoff_error_rms_settled_m",
    "path_length_m",
    "target_estimate_rmse_m",
    "sim_time_s",
)


@dataclass(frozen=True, slots=True)
class ExpectationResult:
    """One ``[expect]`` bound and whether the run met it."""

    key: str
    bound: float
    value: float | None
    passed: bool

    def describe(self) -> str:
        op = ">=" if self.key.startswith("min_") else "<="
        shown = "null" if self.value is None else f"{self.value:.4g}"
        verdict = "ok" if self.passed else "FAILED"
        return f"{self.key}: {shown} (bound {op} {self.bound:g}) {verdict}"


@dataclass(frozen=True, slots=True, eq=False)
class RunResult:
    scenario_name: str
    model: str
    seed: int
    termination: Termination
    termination_message: str
    metrics: Metrics
    expectations: tuple[ExpectationResult, ...]
    vehicle: VehicleHistory
    planner: PlannerHistory
    obstacles: tuple[ObstacleTrack, ...] = ()
    events: tuple[Event, ...] = ()

    @property
    def passed(self) -> bool:
        """Completed, every ``[expect]`` bound met, and every flight metric a finite number: a
        NaN or infinite metric is no evidence that the run went well."""
        return (
            self.termination is Termination.COMPLETED
            and all(e.passed for e in self.expectations)
            and not self.metrics.non_finite()
        )
