"""Exact miss distance (sim/world/clearance.py) against brute-force dense sampling of true surfaces."""

from __future__ import annotations

import math

import numpy as np
import pytest
from numba import njit
from scipy.spatial import cKDTree

from flowtrack.planner.avoidance.surrogate import superellipsoid_surface_points
from flowtrack.planner.types import ObstacleGeometry, Shape
from flowtrack.sim.world.clearance import count_entries, signed_distance

# Dense reference samples are spaced ≈ SPACING_M apart, so the brute-force distance overshoots
# the true one by at most ≈ SPACING_M/√2 (nearest sample off the foot point); the exact
# distance must never exceed the brute-force one by more than rounding (it is a true minimum).
SPACING_M = 0.25
BRUTE_SLACK_M = SPACING_M
ROUNDING_M = 1e-6


def _grid(n_u, n_v):
    u, v = np.meshgrid(np.linspace(0, 1, n_u), np.linspace(0, 1, n_v), indexing="ij")
    return u.ravel(), v.ravel()


def _dense_surface(g: ObstacleGeometry) -> np.ndarray:
    """Points ≈ SPACING_M apart on the true surface (ENU)."""
    anchor = np.asarray(g.anchor_m, float)
    if g.shape is Shape.SPHERE:
        area = 4 * math.pi * g.radius_m**2
        body = superellipsoid_surface_points((g.radius_m,) * 3, (1, 1, 1), int(area / SPACING_M**2))
        return body + anchor
    if g.shape in (Shape.CYLINDER, Shape.CONE):
        R, h = g.radius_m, g.height_m
        n_phi = int(2 * math.pi * R / SPACING_M)
        if g.shape is Shape.CYLINDER:
            phi, z = _grid(n_phi, int(h / SPACING_M))
            side = np.column_stack([R * np.cos(2 * math.pi * phi), R * np.sin(2 * math.pi * phi), h * z])
        else:
            slant = math.hypot(R, h)
            phi, s = _grid(n_phi, int(slant / SPACING_M))
            side = np.column_stack(
                [R * (1 - s) * np.cos(2 * math.pi * phi), R * (1 - s) * np.sin(2 * math.pi * phi), h * s]
            )
        xy = np.mgrid[-R:R:SPACING_M, -R:R:SPACING_M].reshape(2, -1).T
        disk = xy[np.hypot(xy[:, 0], xy[:, 1]) <= R]
        caps = [np.column_stack([disk, np.zeros(len(disk))])]
        if g.shape is Shape.CYLINDER:
            caps.append(np.column_stack([disk, np.full(len(disk), h)]))
        return np.vstack([side] + caps) + anchor
    if g.shape is Shape.BOX:
        lx, ly, lz = g.size_m
        faces = []
        for axis, (L, others) in enumerate([(lx, (ly, lz)), (ly, (lx, lz)), (lz, (lx, ly))]):
            a, b = _grid(int(others[0] / SPACING_M) + 2, int(others[1] / SPACING_M) + 2)
            for side in (-0.5, 0.5):
                f = np.empty((len(a), 3))
                idx = [k for k in range(3) if k != axis]
                f[:, axis] = side * L
                f[:, idx[0]] = (a - 0.5) * others[0]
                f[:, idx[1]] = (b - 0.5) * others[1]
                faces.append(f)
        body = np.vstack(faces) + np.array([0.0, 0.0, 0.5 * lz])
    else:
        exps = (1.0, 1.0, 1.0) if g.shape is Shape.ELLIPSOID else g.exponents
        ax = np.asarray(g.semi_axes_m)
        area = 4 * math.pi * (ax.prod() ** (2 / 3)) * 1.5
        body = superellipsoid_surface_points(ax, exps, int(4 * area / SPACING_M**2))
    c, s = math.cos(g.yaw_rad), math.sin(g.yaw_rad)
    rot = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    return body @ rot.T + anchor


