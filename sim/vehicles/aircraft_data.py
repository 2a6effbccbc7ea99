"""Per-aircraft autopilot gains and flight envelope, read from ``aircraft/<name>/autopilot.toml``.

Every JSBSim aircraft the project flies (its own, such as ``aerosonde``, and stock ones, such
as ``c172p``) has one such file.  Angles are written in degrees in the file (people edit it)
and held in radians here.  Gains act on SI/radian errors and produce normalised surface
commands (elevator > 0 nose down, aileron > 0 roll right, rudder > 0 nose left, throttle in
[0, 1]); see :mod:`flowtrack.sim.vehicles.autopilot`.

The file is validated like a scenario (:mod:`flowtrack.sim.scenario.tomltable`): an unknown table or key
is an error with the closest known name (a typo such as ``kI`` would otherwise be a gain of 0),
and so is a missing key, a wrong type, a value out of range or an envelope out of order
(stall < min <= cruise <= max speed).  Every gain is a finite number >= 0 (the autopilot
applies each loop's sign), ``loops.outer_divisor`` an integer >= 1.
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

from flowtrack.planner.types import UavLimits
from flowtrack.sim.scenario.paths import AIRCRAFT_DIR, find_aircraft_file
from flowtrack.sim.scenario.tomltable import TomlTable


class AircraftDataError(ValueError):
    """An autopilot.toml is missing, unreadable or invalid; the one-line message names file and key."""

    def __init__(self, message: str):
        super().__init__(message)
        self.message = message


@dataclass(frozen=True, slots=True)
class PidGains:
    """Gains of one loop: output = kp·e + ki·∫e dt − kd·(measured rate)."""

    kp: float
    ki: float = 0.0
    kd: float = 0.0


@dataclass(frozen=True, slots=True)
class Envelope:
    """Flight envelope of one aircraft (speeds m/s true airspeed, angles rad, heights m)."""

    cruise_speed_mps: float
    min_speed_mps: float
    max_speed_mps: float
    stall_speed_mps: float
    stall_alpha_rad: float
    max_bank_rad: float
    max_pitch_rad: float
    max_climb_rad: float
    max_dive_rad: float
    min_altitude_m: float
    max_altitude_m: float


@dataclass(frozen=True, slots=True)
class AutopilotGains:
    """Gains of the successive-loop-closure autopilot (loop names as in :mod:`flowtrack.sim.vehicles.autopilot`).

    ``outer_divisor``: the outer loops (course, flight path, airspeed) run every
    ``outer_divisor``-th autopilot tick; ``yaw_damper_tau_s`` is the wash-out time constant.
    """

    airspeed_from_throttle: PidGains
    pitch_from_flight_path: PidGains
    elevator_from_pitch: PidGains
    roll_from_course: PidGains
    aileron_from_roll: PidGains
    rudder_from_sideslip: PidGains
    yaw_damper_gain: float
    yaw_damper_tau_s: float
    outer_divisor: int


@dataclass(frozen=True, slots=True)
class AircraftData:
    name: str
    source: Path
    envelope: Envelope
    gains: AutopilotGains


def autopilot_file(model: str) -> Path:
    return find_aircraft_file(model, "autopilot.toml", AIRCRAFT_DIR) or AIRCRAFT_DIR / model / "autopilot.toml"


class _Table(TomlTable):
    """One table of an autopilot.toml being validated (its errors are :class:`AircraftDataError`)."""

    error = AircraftDataError


#: The six loops of :class:`AutopilotGains`, each a ``[<name>]`` table of kp (required), ki, kd.
PID_LOOPS = (
    "airspeed_from_throttle",
    "pitch_from_flight_path",
    "elevator_from_pitch",
    "roll_from_course",
    "aileron_from_roll",
    "rudder_from_sideslip",
)


def _pid(top: _Table, name: str) -> PidGains:
    # The autopilot applies each loop's sign itself (see the module docstring), so gains are >= 0.
    t = top.table(name, required=True)
    t.allow("kp", "ki", "kd")
    gains = PidGains(
        kp=t.number("kp", required=True, ge=0.0),
        ki=t.number("ki", default=0.0, ge=0.0),
        kd=t.number("kd", default=0.0, ge=0.0),
    )
    t.done()
    return gains


def _angle_deg(t: _Table, name: str) -> float:
    return math.radians(t.number(name, required=True, gt=0.0, lt=90.0))


ENVELOPE_KEYS = (
    "cruise_speed_mps",
    "min_speed_mps",
    "max_speed_mps",
    "stall_speed_mps",
    "stall_alpha_deg",
    "max_bank_deg",
    "max_pitch_deg",
    "max_climb_deg",
    "max_dive_deg",
    "min_altitude_m",
    "max_altitude_m",
)


def _envelope(t: _Table) -> Envelope:
    t.allow(*ENVELOPE_KEYS)
    speed = lambda name: t.number(name, required=True, gt=0.0)
    env = Envelope(
        cruise_speed_mps=speed("cruise_speed_mps"),
        min_speed_mps=speed("min_speed_mps"),
        max_speed_mps=speed("max_speed_mps"),
        stall_speed_mps=speed("stall_speed_mps"),
        stall_alpha_rad=_angle_deg(t, "stall_alpha_deg"),
        max_bank_rad=_angle_deg(t, "max_bank_deg"),
        max_pitch_rad=_angle_deg(t, "max_pitch_deg"),
        max_climb_rad=_angle_deg(t, "max_climb_deg"),
        max_dive_rad=_angle_deg(t, "max_dive_deg"),
        min_altitude_m=t.number("min_altitude_m", required=True, ge=0.0),
        max_altitude_m=t.number("max_altitude_m", required=True),
    )
    # stall < min <= cruise <= max: each pair reported on the key that breaks it.
    for key, value, rule, bound_key, bound in (
        ("min_speed_mps", env.min_speed_mps, ">", "stall_speed_mps", env.stall_speed_mps),
        ("cruise_speed_mps", env.cruise_speed_mps, ">=", "min_speed_mps", env.min_speed_mps),
        ("max_speed_mps", env.max_speed_mps, ">=", "cruise_speed_mps", env.cruise_speed_mps),
        ("max_altitude_m", env.max_altitude_m, ">", "min_altitude_m", env.min_altitude_m),
    ):
        if not (value > bound if rule == ">" else value >= bound):
            t.fail(t.key(key), f"must be {rule} {bound_key} ({bound:g}), got {value:g}")
    t.done()
    return env


def parse_aircraft_data(name: str, text: str, source: Path) -> AircraftData:
    """Parse and validate the text of an autopilot.toml (``source`` is only used in error messages).

    Raises
    ------
    AircraftDataError
        One line ``<source>: <dotted.key>: <problem>`` for invalid TOML, an unknown table or key
        (with the closest known name), a missing key, a wrong type or a value out of range.
    """
    try:
        doc = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise AircraftDataError(f"{source}: not valid TOML: {exc}") from None
    top = _Table(source, "", doc)
    top.allow("envelope", "loops", *PID_LOOPS, "yaw_damper")
    envelope = _envelope(top.table("envelope", required=True))
    loops = top.table("loops", required=True)
    loops.allow("outer_divisor")
    outer_divisor = loops.integer("outer_divisor", required=True, ge=1)
    loops.done()
    pids = {loop: _pid(top, loop) for loop in PID_LOOPS}
    yd = top.table("yaw_damper", required=True)
    yd.allow("gain", "tau_s")
    yaw_damper_gain = yd.number("gain", required=True, ge=0.0)
    yaw_damper_tau_s = yd.number("tau_s", required=True, gt=0.0)
    yd.done()
    top.done()
    gains = AutopilotGains(
        **pids, yaw_damper_gain=yaw_damper_gain, yaw_damper_tau_s=yaw_damper_tau_s, outer_divisor=outer_divisor
    )
    return AircraftData(name, source, envelope, gains)


def read_aircraft_data(name: str, source: Path) -> AircraftData:
    """Read and validate the autopilot.toml at ``source`` (``name`` is the aircraft's).

    Raises
    ------
    AircraftDataError
        One line naming ``source``: it does not exist, cannot be read, is not UTF-8, or is invalid
        (see :func:`parse_aircraft_data`).
    """
    try:
        text = source.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise AircraftDataError(
            f"no autopilot data for aircraft '{name}': expected {source} "
            f"(every JSBSim model flown needs gains and an envelope there)"
        ) from None
    except OSError as exc:
        raise AircraftDataError(f"{source}: cannot read: {exc.strerror}") from None
    except UnicodeDecodeError as exc:
        raise AircraftDataError(f"{source}: not UTF-8 text: {exc.reason} at byte {exc.start}") from None
    return parse_aircraft_data(name, text, source)


@lru_cache(maxsize=None)
def load_aircraft_data(model: str) -> AircraftData:
    """The autopilot data of ``model`` from ``aircraft/<model>/autopilot.toml``.

    Raises
    ------
    AircraftDataError
        If the file does not exist or is invalid (one line naming the file and the key).
    """
    return read_aircraft_data(model, autopilot_file(model))


def aircraft_limits(model: str, speed_mps: float | None = None) -> UavLimits:
    """Default planner limits of ``model`` from ``aircraft/<model>/autopilot.toml``.

    ``speed_mps`` (true airspeed) defaults to the aircraft's cruise speed.
    """
    env = load_aircraft_data(model).envelope
    return UavLimits(
        speed_mps=env.cruise_speed_mps if speed_mps is None else float(speed_mps),
        max_bank_rad=env.max_bank_rad,
        max_climb_rad=env.max_climb_rad,
        max_dive_rad=env.max_dive_rad,
        min_altitude_m=env.min_altitude_m,
        max_altitude_m=env.max_altitude_m,
    )
