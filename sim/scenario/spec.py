"""The frozen types of a scenario, apart from how a file is read (:mod:`.loader`).

World truth, the loop and the metrics depend on these types only; only the loader knows the
TOML schema.
"""

from __future__ import annotations

import json
import re
from dataclasses import dataclass, field
from enum import Enum
from pathlib import Path
from typing import Any, Mapping

from flowtrack.planner.config import PlannerConfig
from flowtrack.planner.config_keys import MAX_LENGTH_M, MAX_RATE_HZ, MIN_LENGTH_M, MIN_RATE_HZ
from flowtrack.planner.types import KnownObstacle, ObstacleGeometry, Vec3, course_from_compass_deg
from flowtrack.sim.vehicles.base import Environment, Turbulence

FORMAT_VERSION = 1
POINT_MASS = "point-mass"
DEFAULT_VEHICLE_RATE_HZ = 120

# Documented ranges of the loader (docs/scenario-format.md, "Limits").  They are physical limits
# of a scenario the simulator can fly honestly, not tuning advice: a value outside them used to
# stall the loader, exhaust memory or overflow inside the planner.  The [planner] keys' ranges
# are their metadata's (flowtrack.planner.config); the lengths and rates below are the same.
MAX_VEHICLE_RATE_HZ = MAX_RATE_HZ
MIN_SUB_RATE_HZ = MIN_RATE_HZ  # planner and sensor rates (one cycle every 1000 s at most)
MAX_COORDINATE_M = 1e6  # every position component
MIN_SIZE_M, MAX_SIZE_M = MIN_LENGTH_M, MAX_LENGTH_M  # every length: sizes, standoff, ranges, margins
MIN_UAV_SPEED_MPS, MAX_SPEED_MPS = 1.0, 200.0
MAX_ACCEL_MPS2 = 100.0
MAX_TURN_RATE_DEG_S = 360.0
MIN_ANGLE_LIMIT_DEG, MAX_ANGLE_LIMIT_DEG = 1.0, 80.0  # bank, climb and dive limits
MIN_EXPONENT, MAX_EXPONENT = 0.5, 20.0
MAX_NOISE_M = 1e3
MAX_WIND_MPS = 100.0  # length of the wind vector
MAX_TIME_S = 1e7  # appear_s, disappear_s, leg durations
#: Estimated memory of one run (per-tick histories, planner rows, look-ahead buffers): a run
#: above this is refused before it starts (flowtrack.sim.scenario.run_size.run_memory_bytes).
MAX_RUN_MEMORY_BYTES = 4 * 1024**3
#: Scenario and obstacle names: one safe path component, also a safe CSV header and entity path.
NAME_RULE = "use 1 to 64 letters, digits, '_', '-', '.' or '+', starting with a letter, digit or '_'"

# Limits of the point-mass model where the scenario gives none.
POINT_MASS_DEFAULTS = {
    "max_bank_deg": 30.0,
    "max_climb_deg": 15.0,
    "max_dive_deg": 15.0,
    "min_altitude_m": 20.0,
    "max_altitude_m": 3000.0,
}


_CONTROL = re.compile(r"[\x00-\x1f\x7f]")


def one_line(text: str) -> str:
    """``text`` with every control character escaped (``\\n``, ``\\x1b``): a value quoted from a
    file or an override can never break an error message over lines."""
    return _CONTROL.sub(lambda m: json.dumps(m.group())[1:-1], str(text))


class ScenarioError(Exception):
    """A user mistake in a scenario file or an override; the message is meant for the user (one line)."""

    def __init__(self, message: str):
        message = one_line(message)
        super().__init__(message)
        self.message = message


class TargetMotion(Enum):
    WAYPOINTS = "waypoints"
    LEGS = "legs"


@dataclass(frozen=True, slots=True)
class UavSpec:
    model: str
    position_m: Vec3
    heading_deg: float
    speed_mps: float
    rate_hz: int = DEFAULT_VEHICLE_RATE_HZ
    max_bank_deg: float | None = None
    max_climb_deg: float | None = None
    max_dive_deg: float | None = None
    min_altitude_m: float | None = None
    max_altitude_m: float | None = None

    @property
    def course_rad(self) -> float:
        return course_from_compass_deg(self.heading_deg)


@dataclass(frozen=True, slots=True)
class TargetLeg:
    duration_s: float
    turn_rate_rad_s: float = 0.0
    accel_mps2: float = 0.0
    velocity_mps: Vec3 | None = None


@dataclass(frozen=True, slots=True)
class TargetSpec:
    motion: TargetMotion
    position_m: Vec3
    waypoints_m: tuple[Vec3, ...] = ()
    speed_mps: float = 0.0
    loop: bool = False
    velocity_mps: Vec3 = (0.0, 0.0, 0.0)
    legs: tuple[TargetLeg, ...] = ()


@dataclass(frozen=True, slots=True)
class SensorSpec:
    rate_hz: float = 5.0
    position_noise_m: float = 5.0


@dataclass(frozen=True, slots=True)
class ObstacleSpec:
    name: str
    geometry: ObstacleGeometry
    velocity_mps: Vec3 | None = None
    waypoints_m: tuple[Vec3, ...] = ()
    speed_mps: float = 0.0
    loop: bool = False
    appear_s: float | None = None
    disappear_s: float | None = None

    @property
    def moving(self) -> bool:
        return self.velocity_mps is not None or bool(self.waypoints_m)

    def known(self) -> KnownObstacle:
        """What the planner is told: the shape, whether it moves, when it exists (not its motion)."""
        return KnownObstacle(self.name, self.geometry, self.moving, self.appear_s, self.disappear_s)


@dataclass(frozen=True, slots=True)
class Expectations:
    collisions: int | None = None
    min_clearance_m: float | None = None
    settle_s: float | None = None
    standoff_error_rms_m: float | None = None
    standoff_error_max_m: float | None = None
    height_error_rms_m: float | None = None

    def merged(self, other: "Expectations") -> "Expectations":
        """These bounds with every bound that ``other`` sets taking precedence."""
        values = {k: getattr(self, k) for k in self.__slots__}
        values.update({k: getattr(other, k) for k in other.__slots__ if getattr(other, k) is not None})
        return Expectations(**values)


@dataclass(frozen=True, slots=True)
class Scenario:
    path: Path
    name: str
    description: str
    duration_s: float
    seed: int
    uav: UavSpec
    target: TargetSpec
    sensor: SensorSpec
    obstacles: tuple[ObstacleSpec, ...]
    planner: PlannerConfig
    environment: Environment
    turbulence: Turbulence
    expect_base: Expectations
    expect_by_model: Mapping[str, Expectations] = field(default_factory=dict)
    #: The ``[planner] kind`` (flowtrack.planner.registry) and its own keys' settings (its
    #: ``Options``; None for a kind that declares none).
    planner_kind: str = "lgvf-ifds"
    planner_options: Any = None

    @property
    def settle_warning(self) -> str | None:
        """Why the tracking metrics will be empty: the run ends at or before ``[expect] settle_s``."""
        settle = self.expect.settle_s
        if settle is not None and self.duration_s <= settle:
            return (
                f"{self.path}: duration_s {self.duration_s:g} s <= [expect] settle_s {settle:g} s: "
                f"the standoff and height metrics will have no settled samples"
            )
        return None

    @property
    def expect(self) -> Expectations:
        """The bounds for the model this scenario flies (``[expect.<model>]`` overrides ``[expect]``)."""
        extra = self.expect_by_model.get(self.uav.model)
        return self.expect_base if extra is None else self.expect_base.merged(extra)
