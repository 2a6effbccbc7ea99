"""``flowtrack generate``: families of random tracking encounters, written as ordinary scenario files.

A family is a rule for drawing one encounter from a generator: how the target moves, which
obstacles stand where, what threatens, what the air does.  Each draw is checked against the
family's fairness rules and rejected when it breaks one; the share of rejected draws is
reported per rule.  A kept draw is written as a plain scenario file, so any one encounter can be
flown again alone with ``flowtrack run FILE``.

Reproducibility: draw ``index`` of ``(family, seed)`` uses ``default_rng([crc32(family), seed,
index, attempt])`` (attempt = 0, 1, ... until a draw passes the rules), so the same
``(family, seed, index)`` always gives the same file, whatever else is generated.

The fairness rules are those of :mod:`flowtrack.sim.scenario.fairness`.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import zlib
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from flowtrack.sim.scenario.fairness import TURN_RADIUS_M, UAV_SPEED_MPS, broken_rule
from flowtrack.sim.scenario.toml_writer import to_toml

STANDOFF_RADIUS_M = 150.0
STANDOFF_HEIGHT_M = 100.0
SAFETY_MARGIN_M = 10.0
DURATION_S = 240.0
SETTLE_S = 120.0
MAX_ATTEMPTS = 200
SHAPES = ("sphere", "ellipsoid", "cylinder", "cone", "box", "superellipsoid")


class GenerateError(ValueError):
    """A bad ``flowtrack generate`` request (unknown family, bad count, ...)."""


@dataclass(frozen=True, slots=True)
class Family:
    name: str
    description: str
    target: str  # parked | straight | turning | waypoints | stop-and-go
    n_static: tuple[int, int]  # how many static obstacles, inclusive range
    threats: int = 0
    popups: int = 0
    windy: bool = False


FAMILIES: dict[str, Family] = {
    f.name: f
    for f in (
        Family(
            "parked-clutter",
            "a parked target among 2-5 static obstacles of every shape on and near its circle",
            "parked",
            (2, 5),
        ),
        Family(
            "straight-road",
            "a target driving straight at up to half the UAV speed past static obstacles",
            "straight",
            (1, 4),
        ),
        Family(
            "turning",
            "a target turning at a steady rate between straight legs, with static obstacles",
            "turning",
            (1, 3),
        ),
        Family("waypoint-loop", "a target looping through waypoints, with static obstacles", "waypoints", (1, 3)),
        Family(
            "stop-and-go",
            "a target that accelerates, stops, waits and drives on, with static obstacles",
            "stop-and-go",
            (1, 3),
        ),
        Family(
            "crossing-threats",
            "one or two moving threats crossing the loiter circle of a slow target",
            "parked",
            (0, 2),
            threats=2,
        ),
        Family("popups", "obstacles that pop up ahead of the UAV on its approach", "straight", (0, 2), popups=2),
        Family(
            "gusty",
            "steady wind up to 8 m/s and light to moderate turbulence, with static obstacles",
            "parked",
            (1, 3),
            windy=True,
        ),
    )
}


def family_of(scenario_name: str) -> str | None:
    """The family a generated scenario's name says it was drawn from (None for other names)."""
    head, sep, index = scenario_name.rpartition("-")
    fam, sep2, seed = head.rpartition("-s")
    if sep and sep2 and index.isdigit() and seed.isdigit() and fam in FAMILIES:
        return fam
    return None


def encounter_rng(family: str, seed: int, index: int, attempt: int) -> np.random.Generator:
    return np.random.default_rng([zlib.crc32(family.encode()), int(seed), int(index), int(attempt)])


