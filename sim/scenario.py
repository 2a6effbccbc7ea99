"""Scenario files: the one module that knows the TOML schema (format 1, docs/scenario-format.md).

:func:`load_scenario` reads a file, applies command-line overrides to the raw table, validates
every key and returns a frozen :class:`Scenario`.  Every user mistake raises
:class:`ScenarioError` whose message names the file, the key path and what is wrong.
"""

from __future__ import annotations

import math
import tomllib
from pathlib import Path
from typing import Any, Mapping

from flowtrack.planner.types import (
    Avoidance,
    KnownObstacle,
    MotionModel,
    ObstacleGeometry,
    Orbit,
    PlannerConfig,
    Shape,
    course_from_compass_deg,
)

from flowtrack.sim.overrides import apply_override
from flowtrack.sim.paths import PROJECT_ROOT
from flowtrack.sim.scenario_types import (
    DEFAULT_VEHICLE_RATE_HZ,
    FORMAT_VERSION,
    POINT_MASS,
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
from flowtrack.sim.tomltable import TomlTable
from flowtrack.sim.vehicles.aircraft_data import AircraftDataError, autopilot_file, load_aircraft_data
from flowtrack.sim.vehicles.base import Environment, Turbulence

# ----------------------------------------------------------------------------------------------
# Reading and validating


class _Table(TomlTable):
    """One scenario table being validated (its errors are :class:`ScenarioError`)."""

    error = ScenarioError


def _divides(base_hz: int, rate_hz: float) -> bool:
    ratio = base_hz / rate_hz
    return abs(ratio - round(ratio)) < 1e-9 and round(ratio) >= 1


def _rates_that_divide(base_hz: int) -> str:
    return ", ".join(str(d) for d in range(1, base_hz + 1) if base_hz % d == 0)


def model_exists(name: str) -> bool:
    """A JSBSim aircraft of that name exists in the project's aircraft/ or the stock set."""
    from flowtrack.sim.vehicles.jsbsim_fdm import known_model  # the JSBSim adapter owns where JSBSim looks

    return known_model(name)


def _check_model(t: _Table, key_path: str, model: str) -> None:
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
    spec = UavSpec(
        model=model,
        position_m=t.vec3("position_m", required=True),
        heading_deg=t.number("heading_deg", required=True),
        speed_mps=t.number("speed_mps", required=True, gt=0.0),
        rate_hz=t.integer("rate_hz", default=DEFAULT_VEHICLE_RATE_HZ, ge=1),
        max_bank_deg=t.number("max_bank_deg", gt=0.0, lt=90.0),
        max_climb_deg=t.number("max_climb_deg", gt=0.0, lt=90.0),
        max_dive_deg=t.number("max_dive_deg", gt=0.0, lt=90.0),
        min_altitude_m=t.number("min_altitude_m"),
        max_altitude_m=t.number("max_altitude_m"),
    )
    if spec.min_altitude_m is not None and spec.max_altitude_m is not None \
            and spec.min_altitude_m >= spec.max_altitude_m:
        t.fail(t.key("max_altitude_m"), f"must be > min_altitude_m ({spec.min_altitude_m:g}), "
               f"got {spec.max_altitude_m:g}")
    t.done()
    return spec


def _target(t: _Table) -> TargetSpec:
    position = t.vec3("position_m", required=True)
    has_waypoints = t.has("waypoints_m")
    has_velocity = t.has("velocity_mps")
    if has_waypoints and has_velocity:
        t.fail(t.key("velocity_mps"), "give either waypoints_m (with speed_mps) or velocity_mps "
               "(with optional legs), not both")
    if not has_waypoints and not has_velocity:
        t.fail(t.key("velocity_mps"), "required key is missing (a target needs either waypoints_m "
               "with speed_mps, or velocity_mps)")
    if has_waypoints:
        waypoints = t.vec3_list("waypoints_m", required=True)
        speed = t.number("speed_mps", required=True, gt=0.0)
        loop = t.boolean("loop", default=False)
        if t.has("legs"):
            t.fail(t.key("legs"), "legs belong to the velocity_mps form, not to waypoints_m")
        t.done()
        return TargetSpec(TargetMotion.WAYPOINTS, position, waypoints, speed, loop)
    velocity = t.vec3("velocity_mps", required=True)
    for k in ("speed_mps", "loop"):
        if t.has(k):
            t.fail(t.key(k), "belongs to the waypoints_m form, not to velocity_mps")
    legs = []
    for leg in t.tables("legs"):
        legs.append(TargetLeg(
            duration_s=leg.number("duration_s", required=True, gt=0.0),
            turn_rate_rad_s=math.radians(leg.number("turn_rate_deg_s", default=0.0)),
            accel_mps2=leg.number("accel_mps2", default=0.0),
            velocity_mps=leg.vec3("velocity_mps"),
        ))
        leg.done()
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


def _obstacle(t: _Table) -> ObstacleSpec:
    name = t.string("name", required=True)
    shape = t.choice("shape", Shape, required=True)
    for k in t.raw:  # file order: the message must not depend on set iteration order
        if k in _ALL_SHAPE_KEYS and k not in _SHAPE_KEYS[shape]:
            t.fail(t.key(k), f'not a key of shape "{shape.value}" (it takes {", ".join(_SHAPE_KEYS[shape])})')
    if shape in (Shape.SPHERE, Shape.ELLIPSOID, Shape.SUPERELLIPSOID):
        anchor = t.vec3("center_m", required=True)
    else:
        anchor = t.vec3("base_m", required=True)
    geometry_args: dict[str, Any] = {}
    if shape in (Shape.SPHERE, Shape.CYLINDER, Shape.CONE):
        geometry_args["radius_m"] = t.number("radius_m", required=True, gt=0.0)
    if shape in (Shape.CYLINDER, Shape.CONE):
        geometry_args["height_m"] = t.number("height_m", required=True, gt=0.0)
    if shape in (Shape.ELLIPSOID, Shape.SUPERELLIPSOID):
        geometry_args["semi_axes_m"] = t.vec3("semi_axes_m", required=True, positive=True)
    if shape is Shape.SUPERELLIPSOID:
        exps = t.vec3("exponents", required=True, positive=True)
        for i, e in enumerate(exps):
            if e < 0.5:
                t.fail(f"{t.key('exponents')}[{i}]", f"must be >= 0.5 (a convex-enough surface), got {e:g}")
        geometry_args["exponents"] = exps
    if shape is Shape.BOX:
        geometry_args["size_m"] = t.vec3("size_m", required=True, positive=True)
        geometry_args["yaw_rad"] = math.radians(t.number("yaw_deg", default=0.0))
    geometry = ObstacleGeometry(shape, anchor, **geometry_args)

    velocity = t.vec3("velocity_mps")
    waypoints = t.vec3_list("waypoints_m")
    if velocity is not None and waypoints:
        t.fail(t.key("waypoints_m"), "give either velocity_mps or waypoints_m (with speed_mps), not both")
    speed = 0.0
    loop = False
    if waypoints:
        speed = t.number("speed_mps", required=True, gt=0.0)
        loop = t.boolean("loop", default=False)
    else:
        for k in ("speed_mps", "loop"):
            if t.has(k):
                t.fail(t.key(k), "only goes with waypoints_m")
    appear = t.number("appear_s", ge=0.0)
    disappear = t.number("disappear_s", ge=0.0)
    if disappear is not None and appear is not None and disappear <= appear:
        t.fail(t.key("disappear_s"), f"must be > appear_s ({appear:g}), got {disappear:g}")
    t.done()
    return ObstacleSpec(name, geometry, velocity, waypoints, speed, loop, appear, disappear)


def _planner(t: _Table, sensor: SensorSpec) -> PlannerConfig:
    d = PlannerConfig(standoff_radius_m=1.0, standoff_height_m=1.0)
    cfg = PlannerConfig(
        standoff_radius_m=t.number("standoff_radius_m", required=True, gt=0.0),
        standoff_height_m=t.number("standoff_height_m", required=True, gt=0.0),
        orbit=t.choice("orbit", Orbit, default=d.orbit),
        rate_hz=t.number("rate_hz", default=d.rate_hz, gt=0.0),
        avoidance=t.choice("avoidance", Avoidance, default=d.avoidance),
        optimize=t.boolean("optimize", default=d.optimize),
        rho0=t.number("rho0", default=d.rho0, gt=0.0),
        sigma0=t.number("sigma0", default=d.sigma0, ge=0.0),
        theta_rad=math.radians(t.number("theta_deg", default=math.degrees(d.theta_rad), ge=-180.0, le=180.0)),
        safety_margin_m=t.number("safety_margin_m", default=d.safety_margin_m, ge=0.0),
        height_scale_m=t.number("height_scale_m", default=d.height_scale_m, gt=0.0),
        fix_noise_m=sensor.position_noise_m,
        ekf_model=t.choice("ekf_model", MotionModel, default=d.ekf_model),
        ekf_accel_noise_mps2=t.number("ekf_accel_noise_mps2", default=d.ekf_accel_noise_mps2, gt=0.0),
        sensing_range_m=t.number("sensing_range_m", default=d.sensing_range_m, gt=0.0),
        max_active_obstacles=t.integer("max_active_obstacles", default=d.max_active_obstacles, ge=1),
        horizon_min_steps=t.integer("horizon_min_steps", default=d.horizon_min_steps, ge=1),
        horizon_max_steps=t.integer("horizon_max_steps", default=d.horizon_max_steps, ge=1),
        horizon_step_s=t.number("horizon_step_s", default=d.horizon_step_s, gt=0.0),
        pso_particles=t.integer("pso_particles", default=d.pso_particles, ge=2),
        pso_iterations=t.integer("pso_iterations", default=d.pso_iterations, ge=1),
        weight_track=t.number("weight_track", default=d.weight_track, ge=0.0),
        weight_avoid=t.number("weight_avoid", default=d.weight_avoid, ge=0.0),
        weight_altitude=t.number("weight_altitude", default=d.weight_altitude, ge=0.0),
        weight_smooth=t.number("weight_smooth", default=d.weight_smooth, ge=0.0),
        avoid_shell_m=t.number("avoid_shell_m", default=d.avoid_shell_m, gt=0.0),
        turn_guard=t.boolean("turn_guard", default=d.turn_guard),
    )
    if cfg.horizon_max_steps < cfg.horizon_min_steps:
        t.fail(t.key("horizon_max_steps"), f"must be >= horizon_min_steps ({cfg.horizon_min_steps}), "
               f"got {cfg.horizon_max_steps}")
    t.done()
    return cfg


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
    wind = t.vec3("wind_mps", default=(0.0, 0.0, 0.0))
    turbulence = t.choice("turbulence", Turbulence, default=Turbulence.NONE)
    t.done()
    return Environment(wind, turbulence), turbulence


def parse_scenario(raw: dict, file: Path) -> Scenario:
    """Validate a raw TOML table (already overridden) into a :class:`Scenario`."""
    top = _Table(file, "", raw)
    version = top.integer("format", required=True)
    if version != FORMAT_VERSION:
        top.fail("format", f"unsupported format {version}; this flowtrack reads format {FORMAT_VERSION}")
    name = top.string("name", default=file.stem)
    description = top.string("description", default="")
    duration = top.number("duration_s", required=True, gt=0.0)
    seed = top.integer("seed", default=0, ge=0)
    uav = _uav(top.table("uav", required=True))
    target = _target(top.table("target", required=True))
    sensor_t = top.table("sensor")
    if sensor_t is None:
        sensor = SensorSpec()
    else:
        sensor = SensorSpec(sensor_t.number("rate_hz", default=5.0, gt=0.0),
                            sensor_t.number("position_noise_m", default=5.0, ge=0.0))
        sensor_t.done()
    obstacles = tuple(_obstacle(o) for o in top.tables("obstacles"))
    seen: dict[str, int] = {}
    for i, o in enumerate(obstacles):
        if o.name in seen:
            top.fail(f"obstacles[{i}].name", f'"{o.name}" is already the name of obstacles[{seen[o.name]}]')
        seen[o.name] = i
    planner = _planner(top.table("planner", required=True), sensor)
    environment, turbulence = _environment(top.table("environment"))
    expect_t = top.table("expect")
    expect, by_model = (Expectations(), {}) if expect_t is None else _expectations(expect_t, True)
    top.done()

    for key, rate in (("planner.rate_hz", planner.rate_hz), ("sensor.rate_hz", sensor.rate_hz)):
        if not _divides(uav.rate_hz, rate):
            top.fail(key, f"{rate:g} Hz does not divide the vehicle rate {uav.rate_hz} Hz "
                     f"(uav.rate_hz); use one of {_rates_that_divide(uav.rate_hz)}")
    scenario = Scenario(file, name, description, duration, seed, uav, target, sensor, obstacles,
                        planner, environment, turbulence, expect, by_model)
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
    try:
        text = file.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise ScenarioError(f"{file}: no such scenario file") from None
    except OSError as exc:
        raise ScenarioError(f"{file}: cannot read: {exc.strerror}") from None
    except UnicodeDecodeError as exc:
        raise ScenarioError(f"{file}: not UTF-8 text: {exc.reason} at byte {exc.start}") from None
    try:
        raw = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(f"{file}: not valid TOML: {exc}") from None
    for key, value in (overrides or {}).items():
        apply_override(raw, key, value, file)
    if model is not None:
        apply_override(raw, "uav.model", model, file)
    if seed is not None:
        apply_override(raw, "seed", seed, file)
    return parse_scenario(raw, file)
