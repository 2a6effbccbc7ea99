"""The support points of cylinders' and cones' rims (planner/avoidance/rim_support.py) against the
arg-max of the dot products with every generator, which the surrogate fit took before: the same
indices for every direction of the fit, or None."""

from __future__ import annotations

import math

import numpy as np

from flowtrack.planner.avoidance import rim_support as rs

# private on purpose: the fit's own directions and rim samples
from flowtrack.planner.avoidance import superellipsoid as se


def generators(radius: float, height: float, cone: bool) -> tuple[np.ndarray, np.ndarray]:
    """The rim (N_RIM, 3) and every generator, as superellipsoid._dilated_rows builds them."""
    phi = np.linspace(0.0, 2.0 * math.pi, se.N_RIM, endpoint=False)
    rim = np.column_stack([radius * np.cos(phi), radius * np.sin(phi), np.zeros(se.N_RIM)])
    if cone:
        return rim, np.vstack([rim, [[0.0, 0.0, height]]])
    return rim, np.vstack([rim, rim + np.array([0.0, 0.0, height])])


def test_the_support_indices_are_the_arg_max_of_the_dot_products():
    u = se._direction_rows()
    rng = np.random.default_rng(41)
    found = 0
    for i in range(200):
        radius = float(rng.uniform(0.5, 150.0) if i % 3 else rng.choice(np.arange(10.0, 41.0, 5.0)))
        height = float(rng.uniform(1.0, 400.0) if i % 3 else rng.choice(np.arange(20.0, 121.0, 5.0)))
        cone = bool(i % 2)
        rim, gens = generators(radius, height, cone)
        got = rs.rim_support(u, rim[:, 0], rim[:, 1], height, cone)
        if got is not None:
            found += 1
            assert np.array_equal(got, np.argmax(u.T @ gens.T, axis=1)), (radius, height, cone)
    assert found >= 190


def test_a_direction_within_rounding_of_a_tie_leaves_the_arg_max_to_the_dot_products():
    rim, gens = generators(30.0, 60.0, cone=False)
    mid = 0.5 * 2.0 * math.pi / se.N_RIM  # half-way between rim samples 0 and 1
    u = np.array([[math.cos(mid)], [math.sin(mid)], [-0.5]])
    u /= np.sqrt((u * u).sum())
    assert rs.rim_support(u, rim[:, 0], rim[:, 1], 60.0, cone=False) is None
    # Straight up and down: every rim sample ties exactly; the first of the better level.
    ud = np.array([[0.0, 0.0], [0.0, 0.0], [1.0, -1.0]])
    for cone in (False, True):
        rim, gens = generators(30.0, 60.0, cone)
        got = rs.rim_support(ud, rim[:, 0], rim[:, 1], 60.0, cone)
        assert got is not None and np.array_equal(got, np.argmax(ud.T @ gens.T, axis=1))
