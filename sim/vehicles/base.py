"""The contract between the simulation loop and a vehicle model (point-mass or JSBSim).

A vehicle advances in fixed ticks of ``1 / rate_hz`` seconds.  The loop hands it the latest
guidance with :meth:`Vehicle.command` (at the planner rate) and calls :meth:`Vehicle.step`
once per tick; the vehicle flies that guidance (the point-mass directly, a JSBSim aircraft
through its autopilot) until the next command.  A vehicle that leaves controlled flight raises
:class:`VehicleDiverged` from ``step``; the loop ends the run with that termination.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import Enum
from typing import Protocol, runtime_checkable

from flowtrack.planner.types import Guidance, UavState, Vec3
from flowtrack.sim.run.results import Termination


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


# Divergence criteria (shared by all aircraft; the stall figures are per aircraft).
DEPARTURE_BANK_RAD = math.radians(80.0)
DEPARTURE_PITCH_RAD = math.radians(60.0)
DEPARTURE_PERSIST_S = 1.0  # a gust may flick the attitude past the limit for an instant
STALL_ALPHA_PERSIST_S = 1.0
STALL_SPEED_FRACTION = 0.7  # airspeed this far below the stall speed is a stall at once
ALPHA_PROTECTION_MARGIN_RAD = math.radians(8.0)  # the autopilot's alpha limiter acts this far below the stall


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


# The fast paths a vehicle may offer the loop (flowtrack.sim.run.loop checks for them once per
# run).  Each gives the same history, bit for bit, as state() and step() tick by tick.
@runtime_checkable
class BatchedVehicle(Vehicle, Protocol):
    """A vehicle that steps many ticks in one call (the point-mass model: one kernel call)."""

    def advance(self, n: int, k0: int, pos, vel, airspeed, course, climb, att) -> tuple[bool, bool]:
        """Write the state of ticks k0..k0+n-1 into rows k0.. of the loop's history columns (pos,
        vel, att (N, 3); airspeed, course, climb (N,)), stepping after each but the last under
        the current guidance; returns the (turn, altitude) saturation flags after the first step."""


@runtime_checkable
class StateRecorder(Vehicle, Protocol):
    """A vehicle stepped tick by tick that writes its state into the history columns itself,
    without building a UavState (the JSBSim model)."""

    def record_state(self, m: int, pos, vel, airspeed, course, climb, att) -> None:
        """Write :meth:`Vehicle.state` into row ``m`` of the history columns."""
