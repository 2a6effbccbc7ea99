"""Speed of the tracker (not part of ``flowtrack bench``'s fixed set):
``.venv/bin/python -m flowtrack.planner.estimation.bench`` prints µs per update and per
30-step predict_path."""

from __future__ import annotations

import time

import numpy as np

from flowtrack.planner.estimation.tracker import TargetTracker
from flowtrack.planner.types import Fix, MotionModel, as_vec3


def bench(n_fixes: int = 2000) -> dict[str, float]:
    """Microseconds per tracker update (CV, CT) and per 30-step predict_path (median of 5)."""
    rng = np.random.default_rng(0)
    times = np.cumsum(rng.uniform(0.05, 0.15, n_fixes))
    circle = np.column_stack([np.cos(0.1 * times), np.sin(0.1 * times), np.zeros(n_fixes)])
    positions = 100.0 * circle + rng.normal(0, 5.0, (n_fixes, 3))  # 10 m/s on a 100 m circle
    fixes = [Fix(float(t), as_vec3(p)) for t, p in zip(times, positions)]
    out: dict[str, float] = {}
    for model in MotionModel:
        runs, path_runs = [], []
        for _ in range(5):
            trk = TargetTracker(model, 5.0, 0.5, ground_target=True)
            t0 = time.perf_counter()
            for fix in fixes:
                trk.update(fix)
            runs.append((time.perf_counter() - t0) / n_fixes * 1e6)
            fix_time_s = trk.time_s
            assert fix_time_s is not None  # the fixes above
            t0 = time.perf_counter()
            for _ in range(200):
                trk.predict_path(fix_time_s, 30, 0.5)
            path_runs.append((time.perf_counter() - t0) / 200 * 1e6)
        out[f"update_{model.value}_us"] = float(np.median(runs))
        out[f"predict_path30_{model.value}_us"] = float(np.median(path_runs))
    return out


if __name__ == "__main__":
    for name, value in bench().items():
        print(f"{name}: {value:.1f}")
