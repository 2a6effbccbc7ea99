"""The obstacles near the UAV: a uniform grid over the obstacles' bounding spheres, and the local
set of obstacles a planning cycle works on, so that a cycle's cost follows the obstacles around
the UAV and not the size of the map.

An obstacle is *active* in a cycle when its surrogate lies within ``sensing_range_m`` of the UAV,
measured to its centre less its largest semi-axis (flowtrack.planner.avoidance.avoider).  The
local set holds every obstacle that can be active while the UAV stays within ``move_m`` of the
point the set was built at: the static obstacles within ``sensing_range_m + hysteresis_m`` of it
(found through the grid), and every moving or pop-up obstacle.  It is rebuilt once the UAV has
moved ``move_m`` = ``hysteresis_m - SLACK_M`` away.  An obstacle left out is at least
``sensing_range_m + SLACK_M`` from the UAV's surface distance there (the triangle inequality), so
the cycle's active obstacles are exactly those of a scan over the whole map, in the same
(obstacle list) order, and every kernel that sees only them computes the same bits.
"""

from __future__ import annotations

import math

import numpy as np

# Metres of the hysteresis kept in reserve against rounding (the distances are O(1e5) m at most:
# their rounding is O(1e-11) m).
SLACK_M = 1.0
# The hysteresis: a share of the sensing range, at least MIN_HYSTERESIS_M.
HYSTERESIS_SHARE = 0.5
MIN_HYSTERESIS_M = 50.0
# A sphere whose bounding square covers more cells than this is kept aside and offered to every
# query (the exact test decides), so one vast obstacle cannot fill the grid.
MAX_CELLS_PER_SPHERE = 4096


def reach_test(centers: np.ndarray, extent: np.ndarray, p, reach_m: float) -> np.ndarray:
    """(K,) bool: ‖centers[i] − p‖ − extent[i] ≤ reach_m (the within-range test, in numpy)."""
    d = centers - np.asarray(p, float)
    return np.sqrt(d[:, 0] * d[:, 0] + d[:, 1] * d[:, 1] + d[:, 2] * d[:, 2]) - extent <= reach_m


class ObstacleGrid:
    """A uniform grid of square cells of side ``cell_m`` in (x, y) over spheres (``centers``
    (N, 3), ``radii`` (N,)): each sphere is listed in every cell its bounding square touches.

    :meth:`near` returns, in increasing order, the indices i with ‖c_i − p‖ − r_i ≤ reach_m:
    the same set as :func:`reach_test` over all N, from the cells within reach only (and the
    spheres too large for cells, MAX_CELLS_PER_SPHERE).
    """

    def __init__(self, centers: np.ndarray, radii: np.ndarray, cell_m: float):
        c = np.asarray(centers, float).reshape(-1, 3)
        r = np.asarray(radii, float).reshape(-1)
        self.centers = c
        self.radii = r
        self.cell_m = float(cell_m)
        self._keys = np.zeros(0, np.int64)
        self._owners = np.zeros(0, np.int64)
        self.origin = np.zeros(2, np.int64)
        self.shape = (0, 0)
        lo = np.floor((c[:, :2] - r[:, None]) / self.cell_m).astype(np.int64)
        hi = np.floor((c[:, :2] + r[:, None]) / self.cell_m).astype(np.int64)
        span = (hi - lo + 1).astype(float)
        big = span[:, 0] * span[:, 1] > MAX_CELLS_PER_SPHERE
        self._big = np.flatnonzero(big)
        small = np.flatnonzero(~big)
        if small.size == 0:
            return
        lo, hi = lo[small], hi[small]
        self.origin = lo.min(axis=0)
        lo -= self.origin
        hi -= self.origin
        self.shape = (int(hi[:, 0].max()) + 1, int(hi[:, 1].max()) + 1)
        nx = hi[:, 0] - lo[:, 0] + 1
        ny = hi[:, 1] - lo[:, 1] + 1
        count = nx * ny
        owners = np.repeat(small.astype(np.int64), count)
        offset = np.arange(owners.size, dtype=np.int64) - np.repeat(np.cumsum(count) - count, count)
        row = np.repeat(np.arange(small.size, dtype=np.int64), count)
        ix = lo[row, 0] + offset % nx[row]
        iy = lo[row, 1] + offset // nx[row]
        keys = ix * self.shape[1] + iy
        order = np.argsort(keys, kind="stable")
        self._keys = keys[order]
        self._owners = owners[order]

    def candidates(self, p, reach_m: float) -> np.ndarray:
        """Sorted indices of the spheres listed in the cells within ``reach_m`` of ``p`` in (x, y)
        (a superset of :meth:`near`)."""
        x, y = float(p[0]), float(p[1])
        if not (math.isfinite(x) and math.isfinite(y) and math.isfinite(reach_m)):
            return np.arange(self.centers.shape[0], dtype=np.int64)  # the exact test decides
        parts = [self._big]
        if self._keys.size == 0:
            return self._big
        cell = self.cell_m
        ox, oy = int(self.origin[0]), int(self.origin[1])
        x0 = max(math.floor((x - reach_m) / cell) - ox, 0)
        x1 = min(math.floor((x + reach_m) / cell) - ox, self.shape[0] - 1)
        y0 = max(math.floor((y - reach_m) / cell) - oy, 0)
        y1 = min(math.floor((y + reach_m) / cell) - oy, self.shape[1] - 1)
        if x0 <= x1 and y0 <= y1:
            rows = np.arange(x0, x1 + 1, dtype=np.int64) * self.shape[1]
            start = np.searchsorted(self._keys, rows + y0, side="left")
            end = np.searchsorted(self._keys, rows + y1, side="right")
            parts += [self._owners[a:b] for a, b in zip(start.tolist(), end.tolist()) if b > a]
        return np.unique(np.concatenate(parts))

    def near(self, p, reach_m: float) -> np.ndarray:
        """Sorted indices i with ‖c_i − p‖ − r_i ≤ ``reach_m`` (:func:`reach_test`)."""
        idx = self.candidates(p, reach_m)
        if idx.size == 0:
            return idx
        return idx[reach_test(self.centers[idx], self.radii[idx], p, reach_m)]


