"""planner/optimize/seeding.py: a reseeded Generator is in the state np.random.default_rng starts in."""

from __future__ import annotations

import numpy as np
import pytest

from flowtrack.planner.optimize.pso import latin_hypercube, pso_start
from flowtrack.planner.optimize.seeding import ReseededGenerator, entropy_words


def _draws(g):
    lower, upper = np.array([0.1, 0.0, -np.pi]), np.array([4.0, 3.0, np.pi])
    lhs = latin_hypercube(g, 32, lower, upper)
    x, v, rand = pso_start(lower, upper, 16, 3, g, np.zeros((10, 3)))
    return np.concatenate(
        [
            lhs.ravel(),
            x.ravel(),
            v.ravel(),
            rand.ravel(),
            g.random(3),
            g.integers(0, 1000, 5).astype(float),
            g.normal(size=3),
        ]
    )


@pytest.mark.parametrize("kind", ["optimiser", "wide", "long", "zeros"])
def test_reseeded_generator_draws_what_default_rng_draws(kind):
    rng = np.random.default_rng(11)
    r = ReseededGenerator()
    for _ in range(400):
        if kind == "optimiser":  # (seed, round(t·1000)) as the optimiser seeds
            values = [int(rng.integers(0, 2**32)), int(rng.integers(0, 2_000_000))]
        elif kind == "wide":  # ints of two and three 32-bit words
            values = [int(rng.integers(0, 2**63)) * 3, int(rng.integers(2**32, 2**40))]
        elif kind == "long":  # more words than the pool of four
            values = [int(v) for v in rng.integers(0, 2**32, 7)]
        else:
            values = [0, int(rng.integers(0, 3))]
        assert np.array_equal(_draws(r.seeded(values)), _draws(np.random.default_rng(values)))


def test_entropy_words_and_refusal():
    assert entropy_words([0, 5, 2**32 + 3]) == [0, 5, 3, 1]
    with pytest.raises(ValueError, match="^seeding: entropy must be non-negative, not -1$"):
        entropy_words([-1])
