"""Scenario files: the one module that knows the TOML schema (format 1, docs/scenario-format.md).

:func:`load_scenario` reads a file, applies command-line overrides to the raw table, validates
every key and returns a frozen :class:`Scenario`.  Every user mistake raises
:class:`ScenarioError` whose message names the file, the key path and what is wrong.
"""

from __future__ import annotations

import json
import math
import re
import tomllib
from pathlib import Path
from typing import Any, Mapping

from flowtrack.planner.config import BLOCKS, PLANNER_KEYS, KeyField, PlannerConfig
from flowtrack.planner.interface import DEFAULT_KIND
from flowtrack.planner.registry import PlannerKindError, resolve as resolve_planner
from flowtrack.planner.types import (
    KnownObstacle,
    ObstacleGeometry,
    Shape,
    UavLimits,
    course_from_compass_deg,
)

from flowtrack.sim.overrides import apply_override
from flowtrack.sim.run_size import guard_steps, run_memory_bytes, size_text as _size
from flowtrack.sim.paths import PROJECT_ROOT
from flowtrack.sim import scenario_types as L
from flowtrack.sim.scenario_types import (
    DEFAULT_VEHICLE_RATE_HZ,
    FORMAT_VERSION,
    POINT_MASS,
    POINT_MASS_DEFAULTS,
    Expectations,
    ObstacleSpec,
    Scenario,
    ScenarioError,
    SensorSpec,
    TargetLeg,
    TargetMotion,
    TargetSpec,
    UavSpec,
)
from flowtrack.sim.tomltable import TomlTable, closest
from flowtrack.sim.vehicles.aircraft_data import AircraftDataError, autopilot_file, load_aircraft_data
from flowtrack.sim.vehicles.base import Environment, Turbulence

# ----------------------------------------------------------------------------------------------
# Reading and validating


class _Table(TomlTable):
    """One scenario table being validated (its errors are :class:`ScenarioError`)."""

    error = ScenarioError


#: A scenario or obstacle name: one path component (never "", "." or ".."), no separator, no
#: character a CSV header, a shell or a recording entity path would have to quote.
NAME_PATTERN = re.compile(r"[A-Za-z0-9_][A-Za-z0-9_.+-]{0,63}")


def _divides(base_hz: int, rate_hz: float) -> bool:
    ratio = base_hz / rate_hz
    if not math.isfinite(ratio):
        return False
    return abs(ratio - round(ratio)) < 1e-9 and round(ratio) >= 1


