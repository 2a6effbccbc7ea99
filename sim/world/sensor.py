"""The sensor: noisy position fixes of the target and of moving obstacles.

Noise is drawn from the run's one seeded ``numpy.random.Generator``, in a fixed order (the
target first, then moving obstacles in file order) so a seed gives the same fixes everywhere.
"""

from __future__ import annotations

import numpy as np

from flowtrack.planner.types import Fix


class PositionSensor:
    def __init__(self, noise_m: float, rng: np.random.Generator):
        self.noise_m = noise_m
        self.rng = rng

    def fix(self, time_s: float, true_position_m: np.ndarray) -> Fix:
        noisy = true_position_m + self.rng.normal(0.0, self.noise_m, 3) if self.noise_m > 0 else true_position_m
        return Fix(time_s, (float(noisy[0]), float(noisy[1]), float(noisy[2])))
