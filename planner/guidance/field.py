"""The LGVF from Python, at one point: the guidance velocity and the course-rate feed-forward.

Thin wrappers of the kernels of :mod:`flowtrack.planner.guidance.lgvf` (formulas and symbols
there) that take the planner's units and enums and convert them for one call.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from flowtrack.planner.guidance.lgvf import (
    COURSE_RATE_STEP_S,
    LgvfField,
    course_rate_kernel,
    lgvf_kernel,
    orbit_sign_of,
)
from flowtrack.planner.types import LgvfMode, Orbit

__all__ = ["lgvf_velocity", "course_rate_feedforward"]


def _kernel_args(
    position_m: Sequence[float],
    target_position_m: Sequence[float],
    target_velocity_mps: Sequence[float],
    standoff_radius_m: float,
    standoff_height_m: float,
    height_scale_m: float,
    max_climb_rad: float,
    speed_mps: float,
    orbit: Orbit,
    mode: LgvfMode,
) -> tuple[float, float, float, tuple[float, float, float, float, float, float], LgvfField]:
    """(px, py, pz, target, field) of the kernels for the wrappers' arguments."""
    target = (
        float(target_position_m[0]),
        float(target_position_m[1]),
        float(target_position_m[2]),
        float(target_velocity_mps[0]),
        float(target_velocity_mps[1]),
        float(target_velocity_mps[2]),
    )
    field = LgvfField(
        float(standoff_radius_m),
        float(standoff_height_m),
        float(height_scale_m),
        math.tan(max_climb_rad),
        float(speed_mps),
        orbit_sign_of(orbit),
        mode.code,
    )
    return float(position_m[0]), float(position_m[1]), float(position_m[2]), target, field


def lgvf_velocity(
    position_m: Sequence[float],
    target_position_m: Sequence[float],
    target_velocity_mps: Sequence[float],
    standoff_radius_m: float,
    standoff_height_m: float,
    height_scale_m: float,
    max_climb_rad: float,
    speed_mps: float,
    orbit: Orbit,
    mode: LgvfMode = LgvfMode.THREE_D,
) -> np.ndarray:
    """Guidance velocity of the LGVF at one UAV position.

    Parameters
    ----------
    position_m : (3,) UAV position, ENU, m.
    target_position_m : (3,) estimated target position, ENU, m.
    target_velocity_mps : (3,) estimated target velocity, ENU, m/s.
    standoff_radius_m : r_d, m.
    standoff_height_m : h*, height above the target, m.
    height_scale_m : H_s, m.
    max_climb_rad : γ_c, largest climb/dive angle the field commands relative to the target
        (pass min(max climb, max dive)), rad.
    speed_mps : V0, m/s.
    orbit : loiter direction.
    mode : the 3-D field or the planar field with the altitude law.

    Returns
    -------
    (3,) float array, ENU, m/s, with norm ``speed_mps``.

    Examples
    --------
    >>> u = lgvf_velocity((150.0, 0.0, 100.0), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0),
    ...                   150.0, 100.0, 40.0, 0.26, 20.0, Orbit.CCW)
    >>> [round(float(v), 9) + 0.0 for v in u]   # on the circle: due north, counter-clockwise
    [0.0, 20.0, 0.0]
    """
    ux, uy, uz = lgvf_kernel(
        *_kernel_args(
            position_m,
            target_position_m,
            target_velocity_mps,
            standoff_radius_m,
            standoff_height_m,
            height_scale_m,
            max_climb_rad,
            speed_mps,
            orbit,
            mode,
        )
    )
    return np.array((ux, uy, uz))


def course_rate_feedforward(
    position_m: Sequence[float],
    target_position_m: Sequence[float],
    target_velocity_mps: Sequence[float],
    standoff_radius_m: float,
    standoff_height_m: float,
    height_scale_m: float,
    max_climb_rad: float,
    speed_mps: float,
    orbit: Orbit,
    step_s: float = COURSE_RATE_STEP_S,
    mode: LgvfMode = LgvfMode.THREE_D,
) -> float:
    """Course rate χ̇ (rad/s, + = counter-clockwise) of the LGVF along its own flow.

    Same arguments as :func:`lgvf_velocity` (``mode`` too); ``step_s`` is the half-width of the central
    difference (s).  On the loiter circle of a stationary target this is σ·V0/r_d.  Near
    r = 0 the field turns quickly (it reverses across the circle interior), so the value can
    exceed the airframe's turn rate there: the autopilot must saturate it.
    """
    return course_rate_kernel(
        *_kernel_args(
            position_m,
            target_position_m,
            target_velocity_mps,
            standoff_radius_m,
            standoff_height_m,
            height_scale_m,
            max_climb_rad,
            speed_mps,
            orbit,
            mode,
        ),
        float(step_s),
    )
