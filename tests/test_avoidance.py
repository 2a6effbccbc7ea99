"""planner/avoidance.py: which obstacles are active."""

from __future__ import annotations

import numpy as np


def test_within_range_is_the_numpy_range_test():
    """planner/avoidance.within_range (the active mask's range test) is the numpy expression
    it replaced, on every point: ‖c − p‖ − extent ≤ range."""
    from flowtrack.planner.avoidance import within_range

    rng = np.random.default_rng(8)
    centers = rng.uniform(-2000.0, 2000.0, (40, 3))
    extent = rng.uniform(5.0, 300.0, 40)
    out = np.empty(40, np.bool_)
    hits = 0
    for _ in range(2000):
        p = rng.uniform(-2500.0, 2500.0, 3)
        r = float(rng.uniform(100.0, 1500.0))
        d = centers - p[None, :]
        ref = np.sqrt((d * d).sum(axis=1)) - extent
        within_range(centers, float(p[0]), float(p[1]), float(p[2]), extent, r, out)
        assert np.array_equal(out, ref <= r)
        # and on the boundary itself (the distance is the range): the same rounding
        within_range(centers, float(p[0]), float(p[1]), float(p[2]), extent, float(ref[0]), out)
        assert np.array_equal(out, ref <= ref[0])
        hits += int(out.sum())
    assert hits > 1000
