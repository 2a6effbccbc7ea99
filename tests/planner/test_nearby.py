"""The obstacle grid and the local set (planner/avoidance/nearby.py) against a scan over every
obstacle, and the optimiser's memory following the local set (planner/optimize/hold.py)."""

from __future__ import annotations

import numpy as np
import pytest

from flowtrack.planner.avoidance.avoider import within_range
from flowtrack.planner.avoidance.nearby import LocalSet, ObstacleGrid, reach_test
from flowtrack.planner.optimize.hold import rebase


def random_layout(rng, n, spread=5000.0):
    centers = np.column_stack([rng.uniform(-spread, spread, (n, 2)), rng.uniform(-50.0, 300.0, n)])
    radii = rng.choice([5.0, 30.0, 80.0], n)
    radii[rng.random(n) < 0.01] = rng.uniform(500.0, 3000.0)  # a few very large ones
    return centers, radii


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_the_grid_finds_what_a_scan_of_every_obstacle_finds(seed):
    rng = np.random.default_rng(seed)
    centers, radii = random_layout(rng, 3000)
    for cell in (37.0, 400.0, 2500.0):
        grid = ObstacleGrid(centers, radii, cell)
        for _ in range(60):
            p = np.append(rng.uniform(-7000.0, 7000.0, 2), rng.uniform(0.0, 400.0))
            reach = float(rng.choice([0.0, 50.0, 400.0, 1500.0]))
            want = np.flatnonzero(reach_test(centers, radii, p, reach))
            got = grid.near(p, reach)
            assert np.array_equal(got, want), (cell, p, reach)
            assert np.all(np.diff(got) > 0)


def test_an_empty_grid_a_point_off_the_grid_a_vast_obstacle_and_a_lost_uav():
    assert ObstacleGrid(np.zeros((0, 3)), np.zeros(0), 100.0).near((0.0, 0.0, 0.0), 1e6).size == 0
    grid = ObstacleGrid(np.array([[0.0, 0.0, 0.0]]), np.array([10.0]), 100.0)
    assert grid.near((5000.0, 0.0, 0.0), 100.0).size == 0
    assert grid.near((5000.0, 0.0, 0.0), 4990.0).tolist() == [0]
    # A 1000 km obstacle is kept out of the cells (it would list it in 1e8 of them), found all the same.
    vast = ObstacleGrid(np.array([[0.0, 0.0, 0.0], [3e5, 0.0, 0.0]]), np.array([1e6, 5.0]), 100.0)
    assert vast._big.tolist() == [0] and set(vast._owners.tolist()) == {1}
    assert vast.near((9e5, 0.0, 0.0), 0.0).tolist() == [0]
    assert vast.near((3e5, 10.0, 0.0), 10.0).tolist() == [0, 1]
    # A non-finite position finds what the scan finds (nothing), an infinite reach everything.
    assert grid.near((np.nan, 0.0, 0.0), 100.0).size == 0
    assert vast.near((0.0, 0.0, 0.0), np.inf).tolist() == [0, 1]


def test_the_local_set_holds_every_active_obstacle_on_a_random_walk():
    rng = np.random.default_rng(4)
    centers, extent = random_layout(rng, 4000, spread=3000.0)
    dynamic = rng.random(4000) < 0.005
    range_m = 400.0
    local = LocalSet(centers, extent, dynamic, range_m)
    p = np.array([0.0, 0.0, 100.0])
    rebuilt = 0
    for _ in range(1500):
        p = p + np.append(rng.normal(0.0, 15.0, 2), rng.normal(0.0, 2.0))
        rebuilt += local.update(p)
        everywhere = np.empty(4000, np.bool_)
        within_range(centers, p[0], p[1], p[2], extent, range_m, everywhere)
        ids = local.ids
        here = np.empty(ids.size, np.bool_)
        within_range(
            np.ascontiguousarray(centers[ids]), p[0], p[1], p[2], np.ascontiguousarray(extent[ids]), range_m, here
        )
        # The same active obstacles, in the same order; every dynamic one is in the set.
        assert np.array_equal(ids[here], np.flatnonzero(everywhere))
        assert np.isin(np.flatnonzero(dynamic), ids).all()
        assert ids.size < 4000
    assert 3 <= rebuilt <= local.rebuilds


def test_the_last_choices_follow_the_obstacles_across_local_sets():
    default = np.array([2.0, 2.0, 0.0])
    store = np.tile(default, (12, 1))
    old, new = np.array([1, 4, 7]), np.array([4, 7, 9])
    last = np.array([[1.0, 1.0, 0.1], [3.0, 3.0, 0.3], [4.0, 4.0, 0.4]])
    last, held, ids = rebase(last, None, old, new, store, default)
    assert ids.tolist() == [4, 7, 9]
    assert held is None
    assert np.array_equal(last, [[3.0, 3.0, 0.3], [4.0, 4.0, 0.4], default])
    assert np.array_equal(store[1], [1.0, 1.0, 0.1]) and np.array_equal(store[0], default)
    back, _, _ = rebase(last, None, new, old, store, default)
    assert np.array_equal(back, [[1.0, 1.0, 0.1], [3.0, 3.0, 0.3], [4.0, 4.0, 0.4]])
    # Nothing chosen yet (the optimiser's empty start): nothing to carry, the start stays.
    empty = np.zeros((0, 3))
    assert rebase(empty, None, old, new, np.tile(default, (12, 1)), default)[0] is empty


def test_a_held_choice_follows_its_obstacles_or_is_dropped():
    from flowtrack.planner.optimize.hold import Held

    default = np.array([2.0, 2.0, 0.0])
    old = np.array([1, 4, 7, 8])
    active = np.array([False, True, True, False])
    out = np.tile(default, (4, 1))
    out[1], out[2] = (1.0, 1.5, 0.2), (3.0, 0.5, -0.4)
    idx = np.flatnonzero(active)
    held = Held.of(5.0, 20, active, out, idx, np.array([1]), np.array([0, 1]), out[idx], None)
    moved = held.rebased(old, np.array([0, 4, 7, 9]), default)
    assert moved.active_key == np.array([False, True, True, False]).tobytes()
    assert np.array_equal(moved.coefficients[[1, 2]], out[[1, 2]])
    assert np.array_equal(moved.coefficients[[0, 3]], np.tile(default, (2, 1)))
    assert moved.keep_idx.tolist() == [1, 2]
    assert moved.X is held.X and moved.time_s == held.time_s
    smaller = held.rebased(old, np.array([4, 7]), default)
    assert smaller.active_key == np.array([True, True]).tobytes() and smaller.keep_idx.tolist() == [0, 1]
    assert held.rebased(old, np.array([7, 8, 9]), default) is None  # obstacle 4 left: it cannot hold
