"""The vehicle, target and obstacle tables of a scenario file, and the table type every section
reader uses (:func:`flowtrack.sim.scenario.loader.parse_scenario` calls them in file order).

Every reader validates its table key by key: a mistake raises ``ScenarioError`` naming the
file, the key path and what is wrong.
"""

from __future__ import annotations

import math
import re
from typing import Any

from flowtrack.planner.types import (
    ObstacleGeometry,
    Shape,
    UavLimits,
)
from flowtrack.sim.scenario import spec as L
from flowtrack.sim.scenario.paths import PROJECT_ROOT
from flowtrack.sim.scenario.spec import (
    DEFAULT_VEHICLE_RATE_HZ,
    POINT_MASS,
    POINT_MASS_DEFAULTS,
    ObstacleSpec,
    ScenarioError,
    TargetLeg,
    TargetMotion,
    TargetSpec,
    UavSpec,
)
from flowtrack.sim.scenario.tomltable import Bounds, TomlTable
from flowtrack.sim.vehicles.aircraft_data import AircraftDataError, autopilot_file, load_aircraft_data


class ScenarioTable(TomlTable):
    """One scenario table being validated (its errors are :class:`ScenarioError`)."""

    error = ScenarioError


#: A scenario or obstacle name: one path component (never "", "." or ".."), no separator, no
#: character a CSV header, a shell or a recording entity path would have to quote.
NAME_PATTERN = re.compile(r"[A-Za-z0-9_][A-Za-z0-9_.+-]{0,63}")


def divides(base_hz: int, rate_hz: float) -> bool:
    ratio = base_hz / rate_hz
    if not math.isfinite(ratio):
        return False
    return abs(ratio - round(ratio)) < 1e-9 and round(ratio) >= 1


def rates_that_divide(base_hz: int) -> str:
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
        base = UavLimits(
            uav.speed_mps,
            math.radians(d["max_bank_deg"]),
            math.radians(d["max_climb_deg"]),
            math.radians(d["max_dive_deg"]),
            d["min_altitude_m"],
            d["max_altitude_m"],
        )
    else:
        env = load_aircraft_data(uav.model).envelope
        base = UavLimits(
            uav.speed_mps, env.max_bank_rad, env.max_climb_rad, env.max_dive_rad, env.min_altitude_m, env.max_altitude_m
        )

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


def check_model(t: ScenarioTable, key_path: str, model: str) -> None:
    # A model name becomes a folder and file name (aircraft/<name>/<name>.xml): one safe path
    # component, checked before the file system is asked about it.
    t.check_identifier(key_path, model, NAME_PATTERN, 'a model is "point-mass" or an aircraft name: ' + L.NAME_RULE)
    if model != POINT_MASS and not model_exists(model):
        t.fail(
            key_path,
            f'unknown model "{model}": not "{POINT_MASS}", not in '
            f"{PROJECT_ROOT / 'aircraft'}, and not a stock JSBSim aircraft",
        )


def _check_flyable(t: ScenarioTable, key_path: str, model: str) -> None:
    """A JSBSim model flies only with its autopilot data: refuse it here, before any run starts."""
    if model == POINT_MASS:
        return
    source = autopilot_file(model)
    if not source.is_file():
        t.fail(
            key_path,
            f'JSBSim model "{model}" has no autopilot data: expected {source} '
            f"(gains and an envelope; see docs/aircraft.md)",
        )
    try:
        load_aircraft_data(model)
    except AircraftDataError as exc:  # its message names the aircraft file and key at fault
        raise ScenarioError(str(exc)) from None


def read_uav(t: ScenarioTable) -> UavSpec:
    model = t.string("model", required=True)
    check_model(t, t.key("model"), model)
    _check_flyable(t, t.key("model"), model)
    angle = Bounds(ge=L.MIN_ANGLE_LIMIT_DEG, le=L.MAX_ANGLE_LIMIT_DEG)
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
    if (
        spec.min_altitude_m is not None
        and spec.max_altitude_m is not None
        and spec.min_altitude_m >= spec.max_altitude_m
    ):
        t.fail(
            t.key("max_altitude_m"), f"must be > min_altitude_m ({spec.min_altitude_m:g}), got {spec.max_altitude_m:g}"
        )
    t.done()
    # The band the UAV flies is the file's limits completed by the model's defaults: a minimum
    # above the default maximum (or the reverse) would be silently flown as the default band.
    limits = uav_limits(spec)
    if not limits.min_altitude_m < limits.max_altitude_m:
        which = "max_altitude_m" if spec.max_altitude_m is not None else "min_altitude_m"
        lo = "" if spec.min_altitude_m is not None else f" ({model}'s default)"
        hi = "" if spec.max_altitude_m is not None else f" ({model}'s default)"
        t.fail(
            t.key(which),
            f"the altitude band is empty: min_altitude_m {limits.min_altitude_m:g}{lo} "
            f"must be < max_altitude_m {limits.max_altitude_m:g}{hi}",
        )
    return spec


