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
import math
from collections.abc import Iterator
from dataclasses import dataclass, field, replace

import numpy as np

from flowtrack.planner.types import ObstacleGeometry, Shape, Vec3, as_vec3

# Relative pad on κ: covers the sampling error of D's boundary (chord sag between sample
# directions, ≲ 1e-4 relative with the sample counts below) so that Γ ≤ 1 holds on all of D.
SCALE_PAD = 1e-3
# Directions sampled on the unit sphere for exposed points of D.
N_DIRECTIONS = 3000
# Newton iterations of the monotone log-space root finds (quadratic once close; 1e-15).
NEWTON_ITERS = 14
# Rim samples of cylinders and cones (chord sag R(1 - cos(π/N)) ≈ 4e-5 R).
N_RIM = 360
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


def fibonacci_sphere(n: int) -> np.ndarray:
    """n near-uniform unit vectors (n, 3)."""
    k = np.arange(n) + 0.5
    z = 1.0 - 2.0 * k / n
    r = np.sqrt(np.maximum(0.0, 1.0 - z * z))
    phi = math.pi * (3.0 - math.sqrt(5.0)) * k
    return np.column_stack([r * np.cos(phi), r * np.sin(phi), z])


def _rot_z(yaw: float) -> np.ndarray:
    c, s = math.cos(yaw), math.sin(yaw)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def superellipsoid_surface_points(axes, exps, n: int) -> np.ndarray:
    """Points (n, 3) on Σ|x_k/a_k|^(2p_k) = 1 (body frame), by radial projection of
    near-uniform directions (:func:`superellipsoid_radial_points`)."""
    return superellipsoid_radial_points(axes, exps, fibonacci_sphere(n))


def superellipsoid_radial_points(axes, exps, directions) -> np.ndarray:
    """The surface Σ|x_k/a_k|^(2p_k) = 1 along unit ``directions`` (M, 3) from the centre.

    The one superellipsoid surface routine of flowtrack: the surrogates' enclosure, the
    clearance solver's start samples and the recordings' wireframes all use it.  The radius is
    solved in log space, so any exponents work (no overflow at high powers).

    Parameters
    ----------
    axes : (3,) semi-axes (a, b, c), m, body frame.
    exps : (3,) exponents (p, q, r) > 0.
    directions : (M, 3) unit vectors, body frame.

    Returns
    -------
    (M, 3) body-frame surface points, m.
    """
    a = np.asarray(axes, float)
    e = 2.0 * np.asarray(exps, float)
    v = np.asarray(directions, float)
    # log Γ(ρ v) = logsumexp_k(e_k (log ρ + log|v_k/a_k|)) = 0 is convex increasing in log ρ:
    # Newton from the right (start where the largest term is 0) converges monotonically.
    with np.errstate(divide="ignore"):
        lv = np.log(np.abs(v) / a)
    s = -lv.max(axis=1)
    for _ in range(NEWTON_ITERS):
        terms = e * (s[:, None] + lv)
        m = terms.max(axis=1)
        w = np.exp(terms - m[:, None])
        sw = w.sum(axis=1)
        s = s - (m + np.log(sw)) / ((w * e).sum(axis=1) / sw)
    return v * np.exp(s)[:, None]


def superellipsoid_unit_normals(points, axes, exps) -> np.ndarray:
    """Unit outward normals ∇Γ/‖∇Γ‖ (n, 3) at body-frame points (n, 3)."""
    a = np.asarray(axes, float)
    e = 2.0 * np.asarray(exps, float)
    x = np.asarray(points, float)
    with np.errstate(divide="ignore", invalid="ignore"):
        lg = np.log(e / a) + (e - 1.0) * (np.log(np.abs(x)) - np.log(a))
    lg = np.where(x == 0.0, -np.inf, lg)
    m = lg.max(axis=1, keepdims=True)
    n = np.sign(x) * np.exp(lg - m)
    return n / np.linalg.norm(n, axis=1, keepdims=True)


