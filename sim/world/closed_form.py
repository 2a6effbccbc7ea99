"""Signed distance to a sphere, box, cylinder or cone in closed form: one jitted pass over the
points, the same bits as the elementwise numpy form (:func:`flowtrack.sim.world.clearance.signed_distance`
uses it for those shapes; tests/sim/test_clearance.py)."""

from __future__ import annotations

import math

from numba import njit

SD_SPHERE, SD_BOX, SD_CYLINDER, SD_CONE = 0, 1, 2, 3
"""Shape codes of :func:`closed_form_sd`."""


@njit(cache=True)
def segment_distance_1(px, pz, ax, az, bx, bz):
    """2-D distance from (px, pz) to the segment A-B (the same operations as numpy's
    elementwise form: t clipped to [0, 1], then hypot)."""
    vx = bx - ax
    vz = bz - az
    t = min(max(((px - ax) * vx + (pz - az) * vz) / (vx * vx + vz * vz), 0.0), 1.0)
    return math.hypot(px - ax - t * vx, pz - az - t * vz)


@njit(cache=True)
def closed_form_sd(kind, pts, anchor, yawed, c, s, p0, p1, p2, out):
    """Signed distance of points (N, 3) to a sphere (p0 = radius), box (p0..p2 = size),
    cylinder (p0 = radius, p1 = height) or cone (p0 = radius, p1 = height) anchored at
    ``anchor``, yaw (cos c, sin s) applied when ``yawed`` (not for the sphere): one pass over
    the points with no temporary arrays.  Each point takes the operations of the elementwise
    numpy form, in its order (sums of squares left to right, as np.linalg.norm reduces
    them), so the distances are the same bits (tests/sim/test_clearance.py)."""
    for i in range(pts.shape[0]):
        d0 = pts[i, 0] - anchor[0]
        d1 = pts[i, 1] - anchor[1]
        d2 = pts[i, 2] - anchor[2]
        if kind == SD_SPHERE:
            out[i] = math.sqrt(d0 * d0 + d1 * d1 + d2 * d2) - p0
            continue
        if yawed:
            b0 = c * d0 + s * d1
            b1 = -s * d0 + c * d1
        else:
            b0 = d0
            b1 = d1
        b2 = d2
        if kind == SD_BOX:
            h0 = 0.5 * p0
            h1 = 0.5 * p1
            h2 = 0.5 * p2
            q0 = abs(b0 - 0.0) - h0
            q1 = abs(b1 - 0.0) - h1
            q2 = abs(b2 - h2) - h2
            m0 = max(q0, 0.0)
            m1 = max(q1, 0.0)
            m2 = max(q2, 0.0)
            out[i] = math.sqrt(m0 * m0 + m1 * m1 + m2 * m2) + min(max(q0, max(q1, q2)), 0.0)
        elif kind == SD_CYLINDER:
            rho = math.hypot(b0, b1)
            zc = b2 - 0.5 * p1
            q0 = rho - p0
            q1 = abs(zc) - 0.5 * p1
            m0 = max(q0, 0.0)
            m1 = max(q1, 0.0)
            out[i] = math.sqrt(m0 * m0 + m1 * m1) + min(max(q0, q1), 0.0)
        else:
            R = p0
            h = p1
            rho = math.hypot(b0, b1)
            z = b2
            d = min(segment_distance_1(rho, z, 0.0, 0.0, R, 0.0), segment_distance_1(rho, z, R, 0.0, 0.0, h))
            inside = (z > 0.0) and (z < h) and (rho < R * (1.0 - z / h))
            out[i] = -d if inside else d
