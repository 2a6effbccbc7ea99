"""The numerics of the superellipsoid surrogates (docs/method.md §4.1): surface points along
directions, unit normals, the exposed boundary points of a true shape dilated by the margin,
and the enclosure factor κ that scales a surrogate around them (the method is in
flowtrack.planner.avoidance.surrogate's docstring).  κ depends on the shape in its own frame
and the margin only, never on where the obstacle stands or how it is turned: it is computed
once per (shape, size, margin) (:func:`enclosure_factor`), so a map of many buildings of a few
sizes fits each size once.  An ellipsoid's or superellipsoid's fit of a new size runs on the few
sample directions that may give the largest κ (flowtrack.planner.avoidance.fit_screen finds them
with products alone): the same bits as over all of them, in a fraction of the time.
"""

from __future__ import annotations

import functools
import math

import numpy as np

from flowtrack.planner.avoidance.fit_screen import candidates
from flowtrack.planner.avoidance.rim_support import rim_support
from flowtrack.planner.types import ObstacleGeometry, Shape

# Relative pad on κ: covers the sampling error of D's boundary (chord sag between sample
# directions, ≲ 1e-4 relative with the sample counts below) so that Γ ≤ 1 holds on all of D.
SCALE_PAD = 1e-3
# Directions sampled on the unit sphere for exposed points of D.
N_DIRECTIONS = 3000
# Newton iterations of the monotone log-space root finds (quadratic once close; 1e-15).
NEWTON_ITERS = 14
# Newton steps on every point before the points that cannot give the largest κ are left out,
# and the slack of that bound in log κ (far above the rounding of the steps, ~1e-15).
SCREEN_ITERS = 2
SCREEN_SLACK = 1e-9
# Rim samples of cylinders and cones (chord sag R(1 - cos(π/N)) ≈ 4e-5 R).
N_RIM = 360


def fibonacci_sphere(n: int) -> np.ndarray:
    """n near-uniform unit vectors (n, 3) (a fresh array; the fit reuses its own copies)."""
    return _fibonacci_rows(n).T.copy()


@functools.lru_cache(maxsize=8)
def _fibonacci_rows(n: int) -> np.ndarray:
    """:func:`fibonacci_sphere` as rows (3, n), computed once per n (read-only)."""
    k = np.arange(n) + 0.5
    z = 1.0 - 2.0 * k / n
    r = np.sqrt(np.maximum(0.0, 1.0 - z * z))
    phi = math.pi * (3.0 - math.sqrt(5.0)) * k
    out = np.ascontiguousarray(np.column_stack([r * np.cos(phi), r * np.sin(phi), z]).T)
    out.flags.writeable = False
    return out


# The numerics below keep the three coordinates as rows (3, M): a reduction over a point's
# three coordinates is then two elementwise operations over contiguous rows, where numpy's
# reduction over a row of three costs ten times more.  Every operation is the one of the
# (M, 3) form it replaces, in its order (numpy sums a row of three left to right, and takes
# its maximum so), so the results are the same bits (tests/planner/test_surrogate_fit.py).


def _max3(t: np.ndarray) -> np.ndarray:
    return np.maximum(np.maximum(t[0], t[1]), t[2])


def _sum3(t: np.ndarray) -> np.ndarray:
    return t[0] + t[1] + t[2]


def _col(v) -> np.ndarray:
    return np.asarray(v, float).reshape(3, 1)


def _newton(step, x: np.ndarray, lv: np.ndarray, iters: int) -> np.ndarray:
    """``iters`` steps x ← step(x, lv) of a Newton iteration per column (x (M,), lv (3, M)).  A
    column that a step leaves unchanged (a fixed point) or brings back to its value of two steps
    before (a 2-cycle: it alternates between its last two values from then on) is set aside with
    the value it has after all ``iters`` steps, so the rest run on fewer columns: the same bits as
    every step on every column (a step is a function of the column's own x and lv only)."""
    out = x.copy()
    idx = None  # the columns still running (None: all)
    prev = None  # their values one step before x (None before the second step)
    for i in range(iters):
        new = step(x, lv)
        done = new == x
        if prev is not None:
            done |= new == prev
        left = iters - 1 - i  # steps after this one
        # A set-aside column ends on new after an even number of further steps, else on x
        # (a fixed point has new == x; the first step can only find fixed points).
        final = x if left % 2 and prev is not None else new
        if left == 0 or done.all():
            final = new if left == 0 else final
            if idx is None:
                return final
            out[idx] = final
            return out
        if done.any():
            keep = ~done
            if idx is None:
                out[done] = final[done]
                idx = np.flatnonzero(keep)
            else:
                out[idx[done]] = final[done]
                idx = idx[keep]
            prev, x, lv = x[keep], new[keep], np.ascontiguousarray(lv[:, keep])
        else:
            prev, x = x, new
    return out


