"""The surrogate fit (planner/avoidance/superellipsoid.py) against the (M, 3) numpy form it
replaced, kept here verbatim as the reference: the same bits for every shape, so every flight
flies the same surrogates; and the fit cache keyed on the shape in its own frame."""

from __future__ import annotations

import math

import numpy as np
import pytest

# private on purpose: the fit's own steps (se._col, se._enclosure_rows, se._dilated_boundary_points) are
# checked bit for bit against the old code they replaced
from flowtrack.planner.avoidance import superellipsoid as se
from flowtrack.planner.avoidance.surrogate import surrogate_from_geometry
from flowtrack.planner.types import ObstacleGeometry, Shape

N_DIRECTIONS, NEWTON_ITERS, N_RIM, SCALE_PAD = 3000, 14, 360, 1e-3


# -- the reference: the (M, 3) form of commit 97904d3, unchanged ------------------------------
def ref_fibonacci_sphere(n):
    k = np.arange(n) + 0.5
    z = 1.0 - 2.0 * k / n
    r = np.sqrt(np.maximum(0.0, 1.0 - z * z))
    phi = math.pi * (3.0 - math.sqrt(5.0)) * k
    return np.column_stack([r * np.cos(phi), r * np.sin(phi), z])


def ref_radial_points(axes, exps, directions):
    a = np.asarray(axes, float)
    e = 2.0 * np.asarray(exps, float)
    v = np.asarray(directions, float)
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


def ref_unit_normals(points, axes, exps):
    a = np.asarray(axes, float)
    e = 2.0 * np.asarray(exps, float)
    x = np.asarray(points, float)
    with np.errstate(divide="ignore", invalid="ignore"):
        lg = np.log(e / a) + (e - 1.0) * (np.log(np.abs(x)) - np.log(a))
    lg = np.where(x == 0.0, -np.inf, lg)
    m = lg.max(axis=1, keepdims=True)
    n = np.sign(x) * np.exp(lg - m)
    return n / np.linalg.norm(n, axis=1, keepdims=True)


def ref_dilated(geometry, margin_m):
    u = ref_fibonacci_sphere(N_DIRECTIONS)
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
            axes, exps = (geometry.radius_m,) * 3, (1.0, 1.0, 1.0)
        elif shape is Shape.ELLIPSOID:
            axes, exps = geometry.semi_axes_m, (1.0, 1.0, 1.0)
        else:
            axes, exps = geometry.semi_axes_m, geometry.exponents
        q = ref_radial_points(axes, exps, ref_fibonacci_sphere(2 * N_DIRECTIONS))
        return q + margin_m * ref_unit_normals(q, axes, exps)
    if shape is Shape.BOX:
        hx, hy = 0.5 * geometry.size_m[0], 0.5 * geometry.size_m[1]
        gens = np.array([[sx * hx, sy * hy, z] for sx in (-1, 1) for sy in (-1, 1) for z in (0.0, geometry.size_m[2])])
    else:
        phi = np.linspace(0.0, 2.0 * math.pi, N_RIM, endpoint=False)
        rim = np.column_stack([geometry.radius_m * np.cos(phi), geometry.radius_m * np.sin(phi), np.zeros(N_RIM)])
        if shape is Shape.CYLINDER:
            gens = np.vstack([rim, rim + np.array([0.0, 0.0, geometry.height_m])])
        else:
            gens = np.vstack([rim, [[0.0, 0.0, geometry.height_m]]])
    best = np.argmax(u @ gens.T, axis=1)
    return gens[best] + margin_m * u


def ref_enclosure_scale(points, axes, exps):
    a = np.asarray(axes, float)
    e = 2.0 * np.asarray(exps, float)
    x = np.asarray(points, float)
    with np.errstate(divide="ignore"):
        lx = np.log(np.abs(x) / a)
    sig = lx.max(axis=1)
    for _ in range(NEWTON_ITERS):
        terms = e * (lx - sig[:, None])
        m = terms.max(axis=1)
        w = np.exp(terms - m[:, None])
        sw = w.sum(axis=1)
        sig = sig + (m + np.log(sw)) / ((w * e).sum(axis=1) / sw)
    return float(np.exp(sig.max()))


# -- random shapes of every kind ---------------------------------------------------------------
def random_geometry(rng, shape):
    anchor = tuple(rng.uniform(-500.0, 500.0, 3))
    yaw = float(rng.uniform(-math.pi, math.pi))
    if shape is Shape.SPHERE:
        return ObstacleGeometry(shape, anchor, radius_m=float(rng.uniform(2.0, 120.0)))
    if shape in (Shape.CYLINDER, Shape.CONE):
        return ObstacleGeometry(
            shape, anchor, radius_m=float(rng.uniform(2.0, 80.0)), height_m=float(rng.uniform(5.0, 200.0))
        )
    if shape is Shape.BOX:
        return ObstacleGeometry(shape, anchor, size_m=tuple(rng.uniform(3.0, 150.0, 3)), yaw_rad=yaw)
    expo = (1.0, 1.0, 1.0) if shape is Shape.ELLIPSOID else tuple(rng.choice([0.5, 1.0, 1.5, 2.0, 3.0, 4.0], 3))
    return ObstacleGeometry(
        shape,
        anchor,
        semi_axes_m=tuple(rng.uniform(2.0, 100.0, 3)),
        exponents=tuple(float(v) for v in expo),
        yaw_rad=yaw,
    )


SHAPES = list(Shape)


