"""IFDS superellipsoid surrogates of the true obstacle shapes (docs/method.md §4.1).

A surrogate is Γ(P) = |dx/a|^(2p) + |dy/b|^(2q) + |dz/c|^(2r) in the obstacle body frame
(dx, dy rotated by -yaw about z), with its centre at the geometry's anchor:

============== ========================= ===================== ==============================
shape          centre                    semi-axes before scale exponents (p, q, r)
============== ========================= ===================== ==============================
sphere         centre                    R+m, R+m, R+m          1, 1, 1
ellipsoid      centre                    a+m, b+m, c+m          1, 1, 1  (yaw if given)
cylinder       base centre               R+m, R+m, h+m          1, 1, ``cylinder_r`` (4)
cone           base centre               R+m, R+m, h+m          1, 1, 0.5 (paraboloid)
box            base centre               lx/2+m, ly/2+m, lz+m   ``box_p`` each (2), yaw
superellipsoid centre                    a+m, b+m, c+m          as given (yaw if given)
============== ========================= ===================== ==============================

m is the safety margin.  Grown semi-axes alone do not enclose the true shape dilated by m
(a superellipsoid rounds off the box corners and cylinder rims).  So all three
semi-axes are then scaled by one factor κ, the smallest that puts every point of the dilated
shape D = shape ⊕ ball(m) inside Γ ≤ 1, times (1 + SCALE_PAD).  κ is computed numerically:

* D is convex for every contract shape, and so is {Γ ≤ 1} when all powers 2p, 2q, 2r ≥ 1.
  It therefore suffices that the surrogate holds the boundary points of D that are exposed
  in some direction u: g*(u) + m·u, where g*(u) is the support point of the true shape
  (box: a corner; cylinder: a rim point; cone: a rim point or the apex; smooth shapes: the
  surface point with normal u).  The flat parts of D lie in the convex hull of these.
* For each such point x the factor κ(x) that puts x on the scaled surface solves
  Σ_k |x_k/(κ a_k)|^(e_k) = 1 (Newton in log κ), and κ = max_x κ(x).

Base-anchored shapes (cylinder, cone, box) are centred at the base, so their surrogates are
mirror-symmetric about the base plane and reach as far below it as above (harmless for ground
obstacles; conservative for a floating one).  For the cone, 2r = 1 gives the paraboloid
ρ = a√(1 - |dz|/c), which already encloses a cone of the same base and height.

Measured enclosure factors κ are listed by :func:`surrogate_from_geometry`'s ``scale``.
"""

from __future__ import annotations

import functools
import itertools
from collections.abc import Iterator
from dataclasses import dataclass, field, replace

import numpy as np

# The surface routines keep their import path here (clearance, recordings and tests use it).
from flowtrack.planner.avoidance.superellipsoid import SCALE_PAD as SCALE_PAD
from flowtrack.planner.avoidance.superellipsoid import enclosure_factor, shape_key
from flowtrack.planner.avoidance.superellipsoid import enclosure_scale as enclosure_scale
from flowtrack.planner.avoidance.superellipsoid import fibonacci_sphere as fibonacci_sphere
from flowtrack.planner.avoidance.superellipsoid import superellipsoid_radial_points as superellipsoid_radial_points
from flowtrack.planner.avoidance.superellipsoid import superellipsoid_surface_points as superellipsoid_surface_points
from flowtrack.planner.avoidance.superellipsoid import superellipsoid_unit_normals as superellipsoid_unit_normals
from flowtrack.planner.types import ObstacleGeometry, Shape, Vec3, as_vec3

# Default cylinder z exponent r (docs/method.md §4.1) and box exponent (all three axes).
CYLINDER_R = 4.0
BOX_P = 2.0
CONE_R = 0.5


@dataclass(frozen=True, slots=True)
class Surrogate:
    """One IFDS superellipsoid obstacle (docs/method.md §4.1).

    Attributes
    ----------
    center_m : (x, y, z) ENU m, P_i.
    semi_axes_m : (a, b, c) m, body frame.
    exponents : (p, q, r); Γ uses the powers 2p, 2q, 2r.
    yaw_rad : body yaw about z (CCW, ENU).
    velocity_mps : v_i, ENU m/s (zero if static).
    scale : κ, the enclosure factor applied to the grown semi-axes (diagnostic).
    """

    center_m: Vec3
    semi_axes_m: Vec3
    exponents: Vec3
    yaw_rad: float = 0.0
    velocity_mps: Vec3 = (0.0, 0.0, 0.0)
    scale: float = 1.0

    def moved_to(self, center_m: Vec3, velocity_mps: Vec3 | None = None) -> "Surrogate":
        """The same surrogate at another centre (the anchor of a moving obstacle)."""
        vel = self.velocity_mps if velocity_mps is None else as_vec3(velocity_mps)
        return replace(self, center_m=as_vec3(center_m), velocity_mps=vel)


@dataclass(frozen=True, slots=True, eq=False)
class ObstaclePack:
    """K surrogates as contiguous float64 arrays for the numba kernels of flowtrack.planner.avoidance.ifds.

    centers (K, 3) m ENU; axes (K, 3) m; exps (K, 3); yaw (K,) rad; velocities (K, 3) m/s.
    ``shape_version`` names the static rows (axes, exps, yaw): every :func:`pack` gets a new one,
    and a pack of the same shapes at other centres (:meth:`moved`) keeps it, so caches of what
    follows from the shapes key on it (never on array identity).
    """

    centers: np.ndarray
    axes: np.ndarray
    exps: np.ndarray
    yaw: np.ndarray
    velocities: np.ndarray
    shape_version: int = field(default_factory=lambda: next(_SHAPE_VERSIONS))

    def moved(self, centers: np.ndarray, velocities: np.ndarray) -> "ObstaclePack":
        """The same shapes (and shape version) at other centres and velocities."""
        return ObstaclePack(centers, self.axes, self.exps, self.yaw, velocities, self.shape_version)

    @property
    def size(self) -> int:
        return int(self.centers.shape[0])


