"""The turn guard's margin (planner/avoidance/margin.py, docs/method.md §6.7) is a lower bound of the signed
Euclidean distance to the surrogate, for every surrogate shape the planner builds, and close to
it at the wall."""

from __future__ import annotations

import math
import zlib

import numpy as np
import pytest

from flowtrack.planner.avoidance.margin import margin_floor, margin_of_set, surface_margin
from flowtrack.planner.avoidance.obstacles import obstacle_set
from flowtrack.planner.avoidance.surrogate import (
    superellipsoid_surface_points,
    superellipsoid_unit_normals,
    surrogate_from_geometry,
)
from flowtrack.planner.types import ObstacleGeometry, Shape
from flowtrack.sim.world.clearance import signed_distance

SAFETY_MARGIN_M = 10.0
# The clearance solver's superellipsoid distance converges from above in |d|: allow its rounding.
SD_ABS_TOL_M = 1e-6
NEAR_WALL_M = 5.0

GEOMETRIES = {
    "sphere": ObstacleGeometry(Shape.SPHERE, (100.0, -50.0, 80.0), radius_m=40.0),
    "ellipsoid": ObstacleGeometry(Shape.ELLIPSOID, (0.0, 0.0, 60.0), semi_axes_m=(90.0, 35.0, 50.0), yaw_rad=0.7),
    "cylinder": ObstacleGeometry(Shape.CYLINDER, (50.0, 20.0, 0.0), radius_m=45.0, height_m=200.0),
    "cone": ObstacleGeometry(Shape.CONE, (-80.0, 0.0, 0.0), radius_m=70.0, height_m=120.0),
    "box": ObstacleGeometry(Shape.BOX, (0.0, 100.0, 0.0), size_m=(60.0, 140.0, 90.0), yaw_rad=-0.4),
    "superellipsoid": ObstacleGeometry(
        Shape.SUPERELLIPSOID,
        (20.0, 20.0, 100.0),
        semi_axes_m=(60.0, 40.0, 80.0),
        exponents=(2.0, 2.0, 2.0),
        yaw_rad=0.3,
    ),
    "superellipsoid-mixed": ObstacleGeometry(
        Shape.SUPERELLIPSOID, (0.0, 0.0, 50.0), semi_axes_m=(50.0, 70.0, 40.0), exponents=(0.6, 3.0, 1.5)
    ),
}
# Within NEAR_WALL_M of the wall the bound is within this factor of the distance (measured
# ≤ 1.07 on these samples; exact for the sphere); over all samples (out to 300 m) within FAR_FACTOR.
NEAR_WALL_FACTOR = 1.1
FAR_FACTOR = 3.0


def surrogate_geometry(s):
    """The surrogate as a superellipsoid geometry, so that the clearance solver measures it."""
    return ObstacleGeometry(
        Shape.SUPERELLIPSOID, s.center_m, semi_axes_m=s.semi_axes_m, exponents=s.exponents, yaw_rad=s.yaw_rad
    )


def margins(s, points):
    obs = obstacle_set(
        np.array([s.center_m]),
        np.array([s.semi_axes_m]),
        np.array([s.exponents]),
        np.array([s.yaw_rad]),
        np.zeros((1, 3)),
    )
    return np.array([margin_of_set(p[0], p[1], p[2], obs.centers, obs) for p in points])


def sample_points(s, rng, n):
    """Points near the wall (±NEAR_WALL_M along the normal), deep inside and far outside."""
    body = superellipsoid_surface_points(s.semi_axes_m, s.exponents, 4 * n)
    pick = rng.choice(len(body), n, replace=False)
    q = body[pick]
    nrm = superellipsoid_unit_normals(q, s.semi_axes_m, s.exponents)
    off = rng.uniform(-NEAR_WALL_M, NEAR_WALL_M, n)
    far = rng.random(n) < 0.3
    off[far] = rng.uniform(5.0, 300.0, far.sum())
    deep = rng.random(n) < 0.2
    pts = q + off[:, None] * nrm
    pts[deep] = q[deep] * rng.uniform(0.0, 1.0, (deep.sum(), 1))
    c, sn = math.cos(s.yaw_rad), math.sin(s.yaw_rad)
    world = np.column_stack([c * pts[:, 0] - sn * pts[:, 1], sn * pts[:, 0] + c * pts[:, 1], pts[:, 2]])
    return world + np.asarray(s.center_m)