def _radial_rows(a: np.ndarray, e: np.ndarray, v: np.ndarray) -> np.ndarray:
    """:func:`superellipsoid_radial_points` on rows: ``a``, ``e`` (3, 1) semi-axes and powers,
    ``v`` (3, M) unit directions; returns (3, M)."""
    # log Γ(ρ v) = logsumexp_k(e_k (log ρ + log|v_k/a_k|)) = 0 is convex increasing in log ρ:
    # Newton from the right (start where the largest term is 0) converges monotonically.
    with np.errstate(divide="ignore"):
        lv = np.log(np.abs(v) / a)

    def step(s, lv):
        terms = e * (s + lv)
        m = _max3(terms)
        w = np.exp(terms - m)
        sw = _sum3(w)
        return s - (m + np.log(sw)) / (_sum3(w * e) / sw)

    return v * np.exp(_newton(step, -_max3(lv), lv, NEWTON_ITERS))


def superellipsoid_surface_points(axes, exps, n: int) -> np.ndarray:
    """Points (n, 3) on Σ|x_k/a_k|^(2p_k) = 1 (body frame), by radial projection of
    near-uniform directions (:func:`superellipsoid_radial_points`)."""
    return _radial_rows(_col(axes), 2.0 * _col(exps), _fibonacci_rows(n)).T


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
    v = np.ascontiguousarray(np.asarray(directions, float).reshape(-1, 3).T)
    return _radial_rows(_col(axes), 2.0 * _col(exps), v).T


def _normal_rows(x: np.ndarray, a: np.ndarray, e: np.ndarray) -> np.ndarray:
    """:func:`superellipsoid_unit_normals` on rows (3, M)."""
    with np.errstate(divide="ignore", invalid="ignore"):
        lg = np.log(e / a) + (e - 1.0) * (np.log(np.abs(x)) - np.log(a))
    lg = np.where(x == 0.0, -np.inf, lg)
    n = np.sign(x) * np.exp(lg - _max3(lg))
    return n / np.sqrt(_sum3(n * n))


def superellipsoid_unit_normals(points, axes, exps) -> np.ndarray:
    """Unit outward normals ∇Γ/‖∇Γ‖ (n, 3) at body-frame points (n, 3)."""
    x = np.ascontiguousarray(np.asarray(points, float).reshape(-1, 3).T)
    return _normal_rows(x, _col(axes), 2.0 * _col(exps)).T


def _smooth_axes_exps(geometry: ObstacleGeometry):
    if geometry.shape is Shape.SPHERE:
        return (geometry.radius_m,) * 3, (1.0, 1.0, 1.0)
    if geometry.shape is Shape.ELLIPSOID:
        return geometry.semi_axes_m, (1.0, 1.0, 1.0)
    return geometry.semi_axes_m, geometry.exponents


@functools.lru_cache(maxsize=1)
def _direction_rows() -> np.ndarray:
    """The directions of the exposed points of the non-smooth shapes (3, N_DIRECTIONS + 14)."""
    u = np.vstack(
        [
            fibonacci_sphere(N_DIRECTIONS),
            np.eye(3),
            -np.eye(3),
            np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)]) / math.sqrt(3.0),
        ]
    )
    out = np.ascontiguousarray(u.T)
    out.flags.writeable = False
    return out


def _dilated_rows(geometry: ObstacleGeometry, margin_m: float) -> np.ndarray:
    """:func:`_dilated_boundary_points` as rows (3, M)."""
    shape = geometry.shape
    if shape in (Shape.SPHERE, Shape.ELLIPSOID, Shape.SUPERELLIPSOID):
        axes, exps = _smooth_axes_exps(geometry)
        a, e = _col(axes), 2.0 * _col(exps)
        q = _radial_rows(a, e, _fibonacci_rows(2 * N_DIRECTIONS))
        return q + margin_m * _normal_rows(q, a, e)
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
    u = _direction_rows()
    best = None
    if shape is not Shape.BOX:  # the same indices without the dot products (rim_support's doc)
        best = rim_support(u, rim[:, 0], rim[:, 1], float(geometry.height_m), shape is Shape.CONE)
    if best is None:
        best = np.argmax(u.T @ gens.T, axis=1)
    return np.ascontiguousarray(gens[best].T) + margin_m * u


def _dilated_boundary_points(geometry: ObstacleGeometry, margin_m: float) -> np.ndarray:
    """Exposed boundary points of the true shape dilated by ``margin_m`` (M, 3), expressed
    relative to the anchor in the obstacle body frame (yaw removed)."""
    return _dilated_rows(geometry, margin_m).T


def _enclosure_sigma(lx: np.ndarray, e: np.ndarray, iters: int) -> np.ndarray:
    """log κ(x) of each point, log|x_k/a_k| in rows ``lx`` (3, M), after ``iters`` Newton steps."""

    # logsumexp_k(e_k (lx_k - σ)) = 0, σ = log κ: convex decreasing, Newton from the left.
    def step(sig, lx):
        terms = e * (lx - sig)
        m = _max3(terms)
        w = np.exp(terms - m)
        sw = _sum3(w)
        return sig + (m + np.log(sw)) / (_sum3(w * e) / sw)

    return _newton(step, _max3(lx), lx, iters)


