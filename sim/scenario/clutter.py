"""A town of many buildings around a target's road: the clutter scene (``flowtrack generate
clutter``, ``flowtrack bench --only clutter``).

The town is a square of ``2 * HALF_SIDE_M`` on a side, cut into square lots, one building (a
box) per lot, jittered inside its lot so that no two footprints meet.  The target drives east
along a straight road through the middle (``y = 0``), which no lot within ``ROAD_CLEAR_M`` of it
takes; near the road the buildings are low (the UAV orbits above them), towers stand only
``TOWER_MIN_ROAD_M`` or more from it.  Sizes come from a catalogue on a ``SIZE_STEP_M`` grid, as
a map's footprints and heights do, so the planner fits each size once
(flowtrack.planner.avoidance.superellipsoid.enclosure_factor).

Deterministic: the same ``(seed, buildings)`` gives the same town.  ``within_m`` keeps only the
buildings whose centre lies within that distance of the target's path: the same flight over a
smaller map (the bench's cycle ratio compares the two).
"""

from __future__ import annotations

import math
import zlib

import numpy as np

HALF_SIDE_M = 10000.0
ROAD_CLEAR_M = 60.0
NEAR_ROAD_M = 400.0  # buildings closer than this to the road stay at most LOW_MAX_M tall
LOW_MAX_M = 40.0
TOWER_MIN_ROAD_M = 1500.0
TOWER_SHARE = 0.05
SIZE_STEP_M = 5.0
FOOTPRINTS_M = (20.0, 60.0)
HEIGHTS_M = (10.0, 60.0)
TOWER_HEIGHTS_M = (80.0, 160.0)
TARGET_SPEED_MPS = 8.0
DURATION_S = 60.0
UAV_RATE_HZ = 20
DEFAULT_SEED = 2029
DEFAULT_BUILDINGS = 10000


def _steps(lo: float, hi: float) -> np.ndarray:
    return np.arange(lo, hi + 0.5 * SIZE_STEP_M, SIZE_STEP_M)


def target_path(duration_s: float = DURATION_S) -> tuple[np.ndarray, np.ndarray]:
    """The target's road: from (0, 0) east at TARGET_SPEED_MPS, its end after ``duration_s``."""
    return np.zeros(2), np.array([TARGET_SPEED_MPS * duration_s, 0.0])


def _distance_to_path(xy: np.ndarray, duration_s: float) -> np.ndarray:
    a, b = target_path(duration_s)
    t = np.clip((xy[:, 0] - a[0]) / (b[0] - a[0]), 0.0, 1.0)
    return np.hypot(xy[:, 0] - (a[0] + t * (b[0] - a[0])), xy[:, 1])


def buildings(seed: int = DEFAULT_SEED, count: int = DEFAULT_BUILDINGS) -> list[dict]:
    """``count`` buildings as scenario obstacle tables (name, shape, base_m, size_m, yaw_deg)."""
    if count < 1:
        raise ValueError(f"a town needs at least one building, got {count}")
    rng = np.random.default_rng([zlib.crc32(b"clutter"), int(seed), int(count)])
    # Lots: the smallest square grid with enough lots off the road.
    n = int(math.ceil(math.sqrt(count)))
    while True:
        lot = 2.0 * HALF_SIDE_M / n
        centres = (np.arange(n) + 0.5) * lot - HALF_SIDE_M
        gx, gy = np.meshgrid(centres, centres, indexing="ij")
        xy = np.column_stack([gx.ravel(), gy.ravel()])
        off_road = np.abs(xy[:, 1]) - 0.5 * lot >= ROAD_CLEAR_M
        if np.count_nonzero(off_road) >= count or lot < FOOTPRINTS_M[1] * 1.5:
            break
        n += 1
    free = np.flatnonzero(off_road)
    chosen = np.sort(rng.choice(free, size=min(count, free.size), replace=False))
    xy = xy[chosen]
    k = xy.shape[0]
    feet = _steps(*FOOTPRINTS_M)
    lx = rng.choice(feet, k)
    ly = rng.choice(feet, k)
    road = np.abs(xy[:, 1])
    tall = (rng.random(k) < TOWER_SHARE) & (road >= TOWER_MIN_ROAD_M)
    low = _steps(HEIGHTS_M[0], LOW_MAX_M)
    lz = np.where(road < NEAR_ROAD_M, rng.choice(low, k), rng.choice(_steps(*HEIGHTS_M), k))
    lz = np.where(tall, rng.choice(_steps(*TOWER_HEIGHTS_M), k), lz)
    yaw = rng.choice(np.arange(0.0, 90.0, 15.0), k)
    # Jitter inside the lot, the footprint's circumcircle kept inside it.
    slack = np.maximum(0.5 * lot - 0.5 * np.hypot(lx, ly), 0.0)
    xy = xy + rng.uniform(-1.0, 1.0, (k, 2)) * slack[:, None]
    out = []
    for i in range(k):
        out.append(
            {
                "name": f"b{i:05d}",
                "shape": "box",
                "base_m": [round(float(xy[i, 0]), 1), round(float(xy[i, 1]), 1), 0.0],
                "size_m": [float(lx[i]), float(ly[i]), float(lz[i])],
                "yaw_deg": float(yaw[i]),
            }
        )
    return out