_SHAPE_VERSIONS: Iterator[int] = itertools.count(1)


def pack(surrogates) -> ObstaclePack:
    """Pack a sequence of :class:`Surrogate` into an :class:`ObstaclePack`."""
    s = list(surrogates)

    def arr(rows, width):
        a = np.array(rows, dtype=np.float64).reshape(len(s), width)
        return np.ascontiguousarray(a)

    return ObstaclePack(
        centers=arr([x.center_m for x in s], 3),
        axes=arr([x.semi_axes_m for x in s], 3),
        exps=arr([x.exponents for x in s], 3),
        yaw=np.ascontiguousarray(np.array([x.yaw_rad for x in s], dtype=np.float64)),
        velocities=arr([x.velocity_mps for x in s], 3),
    )


def surrogate_from_geometry(
    geometry: ObstacleGeometry,
    safety_margin_m: float,
    velocity_mps: Vec3 = (0.0, 0.0, 0.0),
    *,
    cylinder_r: float = CYLINDER_R,
    box_p: float = BOX_P,
) -> Surrogate:
    """The IFDS surrogate of a true obstacle inflated by ``safety_margin_m`` (see module doc).

    Parameters
    ----------
    geometry : the true shape (flowtrack.planner.types.ObstacleGeometry).
    safety_margin_m : m ≥ 0, clearance the surrogate must add around the true surface.
    velocity_mps : v_i, ENU m/s (moving obstacles).
    cylinder_r, box_p : exponents for the cylinder's z axis and the box's three axes (≥ 1
        keeps the powers ≥ 2; higher values fit tighter but bend the flow more sharply).

    Returns
    -------
    Surrogate whose Γ ≤ 1 region encloses the true shape dilated by the margin.
    """
    m = float(safety_margin_m)
    if m < 0.0:
        raise ValueError(f"safety_margin_m must be >= 0, got {m}")
    shape = geometry.shape
    yaw = 0.0
    if shape is Shape.SPHERE:
        axes = np.full(3, geometry.radius_m + m)
        exps = (1.0, 1.0, 1.0)
    elif shape is Shape.ELLIPSOID:
        axes = np.asarray(geometry.semi_axes_m, float) + m
        exps = (1.0, 1.0, 1.0)
        yaw = geometry.yaw_rad
    elif shape is Shape.SUPERELLIPSOID:
        axes = np.asarray(geometry.semi_axes_m, float) + m
        exps = as_vec3(geometry.exponents)
        yaw = geometry.yaw_rad
    elif shape is Shape.CYLINDER:
        axes = np.array([geometry.radius_m + m, geometry.radius_m + m, geometry.height_m + m])
        exps = (1.0, 1.0, float(cylinder_r))
    elif shape is Shape.CONE:
        axes = np.array([geometry.radius_m + m, geometry.radius_m + m, geometry.height_m + m])
        exps = (1.0, 1.0, CONE_R)
    elif shape is Shape.BOX:
        lx, ly, lz = geometry.size_m
        axes = np.array([0.5 * lx + m, 0.5 * ly + m, lz + m])
        exps = (float(box_p),) * 3
        yaw = geometry.yaw_rad
    else:  # pragma: no cover
        raise ValueError(f"unknown shape {shape}")
    if np.any(axes <= 0.0):
        raise ValueError(f"obstacle has a non-positive extent: {geometry}")
    if m == 0.0 and shape is Shape.SPHERE:
        kappa = 1.0
    else:
        kappa = enclosure_factor(shape_key(geometry), m, as_vec3(axes), as_vec3(exps))
    return Surrogate(
        center_m=as_vec3(geometry.anchor_m),
        semi_axes_m=as_vec3(axes * kappa),
        exponents=as_vec3(exps),
        yaw_rad=float(yaw),
        velocity_mps=as_vec3(velocity_mps),
        scale=float(kappa),
    )


#: The shapes :func:`turn_radius_extra_m` may inflate more (round bodies; docs/method.md §11.4).
ROUND_SHAPES = (Shape.SPHERE, Shape.ELLIPSOID, Shape.SUPERELLIPSOID)


def turn_radius_extra_m(geometry: ObstacleGeometry, margin_m: float, turn_radius_m: float, most_m: float) -> float:
    """The extra inflation of ``turn_radius_margin_m`` (the key ``most_m``) for a static obstacle
    inflated by ``margin_m``: min(most_m, turn_radius_m − (horizontal half-width + margin_m)) for
    a round shape (ROUND_SHAPES) narrower than the turn radius, else 0."""
    if most_m <= 0.0 or geometry.shape not in ROUND_SHAPES:
        return 0.0
    if geometry.shape is Shape.SPHERE:
        half_width = geometry.radius_m
    else:
        half_width = min(geometry.semi_axes_m[0], geometry.semi_axes_m[1])
    return min(most_m, max(0.0, turn_radius_m - half_width - margin_m))


@functools.lru_cache(maxsize=1024)
def cached_surrogate(geometry: ObstacleGeometry, safety_margin_m: float) -> Surrogate:
    """:func:`surrogate_from_geometry` (default exponents, no velocity), computed once per
    process for each (geometry, margin): a batch worker or a benchmark flying the same
    obstacles again gets the same (immutable) surrogate without the fit (what one costs by shape:
    the fit_ms_<shape> keys of ``flowtrack bench --json --only clutter``)."""
    return surrogate_from_geometry(geometry, float(safety_margin_m))
