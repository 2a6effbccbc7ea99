"""Typed messages that cross the planner boundary.

Frames and units everywhere in flowtrack: SI units, radians, and the local ENU world frame
(x east, y north, z up, metres; z = 0 is the ground at the scenario origin).

Angles inside the code follow the ENU mathematical convention: a course or yaw of 0 points
east (+x) and grows counter-clockwise seen from above, so ``course_rad = atan2(v_north,
v_east)``.  Compass headings (0 = north, clockwise) exist only in scenario files and in the
JSBSim adapter; :func:`course_from_compass_deg` is the one conversion.

The planner sees only what these messages carry: the UAV's own state, noisy position fixes of
the target and of moving obstacles, and the geometry of obstacles it has been told about.  It
never sees ground truth.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass, field
from enum import Enum, IntEnum
from typing import NamedTuple, SupportsFloat

import numpy as np

Vec3 = tuple[float, float, float]


def as_vec3(v: Iterable[SupportsFloat]) -> Vec3:
    """The three components of ``v`` (a tuple, a list, an array) as a tuple of Python floats."""
    x, y, z = v
    return (float(x), float(y), float(z))


GRAVITY_MPS2 = 9.80665


def course_from_compass_deg(heading_deg: float) -> float:
    """ENU course angle (rad, from east, counter-clockwise) of a compass heading in degrees."""
    return math.atan2(math.cos(math.radians(heading_deg)), math.sin(math.radians(heading_deg)))


def compass_deg_from_course(course_rad: float) -> float:
    """Compass heading in degrees [0, 360) of an ENU course angle."""
    return math.degrees(math.pi / 2.0 - course_rad) % 360.0


def wrap_pi(angle_rad: float) -> float:
    """Wrap an angle to [-pi, pi)."""
    return (angle_rad + math.pi) % (2.0 * math.pi) - math.pi


class Shape(Enum):
    """Obstacle shapes of the scenario contract."""

    SPHERE = "sphere"
    ELLIPSOID = "ellipsoid"
    CYLINDER = "cylinder"
    CONE = "cone"
    BOX = "box"
    SUPERELLIPSOID = "superellipsoid"


@dataclass(frozen=True, slots=True)
class ObstacleGeometry:
    """The true shape of one obstacle, placed in the ENU world.

    ``anchor_m`` is the obstacle's reference point: the centre for sphere, ellipsoid and
    superellipsoid; the centre of the bottom face for cylinder, cone and box.  Moving
    obstacles move their anchor; sensor fixes of a moving obstacle are fixes of its anchor.

    Fields that a shape does not use keep their defaults:

    - sphere: ``radius_m``
    - ellipsoid: ``semi_axes_m`` (a, b, c along x, y, z)
    - cylinder, cone: ``radius_m``, ``height_m`` (the cone's apex is ``height_m`` above the base)
    - box: ``size_m`` (lx, ly, lz), ``yaw_rad`` (counter-clockwise about z; at 0 lx runs along x)
    - superellipsoid: ``semi_axes_m``, ``exponents`` (p, q, r) of
      Γ = (dx/a)^(2p) + (dy/b)^(2q) + (dz/c)^(2r)
    """

    shape: Shape
    anchor_m: Vec3
    radius_m: float = 0.0
    height_m: float = 0.0
    semi_axes_m: Vec3 = (0.0, 0.0, 0.0)
    size_m: Vec3 = (0.0, 0.0, 0.0)
    exponents: Vec3 = (1.0, 1.0, 1.0)
    yaw_rad: float = 0.0

    def moved_to(self, anchor_m: Vec3) -> "ObstacleGeometry":
        """The same shape with its anchor at ``anchor_m``."""
        return ObstacleGeometry(
            self.shape,
            as_vec3(anchor_m),
            self.radius_m,
            self.height_m,
            self.semi_axes_m,
            self.size_m,
            self.exponents,
            self.yaw_rad,
        )


@dataclass(frozen=True, slots=True)
class KnownObstacle:
    """What the planner is told about one obstacle.

    Static obstacles: their geometry is known exactly.  Moving obstacles (``moving``): the
    shape is known but its placement is not; the planner must estimate the anchor from fixes.
    Pop-ups (``appear_s``): the planner must ignore the obstacle before ``appear_s`` and after
    ``disappear_s``.
    """

    name: str
    geometry: ObstacleGeometry
    moving: bool = False
    appear_s: float | None = None
    disappear_s: float | None = None

    def known_at(self, time_s: float) -> bool:
        if self.appear_s is not None and time_s < self.appear_s:
            return False
        if self.disappear_s is not None and time_s >= self.disappear_s:
            return False
        return True


@dataclass(frozen=True, slots=True)
class Fix:
    """One noisy position measurement (ENU, m) taken at ``time_s``."""

    time_s: float
    position_m: Vec3


@dataclass(frozen=True, slots=True)
class UavState:
    """The UAV's own navigation state, as the planner and autopilot see it.

    ``velocity_mps`` is the ground velocity (ENU).  ``course_rad`` and ``climb_rad`` are the
    direction of the ground velocity; ``yaw_rad`` is where the nose points (ENU convention).
    ``roll_rad`` and ``pitch_rad`` keep the aerospace sense: positive roll lowers the right
    wing (a right, clockwise turn), positive pitch raises the nose.
    """

    time_s: float
    position_m: Vec3
    velocity_mps: Vec3
    airspeed_mps: float
    course_rad: float
    climb_rad: float
    roll_rad: float = 0.0
    pitch_rad: float = 0.0
    yaw_rad: float = 0.0


class Orbit(Enum):
    CCW = "ccw"
    CW = "cw"

    @property
    def sign(self) -> float:
        """σ of the LGVF kernels: +1.0 counter-clockwise, -1.0 clockwise."""
        return 1.0 if self is Orbit.CCW else -1.0


class LgvfMode(Enum):
    """The LGVF of docs/method.md §3: ``"3d"`` the height-augmented field (Form B), ``"2d"`` the
    planar Lawrence/Frew field with a separate saturating altitude law.  Kernels take
    :attr:`code` (the ``mode`` field of :class:`LgvfParams`)."""

    THREE_D = "3d"
    TWO_D = "2d"

    @property
    def code(self) -> int:
        """The integer the kernels compare (numba freezes module globals, not Enums)."""
        return 0 if self is LgvfMode.THREE_D else 1


class Avoidance(Enum):
    IFDS = "ifds"
    NONE = "none"


class HorizonMode(Enum):
    """How the optimiser sets its horizon N_k (docs/method.md §6.3): by the encounter rule, or
    always N_max (the ablation's fixed horizon)."""

    VARYING = "varying"
    FIXED = "fixed"


class MotionModel(Enum):
    """Process model of the target/threat EKF."""

    CONSTANT_VELOCITY = "cv"
    COORDINATED_TURN = "ct"


@dataclass(frozen=True, slots=True)
class UavLimits:
    """Flight envelope the planner must respect (all angles positive numbers)."""

    speed_mps: float
    max_bank_rad: float
    max_climb_rad: float
    max_dive_rad: float
    min_altitude_m: float
    max_altitude_m: float

    @property
    def max_turn_rate_rad_s(self) -> float:
        """Turn rate of a level coordinated turn at ``max_bank_rad`` and ``speed_mps``."""
        return GRAVITY_MPS2 * math.tan(self.max_bank_rad) / self.speed_mps


@dataclass(frozen=True, slots=True)
class ObstacleCoefficients:
    """IFDS coefficients (ρ0, σ0, θ) in force for one obstacle during a planning cycle."""

    name: str
    rho0: float
    sigma0: float
    theta_rad: float


class EscapeTurn(IntEnum):
    """The turn-feasibility guard's decision (docs/method.md §6.7).  The value is the turn's
    sign: +1 a full-rate left (counter-clockwise) turn, -1 right, 0 follow the flow."""

    NONE = 0
    LEFT = 1
    RIGHT = -1


class Fluid(IntEnum):
    """The original fluid a guard rollout follows: the LGVF towards the predicted target (the
    planner) or a sink at a goal (the classic IFDS setting).  Kernels take ``int(fluid)``."""

    SINK = 0
    LGVF = 1


@dataclass(frozen=True, slots=True, eq=False)
class PlannerDiagnostics:
    """What the planner believed and chose during one cycle (for metrics and recordings).

    Arrays: ``target_position_cov_m2`` (3, 3); ``predicted_target_m`` (N, 3) ENU;
    ``planned_path_m`` (M, 3) ENU, the rollout of the chosen coefficients (empty if none).
    ``guard_flow_margin_m``, ``guard_margin_m``: the turn guard's look-ahead margins of the flow
    and of the manoeuvre it chose (m; +inf with no obstacle in reach, NaN without a guard).
    """

    target_position_m: Vec3
    target_velocity_mps: Vec3
    target_position_cov_m2: np.ndarray
    predicted_target_m: np.ndarray
    planned_path_m: np.ndarray
    lgvf_velocity_mps: Vec3
    coefficients: tuple[ObstacleCoefficients, ...] = ()
    horizon_steps: int = 0
    obstacle_estimates_m: tuple[tuple[str, Vec3], ...] = ()
    escape_turn: EscapeTurn = EscapeTurn.NONE
    guard_flow_margin_m: float = math.nan
    guard_margin_m: float = math.nan


@dataclass(frozen=True, slots=True, eq=False)
class Guidance:
    """The planner's output for one cycle: what the autopilot (or point-mass) should fly.

    ``velocity_mps`` is the desired ground velocity (ENU) with ‖·‖ = speed_mps;
    ``course_rad``/``climb_rad`` its direction; ``course_rate_rad_s`` the feed-forward turn
    rate (positive = counter-clockwise/left).
    """

    time_s: float
    velocity_mps: Vec3
    course_rad: float
    climb_rad: float
    course_rate_rad_s: float
    speed_mps: float
    diagnostics: PlannerDiagnostics | None = field(default=None)


# --------------------------------------------------------------------------------------
# Kernel parameters (numba-compatible named tuples: the rollout, guard and IFDS kernels take
# these instead of long positional lists; docs/method.md §6.4, §6.7).
# --------------------------------------------------------------------------------------
class StepLimits(NamedTuple):
    """The rollout's vehicle model: speed ``V0`` m/s, step ``dt`` s, turn per step
    ``dpsi_max`` rad, climb/dive limits ``gam_climb``/``gam_dive`` rad (> 0), altitude band
    ``h_min``..``h_max`` m."""

    V0: float
    dt: float
    dpsi_max: float
    gam_climb: float
    gam_dive: float
    h_min: float
    h_max: float


class LgvfParams(NamedTuple):
    """LGVF parameters of flowtrack.planner.guidance.lgvf.lgvf_kernel: standoff radius ``r_d`` m, height
    ``h_star`` m, scale ``H_s`` m, tan γ_c, orbit sign (+1 CCW), ``mode`` (LgvfMode.code)."""

    r_d: float
    h_star: float
    H_s: float
    tan_gc: float
    orbit_sign: float
    mode: int = 0


class CostWeights(NamedTuple):
    """Weights of the rollout cost (docs/method.md §6.5) and Δγ_max = γ_c + γ_d (rad)."""

    track: float
    avoid: float
    alt: float
    smooth: float
    dgamma_max: float


class ObstacleSet(NamedTuple):
    """K obstacle surrogates as the batched kernels want them (build with
    flowtrack.planner.avoidance.obstacles.obstacle_set).

    centers (K, 3) m ENU now (they move as c + v t); axes (K, 3) m floored at AXES_MIN;
    exps (K, 3) index exponents; yaw, cos_yaw, sin_yaw (K,); vel (K, 3) m/s;
    powers (K, 3) the Γ powers 2 max(p, EXP_MIN); ipow (K, 3) int the same as integers (−1 when
    a power is not a small integer: that obstacle takes the logarithmic path); R (K,) m the
    length scale (a b c)^(1/3); gamma_safe (K,); active (K,) bool.
    """

    centers: np.ndarray
    axes: np.ndarray
    exps: np.ndarray
    yaw: np.ndarray
    cos_yaw: np.ndarray
    sin_yaw: np.ndarray
    vel: np.ndarray
    powers: np.ndarray
    ipow: np.ndarray
    R: np.ndarray
    gamma_safe: np.ndarray
    active: np.ndarray


class ObstacleAt(NamedTuple):
    """One surrogate of an ObstacleSet at one time, as scalars (what an evaluation reads; a
    tuple of scalars crosses kernel calls with no reference counting): centre (cx, cy, cz) m,
    cos ψ, sin ψ, semi-axes a0..a2 m, integer powers n0..n2 (−1: logarithmic path), powers
    e0..e2, length scale R m, velocity (vx, vy, vz) m/s."""

    cx: float
    cy: float
    cz: float
    cos_yaw: float
    sin_yaw: float
    a0: float
    a1: float
    a2: float
    n0: int
    n1: int
    n2: int
    e0: float
    e1: float
    e2: float
    R: float
    vx: float
    vy: float
    vz: float
