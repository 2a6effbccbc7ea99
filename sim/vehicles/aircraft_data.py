"""Per-aircraft autopilot gains and flight envelope, read from ``aircraft/<name>/autopilot.toml``.

Every JSBSim aircraft the project flies (its own, such as ``aerosonde``, and stock ones, such
as ``c172p``) has one such file.  Angles are written in degrees in the file (people edit it)
and held in radians here.  Gains act on SI/radian errors and produce normalised surface
commands (elevator > 0 nose down, aileron > 0 roll right, rudder > 0 nose left, throttle in
[0, 1]); see :mod:`flowtrack.sim.vehicles.autopilot`.
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

from flowtrack.sim.paths import AIRCRAFT_DIR



class AircraftDataError(ValueError):
    """An autopilot.toml is missing, unreadable, or lacks a key (the message names file and key)."""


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
    return AIRCRAFT_DIR / model / "autopilot.toml"


def _get(table: dict, key: str, where: str, source: Path):
    if key not in table:
        raise AircraftDataError(f"{source}: missing key '{where}{key}'")
    value = table[key]
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise AircraftDataError(f"{source}: key '{where}{key}' must be a number, got {value!r}")
    return float(value)


def _table(doc: dict, name: str, source: Path) -> dict:
    table = doc.get(name)
    if not isinstance(table, dict):
        raise AircraftDataError(f"{source}: missing table [{name}]")
    return table


def _pid(doc: dict, name: str, source: Path) -> PidGains:
    t = _table(doc, name, source)
    kp = _get(t, "kp", f"{name}.", source)
    ki = _get(t, "ki", f"{name}.", source) if "ki" in t else 0.0
    kd = _get(t, "kd", f"{name}.", source) if "kd" in t else 0.0
    return PidGains(kp, ki, kd)


def parse_aircraft_data(name: str, text: str, source: Path) -> AircraftData:
    """Parse the text of an autopilot.toml (``source`` is only used in error messages)."""
    try:
        doc = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise AircraftDataError(f"{source}: not valid TOML: {exc}") from exc
    env = _table(doc, "envelope", source)
    e = lambda key: _get(env, key, "envelope.", source)  # noqa: E731
    envelope = Envelope(
        cruise_speed_mps=e("cruise_speed_mps"),
        min_speed_mps=e("min_speed_mps"),
        max_speed_mps=e("max_speed_mps"),
        stall_speed_mps=e("stall_speed_mps"),
        stall_alpha_rad=math.radians(e("stall_alpha_deg")),
        max_bank_rad=math.radians(e("max_bank_deg")),
        max_pitch_rad=math.radians(e("max_pitch_deg")),
        max_climb_rad=math.radians(e("max_climb_deg")),
        max_dive_rad=math.radians(e("max_dive_deg")),
        min_altitude_m=e("min_altitude_m"),
        max_altitude_m=e("max_altitude_m"),
    )
    if not envelope.stall_speed_mps < envelope.min_speed_mps <= envelope.cruise_speed_mps <= envelope.max_speed_mps:
        raise AircraftDataError(
            f"{source}: [envelope] needs stall_speed_mps < min_speed_mps <= cruise_speed_mps <= max_speed_mps"
        )
    yd = _table(doc, "yaw_damper", source)
    loops = _table(doc, "loops", source)
    divisor = _get(loops, "outer_divisor", "loops.", source)
    if divisor < 1 or divisor != int(divisor):
        raise AircraftDataError(f"{source}: key 'loops.outer_divisor' must be an integer >= 1, got {divisor:g}")
    gains = AutopilotGains(
        airspeed_from_throttle=_pid(doc, "airspeed_from_throttle", source),
        pitch_from_flight_path=_pid(doc, "pitch_from_flight_path", source),
        elevator_from_pitch=_pid(doc, "elevator_from_pitch", source),
        roll_from_course=_pid(doc, "roll_from_course", source),
        aileron_from_roll=_pid(doc, "aileron_from_roll", source),
        rudder_from_sideslip=_pid(doc, "rudder_from_sideslip", source),
        yaw_damper_gain=_get(yd, "gain", "yaw_damper.", source),
        yaw_damper_tau_s=_get(yd, "tau_s", "yaw_damper.", source),
        outer_divisor=int(divisor),
    )
    return AircraftData(name, source, envelope, gains)


@lru_cache(maxsize=None)
def load_aircraft_data(model: str) -> AircraftData:
    """The autopilot data of ``model`` from ``aircraft/<model>/autopilot.toml``.

    Raises
    ------
    AircraftDataError
        If the file does not exist, is not TOML, or lacks a table or key (the message names both).
    """
    source = autopilot_file(model)
    if not source.is_file():
        raise AircraftDataError(
            f"no autopilot data for aircraft '{model}': expected {source} "
            f"(every JSBSim model flown needs gains and an envelope there)"
        )
    return parse_aircraft_data(model, source.read_text(), source)