# ----------------------------------------------------------------------------------------------
# Drawing
# ----------------------------------------------------------------------------------------------
def _target(rng: np.random.Generator, kind: str) -> dict:
    vmax = 0.5 * UAV_SPEED_MPS
    heading = rng.uniform(0.0, 2.0 * math.pi)
    speed = rng.uniform(0.3, 1.0) * vmax
    vel = [speed * math.cos(heading), speed * math.sin(heading), 0.0]
    if kind == "parked":
        return {"position_m": [0.0, 0.0, 0.0], "velocity_mps": [0.0, 0.0, 0.0]}
    if kind == "straight":
        return {"position_m": [0.0, 0.0, 0.0], "velocity_mps": vel}
    if kind == "turning":
        rate = float(rng.choice([-1.0, 1.0]) * rng.uniform(1.0, 4.0))
        return {
            "position_m": [0.0, 0.0, 0.0],
            "velocity_mps": vel,
            "legs": [
                {"duration_s": float(rng.uniform(20.0, 60.0))},
                {"duration_s": float(rng.uniform(20.0, 60.0)), "turn_rate_deg_s": rate},
                {"duration_s": DURATION_S},
            ],
        }
    if kind == "waypoints":
        n = int(rng.integers(3, 6))
        r = rng.uniform(150.0, 350.0)
        angles = np.sort(rng.uniform(0.0, 2.0 * math.pi, n))
        pts = [[float(r * math.cos(a) - r), float(r * math.sin(a)), 0.0] for a in angles]
        return {"position_m": [0.0, 0.0, 0.0], "waypoints_m": pts, "speed_mps": float(speed), "loop": True}
    if kind == "stop-and-go":
        accel = float(rng.uniform(0.3, 1.0))
        t_stop = speed / accel
        return {
            "position_m": [0.0, 0.0, 0.0],
            "velocity_mps": vel,
            "legs": [
                {"duration_s": float(rng.uniform(30.0, 60.0))},
                {"duration_s": float(t_stop), "accel_mps2": -accel},
                {"duration_s": float(rng.uniform(20.0, 60.0)), "velocity_mps": [0.0, 0.0, 0.0]},
                {"duration_s": float(rng.uniform(10.0, 20.0)), "velocity_mps": vel},
                {"duration_s": DURATION_S},
            ],
        }
    raise GenerateError(f"unknown target motion {kind!r}")


def _shape(rng: np.random.Generator, anchor_xy: np.ndarray) -> dict:
    shape = str(rng.choice(SHAPES))
    x, y = float(anchor_xy[0]), float(anchor_xy[1])
    yaw = float(rng.uniform(-90.0, 90.0))
    height = float(rng.uniform(40.0, 220.0))
    if shape == "sphere":
        r = float(rng.uniform(20.0, 70.0))
        return {"shape": shape, "center_m": [x, y, float(rng.uniform(0.0, 150.0))], "radius_m": r}
    if shape in ("cylinder", "cone"):
        return {"shape": shape, "base_m": [x, y, 0.0], "radius_m": float(rng.uniform(15.0, 60.0)), "height_m": height}
    if shape == "box":
        return {
            "shape": shape,
            "base_m": [x, y, 0.0],
            "size_m": [float(rng.uniform(20.0, 90.0)), float(rng.uniform(20.0, 90.0)), height],
            "yaw_deg": yaw,
        }
    axes = [float(rng.uniform(20.0, 70.0)), float(rng.uniform(20.0, 70.0)), float(rng.uniform(30.0, 120.0))]
    center = [x, y, float(rng.uniform(0.0, 120.0))]
    if shape == "ellipsoid":
        return {"shape": shape, "center_m": center, "semi_axes_m": axes}
    return {
        "shape": shape,
        "center_m": center,
        "semi_axes_m": axes,
        "exponents": [float(rng.choice([1.0, 2.0])), float(rng.choice([1.0, 2.0])), float(rng.choice([1.0, 2.0, 3.0]))],
    }


def _place(rng: np.random.Generator, uav_xy: np.ndarray) -> np.ndarray:
    """On the loiter circle, near it, or across the approach from the UAV's start."""
    where = rng.choice(["on", "near", "approach"])
    if where == "approach":
        return uav_xy * rng.uniform(0.25, 0.75) + rng.normal(0.0, 60.0, 2)
    r = STANDOFF_RADIUS_M + (rng.uniform(-30.0, 30.0) if where == "on" else rng.uniform(-120.0, 200.0))
    a = rng.uniform(0.0, 2.0 * math.pi)
    return np.array([r * math.cos(a), r * math.sin(a)])


