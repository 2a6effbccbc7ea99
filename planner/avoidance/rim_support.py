"""The support points of a cylinder's or a cone's sampled rim along the surrogate fit's directions
(flowtrack.planner.avoidance.superellipsoid), the same indices as the arg-max of every direction's
dot products with every generator, without forming them (3014 × 720 for a cylinder).

The generators are the rim samples g_i = (R cos φ_i, R sin φ_i, 0), φ_i = 2π i / N, then either
the same rim at height h (cylinder) or the apex (0, 0, h) (cone).  Along a direction u with
u_xy ≠ 0 the best rim sample is the one nearest in angle to atan2(u_y, u_x), or a neighbour of
it; the top rim adds u_z h to each rim sample, the apex is worth u_z h.  So the arg-max is among
six (cylinder) or four (cone) values, computed here.  Where the best of them leads the next by
less than TIE_M times (R + h) (far above the rounding of either computation, ~1e-15 (R + h)), the
order of the dot products' rounding could decide, and :func:`rim_support` returns None: the
caller then takes the arg-max of the dot products, as before.  A direction with u_x = u_y = 0
ties every rim sample exactly, and the arg-max takes the first one of the better level.
"""

from __future__ import annotations

import math

import numpy as np

TIE_M = 1e-9
"""A lead below TIE_M (R + h) between the best two generators leaves the arg-max to the dot products."""


def rim_support(u: np.ndarray, gx: np.ndarray, gy: np.ndarray, height_m: float, cone: bool) -> np.ndarray | None:
    """For each unit direction column of ``u`` (3, M), the index of the arg-max of u·g over the
    generators [rim; top rim] (cylinder) or [rim; apex] (cone), the rim's x and y being ``gx`` and
    ``gy`` (N,) as the fit computes them; None when a direction is too near a tie (module doc)."""
    n = gx.size
    step = 2.0 * math.pi / n
    flat = (u[0] == 0.0) & (u[1] == 0.0)
    i0 = np.rint(np.arctan2(u[1], u[0]) / step).astype(np.int64)
    cand = (i0[None, :] + np.array([-1, 0, 1])[:, None]) % n  # (3, M)
    rim = u[0] * gx[cand] + u[1] * gy[cand]
    up = u[2] * height_m
    # The values of the candidates and their generator indices, rim first (the arg-max's order).
    if cone:
        vals = np.vstack([rim, up[None, :]])
        idx = np.vstack([cand, np.full((1, u.shape[1]), n)])
    else:
        # u_z = 0: the top rim's dot products are the rim's to the bit (the same x, y and a zero
        # z term), and the arg-max takes the rim's, which come first.
        vals = np.vstack([rim, np.where(u[2] == 0.0, -np.inf, rim + up)])
        idx = np.vstack([cand, cand + n])
    order = np.argsort(-vals, axis=0, kind="stable")
    top2 = np.take_along_axis(vals, order[:2], axis=0)
    lead = top2[0] - top2[1]
    # The same sample can appear twice among the three rim candidates only when N < 3.
    scale = float(np.max(np.abs(gx)) + abs(height_m))
    if n < 3 or np.any((lead < TIE_M * scale) & ~flat):
        return None
    best = np.take_along_axis(idx, order[:1], axis=0)[0]
    # u_x = u_y = 0: every rim sample gives u_z · 0, the top or the apex u_z h: the first of the
    # better level.
    return np.where(flat, np.where(up > 0.0, n, 0), best)
