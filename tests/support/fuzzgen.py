"""Hostile scenario generator shared by the fuzz suite (test_fuzz.py) and the campaign
(fuzz_campaign.py): mutations of the bundled scenarios, random ``--set`` paths, and the
contract every answer must meet.

The contract: a bad input is refused with status 2 and one line (never a traceback); anything
accepted flies and ends honestly: a run that passes has only finite flight metrics.
"""

from __future__ import annotations

import copy
import json
import math
import random
import re
import tomllib
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[2]
SCENARIOS = sorted((ROOT / "scenarios").glob("*.toml"))

#: Values that broke the loader, the planner or the result files when they were found.
HOSTILE_NUMBERS = (
    0,
    -1,
    1,
    2,
    0.5,
    -0.0,
    1e-10,
    1e-300,
    1e-310,
    1e6,
    1e12,
    1e308,
    -1e308,
    123456789.123,
    2**31 - 1,
    2**31,
    2**53 + 1,
    2**63 - 1,
    -(2**63),
    1000000007,
    100000000003,
    math.inf,
    -math.inf,
    math.nan,
    37,
    0.001,
    5000,
    10,
    80,
    90,
)
HOSTILE_STRINGS = (
    "",
    ".",
    "..",
    "../../escaped",
    "/abs/path",
    "a,b",
    "a\nb",
    "x" * 300,
    "point-mass",
    "aerosonde",
    "c172p",
    "bogus",
    "ccw",
    "none",
    "severe",
    "sphere",
    "cone",
    "\u00e9t\u00e9",
    'a"b',
    "-rf",
    "tower",
)
HOSTILE_OTHER = (
    True,
    False,
    [],
    [1, 2],
    [1e308, 0, 0],
    [0, 0, 0],
    [-1e308, 1e308, 0],
    [[1, 2, 3]],
    {},
    {"x": 1},
    [math.nan, 0, 0],
    [1e20, 1e20, 1e20],
    [1e-300, 1, 1],
)


def hostile_value(rng: random.Random, like: Any = None) -> Any:
    """A value from the pools, biased towards the kind of ``like`` (the value it replaces)."""
    r = rng.random()
    if isinstance(like, (int, float)) and not isinstance(like, bool) and r < 0.6:
        v = rng.choice(HOSTILE_NUMBERS)
        return v if rng.random() < 0.8 else v * like if isinstance(v, (int, float)) and math.isfinite(like) else v
    if isinstance(like, list) and like and all(isinstance(x, (int, float)) for x in like) and r < 0.6:
        out = list(like)
        out[rng.randrange(len(out))] = rng.choice(HOSTILE_NUMBERS)
        return out
    if isinstance(like, str) and r < 0.6:
        return rng.choice(HOSTILE_STRINGS)
    pool = rng.choice((HOSTILE_NUMBERS, HOSTILE_STRINGS, HOSTILE_OTHER))
    return copy.deepcopy(rng.choice(pool))


def leaves(node: Any, path: str = "") -> list[tuple[str, Any]]:
    """Every (dotted path, value) below ``node``, tables and arrays included, in the ``--set`` syntax."""
    out: list[tuple[str, Any]] = []
    if isinstance(node, dict):
        for k, v in node.items():
            p = f"{path}.{k}" if path else k
            out.append((p, v))
            out.extend(leaves(v, p))
    elif isinstance(node, list) and node and all(isinstance(x, dict) for x in node):
        for i, v in enumerate(node):
            out.extend(leaves(v, f"{path}[{i}]"))
    return out


def _set(raw: dict, path: str, value: Any) -> None:
    node: Any = raw
    parts = re.findall(r"[^.\[\]]+|\[\d+\]", path)
    for i, part in enumerate(parts):
        last = i == len(parts) - 1
        key: Any = int(part[1:-1]) if part.startswith("[") else part
        if last:
            node[key] = value
        else:
            node = node[key]


def _delete(raw: dict, path: str) -> None:
    parts = re.findall(r"[^.\[\]]+|\[\d+\]", path)
    node: Any = raw
    for part in parts[:-1]:
        node = node[int(part[1:-1])] if part.startswith("[") else node[part]
    last = parts[-1]
    if isinstance(node, dict) and not last.startswith("["):
        node.pop(last, None)


def mutate(raw: dict, rng: random.Random, n: int | None = None) -> dict:
    """A copy of ``raw`` with 1-3 mutations: a hostile value, a deleted key, an unknown key, a
    table replaced by a scalar, an obstacle duplicated."""
    raw = copy.deepcopy(raw)
    for _ in range(n or rng.choice((1, 1, 2, 3))):
        paths = leaves(raw)
        kind = rng.random()
        if not paths:
            break
        path, value = rng.choice(paths)
        if kind < 0.35 and isinstance(value, (int, float)) and not isinstance(value, bool):
            # A plausible change (most of these load and fly): scaled, sign kept.
            scaled = value * rng.uniform(0.3, 3.0)
            _set(raw, path, int(scaled) if isinstance(value, int) else scaled)
        elif kind < 0.65:
            _set(raw, path, hostile_value(rng, value))
        elif kind < 0.78:
            _delete(raw, path)
        elif kind < 0.88:
            parent = path.rsplit(".", 1)[0] if "." in path else ""
            target = raw
            try:
                for part in re.findall(r"[^.\[\]]+|\[\d+\]", parent):
                    target = target[int(part[1:-1])] if part.startswith("[") else target[part]
            except (KeyError, IndexError, TypeError):
                continue
            if isinstance(target, dict):
                target[rng.choice(("bogus", "rate", "nme", "Name", "x"))] = hostile_value(rng)
        elif kind < 0.95 and isinstance(raw.get("obstacles"), list) and raw["obstacles"]:
            raw["obstacles"].append(copy.deepcopy(rng.choice(raw["obstacles"])))
        else:
            _set(raw, path, rng.choice((1, "x", [], {})))
    return raw