@pytest.mark.parametrize("name", list(GEOMETRIES))
def test_margin_is_a_lower_bound_of_the_signed_distance(name):
    s = surrogate_from_geometry(GEOMETRIES[name], SAFETY_MARGIN_M)
    rng = np.random.default_rng(zlib.crc32(name.encode()))
    pts = sample_points(s, rng, 600)
    sd = signed_distance(surrogate_geometry(s), pts)
    m = margins(s, pts)
    assert np.all(m <= sd + SD_ABS_TOL_M * (1.0 + np.abs(sd))), name
    assert np.all(np.sign(m[np.abs(sd) > 1e-6]) == np.sign(sd[np.abs(sd) > 1e-6]))
    near = (np.abs(sd) <= NEAR_WALL_M) & (np.abs(sd) > 1e-3)
    assert near.sum() > 100
    ratio = np.where(sd > 0, sd / m, m / sd)
    assert ratio[near].max() <= (1.0 + 1e-9 if name == "sphere" else NEAR_WALL_FACTOR), name
    assert ratio[np.abs(sd) > 1e-3].max() <= FAR_FACTOR, name


def test_ten_metres_inside_a_cylinder_wall_reads_ten_metres():
    """The old margin read −2.75 m here (a log Γ / (2 max e)); the distance is −10 m."""
    m = surface_margin(47.0, 0.0, 0.0, 57.0, 57.0, 218.0, 2.0, 2.0, 8.0)
    assert -10.0 - 1e-9 <= m <= -10.0 + 1e-9
    # higher on the wall the nearest surface point is not on the ray from the centre
    geom = ObstacleGeometry(
        Shape.SUPERELLIPSOID, (0.0, 0.0, 0.0), semi_axes_m=(57.0, 57.0, 218.0), exponents=(1.0, 1.0, 4.0)
    )
    for z in (50.0, 100.0, 150.0):
        sd = float(signed_distance(geom, np.array([[47.0, 0.0, z]]))[0])
        m = surface_margin(47.0, 0.0, z, 57.0, 57.0, 218.0, 2.0, 2.0, 8.0)
        assert m <= sd + SD_ABS_TOL_M
        assert m >= 1.2 * sd  # measured ≤ 1.13 (z = 150 m)


def test_single_power_margin_is_the_gauge_closed_form():
    """For one power the gauge is Γ^(1/e): a sphere's margin is exactly ‖P − c‖ − R."""
    rng = np.random.default_rng(3)
    for _ in range(200):
        d = rng.normal(size=3) * rng.uniform(1.0, 200.0)
        m = surface_margin(d[0], d[1], d[2], 50.0, 50.0, 50.0, 2.0, 2.0, 2.0)
        assert m == pytest.approx(np.linalg.norm(d) - 50.0, abs=1e-9)
    assert surface_margin(0.0, 0.0, 0.0, 30.0, 20.0, 40.0, 2.0, 4.0, 8.0) == -20.0


def _surrogates():
    return [surrogate_from_geometry(g, SAFETY_MARGIN_M) for g in GEOMETRIES.values()]


def _body(s, p):
    c, sn = math.cos(s.yaw_rad), math.sin(s.yaw_rad)
    d = np.asarray(p, float) - np.asarray(s.center_m)
    return c * d[0] + sn * d[1], -sn * d[0] + c * d[1], d[2]


def test_margin_floor_is_below_the_margin_of_every_shape():
    """The floor the guard uses to skip far obstacles is below the margin itself everywhere."""
    rng = np.random.default_rng(11)
    checked = 0
    for s in _surrogates():
        a, e = s.semi_axes_m, [2.0 * x for x in s.exponents]
        for p in sample_points(s, rng, 400):
            d = _body(s, p)
            floor = margin_floor(*d, *a)
            m = surface_margin(*d, *a, *e)
            assert floor <= m + 1e-9 * (1.0 + abs(m)), (s, p)
            checked += floor > -math.inf
    assert checked > 500  # the floor is finite (a skip is possible) for many of the points


def test_margin_with_a_running_minimum_is_the_same_minimum():
    """margin_of_set(..., below) skips obstacles by the floor: it must return exactly
    min(below, every obstacle's margin), bit for bit, for every shape at once."""
    ss = _surrogates()
    obs = obstacle_set(
        np.array([s.center_m for s in ss]),
        np.array([s.semi_axes_m for s in ss]),
        np.array([s.exponents for s in ss]),
        np.array([s.yaw_rad for s in ss]),
        np.zeros((len(ss), 3)),
    )
    rng = np.random.default_rng(5)
    pts = np.concatenate([sample_points(s, rng, 100) for s in ss])
    skipped = 0
    for p in pts:
        each = [surface_margin(*_body(s, p), *s.semi_axes_m, *[2.0 * x for x in s.exponents]) for s in ss]
        full = margin_of_set(p[0], p[1], p[2], obs.centers, obs)
        assert full == min(each)
        for below in (min(each) - 1.0, min(each), min(each) + 0.5, sorted(each)[1], 1e6):
            assert margin_of_set(p[0], p[1], p[2], obs.centers, obs, below) == min(below, min(each))
            skipped += sum(margin_floor(*_body(s, p), *s.semi_axes_m) > below + 1e-6 for s in ss)
    assert skipped > 1000
