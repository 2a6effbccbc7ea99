"""``flowtrack bench --only clutter``: what the planner's set-up costs per obstacle, by shape, and
whether a planning cycle stays as cheap over a town of 10 000 buildings as over its 1 km around
the target (flowtrack.sim.scenario.clutter).  Keys:

- ``setup_ms_per_obstacle_<shape>`` (sphere, ellipsoid, cylinder, cone, box, superellipsoid):
  the wall time of building the planner (``build_planner``, lgvf-ifds, its warm-up included)
  for SETUP_OBSTACLES obstacles of that shape, over their count, the fit cache emptied first.
  Their sizes are drawn from a catalogue on a SIZE_STEP_M grid, as a map's footprints and
  heights are (the fit is cached on the shape in its own frame: each size is fitted once);
- ``fit_ms_<shape>``: one fit of a size not seen before (``surrogate_from_geometry``), the
  median of FIT_REPEATS sizes: what a map of all-different sizes pays per obstacle;
- ``clutter_10k_setup_s``: the town of 10 000 buildings from its table to the flight's first
  tick (the scenario's validation, the truth and the planner, the fit cache emptied first);
  ``clutter_10k_buildings_1km`` the buildings within 1 km of the target's path;
- ``clutter_cycle_ratio``: planner_ms_mean of the town's flight over that of the same flight
  over only the buildings within 1 km of the target's path (``clutter_planner_ms_mean``,
  ``clutter_1km_planner_ms_mean``): two flights of each, alternated, each side's cycles pooled;
  ``clutter_same_flight`` 1 when the two flights flew the same bits (the obstacles beyond 1 km
  can never be active there, so they must); ``clutter_local_rebuilds`` how often a flight
  rebuilt its local set of obstacles (flowtrack.planner.avoidance.nearby);
  ``clutter_10k_run_s`` the wall time of one whole run of the town (its truth after the flight
  included).
"""

from __future__ import annotations

import json
import time
from pathlib import Path
from typing import Any

import numpy as np

SETUP_OBSTACLES = 400
SIZE_STEP_M = 5.0
FIT_REPEATS = 5
WITHIN_M = 1000.0
SHAPE_SIZES: dict[
    str, dict[str, Any]
] = {  # the catalogue's ranges, m, by shape: each key's values on the SIZE_STEP_M grid
    "sphere": {"radius_m": (10.0, 60.0)},
    "ellipsoid": {"semi_axes_m": ((10.0, 60.0), (10.0, 60.0), (10.0, 40.0))},
    "cylinder": {"radius_m": (10.0, 40.0), "height_m": (20.0, 120.0)},
    "cone": {"radius_m": (10.0, 40.0), "height_m": (20.0, 120.0)},
    "box": {"size_m": ((20.0, 60.0), (20.0, 60.0), (10.0, 60.0))},
    "superellipsoid": {"semi_axes_m": ((10.0, 60.0), (10.0, 60.0), (10.0, 40.0))},
}
ANCHOR_KEY = {"sphere": "center_m", "ellipsoid": "center_m", "superellipsoid": "center_m"}


def _grid(rng, lo: float, hi: float) -> float:
    return float(rng.choice(np.arange(lo, hi + 0.5 * SIZE_STEP_M, SIZE_STEP_M)))


