"""Scenario files: the one module that knows the TOML schema (format 1, docs/scenario-format.md).

:func:`load_scenario` reads a file, applies command-line overrides to the raw table, validates
every key and returns a frozen :class:`Scenario`.  Every user mistake raises
:class:`ScenarioError` whose message names the file, the key path and what is wrong.
"""

from __future__ import annotations

import json
import math
import tomllib
from pathlib import Path
from typing import Any, Mapping

from flowtrack.planner.config import BLOCKS, PLANNER_KEYS, KeyField, PlannerConfig, profile_defaults
from flowtrack.planner.interface import DEFAULT_KIND
from flowtrack.planner.registry import PlannerKindError
from flowtrack.planner.registry import resolve as resolve_planner
from flowtrack.sim.scenario import spec as L
from flowtrack.sim.scenario.overrides import apply_override
from flowtrack.sim.scenario.run_size import guard_steps, run_memory_bytes
from flowtrack.sim.scenario.run_size import size_text as _size
from flowtrack.sim.scenario.sections import (
    NAME_PATTERN,
    ScenarioTable,
    check_model,
    divides,
    rates_that_divide,
    read_obstacle,
    read_target,
    read_uav,
    uav_limits,
)
from flowtrack.sim.scenario.spec import (
    FORMAT_VERSION,
    Expectations,
    Scenario,
    ScenarioError,
    SensorSpec,
)
from flowtrack.sim.scenario.tomltable import closest
from flowtrack.sim.vehicles.base import Environment, Turbulence

# ----------------------------------------------------------------------------------------------
# Reading and validating


def _planner_key(t: ScenarioTable, name: str, kf: KeyField, defaults: dict[str, Any]) -> Any:
    """One ``[planner]`` key, read and checked as its metadata says (if absent, its value in
    ``defaults``, the profile's, else its own default)."""
    k, default = kf.key, defaults.get(name, kf.toml_default())
    if k.kind == "number":
        return t.number(name, required=k.required, default=default, gt=k.gt, ge=k.ge, lt=k.lt, le=k.le)
    if k.kind == "integer":
        return t.integer(name, required=k.required, default=default, ge=k.ge, le=k.le)
    if k.kind == "boolean":
        return t.boolean(name, default=default)
    assert k.choices is not None, f"planner key {name}: a choice names its Enum"  # config_keys._kind_of sets it
    return t.choice(name, k.choices, default=default, required=k.required)


def _refuse_blocks(t: ScenarioTable) -> None:
    """``[planner.optimiser]`` or ``--set planner.avoidance.rho0``: the configuration's blocks are
    the code's grouping; the ``[planner]`` keys stay flat.  Names the flat key to write instead."""
    for block in BLOCKS:
        sub = t.raw.get(block)
        if isinstance(sub, dict):
            inner = t.child(t.key(block), sub)
            name = next(iter(sub), None)
            flat = next((k for k, kf in PLANNER_KEYS.items() if kf.block == block and kf.field == name), None)
            hint = f"write planner.{flat}" if flat else "write its keys flat in [planner]"
            t.fail(
                inner.key(name) if name is not None else t.key(block),
                f"the [planner] keys are flat ({block} is a block of the code, not of the file): {hint}",
            )


def _planner(t: ScenarioTable, sensor: SensorSpec) -> tuple[PlannerConfig, str, Any]:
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
    profile = _planner_key(t, "profile", PLANNER_KEYS["profile"], {})
    defaults = profile_defaults(profile)
    values = {name: _planner_key(t, name, kf, defaults) for name, kf in {**PLANNER_KEYS, **own}.items()}
    for name, kf in {**PLANNER_KEYS, **own}.items():
        low = kf.key.at_least
        if low is not None and values[name] < values[low]:
            t.fail(t.key(name), f"must be >= {low} ({values[low]}), got {values[name]}")
    unknown = [k for k in t.raw if k not in t.used]
    if unknown and not isinstance(t.raw[unknown[0]], dict) and closest(unknown[0], list(t.used)) is None:
        declared = ", ".join(own) if own else "none"
        t.fail(
            t.key(unknown[0]),
            f'not a key of planner kind "{kind}" (its own keys: {declared}; '
            "and flowtrack's [planner] keys, docs/scenario-format.md)",
        )
    t.done()
    config = PlannerConfig.from_keys({k: values[k] for k in PLANNER_KEYS}, fix_noise_m=sensor.position_noise_m)
    return config, kind, resolved.options({k: values[k] for k in own})


