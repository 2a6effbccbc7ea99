"""The fit of smooth shapes on the sample directions that may give the largest κ
(planner/avoidance/fit_screen.py) against the fit on every direction, bit for bit; the Newton
iteration that sets aside fixed points and 2-cycles against every step on every column; the
convergence bound the screen relies on, against the fit's own iteration."""

from __future__ import annotations

import numpy as np
import pytest

# private on purpose: the screened fit (se._screened_fit) and the full one (se._dilated_rows,
# se._enclosure_rows, checked against the (M, 3) reference in test_surrogate_fit.py) are compared
# bit for bit, and the iteration (se._newton, se._radial_rows) against every step
from flowtrack.planner.avoidance import fit_screen as fs
from flowtrack.planner.avoidance import superellipsoid as se
from flowtrack.planner.types import ObstacleGeometry, Shape


def smooth(shape: Shape, axes, exps=(1.0, 1.0, 1.0)) -> ObstacleGeometry:
    return ObstacleGeometry(
        shape, (0.0, 0.0, 0.0), semi_axes_m=tuple(float(v) for v in axes), exponents=tuple(float(v) for v in exps)
    )


def both_fits(g: ObstacleGeometry, margin: float):
    """(screened κ or None, κ over every direction), both without the pad."""
    grown = se._col(np.asarray(g.semi_axes_m) + margin)
    e = 2.0 * se._col(g.exponents)
    return se._screened_fit(g, margin, grown, e), se._enclosure_rows(se._dilated_rows(g, margin), grown, e)


def test_the_screened_fit_is_the_same_bits_as_the_fit_over_every_direction():
    rng = np.random.default_rng(2031)
    screened = 0
    for i in range(240):
        shape = Shape.ELLIPSOID if i % 3 == 0 else Shape.SUPERELLIPSOID
        exps = (1.0, 1.0, 1.0) if shape is Shape.ELLIPSOID else rng.choice([0.5, 1.0, 1.5, 2.0, 2.5, 3.0, 4.0], 3)
        g = smooth(shape, rng.uniform(1.0, 150.0, 3), exps)
        margin = float(rng.choice([0.5, 2.5, 10.0, 37.0]))
        fast, full = both_fits(g, margin)
        if fast is not None:
            screened += 1
            assert fast == full, (g, margin)
    assert screened >= 180  # the screen applies to most of them (not to slow-converging powers)


def test_every_shape_of_the_bench_catalogue_is_screened_and_the_same_bits():
    """The clutter bench's sizes (a 5 m grid) and exponents, at the default margin (10 m)."""
    rng = np.random.default_rng(4)
    for shape in (Shape.ELLIPSOID, Shape.SUPERELLIPSOID):
        for _ in range(40):
            axes = [rng.choice(np.arange(10.0, 61.0, 5.0)) for _ in range(2)] + [rng.choice(np.arange(10.0, 41.0, 5.0))]
            exps = (1.0, 1.0, 1.0) if shape is Shape.ELLIPSOID else rng.choice([1.0, 1.5, 2.0, 3.0], 3)
            fast, full = both_fits(smooth(shape, axes, exps), 10.0)
            assert fast is not None and fast == full, (shape, axes, exps)


@pytest.mark.parametrize(
    "g, margin",
    [
        (smooth(Shape.SUPERELLIPSOID, (30.0, 20.0, 10.0), (1.25, 2.0, 2.0)), 10.0),  # a power 2.5: no products
        (smooth(Shape.SUPERELLIPSOID, (30.0, 20.0, 10.0), (0.5, 0.5, 4.0)), 10.0),  # powers 1 and 8: slow Newton
        (smooth(Shape.ELLIPSOID, (25.0, 25.0, 25.0)), 10.0),  # a sphere: every direction ties
        (smooth(Shape.ELLIPSOID, (40.0, 15.0, 22.0)), 0.0),  # no margin: κ = 1 everywhere
    ],
)
def test_where_the_screen_does_not_apply_the_fit_runs_on_every_direction(g, margin):
    fast, full = both_fits(g, margin)
    assert fast is None
    se.enclosure_factor.cache_clear()
    axes = tuple(float(v) + margin for v in g.semi_axes_m)
    assert se.enclosure_factor(se.shape_key(g), margin, axes, g.exponents) == full * (1.0 + se.SCALE_PAD)


def test_a_screen_that_misses_the_largest_factor_falls_back_to_every_direction(monkeypatch):
    """The fit checks the bound of the screen: kept columns far from the maximum do not reach it."""
    g = smooth(Shape.SUPERELLIPSOID, (40.0, 15.0, 22.0), (1.0, 2.0, 1.5))
    _, full = both_fits(g, 10.0)
    cols, floor = fs.candidates(
        se._fibonacci_rows(6000),
        se._col(g.semi_axes_m),
        2.0 * se._col(g.exponents),
        10.0,
        se._col(np.asarray(g.semi_axes_m) + 10.0),
        se.NEWTON_ITERS,
    )
    worst = np.setdiff1d(np.arange(6000), cols)[:5]  # never the arg-max
    monkeypatch.setattr(se, "candidates", lambda *args: (worst, floor))
    assert both_fits(g, 10.0)[0] is None
    se.enclosure_factor.cache_clear()
    axes = tuple(float(v) + 10.0 for v in g.semi_axes_m)
    assert se.enclosure_factor(se.shape_key(g), 10.0, axes, g.exponents) == full * (1.0 + se.SCALE_PAD)
    se.enclosure_factor.cache_clear()


