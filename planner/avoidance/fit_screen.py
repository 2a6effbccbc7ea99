"""Which sample directions of a smooth shape may give the largest enclosure factor κ
(flowtrack.planner.avoidance.superellipsoid), found without the fit's logarithms and exponentials,
so that the fit runs on those few directions only and returns the same bits.

The fit of a sphere, ellipsoid or superellipsoid (docs/method.md §4.1) projects each of its
sample directions v_j onto the surface Σ_k |x_k/a_k|^(e_k) = 1 (e_k = 2p_k) by a Newton
iteration in log space, adds the margin m along the unit normal there (x_j), solves each point's
κ_j with Σ_k |x_jk/(κ_j A_k)|^(e_k) = 1 (A the grown semi-axes), and takes κ = max_j κ_j.  Every
column is computed on its own, so the maximum over any set of columns that holds an arg-max is
the same bits as the maximum over all of them.

When every power e_k is a small integer, the same quantities have a form of only products and
one square root per point: the radial point by Newton on G(ρ) = Σ_k (ρ|v_k|/a_k)^(e_k) = 1, the
normal ∝ sign(x_k) (e_k/a_k) |x_k/a_k|^(e_k - 1), and κ_j ≥ κ_0 exactly when
H_j(1/κ_0) = Σ_k (|x_jk|/(κ_0 A_k))^(e_k) ≥ 1.  :func:`candidates` keeps the columns with
H_j(1/κ_0) ≥ 1 for κ_0 = exp(σ_0 - 2 EPS), σ_0 = log κ of the most likely column, so that

- a column left out has log κ_j < σ_0 - EPS in the fit, as long as the fit's log κ_j is within EPS
  of the one here (both are within ~1e-13: the fit's radial Newton has converged, which
  :func:`radial_newton_converges` proves from the powers alone, its κ Newton from the left never
  passes the root, and the points are the same numbers by two roundings);
- the fit over the kept columns then reaches log κ ≥ σ_0 - EPS, which superellipsoid.py checks
  (:data:`EPS` is far above both errors); if it did not, or if the powers are not small integers,
  or the radial Newton here does not converge, the fit runs on every column as before.

tests/planner/test_fit_screen.py checks the fit on the kept columns against the fit on all of
them, bit for bit, for many random shapes.
"""

from __future__ import annotations

import math

import numpy as np

EPS = 1e-9
"""Bound, in log κ, on the difference between the fit's κ_j and this module's: the radial
Newton here stops within EPS / 10 of the root's κ, the rest is rounding (~1e-13)."""
MAX_POWER = 64
"""The largest power e_k = 2p_k the screen takes (products; the fit's Newton steps must converge)."""
MAX_RADIAL_ITERS = 60
"""Newton steps here before giving up on the screen (the fit then runs on every column)."""
MAX_SHARE = 0.25
"""The screen gives up when more than this share of the columns is kept (near-ties: a sphere)."""


def integer_powers(e: np.ndarray) -> tuple[int, ...] | None:
    """The powers (3, 1) as ints when each is an integer in [1, MAX_POWER], else None."""
    out = []
    for v in np.asarray(e, float).ravel():
        if not (1.0 <= v <= MAX_POWER and v == math.floor(v)):
            return None
        out.append(int(v))
    return tuple(out)


def radial_newton_converges(e: tuple[int, ...], iters: int) -> bool:
    """Whether ``iters`` Newton steps from the right of f(s) = log Σ_k exp(e_k (s + l_k)) (the fit's
    radial iteration, started where the largest term is 1) reach its root to below 1e-15 for
    every l, in exact arithmetic.  f is convex with slope in [e_min, e_max] and curvature at most
    L = (e_max - e_min)²/4, so the distance d to the root starts at most log 3 / e_min and each
    step maps it to at most min(d (1 - e_min/e_max), L d² / (2 e_min))."""
    lo, hi = float(min(e)), float(max(e))
    d = math.log(3.0) / lo
    for _ in range(iters):
        d = min(d * (1.0 - lo / hi), (hi - lo) ** 2 / 4.0 * d * d / (2.0 * lo))
    return d <= 1e-15


def _ipow(y: np.ndarray, n: int) -> np.ndarray:
    """y**n for an integer n ≥ 1 by repeated squaring (products only; n = 1 gives y itself)."""
    out = y if n & 1 else None
    base = y
    n >>= 1
    while n:
        base = base * base
        if n & 1:
            out = base if out is None else out * base
        n >>= 1
    assert out is not None, "n >= 1"
    return out