def _rates_that_divide(base_hz: int) -> str:
    """The divisors of ``base_hz``, ascending (pairs up to its square root: fast for any rate)."""
    small, large = [], []
    d = 1
    while d * d <= base_hz:
        if base_hz % d == 0:
            small.append(d)
            if d * d != base_hz:
                large.append(base_hz // d)
        d += 1
    return ", ".join(str(x) for x in small + large[::-1])


def uav_limits(uav: UavSpec) -> UavLimits:
    """The flight envelope: the scenario's limits, else the model's own defaults."""
    if uav.model == POINT_MASS:
        d = POINT_MASS_DEFAULTS
        base = UavLimits(uav.speed_mps, math.radians(d["max_bank_deg"]), math.radians(d["max_climb_deg"]),
                         math.radians(d["max_dive_deg"]), d["min_altitude_m"], d["max_altitude_m"])
    else:
        env = load_aircraft_data(uav.model).envelope
        base = UavLimits(uav.speed_mps, env.max_bank_rad, env.max_climb_rad, env.max_dive_rad,
                         env.min_altitude_m, env.max_altitude_m)

    def pick(value, default):
        return default if value is None else value

    return UavLimits(
        speed_mps=uav.speed_mps,
        max_bank_rad=pick(uav.max_bank_deg and math.radians(uav.max_bank_deg), base.max_bank_rad),
        max_climb_rad=pick(uav.max_climb_deg and math.radians(uav.max_climb_deg), base.max_climb_rad),
        max_dive_rad=pick(uav.max_dive_deg and math.radians(uav.max_dive_deg), base.max_dive_rad),
        min_altitude_m=pick(uav.min_altitude_m, base.min_altitude_m),
        max_altitude_m=pick(uav.max_altitude_m, base.max_altitude_m),
    )


def model_exists(name: str) -> bool:
    """A JSBSim aircraft of that name exists in the project's aircraft/ or the stock set."""
    from flowtrack.sim.vehicles.jsbsim_fdm import known_model  # the JSBSim adapter owns where JSBSim looks

    return known_model(name)


def _check_model(t: _Table, key_path: str, model: str) -> None:
    # A model name becomes a folder and file name (aircraft/<name>/<name>.xml): one safe path
    # component, checked before the file system is asked about it.
    t.check_identifier(key_path, model, NAME_PATTERN, "a model is \"point-mass\" or an aircraft name: "
                       + L.NAME_RULE)
    if model != POINT_MASS and not model_exists(model):
        t.fail(key_path, f'unknown model "{model}": not "{POINT_MASS}", not in '
               f"{PROJECT_ROOT / 'aircraft'}, and not a stock JSBSim aircraft")


def _check_flyable(t: _Table, key_path: str, model: str) -> None:
    """A JSBSim model flies only with its autopilot data: refuse it here, before any run starts."""
    if model == POINT_MASS:
        return
    source = autopilot_file(model)
    if not source.is_file():
        t.fail(key_path, f'JSBSim model "{model}" has no autopilot data: expected {source} '
               f"(gains and an envelope; see docs/aircraft.md)")
    try:
        load_aircraft_data(model)
    except AircraftDataError as exc:  # its message names the aircraft file and key at fault
        raise ScenarioError(str(exc)) from None


def _uav(t: _Table) -> UavSpec:
    model = t.string("model", required=True)
    _check_model(t, t.key("model"), model)
    _check_flyable(t, t.key("model"), model)
    angle = dict(ge=L.MIN_ANGLE_LIMIT_DEG, le=L.MAX_ANGLE_LIMIT_DEG)
    spec = UavSpec(
        model=model,
        position_m=t.vec3("position_m", required=True, limit=L.MAX_COORDINATE_M),
        heading_deg=t.number("heading_deg", required=True, ge=-360.0, le=360.0),
        speed_mps=t.number("speed_mps", required=True, ge=L.MIN_UAV_SPEED_MPS, le=L.MAX_SPEED_MPS),
        rate_hz=t.integer("rate_hz", default=DEFAULT_VEHICLE_RATE_HZ, ge=1, le=L.MAX_VEHICLE_RATE_HZ),
        max_bank_deg=t.number("max_bank_deg", **angle),
        max_climb_deg=t.number("max_climb_deg", **angle),
        max_dive_deg=t.number("max_dive_deg", **angle),
        min_altitude_m=t.number("min_altitude_m", ge=-L.MAX_COORDINATE_M, le=L.MAX_COORDINATE_M),
        max_altitude_m=t.number("max_altitude_m", ge=-L.MAX_COORDINATE_M, le=L.MAX_COORDINATE_M),
    )
    if spec.min_altitude_m is not None and spec.max_altitude_m is not None \
            and spec.min_altitude_m >= spec.max_altitude_m:
        t.fail(t.key("max_altitude_m"), f"must be > min_altitude_m ({spec.min_altitude_m:g}), "
               f"got {spec.max_altitude_m:g}")
    t.done()
    # The band the UAV flies is the file's limits completed by the model's defaults: a minimum
    # above the default maximum (or the reverse) would be silently flown as the default band.
    limits = uav_limits(spec)
    if not limits.min_altitude_m < limits.max_altitude_m:
        which = "max_altitude_m" if spec.max_altitude_m is not None else "min_altitude_m"
        lo = "" if spec.min_altitude_m is not None else f" ({model}'s default)"
        hi = "" if spec.max_altitude_m is not None else f" ({model}'s default)"
        t.fail(t.key(which), f"the altitude band is empty: min_altitude_m {limits.min_altitude_m:g}{lo} "
               f"must be < max_altitude_m {limits.max_altitude_m:g}{hi}")
    return spec


_SPEED = dict(gt=0.0, le=L.MAX_SPEED_MPS)


def _velocity(t: _Table, name: str, *, required: bool = False):
    """A velocity vector no faster than :data:`MAX_SPEED_MPS`."""
    v = t.vec3(name, required=required, limit=L.MAX_SPEED_MPS)
    if v is not None and math.hypot(*v) > L.MAX_SPEED_MPS:
        t.fail(t.key(name), f"speed {math.hypot(*v):g} m/s is above the limit {L.MAX_SPEED_MPS:g} m/s")
    return v


def _target(t: _Table) -> TargetSpec:
    position = t.vec3("position_m", required=True, limit=L.MAX_COORDINATE_M)
    has_waypoints = t.has("waypoints_m")
    has_velocity = t.has("velocity_mps")
    if has_waypoints and has_velocity:
        t.fail(t.key("velocity_mps"), "give either waypoints_m (with speed_mps) or velocity_mps "
               "(with optional legs), not both")
    if not has_waypoints and not has_velocity:
        t.fail(t.key("velocity_mps"), "required key is missing (a target needs either waypoints_m "
               "with speed_mps, or velocity_mps)")
    if has_waypoints:
        waypoints = t.vec3_list("waypoints_m", required=True, limit=L.MAX_COORDINATE_M)
        speed = t.number("speed_mps", required=True, **_SPEED)
        loop = t.boolean("loop", default=False)
        if t.has("legs"):
            t.fail(t.key("legs"), "legs belong to the velocity_mps form, not to waypoints_m")
        t.done()
        return TargetSpec(TargetMotion.WAYPOINTS, position, waypoints, speed, loop)
    velocity = _velocity(t, "velocity_mps", required=True)
    for k in ("speed_mps", "loop"):
        if t.has(k):
            t.fail(t.key(k), "belongs to the waypoints_m form, not to velocity_mps")
    legs = []
    speed = math.hypot(*velocity)
    for leg in t.tables("legs"):
        legs.append(TargetLeg(
            duration_s=leg.number("duration_s", required=True, gt=0.0, le=L.MAX_TIME_S),
            turn_rate_rad_s=math.radians(leg.number("turn_rate_deg_s", default=0.0, ge=-L.MAX_TURN_RATE_DEG_S,
                                                    le=L.MAX_TURN_RATE_DEG_S)),
            accel_mps2=leg.number("accel_mps2", default=0.0, ge=-L.MAX_ACCEL_MPS2, le=L.MAX_ACCEL_MPS2),
            velocity_mps=_velocity(leg, "velocity_mps"),
        ))
        leg.done()
        # The speed at the end of the leg (a braking target stops, it does not reverse).
        if legs[-1].velocity_mps is not None:
            speed = math.hypot(*legs[-1].velocity_mps)
        speed = max(0.0, speed + legs[-1].accel_mps2 * legs[-1].duration_s)
        if speed > L.MAX_SPEED_MPS:
            leg.fail(leg.key("accel_mps2"), f"the target reaches {speed:g} m/s by the end of this leg, "
                     f"above the limit {L.MAX_SPEED_MPS:g} m/s")
    t.done()
    return TargetSpec(TargetMotion.LEGS, position, velocity_mps=velocity, legs=tuple(legs))


_SHAPE_KEYS: dict[Shape, tuple[str, ...]] = {
    Shape.SPHERE: ("center_m", "radius_m"),
    Shape.ELLIPSOID: ("center_m", "semi_axes_m"),
    Shape.CYLINDER: ("base_m", "radius_m", "height_m"),
    Shape.CONE: ("base_m", "radius_m", "height_m"),
    Shape.BOX: ("base_m", "size_m", "yaw_deg"),
    Shape.SUPERELLIPSOID: ("center_m", "semi_axes_m", "exponents"),
}
_ALL_SHAPE_KEYS = {k for keys in _SHAPE_KEYS.values() for k in keys}


def _sizes(t: _Table, name: str):
    """Three lengths, each in [MIN_SIZE_M, MAX_SIZE_M] (a sliver of 1e-310 m divides by zero)."""
    v = t.vec3(name, required=True, positive=True, limit=L.MAX_SIZE_M)
    for i, x in enumerate(v):
        if x < L.MIN_SIZE_M:
            t.fail(f"{t.key(name)}[{i}]", f"must be >= {L.MIN_SIZE_M:g}, got {x:g}")
    return v


def _obstacle(t: _Table) -> ObstacleSpec:
    name = t.identifier("name", NAME_PATTERN, L.NAME_RULE, required=True)
    shape = t.choice("shape", Shape, required=True)
    for k in t.raw:  # file order: the message must not depend on set iteration order
        if k in _ALL_SHAPE_KEYS and k not in _SHAPE_KEYS[shape]:
            t.fail(t.key(k), f'not a key of shape "{shape.value}" (it takes {", ".join(_SHAPE_KEYS[shape])})')
    if shape in (Shape.SPHERE, Shape.ELLIPSOID, Shape.SUPERELLIPSOID):
        anchor = t.vec3("center_m", required=True, limit=L.MAX_COORDINATE_M)
    else:
        anchor = t.vec3("base_m", required=True, limit=L.MAX_COORDINATE_M)
    size = dict(ge=L.MIN_SIZE_M, le=L.MAX_SIZE_M)
    geometry_args: dict[str, Any] = {}
    if shape in (Shape.SPHERE, Shape.CYLINDER, Shape.CONE):
        geometry_args["radius_m"] = t.number("radius_m", required=True, **size)
    if shape in (Shape.CYLINDER, Shape.CONE):
        geometry_args["height_m"] = t.number("height_m", required=True, **size)
    if shape in (Shape.ELLIPSOID, Shape.SUPERELLIPSOID):
        geometry_args["semi_axes_m"] = _sizes(t, "semi_axes_m")
    if shape is Shape.SUPERELLIPSOID:
        exps = t.vec3("exponents", required=True, positive=True)
        for i, e in enumerate(exps):
            if e < L.MIN_EXPONENT:
                t.fail(f"{t.key('exponents')}[{i}]", f"must be >= {L.MIN_EXPONENT:g} (a convex-enough surface), got {e:g}")
            if e > L.MAX_EXPONENT:
                t.fail(f"{t.key('exponents')}[{i}]", f"must be <= {L.MAX_EXPONENT:g} (already a box to "
                       f"the eye; larger overflows the surface function), got {e:g}")
        geometry_args["exponents"] = exps
    if shape is Shape.BOX:
        geometry_args["size_m"] = _sizes(t, "size_m")
        geometry_args["yaw_rad"] = math.radians(t.number("yaw_deg", default=0.0, ge=-360.0, le=360.0))
    geometry = ObstacleGeometry(shape, anchor, **geometry_args)

    velocity = _velocity(t, "velocity_mps")
    waypoints = t.vec3_list("waypoints_m", limit=L.MAX_COORDINATE_M)
    if velocity is not None and waypoints:
        t.fail(t.key("waypoints_m"), "give either velocity_mps or waypoints_m (with speed_mps), not both")
    speed = 0.0
    loop = False
    if waypoints:
        speed = t.number("speed_mps", required=True, **_SPEED)
        loop = t.boolean("loop", default=False)
    else:
        for k in ("speed_mps", "loop"):
            if t.has(k):
                t.fail(t.key(k), "only goes with waypoints_m")
    appear = t.number("appear_s", ge=0.0, le=L.MAX_TIME_S)
    disappear = t.number("disappear_s", ge=0.0, le=L.MAX_TIME_S)
    if disappear is not None and appear is not None and disappear <= appear:
        t.fail(t.key("disappear_s"), f"must be > appear_s ({appear:g}), got {disappear:g}")
    t.done()
    return ObstacleSpec(name, geometry, velocity, waypoints, speed, loop, appear, disappear)


def _planner_key(t: _Table, name: str, kf: KeyField) -> Any:
    """One ``[planner]`` key, read and checked as its metadata says (its default if absent)."""
    k, default = kf.key, kf.toml_default()
    if k.kind == "number":
        return t.number(name, required=k.required, default=default, gt=k.gt, ge=k.ge, lt=k.lt, le=k.le)
    if k.kind == "integer":
        return t.integer(name, required=k.required, default=default, ge=k.ge, le=k.le)
    if k.kind == "boolean":
        return t.boolean(name, default=default)
    return t.choice(name, k.choices, default=default, required=k.required)


def _refuse_blocks(t: _Table) -> None:
    """``[planner.optimiser]`` or ``--set planner.avoidance.rho0``: the configuration's blocks are
    the code's grouping; the ``[planner]`` keys stay flat.  Names the flat key to write instead."""
    for block in BLOCKS:
        sub = t.raw.get(block)
        if isinstance(sub, dict):
            inner = t.child(t.key(block), sub)
            name = next(iter(sub), None)
            flat = next((k for k, kf in PLANNER_KEYS.items() if kf.block == block and kf.field == name), None)
            hint = f"write planner.{flat}" if flat else "write its keys flat in [planner]"
            t.fail(inner.key(name) if name is not None else t.key(block),
                   f"the [planner] keys are flat ({block} is a block of the code, not of the file): {hint}")


def _planner(t: _Table, sensor: SensorSpec) -> tuple[PlannerConfig, str, Any]:
    """The ``[planner]`` table: ``kind`` (flowtrack.planner.registry), every key of flowtrack's
    planner settings from its metadata (flowtrack.planner.config.PLANNER_KEYS) and the kind's own
    keys from its ``Options``' metadata.  Returns (config, kind, options)."""
    _refuse_blocks(t)
    kind = t.string("kind", default=DEFAULT_KIND)
    try:
        resolved = resolve_planner(kind)
    except PlannerKindError as exc:
        t.fail(t.key("kind"), exc.message)
    own = resolved.keys
    values = {name: _planner_key(t, name, kf) for name, kf in {**PLANNER_KEYS, **own}.items()}
    for name, kf in {**PLANNER_KEYS, **own}.items():
        low = kf.key.at_least
        if low is not None and values[name] < values[low]:
            t.fail(t.key(name), f"must be >= {low} ({values[low]}), got {values[name]}")
    unknown = [k for k in t.raw if k not in t.used]
    if unknown and not isinstance(t.raw[unknown[0]], dict) and closest(unknown[0], list(t.used)) is None:
        declared = ", ".join(own) if own else "none"
        t.fail(t.key(unknown[0]), f'not a key of planner kind "{kind}" (its own keys: {declared}; '
               "and flowtrack's [planner] keys, docs/scenario-format.md)")
    t.done()
    config = PlannerConfig.from_keys({k: values[k] for k in PLANNER_KEYS}, fix_noise_m=sensor.position_noise_m)
    return config, kind, resolved.options({k: values[k] for k in own})


_EXPECT_KEYS = ("collisions", "min_clearance_m", "settle_s", "standoff_error_rms_m",
                "standoff_error_max_m", "height_error_rms_m")


def _expectations(t: _Table, allow_models: bool) -> tuple[Expectations, dict[str, Expectations]]:
    exp = Expectations(
        collisions=t.integer("collisions", ge=0),
        min_clearance_m=t.number("min_clearance_m"),
        settle_s=t.number("settle_s", ge=0.0),
        standoff_error_rms_m=t.number("standoff_error_rms_m", ge=0.0),
        standoff_error_max_m=t.number("standoff_error_max_m", ge=0.0),
        height_error_rms_m=t.number("height_error_rms_m", ge=0.0),
    )
    by_model: dict[str, Expectations] = {}
    for key, value in t.raw.items():
        if key in _EXPECT_KEYS:
            continue
        if allow_models and isinstance(value, dict):
            # A misspelt model would be a table of bounds that silently never applies.
            _check_model(t, t.key(key), key)
            t.used.add(key)
            sub, _ = _expectations(_Table(t.file, t.key(key), value), allow_models=False)
            by_model[key] = sub
    t.done()
    return exp, by_model


def _environment(t: _Table | None) -> tuple[Environment, Turbulence]:
    if t is None:
        return Environment(), Turbulence.NONE
    wind = t.vec3("wind_mps", default=(0.0, 0.0, 0.0), limit=L.MAX_WIND_MPS)
    if math.hypot(*wind) > L.MAX_WIND_MPS:
        t.fail(t.key("wind_mps"), f"wind speed {math.hypot(*wind):g} m/s is above the limit {L.MAX_WIND_MPS:g} m/s")
    turbulence = t.choice("turbulence", Turbulence, default=Turbulence.NONE)
    t.done()
    return Environment(wind, turbulence), turbulence


def parse_scenario(raw: dict, file: Path) -> Scenario:
    """Validate a raw TOML table (already overridden) into a :class:`Scenario`."""
    top = _Table(file, "", raw)
    version = top.integer("format", required=True)
    if version != FORMAT_VERSION:
        top.fail("format", f"unsupported format {version}; this flowtrack reads format {FORMAT_VERSION}")
    name = top.identifier("name", NAME_PATTERN, L.NAME_RULE)
    if name is None:
        name = file.stem
        if not NAME_PATTERN.fullmatch(name):
            top.fail("name", f"the file name gives the scenario name {json.dumps(name)}, which is not "
                     f"allowed: {L.NAME_RULE}; set name = \"...\" in the file")
    description = top.string("description", default="")
    duration = top.number("duration_s", required=True, gt=0.0)
    seed = top.integer("seed", default=0, ge=0)
    uav = _uav(top.table("uav", required=True))
    target = _target(top.table("target", required=True))
    sensor_t = top.table("sensor")
    if sensor_t is None:
        sensor = SensorSpec()
    else:
        sensor = SensorSpec(sensor_t.number("rate_hz", default=5.0, ge=L.MIN_SUB_RATE_HZ, le=L.MAX_VEHICLE_RATE_HZ),
                            sensor_t.number("position_noise_m", default=5.0, ge=0.0, le=L.MAX_NOISE_M))
        sensor_t.done()
    obstacles = tuple(_obstacle(o) for o in top.tables("obstacles"))
    seen: dict[str, int] = {}
    for i, o in enumerate(obstacles):
        if o.name in seen:
            top.fail(f"obstacles[{i}].name", f'"{o.name}" is already the name of obstacles[{seen[o.name]}]')
        seen[o.name] = i
    planner, planner_kind, planner_options = _planner(top.table("planner", required=True), sensor)
    environment, turbulence = _environment(top.table("environment"))
    expect_t = top.table("expect")
    expect, by_model = (Expectations(), {}) if expect_t is None else _expectations(expect_t, True)
    top.done()

    for key, rate in (("planner.rate_hz", planner.tracking.rate_hz), ("sensor.rate_hz", sensor.rate_hz)):
        if not _divides(uav.rate_hz, rate):
            top.fail(key, f"{rate:g} Hz does not divide the vehicle rate {uav.rate_hz} Hz "
                     f"(uav.rate_hz); use one of {_rates_that_divide(uav.rate_hz)}")
    limits = uav_limits(uav)
    need = run_memory_bytes(duration, uav.rate_hz, planner.tracking.rate_hz, len(obstacles), planner.optimiser.horizon_max_steps,
                            guard_steps(limits) if planner.guard.enabled and obstacles else 0)
    if need > L.MAX_RUN_MEMORY_BYTES:
        # Name the key that makes the run big: the duration, unless the guard's look-ahead
        # (a slow turn rate) alone is over the limit.
        key = "duration_s"
        fixed = run_memory_bytes(0.0, uav.rate_hz, planner.tracking.rate_hz, len(obstacles), planner.optimiser.horizon_max_steps,
                                 guard_steps(limits) if planner.guard.enabled and obstacles else 0)
        if fixed > L.MAX_RUN_MEMORY_BYTES:
            key = "uav.max_bank_deg"
        top.fail(key, f"the run would need about {_size(need)} ({duration:g} s at "
                 f"{uav.rate_hz} Hz is {duration * uav.rate_hz:.3g} ticks); the limit is "
                 f"{_size(L.MAX_RUN_MEMORY_BYTES)}: shorten duration_s or lower uav.rate_hz")
    scenario = Scenario(file, name, description, duration, seed, uav, target, sensor, obstacles,
                        planner, environment, turbulence, expect, by_model, planner_kind, planner_options)
    # Build the truth once so motion that cannot be flown (e.g. accelerating a stopped target)
    # is reported at load time, with its key.
    from flowtrack.sim.world import TargetTruth

    TargetTruth(scenario.target, file)
    return scenario


def load_scenario(path: str | Path, overrides: Mapping[str, Any] | None = None,
                  model: str | None = None, seed: int | None = None) -> Scenario:
    """Read, override and validate a scenario file.

    Parameters
    ----------
    path : the TOML file.
    overrides : dotted key paths (``planner.rho0``, ``obstacles[1].radius_m``) and values,
        applied to the raw table before validation (so they obey the same rules).
    model, seed : shorthands for the ``uav.model`` and ``seed`` overrides.
    """
    file = Path(path)
    raw = read_table(file)
    for key, value in (overrides or {}).items():
        apply_override(raw, key, value, file)
    if model is not None:
        apply_override(raw, "uav.model", model, file)
    if seed is not None:
        apply_override(raw, "seed", seed, file)
    return parse_scenario(raw, file)


def read_table(path: str | Path) -> dict:
    """The raw TOML table of a scenario file, unvalidated (ScenarioError naming the file when it
    cannot be read or is not TOML); the one place scenario files are parsed as TOML."""
    file = Path(path)
    try:
        text = file.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise ScenarioError(f"{file}: no such scenario file") from None
    except OSError as exc:
        raise ScenarioError(f"{file}: cannot read: {exc.strerror}") from None
    except UnicodeDecodeError as exc:
        raise ScenarioError(f"{file}: not UTF-8 text: {exc.reason} at byte {exc.start}") from None
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(f"{file}: not valid TOML: {exc}") from None


def obstacle_scenarios(directory: Path | None = None) -> list[Path]:
    """The scenario files in ``directory`` (default: the bundled ones) that have at least one obstacle."""
    from flowtrack.sim.paths import SCENARIOS_DIR

    return [p for p in sorted((directory or SCENARIOS_DIR).glob("*.toml")) if load_scenario(p).obstacles]