_BARE = re.compile(r"[A-Za-z0-9_-]+")


def _key(k: str) -> str:
    return k if _BARE.fullmatch(k) else json.dumps(k)


def toml_value(v: Any) -> str:
    """A TOML literal for ``v`` (inline tables and arrays; nan and inf are TOML floats)."""
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v) if -(2**63) <= v < 2**63 else repr(float(v))
    if isinstance(v, float):
        if math.isnan(v):
            return "nan"
        if math.isinf(v):
            return "inf" if v > 0 else "-inf"
        return repr(v)
    if isinstance(v, str):
        return json.dumps(v).replace("\x7f", "\\u007f")
    if isinstance(v, list):
        return "[" + ", ".join(toml_value(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{" + ", ".join(f"{_key(k)} = {toml_value(x)}" for k, x in v.items()) + "}"
    raise TypeError(type(v))


def to_toml(raw: dict) -> str:
    return "".join(f"{_key(k)} = {toml_value(v)}\n" for k, v in raw.items())


def text_mutation(text: str, rng: random.Random) -> bytes:
    """Byte-level damage to a file: a flipped byte, a truncation, a non-UTF-8 byte, a duplicated line."""
    data = bytearray(text.encode("utf-8"))
    kind = rng.randrange(4)
    if kind == 0:
        data[rng.randrange(len(data))] = rng.randrange(256)
    elif kind == 1:
        data = data[: rng.randrange(len(data))]
    elif kind == 2:
        data.insert(rng.randrange(len(data)), 0xFF)
    else:
        lines = bytes(data).split(b"\n")
        i = rng.randrange(len(lines))
        lines.insert(i, lines[i])
        data = bytearray(b"\n".join(lines))
    return bytes(data)


def random_set(raw: dict, rng: random.Random) -> str:
    """A ``--set KEY=VALUE`` argument: an existing path (sometimes extended through an array
    element or a number), or a made-up one, with a hostile value."""
    paths = [p for p, _ in leaves(raw)]
    path = rng.choice(paths)
    r = rng.random()
    if r < 0.2:
        path += rng.choice(("[0].x", "[1].x.y", "[5]", ".x", "[0]", "[-1].z"))
    elif r < 0.3:
        path = rng.choice(
            (
                "uav.position_m[0].x",
                "target.waypoints_m[0].x",
                "obstacles[9].radius_m",
                "planner..rho0",
                "a.b.c",
                "expect.bogus",
                "sensor.rate_hz",
                "uav.rate_hz",
                "duration_s",
                "seed",
                "name",
                "obstacles[0].name",
                "environment.wind_mps",
            )
        )
    value = hostile_value(rng, dict(leaves(raw)).get(path))
    return f"{path}={toml_value(value)}"


def load_raw(path: Path) -> dict:
    return tomllib.loads(path.read_text(encoding="utf-8"))


def flight_metrics_finite(payload: dict) -> bool:
    """Every flight metric of a metrics.json that has a value is finite (JSON null is 'none')."""
    m = payload["metrics"]
    flight = (
        "collisions",
        "min_clearance_m",
        "standoff_error_rms_m",
        "standoff_error_max_m",
        "height_error_rms_m",
        "settle_time_s",
        "path_length_m",
        "target_estimate_rmse_m",
        "sim_time_s",
    )
    values = [m[k] for k in flight] + list(m["min_clearance_by_obstacle_m"].values())
    return all(v is None or (isinstance(v, (int, float)) and math.isfinite(v)) for v in values)


class ContractBroken(AssertionError):
    """An answer that breaks the contract (a traceback, a multi-line error, a dishonest PASS)."""


def check_case(path: Path, sets: list[str], out_dir: Path, max_flight_s: float = 2.0) -> str:
    """Load, fly (at most ``max_flight_s`` of sim time) and write one case as ``flowtrack run``
    does; returns the outcome ("refused", "passed", "failed:<termination>") or raises
    :class:`ContractBroken` (any other exception is a traceback and propagates)."""
    from flowtrack.sim.scenario.loader import load_scenario
    from flowtrack.sim.scenario.overrides import parse_set_items
    from flowtrack.sim.scenario.spec import ScenarioError
    from flowtrack.sim.tools.cli import OutputError, fly_with_progress, metrics_table, write_outputs
    from flowtrack.sim.vehicles.aircraft_data import AircraftDataError

    try:
        overrides = parse_set_items(sets)
        scenario = load_scenario(path, overrides=overrides)
        if scenario.duration_s > max_flight_s:
            scenario = load_scenario(path, overrides={**overrides, "duration_s": max_flight_s})
        result = fly_with_progress(scenario)
    except (ScenarioError, AircraftDataError, OutputError) as exc:
        message = exc.message
        if "\n" in message or "\r" in message or not message.strip():
            raise ContractBroken(f"error is not one line: {message!r}") from None
        return "refused"
    bad = result.metrics.non_finite()
    judged = [e for e in result.expectations if e.value is not None and not math.isfinite(e.value)]
    if result.passed and (bad or judged):
        raise ContractBroken(f"PASS with non-finite metrics {bad} {judged}")
    if result.passed and result.termination.value != "completed":
        raise ContractBroken(f"PASS with termination {result.termination.value}")
    write_outputs(result, out_dir)
    payload = json.loads((out_dir / "metrics.json").read_text())
    if payload["passed"] != result.passed:
        raise ContractBroken("metrics.json disagrees with the verdict")
    metrics_table(result)
    return "passed" if result.passed else f"failed:{result.termination.value}"