def _inside(g: ObstacleGeometry, x: np.ndarray) -> np.ndarray:
    """Independent membership test (strictly inside)."""
    d = x - np.asarray(g.anchor_m)
    c, s = math.cos(g.yaw_rad), math.sin(g.yaw_rad)
    b = np.column_stack([c * d[:, 0] + s * d[:, 1], -s * d[:, 0] + c * d[:, 1], d[:, 2]])
    if g.shape is Shape.SPHERE:
        return np.linalg.norm(d, axis=1) < g.radius_m
    if g.shape is Shape.CYLINDER:
        return (np.hypot(b[:, 0], b[:, 1]) < g.radius_m) & (b[:, 2] > 0) & (b[:, 2] < g.height_m)
    if g.shape is Shape.CONE:
        z = b[:, 2]
        return (z > 0) & (np.hypot(b[:, 0], b[:, 1]) < g.radius_m * (1 - z / g.height_m))
    if g.shape is Shape.BOX:
        h = np.asarray(g.size_m) * 0.5
        return np.all(np.abs(b - [0, 0, h[2]]) < h, axis=1)
    exps = (1.0, 1.0, 1.0) if g.shape is Shape.ELLIPSOID else g.exponents
    return np.sum(np.abs(b / np.asarray(g.semi_axes_m)) ** (2 * np.asarray(exps)), axis=1) < 1


GEOMETRIES = [
    ObstacleGeometry(Shape.SPHERE, (10.0, -5.0, 3.0), radius_m=12.0),
    ObstacleGeometry(Shape.CYLINDER, (0.0, 4.0, 0.0), radius_m=8.0, height_m=20.0),
    ObstacleGeometry(Shape.CONE, (-3.0, 0.0, 1.0), radius_m=10.0, height_m=18.0),
    ObstacleGeometry(Shape.BOX, (2.0, 1.0, 0.0), size_m=(16.0, 9.0, 12.0), yaw_rad=0.6),
    ObstacleGeometry(Shape.ELLIPSOID, (0.0, 0.0, 5.0), semi_axes_m=(14.0, 8.0, 5.0), yaw_rad=-0.4),
    ObstacleGeometry(
        Shape.SUPERELLIPSOID, (1.0, 2.0, 3.0), semi_axes_m=(10.0, 7.0, 12.0), exponents=(2.5, 1.5, 4.0), yaw_rad=0.3
    ),
    ObstacleGeometry(Shape.SUPERELLIPSOID, (0.0, 0.0, 0.0), semi_axes_m=(9.0, 9.0, 14.0), exponents=(1.0, 1.0, 0.5)),
]


@pytest.mark.parametrize("g", GEOMETRIES, ids=lambda g: g.shape.value)
def test_distance_matches_brute_force_and_sign(g):
    rng = np.random.default_rng(5)
    anchor = np.asarray(g.anchor_m)
    pts = anchor + rng.uniform(-40, 40, (3000, 3))
    pts[:20] = anchor  # the anchor itself (a centre, or a base centre on the surface)
    ref, _ = cKDTree(_dense_surface(g)).query(pts)
    d = signed_distance(g, pts)
    assert np.all(np.abs(d) <= ref + ROUNDING_M), np.max(np.abs(d) - ref)
    assert np.all(ref - np.abs(d) <= BRUTE_SLACK_M), np.max(ref - np.abs(d))
    inside = _inside(g, pts)
    far_from_surface = ref > 2 * SPACING_M
    assert np.all((d < 0)[far_from_surface] == inside[far_from_surface])


