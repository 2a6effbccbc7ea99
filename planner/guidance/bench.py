"""Speed of the LGVF's Python entry points (not part of ``flowtrack bench``'s fixed set):
``.venv/bin/python -m flowtrack.planner.guidance.bench`` prints µs per call."""

from __future__ import annotations

import time

import numpy as np

from flowtrack.planner.guidance.field import course_rate_feedforward, lgvf_velocity
from flowtrack.planner.guidance.lgvf import MODE_3D, LgvfField, lgvf_kernel
from flowtrack.planner.types import Orbit


def bench(n_calls: int = 20000) -> dict[str, float]:
    """Microseconds per call of the Python wrappers and of the kernel from Python (median of 5)."""
    rng = np.random.default_rng(0)
    pts = rng.uniform(-500.0, 500.0, (n_calls, 3))
    tp, tv = (10.0, -5.0, 0.0), (3.0, 4.0, 0.0)
    lgvf_velocity(pts[0], tp, tv, 150.0, 100.0, 40.0, 0.26, 20.0, Orbit.CCW)  # JIT warm-up
    course_rate_feedforward(pts[0], tp, tv, 150.0, 100.0, 40.0, 0.26, 20.0, Orbit.CCW)

    def timed(fn) -> float:
        runs = []
        for _ in range(5):
            t0 = time.perf_counter()
            fn()
            runs.append((time.perf_counter() - t0) / n_calls * 1e6)
        return float(np.median(runs))

    def wrapper():
        for p in pts:
            lgvf_velocity(p, tp, tv, 150.0, 100.0, 40.0, 0.26, 20.0, Orbit.CCW)

    def rate():
        for p in pts:
            course_rate_feedforward(p, tp, tv, 150.0, 100.0, 40.0, 0.26, 20.0, Orbit.CCW)

    rows = [tuple(float(v) for v in p) for p in pts]
    target = (10.0, -5.0, 0.0, 3.0, 4.0, 0.0)
    field = LgvfField(150.0, 100.0, 40.0, 0.26, 20.0, 1.0, MODE_3D)

    def kernel():
        for x, y, z in rows:
            lgvf_kernel(x, y, z, target, field)

    return {
        "lgvf_velocity_us": timed(wrapper),
        "course_rate_feedforward_us": timed(rate),
        "lgvf_kernel_from_python_us": timed(kernel),
    }


if __name__ == "__main__":
    for name, value in bench().items():
        print(f"{name}: {value:.2f}")
