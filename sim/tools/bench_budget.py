"""``flowtrack bench``'s cycle budget: where the planner part's cycle goes, layer by layer, in
bare JSBSim steps (docs/engineering.md, "The cycle budget").

The planner part flies its scenario with every layer on (EKF + LGVF, the IFDS flow and the turn
guard, the optimiser).  This module flies the same scenario twice more in the same process,
each time with the layers above one switched off, and splits the optimiser's own time into
what its kernels spent and the Python around them:

- ``planner_ms_mean_lgvf_only``: ``planner.avoidance = "none"``: the EKF, the LGVF, the
  guidance and its diagnostics (the floor of any flowtrack planner cycle);
- ``planner_ms_mean_without_optimizer``: ``planner.optimize = false``: that and the IFDS flow
  with the default coefficients, the situation and the turn guard;
- ``optimizer_kernel_us_per_cycle`` and ``optimizer_python_us_per_cycle``: the full flight's
  ``optimizer_us_per_cycle`` split by ``optimizer_kernel_share``.

The two lower layers are flown on their own flights (without the optimiser the UAV flies
another path), so the layers add up to the full cycle only roughly; each says what that layer
costs wherever it flies.  :func:`budget_ratios` gives them in bare JSBSim steps, as
``planner_cycle_bare_steps`` gives the whole cycle.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

#: The lower layers' flights: their key and the overrides that switch the layers above off.
LAYERS = (
    ("planner_ms_mean_lgvf_only", {"planner.avoidance": "none"}),
    ("planner_ms_mean_without_optimizer", {"planner.optimize": False}),
)


def layer_overrides(overrides: dict | None = None) -> list[tuple[str, dict]]:
    """(key, overrides) of each lower layer's flight (module docstring): ``overrides``
    (``--set``) beneath the layer's own."""
    return [(key, {**(overrides or {}), **layer}) for key, layer in LAYERS]


def bench_budget(path: Path, overrides: dict | None = None) -> dict[str, float]:
    """The two lower layers' planner_ms_mean (module docstring), each flown once, point-mass,
    after a 2 s warm-up flight of its own."""
    from flowtrack.sim.run.loop import run_scenario
    from flowtrack.sim.scenario.loader import load_scenario

    out: dict[str, float] = {}
    for key, sets in layer_overrides(overrides):
        run_scenario(load_scenario(path, model="point-mass", overrides={**sets, "duration_s": 2.0}))
        result = run_scenario(load_scenario(path, model="point-mass", overrides=sets))
        out[key] = float(np.mean(result.planner.planner_ms))
    return out


def optimizer_split(optimizer_us_per_cycle: float, kernel_share: float) -> dict[str, float]:
    """The optimiser's µs per cycle inside its kernels and in the Python around them."""
    kernel = optimizer_us_per_cycle * kernel_share
    return {
        "optimizer_kernel_us_per_cycle": kernel,
        "optimizer_python_us_per_cycle": optimizer_us_per_cycle - kernel,
    }


def budget_ratios(r: dict[str, float], bare_steps_per_s: float) -> dict[str, float]:
    """The budget's layers in bare JSBSim steps (those of ``r`` that were measured):
    ``planner_cycle_bare_steps_lgvf_only``, ``planner_cycle_bare_steps_without_optimizer``,
    ``optimizer_kernel_bare_steps`` and ``optimizer_python_bare_steps``."""
    per_ms = bare_steps_per_s / 1000.0
    per_us = bare_steps_per_s / 1e6
    keys = (
        ("planner_cycle_bare_steps_lgvf_only", "planner_ms_mean_lgvf_only", per_ms),
        ("planner_cycle_bare_steps_without_optimizer", "planner_ms_mean_without_optimizer", per_ms),
        ("optimizer_kernel_bare_steps", "optimizer_kernel_us_per_cycle", per_us),
        ("optimizer_python_bare_steps", "optimizer_python_us_per_cycle", per_us),
    )
    return {name: r[key] * scale for name, key, scale in keys if key in r}