def test_closed_forms_on_known_points():
    sph, cyl, cone, box = GEOMETRIES[:4]
    assert signed_distance(sph, np.array([[10.0, -5.0, 3.0]]))[0] == pytest.approx(-12.0)
    assert signed_distance(cyl, np.array([[0.0, 4.0, 30.0]]))[0] == pytest.approx(10.0)
    assert signed_distance(cyl, np.array([[8.0 + 3.0, 4.0, 24.0]]))[0] == pytest.approx(5.0)
    # Cone: above the apex, and a point whose foot is on the slant.
    assert signed_distance(cone, np.array([[-3.0, 0.0, 1.0 + 18 + 2]]))[0] == pytest.approx(2.0)
    n = np.array([18.0, 10.0]) / math.hypot(18.0, 10.0)  # outward slant normal (ρ, z)
    foot = np.array([5.0, 9.0])  # mid-slant
    q = foot + 3.0 * n
    assert signed_distance(cone, np.array([[-3.0 + q[0], 0.0, 1.0 + q[1]]]))[0] == pytest.approx(3.0)
    # Box with yaw: 2 m beyond the +lx face along the rotated x axis.
    ex = np.array([math.cos(0.6), math.sin(0.6), 0.0])
    p = np.array([2.0, 1.0, 6.0]) + (8.0 + 2.0) * ex
    assert signed_distance(box, p[None])[0] == pytest.approx(2.0)


def test_many_points_vectorised_and_empty():
    rng = np.random.default_rng(6)
    pts = rng.uniform(-300, 300, (100_000, 3))
    for g in GEOMETRIES:
        d = signed_distance(g, pts)
        assert d.shape == (100_000,) and np.all(np.isfinite(d))
    assert signed_distance(GEOMETRIES[0], np.empty((0, 3))).shape == (0,)


def test_count_entries():
    d = np.array([5.0, 1.0, -1.0, -2.0, 3.0, -0.5, 2.0])
    assert count_entries(d, np.ones(7, bool)) == 2
    assert count_entries(np.array([-1.0, -1.0, 2.0, -1.0]), np.ones(4, bool)) == 2  # starts inside
    # Not present while "inside" (pop-up later): entering when it appears counts once.
    assert count_entries(np.array([-1.0, -1.0, -1.0, 2.0]), np.array([0, 0, 1, 1], bool)) == 1
    assert count_entries(np.array([1.0, 0.0, 1.0]), np.ones(3, bool)) == 0  # touching ≠ entering
    assert count_entries(np.array([]), np.array([], bool)) == 0


# -- the kernels are the elementwise numpy forms they replaced, bit for bit ---------------------
def _numpy_body(g, pts):
    d = pts - np.asarray(g.anchor_m, float)
    if g.yaw_rad == 0.0:
        return d
    c, s = math.cos(g.yaw_rad), math.sin(g.yaw_rad)
    return np.column_stack([c * d[:, 0] + s * d[:, 1], -s * d[:, 0] + c * d[:, 1], d[:, 2]])


def _numpy_box(q):
    return np.linalg.norm(np.maximum(q, 0.0), axis=1) + np.minimum(q.max(axis=1), 0.0)


def _numpy_segment(px, pz, ax, az, bx, bz):
    vx, vz = bx - ax, bz - az
    t = np.clip(((px - ax) * vx + (pz - az) * vz) / (vx * vx + vz * vz), 0.0, 1.0)
    return np.hypot(px - ax - t * vx, pz - az - t * vz)


def _numpy_signed_distance(g, pts):
    """The closed forms as numpy expressions over all points (the form before the kernel)."""
    if g.shape is Shape.SPHERE:
        return np.linalg.norm(pts - np.asarray(g.anchor_m, float), axis=1) - g.radius_m
    body = _numpy_body(g, pts)
    if g.shape is Shape.BOX:
        half = 0.5 * np.asarray(g.size_m, float)
        body = body - np.array([0.0, 0.0, half[2]])
        return _numpy_box(np.abs(body) - half)
    rho = np.hypot(body[:, 0], body[:, 1])
    if g.shape is Shape.CYLINDER:
        zc = body[:, 2] - 0.5 * g.height_m
        return _numpy_box(np.column_stack([rho - g.radius_m, np.abs(zc) - 0.5 * g.height_m]))
    R, h, z = g.radius_m, g.height_m, body[:, 2]
    d = np.minimum(_numpy_segment(rho, z, 0.0, 0.0, R, 0.0), _numpy_segment(rho, z, R, 0.0, 0.0, h))
    return np.where((z > 0.0) & (z < h) & (rho < R * (1.0 - z / h)), -d, d)