def _screened(lx: np.ndarray, e: np.ndarray) -> np.ndarray:
    """The columns of ``lx`` that may hold the largest κ.  After SCREEN_ITERS steps each point's
    σ_j is below its root σ* (Newton from the left), and σ* ≤ σ_j + f(σ_j)/min_k e_k (f, the
    logsumexp, is convex with slope at most -min_k e_k).  A point whose bound is below the
    largest σ_j by more than SCREEN_SLACK cannot give the maximum after all NEWTON_ITERS steps
    (their rounding is ~1e-15), so the maximum over the rest is the same bits."""
    sig = _enclosure_sigma(lx, e, SCREEN_ITERS)
    terms = e * (lx - sig)
    m = _max3(terms)
    f = m + np.log(_sum3(np.exp(terms - m)))
    keep = sig + np.maximum(f, 0.0) / float(e.min()) >= sig.max() - SCREEN_SLACK
    return lx if 4 * np.count_nonzero(keep) > keep.size else np.ascontiguousarray(lx[:, keep])


def _enclosure_rows(x: np.ndarray, a: np.ndarray, e: np.ndarray, screen: bool = True) -> float:
    """:func:`enclosure_scale` on rows (3, M); ``screen`` leaves out first the points that
    cannot give the largest κ (:func:`_screened`), the same result."""
    with np.errstate(divide="ignore"):
        lx = np.log(np.abs(x) / a)
    if screen:
        lx = _screened(lx, e)
    return float(np.exp(_enclosure_sigma(lx, e, NEWTON_ITERS).max()))


def enclosure_scale(points, axes, exps) -> float:
    """Smallest κ with Σ_k |x_k/(κ a_k)|^(2p_k) ≤ 1 for all ``points`` (M, 3) (body frame)."""
    x = np.ascontiguousarray(np.asarray(points, float).reshape(-1, 3).T)
    return _enclosure_rows(x, _col(axes), 2.0 * _col(exps))


@functools.lru_cache(maxsize=65536)
def enclosure_factor(shape_key: tuple, margin_m: float, axes: tuple, exps: tuple) -> float:
    """κ of one fit (module doc), cached on what it depends on: the shape in its own frame
    (``shape_key``: shape, radius, height, semi-axes, size, exponents; never the anchor or
    the yaw), the margin and the surrogate's grown semi-axes and exponents.  A map of many
    obstacles of a few sizes fits each size once."""
    shape, radius, height, semi, size, expo = shape_key
    geometry = ObstacleGeometry(
        shape, (0.0, 0.0, 0.0), radius_m=radius, height_m=height, semi_axes_m=semi, size_m=size, exponents=expo
    )
    if shape in (Shape.ELLIPSOID, Shape.SUPERELLIPSOID):
        screened = _screened_fit(geometry, margin_m, _col(axes), 2.0 * _col(exps))
        if screened is not None:
            return screened * (1.0 + SCALE_PAD)
    pts = _dilated_rows(geometry, margin_m)
    # A sphere's points all give κ = 1 to rounding: nothing to leave out.
    return _enclosure_rows(pts, _col(axes), 2.0 * _col(exps), screen=shape is not Shape.SPHERE) * (1.0 + SCALE_PAD)


def _screened_fit(geometry: ObstacleGeometry, margin_m: float, grown: np.ndarray, e: np.ndarray) -> float | None:
    """κ (without the pad) of a smooth shape from the sample directions that may give the largest
    one (flowtrack.planner.avoidance.fit_screen): the same bits as the fit over all of them, or
    None when the screen does not apply or its bound is not reached."""
    axes, exps = _smooth_axes_exps(geometry)
    a, eg = _col(axes), 2.0 * _col(exps)
    if not np.array_equal(eg, e):
        return None
    v = _fibonacci_rows(2 * N_DIRECTIONS)
    found = candidates(v, a, e, margin_m, grown, NEWTON_ITERS)
    if found is None:
        return None
    cols, floor = found
    q = _radial_rows(a, e, np.ascontiguousarray(v[:, cols]))
    # Leaving out points first pays only on many (the result is the same bits either way).
    kappa = _enclosure_rows(q + margin_m * _normal_rows(q, a, e), grown, e, screen=cols.size > 64)
    return kappa if kappa >= floor else None


def shape_key(geometry: ObstacleGeometry) -> tuple:
    """What a fit depends on of ``geometry``: everything but its anchor and yaw."""
    return (
        geometry.shape,
        float(geometry.radius_m),
        float(geometry.height_m),
        tuple(float(v) for v in geometry.semi_axes_m),
        tuple(float(v) for v in geometry.size_m),
        tuple(float(v) for v in geometry.exponents),
    )