def test_the_bound_on_the_radial_newton_holds_for_the_fit_s_own_iteration(monkeypatch):
    """Where radial_newton_converges says 14 steps reach the root, the fit's radial points after
    14 steps are those after 60 to rounding, over directions that span every ratio of the terms."""
    rng = np.random.default_rng(9)
    d = rng.normal(size=(3, 4000))
    d[:, :1000] = np.abs(d[:, :1000]) ** 6 * np.sign(d[:, :1000])  # near the axes: one term dominates
    d /= np.sqrt((d * d).sum(axis=0))
    checked = 0
    for powers in [(2, 2, 2), (2, 3, 6), (2, 6, 6), (3, 4, 6), (1, 2, 2), (1, 3, 3), (2, 4, 8), (1, 1, 4)]:
        if not fs.radial_newton_converges(powers, se.NEWTON_ITERS):
            continue
        checked += 1
        for axes in [(10.0, 60.0, 25.0), (1.0, 1.0, 100.0)]:
            a, e = se._col(axes), se._col(powers)
            at14 = se._radial_rows(a, e, d)
            monkeypatch.setattr(se, "NEWTON_ITERS", 60)
            at60 = se._radial_rows(a, e, d)
            monkeypatch.setattr(se, "NEWTON_ITERS", 14)
            assert np.max(np.abs(at14 - at60) / np.abs(at60).max(axis=0)) < 1e-14, (powers, axes)
    assert checked >= 6
    assert not fs.radial_newton_converges((1, 1, 8), se.NEWTON_ITERS)


def plain(step, x, lv, iters):
    for _ in range(iters):
        x = step(x, lv)
    return x


def test_setting_aside_fixed_points_and_two_cycles_keeps_every_bit():
    """Columns that settle, that alternate between two values from some step on (of either parity
    against the number of steps), that keep moving, and NaN, for every number of steps."""

    def step(x, lv):
        return np.where(
            lv[1] == 0.0, lv[0], np.where(lv[1] == 1.0, lv[0] - x, np.where(lv[1] == 2.0, 0.5 * x + lv[0], x + 1.0))
        )

    rng = np.random.default_rng(3)
    lv = np.vstack([rng.uniform(-3.0, 3.0, 200), rng.integers(0, 4, 200).astype(float), np.zeros(200)])
    x0 = rng.uniform(-5.0, 5.0, 200)
    x0[:3] = np.nan
    for iters in range(16):
        got, want = se._newton(step, x0, lv, iters), plain(step, x0, lv, iters)
        assert np.array_equal(got, want, equal_nan=True), iters
    # The fit's own steps: κ Newton on points with zero coordinates and near-ties.
    x = rng.normal(0.0, 50.0, (3, 3000))
    x[0, :100] = 0.0
    with np.errstate(divide="ignore"):
        lx = np.log(np.abs(x) / se._col((30.0, 20.0, 10.0)))  # zeros: -inf, as in the fit
    e = se._col((3.0, 8.0, 2.0))
    for iters in (1, 2, 3, 7, 14):
        got = se._enclosure_sigma(lx, e, iters)

        def sig_step(sig, lx):
            terms = e * (lx - sig)
            m = np.maximum(np.maximum(terms[0], terms[1]), terms[2])
            w = np.exp(terms - m)
            sw = w[0] + w[1] + w[2]
            return sig + (m + np.log(sw)) / ((w[0] * e[0, 0] + w[1] * e[1, 0] + w[2] * e[2, 0]) / sw)

        assert np.array_equal(got, plain(sig_step, np.max(lx, axis=0), lx, iters)), iters


def test_the_radial_newton_here_stops_within_its_tolerance():
    """Its last step may be taken without evaluating G again (the bound of fit_screen._radial):
    the residual there is still within the tolerance, for every direction."""
    v = se._fibonacci_rows(6000)
    rng = np.random.default_rng(17)
    stopped = 0
    for _ in range(60):
        powers = tuple(int(k) for k in rng.choice([1, 2, 3, 4, 6, 8], 3))
        rows = [np.abs(v[k]) / rng.uniform(1.0, 100.0) for k in range(3)]
        for tol in (1e-13, 2.5e-11, 1e-8):
            rho = fs._radial(rows, powers, tol)
            assert rho is not None, powers
            residual = sum(fs._ipow(rho * rows[k], powers[k]) for k in range(3)) - 1.0
            assert float(np.abs(residual).max()) <= tol, (powers, tol)
            stopped += 1
    assert stopped == 180