def _radial(c: list[np.ndarray], e: tuple[int, ...], tol: float) -> np.ndarray | None:
    """ρ_j with Σ_k (ρ_j c_jk)^(e_k) = 1 (rows c_k ≥ 0), by Newton from the right, to
    |G - 1| ≤ ``tol``; None when MAX_RADIAL_ITERS steps do not reach it.

    G is convex and increasing, so a step from G - 1 = r ≥ 0 moves ρ by the fraction
    δ = r/H ≤ r/e_min (H = Σ_k e_k (ρ c_k)^(e_k)) and leaves G - 1 = ½ G''(ξ) (ρ δ)² with
    ρ² G''(ξ) ≤ e_max (e_max - 1) G (1 - δ)^-2: when that bound is below ``tol`` the last step is
    taken without evaluating G again."""
    lo, hi = float(min(e)), float(max(e))
    if e == (2, 2, 2):
        rho = 1.0 / np.sqrt(c[0] * c[0] + c[1] * c[1] + c[2] * c[2])  # the root, to rounding
    else:
        rho = 1.0 / np.maximum(np.maximum(c[0], c[1]), c[2])
    for _ in range(MAX_RADIAL_ITERS):
        p = [_ipow(rho * c[k], e[k]) for k in range(3)]
        g = p[0] + p[1]
        g += p[2]
        g -= 1.0
        r = float(np.abs(g).max())
        if r <= tol:
            return rho
        h = e[0] * p[0]
        h += e[1] * p[1]
        h += e[2] * p[2]
        g *= rho
        g /= h
        rho -= g
        d = r / lo
        if d < 0.5 and 0.5 * hi * (hi - 1.0) * (1.0 + r) * (d / (1.0 - d)) ** 2 + 1e-15 <= tol:
            return rho
    return None


def _log_kappa(z: list[float], e: tuple[int, ...]) -> float:
    """log κ of one point, z_k = |x_k|/A_k: Σ_k (z_k/κ)^(e_k) = 1 by Newton from the left."""
    lz = [math.log(v) if v > 0.0 else -math.inf for v in z]
    sig = max(lz)
    for _ in range(60):
        t = [e[k] * (lz[k] - sig) for k in range(3)]
        m = max(t)
        w = [math.exp(v - m) for v in t]
        sw = sum(w)
        new = sig + (m + math.log(sw)) / (sum(w[k] * e[k] for k in range(3)) / sw)
        if abs(new - sig) <= 1e-15:
            return new
        sig = new
    return sig


def candidates(
    v: np.ndarray, a: np.ndarray, e: np.ndarray, margin_m: float, grown: np.ndarray, iters: int
) -> tuple[np.ndarray, float] | None:
    """The columns of the unit directions ``v`` (3, N) that may give the largest κ of the shape
    with semi-axes ``a`` and powers ``e`` (3, 1) dilated by ``margin_m``, against the surrogate's
    ``grown`` semi-axes (3, 1), and the κ the fit over them must reach (module doc); None when the
    screen does not apply (the fit's radial Newton of ``iters`` steps must converge)."""
    ei = integer_powers(e)
    if ei is None or not radial_newton_converges(ei, iters):
        return None
    av = [np.abs(v[k]) for k in range(3)]
    # |G - 1| ≤ tol puts ρ within tol / (e_min (1 - tol)) of the root, relative, and a point's
    # log κ moves by at most K = max(1, e_max - e_min) times log ρ (its normal turns by at most
    # e_max - e_min times as much): the radial error is then at most EPS / 10 in log κ.
    tol = 0.1 * EPS * min(ei) / max(1.0, max(ei) - min(ei)) / 2.0
    rho = _radial([av[k] / a[k, 0] for k in range(3)], ei, tol)
    if rho is None:
        return None
    # |x_k| = |q_k| + m |n_k| (the normal has the sign of the point), q = ρ v, |n_k| ∝ |g_k|.
    aq = [av[k] * rho for k in range(3)]
    g = []
    for k in range(3):
        gk = _ipow(aq[k] / a[k, 0], ei[k] - 1) if ei[k] > 1 else np.sign(aq[k])
        gk *= ei[k] / a[k, 0]
        g.append(gk)
    scale = margin_m / np.sqrt(g[0] * g[0] + g[1] * g[1] + g[2] * g[2])
    zp = []
    for k in range(3):
        zk = g[k] * scale
        zk += aq[k]
        zk /= grown[k, 0]
        zp.append(_ipow(zk, ei[k]))
    j0 = int(np.argmax(zp[0] + zp[1] + zp[2]))
    z0 = [float(zp[k][j0]) ** (1.0 / ei[k]) for k in range(3)]
    if not all(math.isfinite(t) for t in z0):
        return None
    sig0 = _log_kappa(z0, ei)
    lam = math.exp(-(sig0 - 2.0 * EPS))
    h = lam ** ei[0] * zp[0] + lam ** ei[1] * zp[1] + lam ** ei[2] * zp[2]
    if not np.all(np.isfinite(h)):
        return None
    keep = np.flatnonzero(h >= 1.0 - 1e-12)
    if keep.size > MAX_SHARE * v.shape[1]:
        return None
    return keep, math.exp(sig0 - EPS)
