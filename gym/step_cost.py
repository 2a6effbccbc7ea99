"""The environment's step cost for ``flowtrack bench --only gym`` (:mod:`flowtrack.sim.tools.bench`).

``gym_steps_per_s_point_mass`` and ``gym_steps_per_s_6dof``: ``env.step`` calls per wall second
of ``flowtrack/Track-v0`` and ``flowtrack/Track6dof-v0`` on the bundled demo, the actions drawn
from the seeded action space (the policy's own time is not in it; one step is one planning
cycle: observation, reward, and the closed loop flown to the next cycle in its thread);
``gym_reset_ms_point_mass`` and ``gym_reset_ms_6dof``: the mean ``reset`` (the episode's
scenario loaded, the vehicle built, the loop started to its first cycle).
"""

from __future__ import annotations

import time
from pathlib import Path

import gymnasium

import flowtrack.gym  # noqa: F401 (registers the environments)
from flowtrack.sim.scenario.paths import DEFAULT_SCENARIO

#: Steps measured per model (the demo's planner runs at 10 Hz: 120 s of flight).
BENCH_STEPS = 1200
#: The simulated seconds of one measured episode.
EPISODE_S = 60.0


def bench_gym(path: Path = DEFAULT_SCENARIO, steps: int = BENCH_STEPS) -> dict[str, float]:
    out: dict[str, float] = {}
    for env_id, suffix in (("flowtrack/Track-v0", "point_mass"), ("flowtrack/Track6dof-v0", "6dof")):
        # A short episode first: numba's kernels and JSBSim's data loaded outside the timing.
        warm = gymnasium.make(env_id, scenario=path, overrides={"duration_s": 2.0})
        _episode(warm, seed=0, steps=steps)
        warm.close()
        env = gymnasium.make(env_id, scenario=path, overrides={"duration_s": EPISODE_S})
        env.action_space.seed(0)
        step_s = reset_s = 0.0
        done = resets = 0
        while done < steps:
            n, s_step, s_reset = _episode(env, seed=resets, steps=steps - done)
            done, step_s, reset_s, resets = done + n, step_s + s_step, reset_s + s_reset, resets + 1
        env.close()
        out[f"gym_steps_per_s_{suffix}"] = done / step_s
        out[f"gym_reset_ms_{suffix}"] = reset_s / resets * 1e3
    return out


def _episode(env, *, seed: int, steps: int) -> tuple[int, float, float]:
    """One episode of at most ``steps`` steps: (steps, seconds in step, seconds in reset)."""
    t0 = time.perf_counter()
    env.reset(seed=seed)
    reset_s = time.perf_counter() - t0
    step_s, n = 0.0, 0
    while n < steps:
        action = env.action_space.sample()
        t0 = time.perf_counter()
        _, _, terminated, truncated, _ = env.step(action)
        step_s += time.perf_counter() - t0
        n += 1
        if terminated or truncated:
            break
    return n, step_s, reset_s