def clutter_table(
    seed: int = DEFAULT_SEED,
    count: int = DEFAULT_BUILDINGS,
    *,
    within_m: float | None = None,
    duration_s: float = DURATION_S,
    model: str = "point-mass",
) -> dict:
    """The clutter scenario as a raw scenario table (docs/scenario-format.md): the town of
    :func:`buildings`, or only its buildings within ``within_m`` of the target's path."""
    obstacles = buildings(seed, count)
    if within_m is not None:
        xy = np.array([o["base_m"][:2] for o in obstacles], float)
        keep = _distance_to_path(xy, duration_s) <= float(within_m)
        obstacles = [o for o, k in zip(obstacles, keep.tolist()) if k]
    name = f"clutter-s{seed}-{count}" + ("" if within_m is None else f"-within-{within_m:g}m")
    return {
        "format": 1,
        "name": name,
        "duration_s": float(duration_s),
        "seed": int(seed),
        "description": f"{count} buildings over {2.0 * HALF_SIDE_M / 1000.0:g} km square around a "
        f"target driving east on a road (flowtrack.sim.scenario.clutter)"
        + ("" if within_m is None else f"; only the {len(obstacles)} within {within_m:g} m of its path"),
        "uav": {
            "model": model,
            "position_m": [-300.0, -150.0, 100.0],
            "heading_deg": 0.0,
            "speed_mps": 20.0,
            "rate_hz": UAV_RATE_HZ,
        },
        "target": {"position_m": [0.0, 0.0, 0.0], "velocity_mps": [TARGET_SPEED_MPS, 0.0, 0.0]},
        "sensor": {"rate_hz": 5.0, "position_noise_m": 5.0},
        "planner": {"standoff_radius_m": 150.0, "standoff_height_m": 100.0, "rate_hz": 10.0, "safety_margin_m": 10.0},
        "obstacles": obstacles,
    }


def write_clutter(args) -> int:
    """``flowtrack generate clutter``: the town as one scenario file in ``--out``."""
    import sys
    from pathlib import Path

    from flowtrack.sim.scenario.toml_writer import to_toml

    if not args.out:
        print("flowtrack generate: error: give --out DIR", file=sys.stderr)
        return 2
    if args.buildings < 1:
        print(f"flowtrack generate: error: --buildings must be >= 1, got {args.buildings}", file=sys.stderr)
        return 2
    raw = clutter_table(
        args.seed or DEFAULT_SEED, args.buildings, within_m=args.within, model=args.model or "point-mass"
    )
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    path = out / f"{raw['name']}.toml"
    path.write_text(to_toml(raw), encoding="utf-8")
    print(f"clutter: wrote {path} ({len(raw['obstacles'])} buildings)")
    return 0