@njit(cache=True)
def _array_ellipsoid(y, axes, out):
    """Eberly's bisection with three arrays per point, as sim/world/clearance.py had it."""
    a_min = min(axes[0], min(axes[1], axes[2]))
    for i in range(y.shape[0]):
        yy = np.empty(3)
        z = np.empty(3)
        r = np.empty(3)
        for k in range(3):
            yy[k] = max(abs(y[i, k]), 1e-9)
            z[k] = yy[k] / axes[k]
            r[k] = (axes[k] / a_min) ** 2
        lo = -1.0
        for k in range(3):
            lo = max(lo, -r[k] + r[k] * z[k])
        hi = -1.0 + math.sqrt((r[0] * z[0]) ** 2 + (r[1] * z[1]) ** 2 + (r[2] * z[2]) ** 2)
        hi = max(hi, lo)
        s = 0.5 * (lo + hi)
        for _ in range(200):
            s = 0.5 * (lo + hi)
            if s == lo or s == hi:
                break
            g = -1.0
            for k in range(3):
                g += (r[k] * z[k] / (s + r[k])) ** 2
            if g > 0.0:
                lo = s
            elif g < 0.0:
                hi = s
            else:
                break
        d2 = 0.0
        for k in range(3):
            xk = r[k] * yy[k] / (s + r[k])
            d2 += (yy[k] - xk) ** 2
        out[i] = math.sqrt(d2)


CLOSED_FORMS = [
    ObstacleGeometry(Shape.SPHERE, (12.0, -7.0, 40.0), radius_m=33.3),
    ObstacleGeometry(Shape.BOX, (5.0, 9.0, 0.0), size_m=(60.0, 140.0, 90.0)),
    ObstacleGeometry(Shape.BOX, (-40.0, 100.0, 0.0), size_m=(61.7, 13.0, 212.0), yaw_rad=-0.4),
    ObstacleGeometry(Shape.CYLINDER, (50.0, 20.0, 0.0), radius_m=45.0, height_m=200.0),
    ObstacleGeometry(Shape.CYLINDER, (-5.0, 2.0, 10.0), radius_m=12.5, height_m=80.0, yaw_rad=1.1),
    ObstacleGeometry(Shape.CONE, (-80.0, 0.0, 0.0), radius_m=70.0, height_m=120.0),
    ObstacleGeometry(Shape.CONE, (30.0, -60.0, 5.0), radius_m=40.0, height_m=95.0, yaw_rad=2.5),
]


@pytest.mark.parametrize("g", CLOSED_FORMS, ids=lambda g: f"{g.shape.value}-{g.yaw_rad}")
def test_closed_form_kernel_is_the_numpy_form_bit_for_bit(g):
    rng = np.random.default_rng(17)
    anchor = np.asarray(g.anchor_m, float)
    pts = np.concatenate(
        [
            anchor + rng.uniform(-300.0, 300.0, (20000, 3)),
            anchor + rng.normal(0.0, 40.0, (20000, 3)),
            anchor + rng.normal(0.0, 1e-3, (200, 3)),
        ]
    )
    d = signed_distance(g, pts)
    assert np.array_equal(d, _numpy_signed_distance(g, pts))
    assert (d < 0).sum() > 100 and (d > 0).sum() > 100


def test_ellipsoid_kernel_is_the_array_form_bit_for_bit():
    from flowtrack.sim.world.clearance import (
        _ellipsoid_distance,  # private on purpose: the kernel against its array form
    )

    axes = np.array([90.0, 35.0, 50.0])
    rng = np.random.default_rng(3)
    y = np.concatenate(
        [
            rng.uniform(-300.0, 300.0, (3000, 3)),
            rng.normal(0.0, 40.0, (3000, 3)),
            np.array([[0.0, 0.0, 0.0], [0.0, 10.0, 0.0], [90.0, 0.0, 0.0]]),
        ]
    )
    out = np.empty(len(y))
    ref = np.empty(len(y))
    _ellipsoid_distance(y, axes, out)
    _array_ellipsoid(y, axes, ref)
    assert np.array_equal(out, ref)