class LocalSet:
    """The obstacles a cycle works on (module docstring): ``ids`` (L,) their sorted indices in the
    planner's obstacle list, rebuilt by :meth:`update` when the UAV has moved far enough.

    Parameters
    ----------
    centers, extent : (N, 3) centres and (N,) largest semi-axes of the surrogates, m.
    dynamic : (N,) bool, the obstacles whose knowledge changes in time (always in the set).
    range_m : the sensing range, m.
    """

    def __init__(self, centers: np.ndarray, extent: np.ndarray, dynamic: np.ndarray, range_m: float):
        self.range_m = float(range_m)
        self.hysteresis_m = max(HYSTERESIS_SHARE * self.range_m, MIN_HYSTERESIS_M)
        self.move_m = self.hysteresis_m - SLACK_M
        dynamic = np.asarray(dynamic, bool)
        self._static_ids = np.flatnonzero(~dynamic)
        self._dynamic_ids = np.flatnonzero(dynamic)
        self.grid = ObstacleGrid(
            np.asarray(centers, float)[self._static_ids],
            np.asarray(extent, float)[self._static_ids],
            max(self.range_m, MIN_HYSTERESIS_M),
        )
        self.ids: np.ndarray | None = None
        self.rebuilds = 0  # how often the set was built (flowtrack bench)
        self._ref: tuple[float, float, float] | None = None

    def update(self, p) -> bool:
        """Rebuild the set around ``p`` if the UAV has moved ``move_m`` from where it was built;
        True when ``ids`` changed."""
        x, y, z = float(p[0]), float(p[1]), float(p[2])
        if self._ref is not None:
            dx, dy, dz = x - self._ref[0], y - self._ref[1], z - self._ref[2]
            if dx * dx + dy * dy + dz * dz <= self.move_m * self.move_m:
                return False
        self._ref = (x, y, z)
        self.rebuilds += 1
        near = self._static_ids[self.grid.near((x, y, z), self.range_m + self.hysteresis_m)]
        ids = np.union1d(near, self._dynamic_ids).astype(np.int64)
        if self.ids is not None and np.array_equal(ids, self.ids):
            return False
        self.ids = ids
        return True