def grown_axes(g, m):
    """The surrogate's semi-axes before κ (surrogate.py's table)."""
    if g.shape is Shape.SPHERE:
        return np.full(3, g.radius_m + m)
    if g.shape in (Shape.ELLIPSOID, Shape.SUPERELLIPSOID):
        return np.asarray(g.semi_axes_m, float) + m
    if g.shape is Shape.BOX:
        return np.array([0.5 * g.size_m[0] + m, 0.5 * g.size_m[1] + m, g.size_m[2] + m])
    return np.array([g.radius_m + m, g.radius_m + m, g.height_m + m])


def test_the_rows_form_gives_the_same_bits_as_the_reference():
    """Every shape, margins from 0, through the fit's screening of the points that cannot give
    the largest κ (superellipsoid._screened) and through enclosure_scale (no screening)."""
    rng = np.random.default_rng(2029)
    for shape in SHAPES:
        for _ in range(40 if shape is Shape.BOX else 10):
            g = random_geometry(rng, shape)
            margin = float(rng.choice([0.0, 2.5, 10.0, 37.0]))
            if g.shape is Shape.SPHERE and margin == 0.0:
                continue  # κ = 1 without a fit
            s = surrogate_from_geometry(g, margin)
            axes = grown_axes(g, margin)
            ref = ref_enclosure_scale(ref_dilated(g, margin), axes, s.exponents) * (1.0 + SCALE_PAD)
            assert s.scale == ref, (g, margin)
            pts = se._dilated_boundary_points(g, margin)
            assert np.array_equal(pts, ref_dilated(g, margin)), g
            assert se.enclosure_scale(pts, axes, s.exponents) * (1.0 + SCALE_PAD) == ref


def test_surface_points_and_normals_are_the_same_bits():
    rng = np.random.default_rng(7)
    for _ in range(20):
        axes = rng.uniform(0.5, 200.0, 3)
        exps = rng.choice([0.3, 0.5, 1.0, 1.7, 2.0, 4.0, 8.0], 3)
        dirs = rng.normal(size=(257, 3))
        dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
        dirs[:3] = np.eye(3)  # zero coordinates: log 0 = -inf paths
        assert np.array_equal(se.superellipsoid_radial_points(axes, exps, dirs), ref_radial_points(axes, exps, dirs))
        assert np.array_equal(
            se.superellipsoid_surface_points(axes, exps, 600), ref_radial_points(axes, exps, ref_fibonacci_sphere(600))
        )
        q = ref_radial_points(axes, exps, dirs)
        assert np.array_equal(se.superellipsoid_unit_normals(q, axes, exps), ref_unit_normals(q, axes, exps))
    assert np.array_equal(se.fibonacci_sphere(999), ref_fibonacci_sphere(999))


def test_the_fit_is_cached_on_the_shape_in_its_own_frame():
    se.enclosure_factor.cache_clear()
    g = ObstacleGeometry(Shape.BOX, (10.0, 20.0, 0.0), size_m=(31.0, 17.0, 44.0), yaw_rad=0.4)
    a = surrogate_from_geometry(g, 10.0)
    moved = ObstacleGeometry(Shape.BOX, (-900.0, 35.0, 2.0), size_m=(31.0, 17.0, 44.0), yaw_rad=-2.0)
    b = surrogate_from_geometry(moved, 10.0)
    info = se.enclosure_factor.cache_info()
    assert (info.hits, info.misses) == (1, 1)
    assert a.semi_axes_m == b.semi_axes_m and a.scale == b.scale
    assert b.center_m == moved.anchor_m and b.yaw_rad == -2.0
    # Another size, or another margin, is another fit.
    surrogate_from_geometry(ObstacleGeometry(Shape.BOX, (0.0, 0.0, 0.0), size_m=(31.0, 17.0, 45.0)), 10.0)
    surrogate_from_geometry(g, 9.0)
    assert se.enclosure_factor.cache_info().misses == 3


@pytest.mark.parametrize("shape", [Shape.SPHERE, Shape.SUPERELLIPSOID])
def test_a_cached_fit_is_the_same_surrogate_as_a_fresh_one(shape):
    rng = np.random.default_rng(11)
    g = random_geometry(rng, shape)
    fresh = surrogate_from_geometry(g, 10.0)
    se.enclosure_factor.cache_clear()
    assert surrogate_from_geometry(g, 10.0) == fresh


def test_screening_the_points_never_changes_the_largest_factor():
    """Point clouds with near-ties at the top (the screen's bound must keep every point that may
    give the maximum after all the Newton steps) and with zero coordinates."""
    rng = np.random.default_rng(5)
    for _ in range(30):
        a = se._col(rng.uniform(1.0, 100.0, 3))
        e = 2.0 * se._col(rng.choice([0.5, 1.0, 1.5, 2.0, 4.0], 3))
        x = rng.normal(0.0, 60.0, (3, 4000))
        top = np.argmax(np.max(np.abs(x) / a, axis=0))
        x[:, :50] = x[:, [top]] * (1.0 - rng.uniform(0.0, 1e-12, 50))  # near-ties with the top point
        cols = rng.choice(np.arange(50, 4000), 220, replace=False)
        x[rng.integers(0, 3, 200), cols[:200]] = 0.0  # one zero coordinate
        x[:2, cols[200:]] = 0.0  # points on the z axis
        assert se._enclosure_rows(x, a, e, screen=True) == se._enclosure_rows(x, a, e, screen=False)
