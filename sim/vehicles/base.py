"""The contract between the simulation loop and a vehicle model (point-mass or JSBSim).

A vehicle advances in fixed ticks of ``1 / rate_hz`` seconds.  The loop hands it the latest
guidance with :meth:`Vehicle.command` (at the planner rate) and calls :meth:`Vehicle.step`
once per tick; the vehicle flies that guidance (the point-mass directly, a JSBSim aircraft
through its autopilot) until the next command.  A vehicle that leaves controlled flight raises
:class:`VehicleDiverged` from ``step``; the loop ends the run with that termination.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import Enum
from typing import Protocol

from flowtrack.planner.types import Guidance, UavState, Vec3

from flowtrack.sim.results import Termination


@dataclass(frozen=True, slots=True)
class InitialCondition:
    """Where and how a vehicle starts (ENU; course in the ENU convention of flowtrack.planner.types)."""

    position_m: Vec3
    course_rad: float
    speed_mps: float


class Turbulence(Enum):
    NONE = "none"
    LIGHT = "light"
    MODERATE = "moderate"
    SEVERE = "severe"


@dataclass(frozen=True, slots=True)
class Environment:
    """Air around the vehicle: steady wind (velocity of the air, ENU) and turbulence level."""

    wind_mps: Vec3 = (0.0, 0.0, 0.0)
    turbulence: Turbulence = Turbulence.NONE


class Limit(Enum):
    """A limit a vehicle can be held at (reported by :meth:`Vehicle.saturated_limits`)."""

    TURN = "turn"
    ALTITUDE = "altitude"
    THROTTLE = "throttle"


class VehicleDiverged(Exception):
    """The vehicle left controlled flight (NaN state, stall, departure, ground impact)."""

    def __init__(self, termination: Termination, message: str):
        super().__init__(message)
        self.termination = termination
        self.message = message


class Vehicle(Protocol):
    rate_hz: int

    def state(self) -> UavState:
        """Current state in SI/ENU."""

    def command(self, guidance: Guidance) -> None:
        """Set the guidance to follow until the next command."""

    def step(self) -> None:
        """Advance one tick; may raise VehicleDiverged."""

    def saturated_limits(self) -> tuple[Limit, ...]:
        """The limits the vehicle is held at now, in :class:`Limit` order (empty when none)."""
