"""Planners that go wrong during a run (tests/planner/test_planner_kinds.py)."""

import math

from flowtrack.planner import Guidance


class Raising:
    """Raises on its third cycle."""

    def __init__(self, config, limits, obstacles):
        self.limits, self.cycles = limits, 0

    def update(self, time_s, uav, target_fix, obstacle_fixes):
        self.cycles += 1
        if self.cycles == 3:
            raise RuntimeError("lost the target\nbadly")
        v = self.limits.speed_mps
        return Guidance(time_s, (v, 0.0, 0.0), 0.0, 0.0, 0.0, v)


class NotFinite:
    """Returns a NaN velocity from t = 1 s on."""

    def __init__(self, config, limits, obstacles):
        self.limits = limits

    def update(self, time_s, uav, target_fix, obstacle_fixes):
        v = self.limits.speed_mps
        x = math.nan if time_s >= 1.0 else v
        return Guidance(time_s, (x, 0.0, 0.0), 0.0, 0.0, 0.0, v)


class NoUpdate:
    """Has no update method."""

    def __init__(self, config, limits, obstacles):
        pass