_EXPECT_KEYS = (
    "collisions",
    "min_clearance_m",
    "settle_s",
    "standoff_error_rms_m",
    "standoff_error_max_m",
    "height_error_rms_m",
)


def _expectations(t: ScenarioTable, allow_models: bool) -> tuple[Expectations, dict[str, Expectations]]:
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
            check_model(t, t.key(key), key)
            t.used.add(key)
            sub, _ = _expectations(ScenarioTable(t.file, t.key(key), value), allow_models=False)
            by_model[key] = sub
    t.done()
    return exp, by_model


def _environment(t: ScenarioTable | None) -> tuple[Environment, Turbulence]:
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
    top = ScenarioTable(file, "", raw)
    version = top.integer("format", required=True)
    if version != FORMAT_VERSION:
        top.fail("format", f"unsupported format {version}; this flowtrack reads format {FORMAT_VERSION}")
    name = top.identifier("name", NAME_PATTERN, L.NAME_RULE)
    if name is None:
        name = file.stem
        if not NAME_PATTERN.fullmatch(name):
            top.fail(
                "name",
                f"the file name gives the scenario name {json.dumps(name)}, which is not "
                f'allowed: {L.NAME_RULE}; set name = "..." in the file',
            )
    description = top.string("description", default="")
    duration = top.number("duration_s", required=True, gt=0.0)
    seed = top.integer("seed", default=0, ge=0)
    uav = read_uav(top.table("uav", required=True))
    target = read_target(top.table("target", required=True))
    sensor_t = top.table("sensor")
    if sensor_t is None:
        sensor = SensorSpec()
    else:
        sensor = SensorSpec(
            sensor_t.number("rate_hz", default=5.0, ge=L.MIN_SUB_RATE_HZ, le=L.MAX_VEHICLE_RATE_HZ),
            sensor_t.number("position_noise_m", default=5.0, ge=0.0, le=L.MAX_NOISE_M),
        )
        sensor_t.done()
    obstacles = tuple(read_obstacle(o) for o in top.tables("obstacles"))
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
        if not divides(uav.rate_hz, rate):
            top.fail(
                key,
                f"{rate:g} Hz does not divide the vehicle rate {uav.rate_hz} Hz "
                f"(uav.rate_hz); use one of {rates_that_divide(uav.rate_hz)}",
            )
    limits = uav_limits(uav)
    need = run_memory_bytes(
        duration,
        uav.rate_hz,
        planner.tracking.rate_hz,
        len(obstacles),
        planner.optimiser.horizon_max_steps,
        guard_steps(limits) if planner.guard.enabled and obstacles else 0,
    )
    if need > L.MAX_RUN_MEMORY_BYTES:
        # Name the key that makes the run big: the duration, unless the guard's look-ahead
        # (a slow turn rate) alone is over the limit.
        key = "duration_s"
        fixed = run_memory_bytes(
            0.0,
            uav.rate_hz,
            planner.tracking.rate_hz,
            len(obstacles),
            planner.optimiser.horizon_max_steps,
            guard_steps(limits) if planner.guard.enabled and obstacles else 0,
        )
        if fixed > L.MAX_RUN_MEMORY_BYTES:
            key = "uav.max_bank_deg"
        top.fail(
            key,
            f"the run would need about {_size(need)} ({duration:g} s at "
            f"{uav.rate_hz} Hz is {duration * uav.rate_hz:.3g} ticks); the limit is "
            f"{_size(L.MAX_RUN_MEMORY_BYTES)}: shorten duration_s or lower uav.rate_hz",
        )
    scenario = Scenario(
        file,
        name,
        description,
        duration,
        seed,
        uav,
        target,
        sensor,
        obstacles,
        planner,
        environment,
        turbulence,
        expect,
        by_model,
        planner_kind,
        planner_options,
    )
    # Build the truth once so motion that cannot be flown (e.g. accelerating a stopped target)
    # is reported at load time, with its key.
    from flowtrack.sim.world.truth import TargetTruth

    TargetTruth(scenario.target, file)
    return scenario


def load_scenario(
    path: str | Path, overrides: Mapping[str, Any] | None = None, model: str | None = None, seed: int | None = None
) -> Scenario:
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
    from flowtrack.sim.scenario.paths import SCENARIOS_DIR

    return [p for p in sorted((directory or SCENARIOS_DIR).glob("*.toml")) if load_scenario(p).obstacles]
