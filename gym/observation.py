"""The observation of :class:`flowtrack.gym.env.TrackEnv`: what a planner sees, in fixed size.

- ``uav`` (9,): position (3) m ENU, ground velocity (3) m/s, course rad, climb rad, airspeed m/s;
- ``target`` (7,): the target's position relative to the UAV (3) m, its velocity (3) m/s and the
  age of that information (1) s.  ``target="fix"``: the last noisy fix (velocity 0); ``"ekf"``:
  the EKF's estimate at the cycle time (the tracker of LGVF-IFDS).  All zero and age −1 before
  the first fix;
- ``obstacles`` (K, 8): the K nearest known obstacles by radial distance to their surrogate
  (inflated by ``safety_margin_m``; moving ones at their EKF estimate): the surrogate's centre
  relative to the UAV (3) m, its semi-axes (3) m, the radial distance (1) m, and 1 (present) or
  0 (an empty slot, all zero).
"""

from __future__ import annotations

import numpy as np
from gymnasium import spaces

from flowtrack.planner.baselines.common import Surrogates, Trackers, radial_distance
from flowtrack.planner.types import Fix, UavState

UAV_SIZE, TARGET_SIZE, OBSTACLE_SIZE = 9, 7, 8
#: The ``target`` option: the last noisy fix, or the EKF's estimate.
TARGET_MODES = ("fix", "ekf")


def observation_space(k: int) -> spaces.Dict:
    inf = np.inf
    return spaces.Dict(
        {
            "uav": spaces.Box(-inf, inf, (UAV_SIZE,), np.float64),
            "target": spaces.Box(-inf, inf, (TARGET_SIZE,), np.float64),
            "obstacles": spaces.Box(-inf, inf, (k, OBSTACLE_SIZE), np.float64),
        }
    )


class Observer:
    """Builds observations from the fixes a planner gets; keeps the EKFs and the last fix."""

    def __init__(self, config, obstacles, k: int, target: str):
        self.k, self.mode = k, target
        self.trackers = Trackers(config, obstacles)
        self.trackers.warm_up()  # the EKF's kernels compiled (or loaded) now, not in the first step
        self.surrogates = Surrogates(config, obstacles)
        self.last_fix: Fix | None = None

    def estimate(self, time_s: float):
        """The EKF's estimate of the target at ``time_s`` (a TargetEstimate; None before the first fix)."""
        return self.trackers.target_at(time_s)

    def observe(self, time_s: float, uav: UavState, target_fix: Fix | None, obstacle_fixes) -> dict:
        self.trackers.update(target_fix, obstacle_fixes)
        if target_fix is not None:
            self.last_fix = target_fix
        p = np.asarray(uav.position_m, float)
        u = np.array([*uav.position_m, *uav.velocity_mps, uav.course_rad, uav.climb_rad, uav.airspeed_mps])
        t = np.zeros(TARGET_SIZE)
        t[6] = -1.0
        if self.last_fix is not None:
            if self.mode == "ekf":
                est = self.trackers.target_at(time_s)
                assert est is not None, "the tracker has had a fix (last_fix)"
                t[:3], t[3:6] = np.asarray(est.position_m) - p, est.velocity_mps
                t[6] = time_s - self.last_fix.time_s
            else:
                t[:3] = np.asarray(self.last_fix.position_m) - p
                t[6] = time_s - self.last_fix.time_s
        o = np.zeros((self.k, OBSTACLE_SIZE))
        placed = [(radial_distance(ob.surrogate, p), ob) for ob in self.surrogates.at(time_s, self.trackers)]
        placed.sort(key=lambda x: x[0])
        for i, (rho, ob) in enumerate(placed[: self.k]):
            s = ob.surrogate
            o[i] = (*(np.asarray(s.center_m) - p), *s.semi_axes_m, rho, 1.0)
        return {"uav": u, "target": t, "obstacles": o}
