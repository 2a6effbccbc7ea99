"""The target tracker's outputs: the estimate (position, velocity, turn rate and their covariance
at a time) and the innovation statistics of one update (innovation, its covariance, Mahalanobis
distance and NIS)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from flowtrack.planner.types import Vec3


@dataclass(frozen=True, slots=True, eq=False)
class TargetEstimate:
    """The tracker's belief about the body at ``time_s`` (ENU).

    ``position_cov_m2`` (3, 3) m², ``velocity_cov_m2ps2`` (3, 3) (m/s)²; ``turn_rate_rad_s`` is
    ω for the CT model and 0.0 for CV.
    """

    time_s: float
    position_m: Vec3
    velocity_mps: Vec3
    position_cov_m2: np.ndarray
    velocity_cov_m2ps2: np.ndarray
    turn_rate_rad_s: float = 0.0


@dataclass(frozen=True, slots=True, eq=False)
class UpdateDiagnostics:
    """Innovation statistics of one fix: ``innovation_m`` (3,) m, ``innovation_cov_m2`` (3, 3)."""

    time_s: float
    innovation_m: np.ndarray
    innovation_cov_m2: np.ndarray
    mahalanobis: float
    nis: float