def shape_obstacles(shape: str, count: int, seed: int = 0) -> list[dict]:
    """``count`` obstacle tables of ``shape``, 500 m apart, sizes from its catalogue."""
    rng = np.random.default_rng([seed, len(shape)])
    out = []
    side = int(np.ceil(np.sqrt(count)))
    for i in range(count):
        o: dict[str, Any] = {
            "name": f"o{i:05d}",
            "shape": shape,
            ANCHOR_KEY.get(shape, "base_m"): [500.0 * (i % side), 500.0 * (i // side), 0.0],
        }
        for key, lim in SHAPE_SIZES[shape].items():
            o[key] = _grid(rng, *lim) if isinstance(lim[0], float) else [_grid(rng, *r) for r in lim]
        if shape == "superellipsoid":
            o["exponents"] = [float(v) for v in rng.choice([1.0, 1.5, 2.0, 3.0], 3)]
        out.append(o)
    return out


def _table(obstacles: list[dict]) -> dict:
    return {
        "format": 1,
        "name": "setup",
        "duration_s": 1.0,
        "uav": {"model": "point-mass", "position_m": [-2000.0, 0.0, 100.0], "heading_deg": 0.0, "speed_mps": 20.0},
        "target": {"position_m": [0.0, 0.0, 0.0], "velocity_mps": [0.0, 0.0, 0.0]},
        "planner": {"standoff_radius_m": 150.0, "standoff_height_m": 100.0},
        "obstacles": obstacles,
    }


def _clear_fit_caches() -> None:
    from flowtrack.planner.avoidance.superellipsoid import enclosure_factor
    from flowtrack.planner.avoidance.surrogate import cached_surrogate

    enclosure_factor.cache_clear()
    cached_surrogate.cache_clear()


def _parse(raw: dict):
    from flowtrack.sim.scenario.loader import parse_scenario

    return parse_scenario(json.loads(json.dumps(raw)), Path(f"{raw['name']}.toml"))


def bench_setup() -> dict[str, float]:
    """``setup_ms_per_obstacle_<shape>`` and ``fit_ms_<shape>`` (module docstring)."""
    from flowtrack.planner.avoidance.surrogate import surrogate_from_geometry
    from flowtrack.planner.interface import build_planner
    from flowtrack.sim.run.loop import uav_limits

    out: dict[str, float] = {}
    warm = _parse(_table(shape_obstacles("box", 2)))
    build_planner(warm.planner, uav_limits(warm), [o.known() for o in warm.obstacles])  # kernels loaded
    for shape in SHAPE_SIZES:
        scn = _parse(_table(shape_obstacles(shape, SETUP_OBSTACLES)))
        known = [o.known() for o in scn.obstacles]
        limits = uav_limits(scn)
        _clear_fit_caches()
        t0 = time.perf_counter()
        build_planner(scn.planner, limits, known)
        out[f"setup_ms_per_obstacle_{shape}"] = (time.perf_counter() - t0) * 1e3 / len(known)
        times = []
        for k in range(FIT_REPEATS):
            g = known[k].geometry
            _clear_fit_caches()
            t0 = time.perf_counter()
            surrogate_from_geometry(g, scn.planner.avoidance.safety_margin_m)
            times.append(time.perf_counter() - t0)
        out[f"fit_ms_{shape}"] = float(np.median(times)) * 1e3
    return out


def bench_town() -> dict[str, float]:
    """The clutter keys (module docstring)."""
    from flowtrack.sim.run.loop import run_scenario
    from flowtrack.sim.scenario.clutter import clutter_table

    full_raw = clutter_table()
    near_raw = clutter_table(within_m=WITHIN_M)
    run_scenario(_parse(clutter_table(count=400, duration_s=2.0)))  # kernels loaded
    _clear_fit_caches()
    started: list[float] = []
    t0 = time.perf_counter()
    full = _parse(full_raw)
    planners = []

    def first_tick(planner):
        started.append(time.perf_counter())
        planners.append(planner)

    result = run_scenario(full, on_planner=first_tick)
    out = {
        "clutter_10k_setup_s": started[0] - t0,
        "clutter_10k_run_s": time.perf_counter() - t0,
        "clutter_10k_buildings_1km": float(len(near_raw["obstacles"])),
    }
    near = _parse(near_raw)
    runs = {"full": [result], "near": []}
    for which in ("near", "full", "near"):
        runs[which].append(run_scenario(full if which == "full" else near, on_planner=planners.append))
    ms = {k: np.concatenate([r.planner.planner_ms for r in v]) for k, v in runs.items()}
    out["clutter_planner_ms_mean"] = float(np.mean(ms["full"]))
    out["clutter_1km_planner_ms_mean"] = float(np.mean(ms["near"]))
    out["clutter_cycle_ratio"] = out["clutter_planner_ms_mean"] / out["clutter_1km_planner_ms_mean"]
    a, b = runs["full"][0].vehicle, runs["near"][0].vehicle
    out["clutter_same_flight"] = float(np.array_equal(a.uav_position_m, b.uav_position_m))
    local = getattr(getattr(planners[0], "avoid", None), "_local", None)
    out["clutter_local_rebuilds"] = float(local.rebuilds) if local is not None else 0.0
    return out


def bench_clutter() -> dict[str, float]:
    """Every key of the module docstring."""
    return {**bench_setup(), **bench_town()}