def draw(family: Family, rng: np.random.Generator, name: str, seed: int) -> dict:
    """One raw scenario table of ``family`` (not yet checked against the fairness rules)."""
    bearing = rng.uniform(0.0, 2.0 * math.pi)
    dist = rng.uniform(1000.0, 1400.0) if family.popups else rng.uniform(600.0, 1000.0)
    uav_xy = np.array([dist * math.cos(bearing), dist * math.sin(bearing)])
    to_target = math.degrees(math.atan2(-uav_xy[0], -uav_xy[1])) % 360.0  # compass heading
    off_course = 15.0 if family.popups else 60.0  # pop-ups are placed on the approach it flies
    raw: dict = {
        "format": 1,
        "name": name,
        "description": f"generated: family {family.name} ({family.description})",
        "duration_s": DURATION_S,
        "seed": int(seed),
        "uav": {
            "model": "aerosonde",
            "position_m": [float(uav_xy[0]), float(uav_xy[1]), float(rng.uniform(90.0, 140.0))],
            "heading_deg": float((to_target + rng.uniform(-off_course, off_course)) % 360.0),
            "speed_mps": UAV_SPEED_MPS,
        },
        "target": _target(rng, family.target),
        "sensor": {"rate_hz": 5.0, "position_noise_m": float(rng.uniform(2.0, 8.0))},
        "obstacles": [],
        "planner": {
            "standoff_radius_m": STANDOFF_RADIUS_M,
            "standoff_height_m": STANDOFF_HEIGHT_M,
            "safety_margin_m": SAFETY_MARGIN_M,
        },
        "expect": {"settle_s": SETTLE_S, "collisions": 0},
    }
    n_static = int(rng.integers(family.n_static[0], family.n_static[1] + 1))
    for i in range(n_static):
        raw["obstacles"].append({"name": f"obstacle-{i}", **_shape(rng, _place(rng, uav_xy))})
    for i in range(int(rng.integers(1, family.threats + 1)) if family.threats else 0):
        a = rng.uniform(0.0, 2.0 * math.pi)
        start = np.array([700.0 * math.cos(a), 700.0 * math.sin(a)])
        end = -start + rng.normal(0.0, 80.0, 2)
        z = float(rng.uniform(60.0, 140.0))
        raw["obstacles"].append(
            {
                "name": f"threat-{i}",
                "shape": "sphere",
                "center_m": [float(start[0]), float(start[1]), z],
                "radius_m": float(rng.uniform(20.0, 45.0)),
                "waypoints_m": [[float(end[0]), float(end[1]), z]],
                "speed_mps": float(rng.uniform(0.2, 0.5) * UAV_SPEED_MPS),
                "loop": True,
            }
        )
    for i in range(int(rng.integers(1, family.popups + 1)) if family.popups else 0):
        frac = rng.uniform(0.45, 0.75)
        xy = uav_xy * (1.0 - frac) + rng.normal(0.0, 40.0, 2)
        radius = float(rng.uniform(30.0, 80.0))
        nominal_s = frac * dist / UAV_SPEED_MPS  # when the straight approach passes it
        lead_s = (4.0 * TURN_RADIUS_M + SAFETY_MARGIN_M + radius + 60.0) / UAV_SPEED_MPS
        raw["obstacles"].append(
            {
                "name": f"popup-{i}",
                "shape": "cylinder",
                "base_m": [float(xy[0]), float(xy[1]), 0.0],
                "radius_m": radius,
                "height_m": float(rng.uniform(150.0, 250.0)),
                "appear_s": float(max(0.0, nominal_s - lead_s * rng.uniform(1.0, 1.4))),
            }
        )
    if family.windy:
        speed = rng.uniform(2.0, 8.0)
        a = rng.uniform(0.0, 2.0 * math.pi)
        raw["environment"] = {
            "wind_mps": [float(speed * math.cos(a)), float(speed * math.sin(a)), 0.0],
            "turbulence": str(rng.choice(["light", "moderate"])),
        }
    elif rng.uniform() < 0.5:
        speed = rng.uniform(0.0, 4.0)
        a = rng.uniform(0.0, 2.0 * math.pi)
        raw["environment"] = {
            "wind_mps": [float(speed * math.cos(a)), float(speed * math.sin(a)), 0.0],
            "turbulence": str(rng.choice(["none", "light"])),
        }
    return raw


@dataclass(frozen=True, slots=True)
class Generated:
    files: tuple[Path, ...]
    drawn: int
    rejected: dict[str, int]

    @property
    def rejected_share(self) -> float:
        return sum(self.rejected.values()) / self.drawn if self.drawn else 0.0


