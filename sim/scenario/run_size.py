"""How much memory a run needs, estimated before it starts from its duration, rates and sizes
(the loader refuses a run above ``spec.MAX_RUN_MEMORY_BYTES``, naming ``duration_s``)."""

from __future__ import annotations

import math

from flowtrack.planner.types import UavLimits

#: Bytes the run keeps per vehicle tick (the recorded columns, the target's truth, metric
#: temporaries, the trajectory table) and per tick and obstacle (anchors, presence, clearance
#: and its temporaries); generous round numbers, see :func:`run_memory_bytes`.
BYTES_PER_TICK = 8 * 64
BYTES_PER_TICK_PER_OBSTACLE = 8 * 24
#: Bytes per planning cycle besides its look-ahead paths (the guidance row, estimate, covariance).
BYTES_PER_CYCLE = 8 * 64
#: Look-ahead rows (3 floats each) kept per planning cycle: the planned path and the predicted
#: target path, each at most ``horizon_max_steps + 1`` rows.
PATHS_PER_CYCLE = 2


def guard_steps(limits: UavLimits) -> int:
    """Steps of the turn guard's look-ahead (flowtrack.planner.avoidance.guard: 1.5 x the time of a 90°
    turn at 0.2 s steps); it grows as the turn rate shrinks."""
    t90 = 0.5 * math.pi / limits.max_turn_rate_rad_s
    return max(1, int(round(1.5 * t90 / 0.2)))


def run_memory_bytes(
    duration_s: float,
    rate_hz: int,
    planner_rate_hz: float,
    n_obstacles: int,
    horizon_max_steps: int,
    guard_horizon_steps: int,
) -> float:
    """Estimated peak memory of one run in bytes (a float: it may exceed any integer type).

    Histories grow with ``duration_s x rate_hz`` ticks and ``duration_s x planner_rate_hz``
    cycles; the turn guard's rollouts hold a few (steps, 3) arrays per obstacle.
    """
    ticks = duration_s * rate_hz + 1.0
    cycles = duration_s * planner_rate_hz + 1.0
    per_tick = BYTES_PER_TICK + BYTES_PER_TICK_PER_OBSTACLE * n_obstacles
    per_cycle = BYTES_PER_CYCLE + PATHS_PER_CYCLE * 24.0 * (horizon_max_steps + 1)
    guard = 8 * 24.0 * (guard_horizon_steps + 1) * (n_obstacles + 4)
    return ticks * per_tick + cycles * per_cycle + guard


def size_text(nbytes: float) -> str:
    """``3.2 GiB of memory``."""
    if not math.isfinite(nbytes):
        return "unbounded memory"
    for unit, scale in (("TiB", 1024.0**4), ("GiB", 1024.0**3), ("MiB", 1024.0**2)):
        if nbytes >= scale:
            return f"{nbytes / scale:.3g} {unit} of memory"
    return f"{nbytes / 1024.0:.3g} KiB of memory"