_SPEED = Bounds(gt=0.0, le=L.MAX_SPEED_MPS)


def _velocity(t: ScenarioTable, name: str, *, required: bool = False):
    """A velocity vector no faster than :data:`MAX_SPEED_MPS`."""
    v = t.vec3(name, required=required, limit=L.MAX_SPEED_MPS)
    if v is not None and math.hypot(*v) > L.MAX_SPEED_MPS:
        t.fail(t.key(name), f"speed {math.hypot(*v):g} m/s is above the limit {L.MAX_SPEED_MPS:g} m/s")
    return v


def read_target(t: ScenarioTable) -> TargetSpec:
    position = t.vec3("position_m", required=True, limit=L.MAX_COORDINATE_M)
    has_waypoints = t.has("waypoints_m")
    has_velocity = t.has("velocity_mps")
    if has_waypoints and has_velocity:
        t.fail(
            t.key("velocity_mps"),
            "give either waypoints_m (with speed_mps) or velocity_mps (with optional legs), not both",
        )
    if not has_waypoints and not has_velocity:
        t.fail(
            t.key("velocity_mps"),
            "required key is missing (a target needs either waypoints_m with speed_mps, or velocity_mps)",
        )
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
        legs.append(
            TargetLeg(
                duration_s=leg.number("duration_s", required=True, gt=0.0, le=L.MAX_TIME_S),
                turn_rate_rad_s=math.radians(
                    leg.number("turn_rate_deg_s", default=0.0, ge=-L.MAX_TURN_RATE_DEG_S, le=L.MAX_TURN_RATE_DEG_S)
                ),
                accel_mps2=leg.number("accel_mps2", default=0.0, ge=-L.MAX_ACCEL_MPS2, le=L.MAX_ACCEL_MPS2),
                velocity_mps=_velocity(leg, "velocity_mps"),
            )
        )
        leg.done()
        # The speed at the end of the leg (a braking target stops, it does not reverse).
        if legs[-1].velocity_mps is not None:
            speed = math.hypot(*legs[-1].velocity_mps)
        speed = max(0.0, speed + legs[-1].accel_mps2 * legs[-1].duration_s)
        if speed > L.MAX_SPEED_MPS:
            leg.fail(
                leg.key("accel_mps2"),
                f"the target reaches {speed:g} m/s by the end of this leg, above the limit {L.MAX_SPEED_MPS:g} m/s",
            )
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


def _sizes(t: ScenarioTable, name: str):
    """Three lengths, each in [MIN_SIZE_M, MAX_SIZE_M] (a sliver of 1e-310 m divides by zero)."""
    v = t.vec3(name, required=True, positive=True, limit=L.MAX_SIZE_M)
    for i, x in enumerate(v):
        if x < L.MIN_SIZE_M:
            t.fail(f"{t.key(name)}[{i}]", f"must be >= {L.MIN_SIZE_M:g}, got {x:g}")
    return v


def read_obstacle(t: ScenarioTable) -> ObstacleSpec:
    name = t.identifier("name", NAME_PATTERN, L.NAME_RULE, required=True)
    shape = t.choice("shape", Shape, required=True)
    for k in t.raw:  # file order: the message must not depend on set iteration order
        if k in _ALL_SHAPE_KEYS and k not in _SHAPE_KEYS[shape]:
            t.fail(t.key(k), f'not a key of shape "{shape.value}" (it takes {", ".join(_SHAPE_KEYS[shape])})')
    if shape in (Shape.SPHERE, Shape.ELLIPSOID, Shape.SUPERELLIPSOID):
        anchor = t.vec3("center_m", required=True, limit=L.MAX_COORDINATE_M)
    else:
        anchor = t.vec3("base_m", required=True, limit=L.MAX_COORDINATE_M)
    size = Bounds(ge=L.MIN_SIZE_M, le=L.MAX_SIZE_M)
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
                t.fail(
                    f"{t.key('exponents')}[{i}]", f"must be >= {L.MIN_EXPONENT:g} (a convex-enough surface), got {e:g}"
                )
            if e > L.MAX_EXPONENT:
                t.fail(
                    f"{t.key('exponents')}[{i}]",
                    f"must be <= {L.MAX_EXPONENT:g} (already a box to "
                    f"the eye; larger overflows the surface function), got {e:g}",
                )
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