def generate_one(family: str, seed: int, index: int, out_dir: Path | None = None) -> tuple[dict, int, dict[str, int]]:
    """Draw ``(family, seed, index)`` until it passes the rules: (raw table, draws, rejections by rule)."""
    from flowtrack.sim.scenario.loader import parse_scenario

    fam = FAMILIES[family]
    name = f"{family}-s{seed}-{index:04d}"
    path = (out_dir or Path(".")) / f"{name}.toml"
    rejected: dict[str, int] = {}
    for attempt in range(MAX_ATTEMPTS):
        raw = draw(fam, encounter_rng(family, seed, index, attempt), name, seed + index)
        rule = broken_rule(parse_scenario(json.loads(json.dumps(raw)), path))
        if rule is None:
            return raw, attempt + 1, rejected
        rejected[rule] = rejected.get(rule, 0) + 1
    raise GenerateError(f"family {family}: no fair draw for index {index} in {MAX_ATTEMPTS} attempts ({rejected})")


def generate(family: str, count: int, seed: int, out_dir: Path, model: str | None = None) -> Generated:
    """Write ``count`` encounters of ``family`` into ``out_dir`` and a ``generate.json`` summary."""
    if family not in FAMILIES:
        raise GenerateError(f"unknown family {family!r}; `flowtrack generate --list` names them")
    if count < 1:
        raise GenerateError(f"--count must be >= 1, got {count}")
    out_dir.mkdir(parents=True, exist_ok=True)
    files: list[Path] = []
    drawn = 0
    rejected: dict[str, int] = {}
    for index in range(count):
        raw, n, rej = generate_one(family, seed, index, out_dir)
        if model is not None:
            raw["uav"]["model"] = model
        drawn += n
        for k, v in rej.items():
            rejected[k] = rejected.get(k, 0) + v
        path = out_dir / f"{raw['name']}.toml"
        path.write_text(to_toml(raw), encoding="utf-8")
        files.append(path)
    summary_path = out_dir / "generate.json"
    summary = json.loads(summary_path.read_text()) if summary_path.is_file() else {}
    summary[family] = {
        "seed": seed,
        "count": count,
        "drawn": drawn,
        "rejected": rejected,
        "rejected_share": sum(rejected.values()) / drawn,
    }
    summary_path.write_text(json.dumps(summary, indent=2, sort_keys=True) + "\n")
    return Generated(tuple(files), drawn, rejected)


def _handler(args: argparse.Namespace) -> int:
    if args.list:
        for f in FAMILIES.values():
            print(f"{f.name}: {f.description}")
        return 0
    if args.family == "clutter":  # one town of buildings, not a family (flowtrack.sim.scenario.clutter)
        from flowtrack.sim.scenario.clutter import write_clutter

        return write_clutter(args)
    if not args.family or not args.out:
        print("flowtrack generate: error: give FAMILY (or 'all') and --out DIR, or --list", file=sys.stderr)
        return 2
    families = list(FAMILIES) if args.family == "all" else [args.family]
    try:
        for fam in families:
            g = generate(fam, args.count, args.seed, Path(args.out), args.model)
            print(
                f"{fam}: wrote {len(g.files)} scenarios to {args.out} "
                f"({g.drawn} draws, {100.0 * g.rejected_share:.1f} % rejected: "
                f"{', '.join(f'{k} {v}' for k, v in sorted(g.rejected.items())) or 'none'})"
            )
    except GenerateError as exc:
        print(f"flowtrack generate: error: {exc}", file=sys.stderr)
        return 2
    return 0


def register_cli(subparsers) -> None:
    p = subparsers.add_parser(
        "generate",
        help="write random tracking encounters of a family as scenario files",
        description="Draw random, fair tracking encounters of a family and write each as an "
        "ordinary scenario file (fly one with `flowtrack run FILE`, all with "
        "`flowtrack batch DIR`).",
    )
    p.add_argument("family", nargs="?", help="a family name (see --list), or 'all', or 'clutter' (a town)")
    p.add_argument("--list", action="store_true", help="name the families, one a line")
    p.add_argument("--count", type=int, default=10, help="encounters per family (default 10)")
    p.add_argument("--seed", type=int, default=0, help="family seed (default 0)")
    p.add_argument("--out", metavar="DIR", help="output folder")
    p.add_argument("--model", help="uav.model of the files (default aerosonde)")
    p.add_argument("--buildings", type=int, default=10000, help="clutter: buildings in the town (default 10000)")
    p.add_argument("--within", type=float, metavar="M", help="clutter: only the buildings within M m of the road")
    p.set_defaults(func=_handler)
