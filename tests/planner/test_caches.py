"""The planner's caches of what follows from the obstacle shapes key on an explicit shape
version (ObstaclePack.shape_version), not on array identity: a new pack with other shapes is
seen even when it reuses arrays, and a moved pack reuses the cache."""

import numpy as np

from flowtrack.planner.avoidance.surrogate import ObstaclePack, pack
from flowtrack.planner.optimize.situation import SituationObstacles, gamma_safe_of


def _pack(axes):
    K = len(axes)
    return ObstaclePack(
        np.zeros((K, 3)), np.array(axes, float), np.tile([1.0, 1.0, 2.0], (K, 1)), np.zeros(K), np.zeros((K, 3))
    )


def test_every_pack_has_its_own_version_and_moved_keeps_it():
    a, b = _pack([[40.0, 40.0, 100.0]]), _pack([[40.0, 40.0, 100.0]])
    assert a.shape_version != b.shape_version
    m = a.moved(np.ones((1, 3)), np.zeros((1, 3)))
    assert m.shape_version == a.shape_version
    assert m.axes is a.axes and np.array_equal(m.centers, np.ones((1, 3)))
    assert pack([]).shape_version != pack([]).shape_version


def test_situation_cache_follows_the_version_not_the_array():
    so = SituationObstacles(shell_m=20.0)
    idx = np.array([0])
    first = _pack([[40.0, 40.0, 100.0]])
    g0 = so.subset(first, idx).scal.copy()
    # Same axes array object, new shapes written into it, new pack: the cache must rebuild.
    first.axes[0] = [80.0, 80.0, 100.0]
    second = ObstaclePack(first.centers, first.axes, first.exps, first.yaw, first.velocities)
    g1 = so.subset(second, idx).scal
    assert not np.array_equal(g0, g1)
    fresh = SituationObstacles(shell_m=20.0).subset(second, idx).scal
    np.testing.assert_array_equal(g1, fresh)
    assert gamma_safe_of(second.axes, second.exps, 20.0)[0] < gamma_safe_of([[40.0, 40.0, 100.0]], second.exps, 20.0)[0]
