"""The fixed geometry of the optimiser's search (docs/method.md §6.6): the screen's fixed points
and the compass refinement's directions."""

from __future__ import annotations

import functools
import math

import numpy as np

EDGE_SIGMA_FRACTIONS = (1 / 6, 2 / 6, 3 / 6, 4 / 6, 5 / 6)
"""Screen points on the ρ0 = max edge: σ0 at these fractions of its range (:func:`fixed_points`) ..."""
EDGE_RHO_FRACTIONS = (1 / 6, 2 / 6, 3 / 6)
"""... on the σ0 = max edge: ρ0 at these fractions of its range ..."""
VALLEY_SIGMAS = (0.2, 0.4)
VALLEY_RHO_FRACTIONS = (1 / 6, 2 / 6, 3 / 6, 4 / 6)
"""... and, with θ = 0 only, σ0 at VALLEY_SIGMAS and ρ0 at these fractions of its range: the
narrow valley of small tangential gain beside a tower on the loiter circle."""
FIXED_POINTS_PER_OBSTACLE = 2 * (4 + len(EDGE_SIGMA_FRACTIONS) + len(EDGE_RHO_FRACTIONS)) + len(VALLEY_SIGMAS) * len(
    VALLEY_RHO_FRACTIONS
)
"""32: the screen's fixed points of one optimised obstacle (:func:`fixed_points`)."""


def fixed_points(x: np.ndarray, lower: np.ndarray, upper: np.ndarray, full: bool = True) -> np.ndarray:
    """(32 M, 3 M), or (8 M, 3 M) with ``full`` false (the corners only): x with one obstacle's
    (ρ0, σ0) at a time moved to the screen's fixed points: the 4 corners of their bounds,
    EDGE_SIGMA_FRACTIONS of σ0 on the ρ0 = max edge and EDGE_RHO_FRACTIONS of ρ0 on the
    σ0 = max edge, each with θ at 0 and −π; and, with θ = 0,
    the valley points VALLEY_SIGMAS × VALLEY_RHO_FRACTIONS.  Where the real-time search fell
    short, the offline optimum sat on a bound of ρ0 or σ0 in most cycles (circle-cutter: often
    ρ0 = max, θ near ±π; moving-threat: σ0 = max, ρ0 ≈ 0.5, θ near ±π) or in a narrow valley at
    σ0 ≈ 0.2–0.45, θ ≈ 0 (circle-cutter, ``flowtrack optgap``): places that a Latin hypercube
    of a few dozen points rarely comes near."""
    template, mask = _fixed_point_template(tuple(float(v) for v in lower), tuple(float(v) for v in upper), bool(full))
    return np.where(mask, template, np.asarray(x, float).reshape(1, -1))


@functools.cache
def _fixed_point_template(lower: tuple, upper: tuple, full: bool) -> tuple[np.ndarray, np.ndarray]:
    """(points, mask) of :func:`fixed_points` for these bounds: the fixed values in their
    block of rows and columns (mask true), x everywhere else (shared: never written)."""
    M = len(lower) // 3
    blocks, masks = [], []
    for o in range(M):
        pts = _obstacle_points(lower[3 * o], upper[3 * o], lower[3 * o + 1], upper[3 * o + 1], full)
        block = np.zeros((pts.shape[0], 3 * M))
        block[:, 3 * o : 3 * o + 3] = pts
        m = np.zeros(block.shape, bool)
        m[:, 3 * o : 3 * o + 3] = True
        blocks.append(block)
        masks.append(m)
    template, mask = np.concatenate(blocks), np.concatenate(masks)
    template.setflags(write=False)
    mask.setflags(write=False)
    return template, mask


@functools.cache
def _obstacle_points(lo_r: float, hi_r: float, lo_s: float, hi_s: float, full: bool) -> np.ndarray:
    """(32, 3), or (8, 3) without ``full``: one obstacle's fixed (ρ0, σ0, θ) of
    :func:`fixed_points` for these bounds (shared: never written)."""
    pairs = [(rho, sigma) for rho in (lo_r, hi_r) for sigma in (lo_s, hi_s)]
    if full:
        pairs += [(hi_r, lo_s + f * (hi_s - lo_s)) for f in EDGE_SIGMA_FRACTIONS]
        pairs += [(lo_r + f * (hi_r - lo_r), hi_s) for f in EDGE_RHO_FRACTIONS]
    points = [(rho, sigma, theta) for rho, sigma in pairs for theta in (0.0, -math.pi)]
    if full:
        points += [(lo_r + f * (hi_r - lo_r), sigma, 0.0) for sigma in VALLEY_SIGMAS for f in VALLEY_RHO_FRACTIONS]
    out = np.array(points, float)
    out.setflags(write=False)
    return out


@functools.cache
def compass_directions(D: int) -> np.ndarray:
    """(M, D) moves of the compass search in units of each variable's step: ±e_d for every
    variable, and per obstacle ±(e_ρ − e_σ), ±(e_ρ + e_σ).  ρ0 and σ0 trade off (more
    repulsion with less tangential flow bends the path alike), so the cost has curved valleys
    across the axes that moves along the axes alone descend only in tiny steps (a tower on the
    loiter circle, ``flowtrack optgap``).  Shared: never written."""
    rows = [s * np.eye(D)[d] for d in range(D) for s in (1.0, -1.0)]
    for o in range(D // 3):
        for a, b in ((1.0, -1.0), (-1.0, 1.0), (1.0, 1.0), (-1.0, -1.0)):
            u = np.zeros(D)
            u[3 * o], u[3 * o + 1] = a, b
            rows.append(u)
    out = np.array(rows)
    out.setflags(write=False)
    return out