def _dilated_boundary_points(geometry: ObstacleGeometry, margin_m: float) -> np.ndarray:
    """Exposed boundary points of the true shape dilated by ``margin_m`` (M, 3), expressed
    relative to the anchor in the obstacle body frame (yaw removed)."""
    u = fibonacci_sphere(N_DIRECTIONS)
    u = np.vstack(
        [
            u,
            np.eye(3),
            -np.eye(3),
            np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)]) / math.sqrt(3.0),
        ]
    )
    shape = geometry.shape
    if shape in (Shape.SPHERE, Shape.ELLIPSOID, Shape.SUPERELLIPSOID):
        if shape is Shape.SPHERE:
            axes = (geometry.radius_m,) * 3
            exps = (1.0, 1.0, 1.0)
        elif shape is Shape.ELLIPSOID:
            axes, exps = geometry.semi_axes_m, (1.0, 1.0, 1.0)
        else:
            axes, exps = geometry.semi_axes_m, geometry.exponents
        q = superellipsoid_surface_points(axes, exps, 2 * N_DIRECTIONS)
        return q + margin_m * superellipsoid_unit_normals(q, axes, exps)
    if shape is Shape.BOX:
        hx, hy = 0.5 * geometry.size_m[0], 0.5 * geometry.size_m[1]
        gens = np.array([[sx * hx, sy * hy, z] for sx in (-1, 1) for sy in (-1, 1) for z in (0.0, geometry.size_m[2])])
    elif shape in (Shape.CYLINDER, Shape.CONE):
        phi = np.linspace(0.0, 2.0 * math.pi, N_RIM, endpoint=False)
        rim = np.column_stack([geometry.radius_m * np.cos(phi), geometry.radius_m * np.sin(phi), np.zeros(N_RIM)])
        if shape is Shape.CYLINDER:
            top = rim + np.array([0.0, 0.0, geometry.height_m])
            gens = np.vstack([rim, top])
        else:
            gens = np.vstack([rim, [[0.0, 0.0, geometry.height_m]]])
    else:  # pragma: no cover - Shape is closed
        raise ValueError(f"unknown shape {shape}")
    best = np.argmax(u @ gens.T, axis=1)
    return gens[best] + margin_m * u


def enclosure_scale(points, axes, exps) -> float:
    """Smallest κ with Σ_k |x_k/(κ a_k)|^(2p_k) ≤ 1 for all ``points`` (M, 3) (body frame)."""
    a = np.asarray(axes, float)
    e = 2.0 * np.asarray(exps, float)
    x = np.asarray(points, float)
    with np.errstate(divide="ignore"):
        lx = np.log(np.abs(x) / a)
    # logsumexp_k(e_k (lx_k - σ)) = 0, σ = log κ: convex decreasing, Newton from the left.
    sig = lx.max(axis=1)
    for _ in range(NEWTON_ITERS):
        terms = e * (lx - sig[:, None])
        m = terms.max(axis=1)
        w = np.exp(terms - m[:, None])
        sw = w.sum(axis=1)
        sig = sig + (m + np.log(sw)) / ((w * e).sum(axis=1) / sw)
    return float(np.exp(sig.max()))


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
        pts = _dilated_boundary_points(geometry, m)
        kappa = enclosure_scale(pts, axes, exps) * (1.0 + SCALE_PAD)
    return Surrogate(
        center_m=as_vec3(geometry.anchor_m),
        semi_axes_m=as_vec3(axes * kappa),
        exponents=as_vec3(exps),
        yaw_rad=float(yaw),
        velocity_mps=as_vec3(velocity_mps),
        scale=float(kappa),
    )


@functools.lru_cache(maxsize=1024)
def cached_surrogate(geometry: ObstacleGeometry, safety_margin_m: float) -> Surrogate:
    """:func:`surrogate_from_geometry` (default exponents, no velocity), computed once per
    process for each (geometry, margin): a batch worker or a benchmark flying the same
    obstacles again gets the same (immutable) surrogate without the fit (≈ 25 ms each)."""
    return surrogate_from_geometry(geometry, float(safety_margin_m))
