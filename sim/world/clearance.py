"""Exact miss distance: signed Euclidean distance from points to an obstacle's TRUE surface.

The distance is measured against the contract geometry (flowtrack.planner.types.ObstacleGeometry), never
against the planner's IFDS surrogate; it is negative inside.

* sphere, cylinder, box (with yaw): closed form (exact).
* cone (right circular, apex ``height_m`` above the base centre): closed form in the meridian
  half-plane: the distance to the solid of revolution equals the 2-D distance from (ρ, z) to
  its profile triangle, whose surface edges are the base and the slant (exact).
* ellipsoid: Eberly's one-dimensional root (bisection), exact to rounding.
* superellipsoid: numerical projection.  Start from the nearest of N_SURFACE_SAMPLES surface
  samples (inside points also from their projections along each axis; powers ≤ 1 also measure
  to the crease curve), then Newton steps on the Lagrange conditions with a damped
  projected-gradient fallback, every iterate on the surface, best kept.  |distance| is thus an
  upper bound that converges to the exact value; vs dense brute force it was never larger
  (tests/sim/test_clearance.py).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

from flowtrack.planner.avoidance.surrogate import superellipsoid_surface_points
from flowtrack.planner.types import ObstacleGeometry, Shape
from flowtrack.sim.world.closed_form import SD_BOX, SD_CONE, SD_CYLINDER, SD_SPHERE, closed_form_sd

# Surface samples that seed the projection of ellipsoids and superellipsoids.
N_SURFACE_SAMPLES = 600
# Zero coordinates are nudged off the symmetry planes by this much in the ellipsoid solver.
ELLIPSOID_NUDGE_M = 1e-9
# Semi-axis standing in for 'infinite' when measuring to a crease curve (2-D sub-problem).
CREASE_AXIS_M = 1e12
# Projected-gradient iterations (each halves the step on failure).
N_PROJECTION_ITERS = 30


def _body_points(geometry: ObstacleGeometry, points_m: np.ndarray) -> np.ndarray:
    """Points relative to the anchor, rotated by -yaw about z (N, 3)."""
    d = np.asarray(points_m, float) - np.asarray(geometry.anchor_m, float)
    if geometry.yaw_rad == 0.0:
        return d
    c, s = math.cos(geometry.yaw_rad), math.sin(geometry.yaw_rad)
    return np.column_stack([c * d[:, 0] + s * d[:, 1], -s * d[:, 0] + c * d[:, 1], d[:, 2]])


@njit(cache=True)
def _radial_project(x0, x1, x2, a0, a1, a2, e0, e1, e2):
    """Scale (x0, x1, x2) radially onto Σ|x_k/a_k|^e_k = 1 (Newton in log-radius)."""
    l0 = math.log(abs(x0) / a0) if x0 != 0.0 else -np.inf
    l1 = math.log(abs(x1) / a1) if x1 != 0.0 else -np.inf
    l2 = math.log(abs(x2) / a2) if x2 != 0.0 else -np.inf
    s = 0.0
    for _ in range(60):
        t0 = e0 * (s + l0)
        t1 = e1 * (s + l1)
        t2 = e2 * (s + l2)
        m = max(t0, max(t1, t2))
        w0 = math.exp(t0 - m)
        w1 = math.exp(t1 - m)
        w2 = math.exp(t2 - m)
        sw = w0 + w1 + w2
        g = m + math.log(sw)
        dg = (w0 * e0 + w1 * e1 + w2 * e2) / sw
        step = g / dg
        s -= step
        if abs(step) < 1e-14:
            break
    k = math.exp(s)
    return x0 * k, x1 * k, x2 * k


@njit(cache=True)
def _dgamma(x, a, e):
    """∂/∂x |x/a|^e."""
    if x == 0.0:
        return 0.0 if e > 1.0 else math.copysign(1.0 / a, 1.0) * (e == 1.0)
    return math.copysign(e / a * math.exp((e - 1.0) * math.log(abs(x) / a)), x)


@njit(cache=True)
def _d2gamma(x, a, e):
    """∂²/∂x² |x/a|^e (inf at x = 0 for e < 2)."""
    if x == 0.0:
        return 0.0 if e >= 2.0 else np.inf
    return e * (e - 1.0) / (a * a) * math.exp((e - 2.0) * math.log(abs(x) / a))


@njit(cache=True)
def _unit_normal(x0, x1, x2, a0, a1, a2, e0, e1, e2):
    g0 = math.log(e0 / a0) + (e0 - 1.0) * math.log(abs(x0) / a0) if x0 != 0.0 else -np.inf
    g1 = math.log(e1 / a1) + (e1 - 1.0) * math.log(abs(x1) / a1) if x1 != 0.0 else -np.inf
    g2 = math.log(e2 / a2) + (e2 - 1.0) * math.log(abs(x2) / a2) if x2 != 0.0 else -np.inf
    m = max(g0, max(g1, g2))
    n0 = math.copysign(math.exp(g0 - m), x0) if x0 != 0.0 else 0.0
    n1 = math.copysign(math.exp(g1 - m), x1) if x1 != 0.0 else 0.0
    n2 = math.copysign(math.exp(g2 - m), x2) if x2 != 0.0 else 0.0
    nn = math.sqrt(n0 * n0 + n1 * n1 + n2 * n2)
    return n0 / nn, n1 / nn, n2 / nn


@njit(cache=True)
def _refine(y, x, shape, n_iter):
    """Local descent of |y - x| over surface points x from the surface point ``x``; ``y`` and
    ``x`` are (3,) tuples, ``shape`` = (a0, a1, a2, e0, e1, e2) the semi-axes and exponents."""
    y0, y1, y2 = y
    x0, x1, x2 = x
    a0, a1, a2, e0, e1, e2 = shape
    best = math.sqrt((y0 - x0) ** 2 + (y1 - x1) ** 2 + (y2 - x2) ** 2)
    alpha = 1.0
    for _ in range(n_iter):
        # Candidate 1: Newton step on x - y + λ∇Γ = 0, Γ = 1 (diagonal Hessian of the
        # separable Γ makes the bordered 4x4 system closed form).
        ga0 = _dgamma(x0, a0, e0)
        ga1 = _dgamma(x1, a1, e1)
        ga2 = _dgamma(x2, a2, e2)
        gg = ga0 * ga0 + ga1 * ga1 + ga2 * ga2
        r0, r1, r2 = y0 - x0, y1 - x1, y2 - x2
        lam = (r0 * ga0 + r1 * ga1 + r2 * ga2) / gg
        f0, f1, f2 = -r0 + lam * ga0, -r1 + lam * ga1, -r2 + lam * ga2
        if math.sqrt(f0 * f0 + f1 * f1 + f2 * f2) < 1e-10 * (1.0 + best):
            break
        D0 = 1.0 + lam * _d2gamma(x0, a0, e0)
        D1 = 1.0 + lam * _d2gamma(x1, a1, e1)
        D2 = 1.0 + lam * _d2gamma(x2, a2, e2)
        improved = False
        if D0 > 1e-6 and D1 > 1e-6 and D2 > 1e-6:
            num = -(ga0 * f0 / D0 + ga1 * f1 / D1 + ga2 * f2 / D2)
            den = ga0 * ga0 / D0 + ga1 * ga1 / D1 + ga2 * ga2 / D2
            dl = num / den
            c0, c1, c2 = _radial_project(
                x0 + (-f0 - ga0 * dl) / D0,
                x1 + (-f1 - ga1 * dl) / D1,
                x2 + (-f2 - ga2 * dl) / D2,
                a0,
                a1,
                a2,
                e0,
                e1,
                e2,
            )
            dist = math.sqrt((y0 - c0) ** 2 + (y1 - c1) ** 2 + (y2 - c2) ** 2)
            if dist < best:
                best = dist
                x0, x1, x2 = c0, c1, c2
                improved = True
        if not improved:
            # Candidate 2: damped projected-gradient step along the tangent plane.
            n0, n1, n2 = _unit_normal(x0, x1, x2, a0, a1, a2, e0, e1, e2)
            rn = r0 * n0 + r1 * n1 + r2 * n2
            g0, g1, g2 = r0 - rn * n0, r1 - rn * n1, r2 - rn * n2
            c0, c1, c2 = _radial_project(x0 + alpha * g0, x1 + alpha * g1, x2 + alpha * g2, a0, a1, a2, e0, e1, e2)
            dist = math.sqrt((y0 - c0) ** 2 + (y1 - c1) ** 2 + (y2 - c2) ** 2)
            if dist < best:
                best = dist
                x0, x1, x2 = c0, c1, c2
                alpha = min(1.0, 2.0 * alpha)
            else:
                alpha *= 0.5
                if alpha < 1e-6:
                    break
    return best


@njit(cache=True, parallel=True)
def _project_superellipsoid(y, samples, axes, e, n_iter, out):
    """|distance| from body points y (N, 3) to the surface Σ|x_k/a_k|^e_k = 1.

    Start: the nearest of the surface ``samples`` (M, 3) (brute force); inside points also
    start from their projections along each body axis (the inside problem has one local
    minimum per face).  From each start: Newton steps on the Lagrange conditions with a
    damped projected-gradient fallback, all iterates kept on the surface; best one wins.
    """
    a0, a1, a2 = axes[0], axes[1], axes[2]
    e0, e1, e2 = e[0], e[1], e[2]
    for i in prange(y.shape[0]):
        y0, y1, y2 = y[i, 0], y[i, 1], y[i, 2]
        best2 = np.inf
        j_best = 0
        for j in range(samples.shape[0]):
            dd = (y0 - samples[j, 0]) ** 2 + (y1 - samples[j, 1]) ** 2 + (y2 - samples[j, 2]) ** 2
            if dd < best2:
                best2 = dd
                j_best = j
        yv = (y0, y1, y2)
        shape = (a0, a1, a2, e0, e1, e2)
        best = _refine(yv, (samples[j_best, 0], samples[j_best, 1], samples[j_best, 2]), shape, n_iter)
        t0 = abs(y0 / a0) ** e0
        t1 = abs(y1 / a1) ** e1
        t2 = abs(y2 / a2) ** e2
        if t0 + t1 + t2 < 1.0:
            for k in range(3):
                if k == 0:
                    x0 = math.copysign(a0 * (1.0 - t1 - t2) ** (1.0 / e0), y0)
                    d = _refine(yv, (x0, y1, y2), shape, n_iter)
                elif k == 1:
                    x1 = math.copysign(a1 * (1.0 - t0 - t2) ** (1.0 / e1), y1)
                    d = _refine(yv, (y0, x1, y2), shape, n_iter)
                else:
                    x2 = math.copysign(a2 * (1.0 - t0 - t1) ** (1.0 / e2), y2)
                    d = _refine(yv, (y0, y1, x2), shape, n_iter)
                best = min(best, d)
        # A power e_k <= 1 makes a crease on the plane x_k = 0 where local descent stalls:
        # also measure to the crease curve (the 2-D superellipse in the other two axes).
        for k in range(3):
            ek = e0 if k == 0 else (e1 if k == 1 else e2)
            if ek > 1.0:
                continue
            b0 = CREASE_AXIS_M if k == 0 else a0
            b1 = CREASE_AXIS_M if k == 1 else a1
            b2 = CREASE_AXIS_M if k == 2 else a2
            q0 = 0.0 if k == 0 else y0
            q1 = 0.0 if k == 1 else y1
            q2 = 0.0 if k == 2 else y2
            yk = y0 if k == 0 else (y1 if k == 1 else y2)
            if q0 == 0.0 and q1 == 0.0 and q2 == 0.0:
                q0 = 1e-9 if k != 0 else 0.0
                q1 = 1e-9 if k == 0 else q1
            s0, s1, s2 = _radial_project(
                q0, q1, q2, b0, b1, b2, 2.0 if k == 0 else e0, 2.0 if k == 1 else e1, 2.0 if k == 2 else e2
            )
            d2 = _refine(
                (q0, q1, q2),
                (s0, s1, s2),
                (b0, b1, b2, 2.0 if k == 0 else e0, 2.0 if k == 1 else e1, 2.0 if k == 2 else e2),
                n_iter,
            )
            best = min(best, math.sqrt(yk * yk + d2 * d2))
        out[i] = best


@njit(cache=True, parallel=True)
def _ellipsoid_distance(y, axes, out):
    """|distance| from body points y (N, 3) to the ellipsoid Σ(x_k/a_k)² = 1 (Eberly's
    root of g(s) = Σ (r_k z_k/(s + r_k))² - 1, r_k = (a_k/a_min)², z_k = y_k/a_k, by
    bisection; exact to rounding).  A zero coordinate is nudged by ELLIPSOID_NUDGE_M, which
    moves the distance by less than that and removes Eberly's special cases.  Scalars only
    (no array per point)."""
    a_min = min(axes[0], min(axes[1], axes[2]))
    r0 = (axes[0] / a_min) ** 2
    r1 = (axes[1] / a_min) ** 2
    r2 = (axes[2] / a_min) ** 2
    for i in prange(y.shape[0]):
        y0 = max(abs(y[i, 0]), ELLIPSOID_NUDGE_M)
        y1 = max(abs(y[i, 1]), ELLIPSOID_NUDGE_M)
        y2 = max(abs(y[i, 2]), ELLIPSOID_NUDGE_M)
        z0 = y0 / axes[0]
        z1 = y1 / axes[1]
        z2 = y2 / axes[2]
        lo = -1.0
        lo = max(lo, -r0 + r0 * z0)
        lo = max(lo, -r1 + r1 * z1)
        lo = max(lo, -r2 + r2 * z2)
        hi = -1.0 + math.sqrt((r0 * z0) ** 2 + (r1 * z1) ** 2 + (r2 * z2) ** 2)
        hi = max(hi, lo)
        s = 0.5 * (lo + hi)
        for _ in range(200):
            s = 0.5 * (lo + hi)
            if s == lo or s == hi:
                break
            g = -1.0
            g += (r0 * z0 / (s + r0)) ** 2
            g += (r1 * z1 / (s + r1)) ** 2
            g += (r2 * z2 / (s + r2)) ** 2
            if g > 0.0:
                lo = s
            elif g < 0.0:
                hi = s
            else:
                break
        d2 = 0.0
        x0 = r0 * y0 / (s + r0)
        d2 += (y0 - x0) ** 2
        x1 = r1 * y1 / (s + r1)
        d2 += (y1 - x1) ** 2
        x2 = r2 * y2 / (s + r2)
        d2 += (y2 - x2) ** 2
        out[i] = math.sqrt(d2)


def _log_gamma(body: np.ndarray, axes, exps) -> np.ndarray:
    a = np.asarray(axes, float)
    e = 2.0 * np.asarray(exps, float)
    with np.errstate(divide="ignore"):
        lg = e * np.log(np.abs(body) / a)
    m = lg.max(axis=1)
    with np.errstate(invalid="ignore"):
        out = m + np.log(np.exp(lg - m[:, None]).sum(axis=1))
    return np.where(np.isneginf(m), -np.inf, out)


def _superellipsoid_sd(body: np.ndarray, axes, exps) -> np.ndarray:
    a = np.ascontiguousarray(axes, dtype=float)
    e = 2.0 * np.asarray(exps, float)
    dist = np.empty(len(body))
    body = np.ascontiguousarray(body)
    if np.all(e == 2.0):
        _ellipsoid_distance(body, a, dist)
    else:
        samples = superellipsoid_surface_points(a, np.asarray(exps, float), N_SURFACE_SAMPLES)
        _project_superellipsoid(body, samples, a, e, N_PROJECTION_ITERS, dist)
    return np.where(_log_gamma(body, axes, exps) < 0.0, -dist, dist)


def signed_distance(geometry: ObstacleGeometry, points_m: np.ndarray) -> np.ndarray:
    """Signed Euclidean distance from points to the obstacle's true surface.

    Parameters
    ----------
    geometry : the obstacle (true shape, placed in the ENU world).
    points_m : (N, 3) float, m, ENU (a single (3,) point is accepted too).

    Returns
    -------
    (N,) float, m — distance to the surface; negative inside, 0 on it.
    """
    pts = np.atleast_2d(np.asarray(points_m, float))
    if pts.shape[0] == 0:
        return np.empty(0)
    shape = geometry.shape
    if shape in _CLOSED_FORM:
        if shape is Shape.SPHERE:
            p: tuple[float, ...] = (geometry.radius_m, 0.0, 0.0)
        elif shape is Shape.BOX:
            p = tuple(float(v) for v in geometry.size_m)
        else:
            p = (geometry.radius_m, geometry.height_m, 0.0)
        out = np.empty(pts.shape[0])
        yaw = float(geometry.yaw_rad)
        closed_form_sd(
            _CLOSED_FORM[shape],
            np.ascontiguousarray(pts),
            np.asarray(geometry.anchor_m, float),
            yaw != 0.0,
            math.cos(yaw),
            math.sin(yaw),
            float(p[0]),
            float(p[1]),
            float(p[2]),
            out,
        )
        return out
    body = _body_points(geometry, pts)
    if shape is Shape.ELLIPSOID:
        return _superellipsoid_sd(body, geometry.semi_axes_m, (1.0, 1.0, 1.0))
    if shape is Shape.SUPERELLIPSOID:
        return _superellipsoid_sd(body, geometry.semi_axes_m, geometry.exponents)
    raise ValueError(f"unknown shape {shape}")  # pragma: no cover


_CLOSED_FORM = {Shape.SPHERE: SD_SPHERE, Shape.BOX: SD_BOX, Shape.CYLINDER: SD_CYLINDER, Shape.CONE: SD_CONE}


def count_entries(distance: np.ndarray, present: np.ndarray) -> int:
    """Number of transitions from outside to inside the true surface.

    Parameters
    ----------
    distance : (N,) float, m — signed distance over time (negative inside).
    present : (N,) bool — whether the obstacle exists at each sample (pop-ups).

    Returns
    -------
    int — samples that are inside (distance < 0 and present) while the previous sample was
    not; a run that starts inside counts 1.  NaN distances count as outside.
    """
    d = np.asarray(distance, float)
    inside = np.asarray(present, bool) & (d < 0.0)
    if inside.size == 0:
        return 0
    return int(inside[0]) + int(np.count_nonzero(inside[1:] & ~inside[:-1]))
