"""A cycle's IFDS flow now and a step ahead in one kernel call (the avoider's, flowtrack.planner.
avoidance.avoider, which re-exports both): the LGVF deformed by the flown IFDS of the packed
obstacles, at the UAV and where it will be one planner step later."""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from flowtrack.planner.avoidance.ifds import modulated_velocity
from flowtrack.planner.guidance.lgvf import LgvfField, lgvf_kernel


@njit(cache=True)
def flow_ahead(p, ubar, scale, tp, tv, dt, field, vecs, ipow, scal, active, coeffs):
    """ū at p + ū/scale·V0·dt, the target at tp + tv·dt, the obstacles at c + v·dt: the LGVF
    there (flowtrack.planner.guidance.lgvf.lgvf_kernel, ``field`` an LgvfField) deformed by the
    flown IFDS (flowtrack.planner.avoidance.ifds.modulated_velocity) of the obstacles packed in
    ``vecs``, ``ipow``, ``scal`` (PackedObstacles) with ``coeffs`` (K, 3).  Returns (ūx, ūy, ūz)."""
    V0 = field.V0
    pos = np.empty(3)
    tgt = np.empty(3)
    for k in range(3):
        pos[k] = p[k] + ubar[k] / scale * V0 * dt
        tgt[k] = tp[k] + tv[k] * dt
    ahead = vecs.copy()
    for i in range(vecs.shape[1]):
        for k in range(3):
            ahead[0, i, k] = vecs[0, i, k] + vecs[3, i, k] * dt
    u = np.empty(3)
    u[0], u[1], u[2] = lgvf_kernel(pos[0], pos[1], pos[2], (tgt[0], tgt[1], tgt[2], tv[0], tv[1], tv[2]), field)
    ub = modulated_velocity(pos, u, tgt, ahead, ipow, scal, active, coeffs)
    return ub[0], ub[1], ub[2]


@njit(cache=True)
def flow_now_and_ahead(p, u, tp, tv, dt, field, vecs, ipow, scal, active, coeffs):
    """A cycle's two IFDS evaluations in one call: ū at ``p`` (modulated_velocity of the LGVF
    ``u`` there, the target at ``tp``) and ū ahead (:func:`flow_ahead` with ‖ū‖, at least
    1e-12, as its scale).  ``field`` the LgvfField's values as a plain tuple (a named tuple
    is typed field by field in Python at every call).  Returns (7,): ū, ū ahead, ‖ū‖ (the
    squares summed left to right, the bits of numpy's dot of a (3,) array)."""
    ubar = modulated_velocity(p, u, tp, vecs, ipow, scal, active, coeffs)
    norm = math.sqrt(ubar[0] * ubar[0] + ubar[1] * ubar[1] + ubar[2] * ubar[2])
    scale = 1e-12 if 1e-12 > norm else norm  # Python's max(norm, 1e-12), NaN included
    f = LgvfField(field[0], field[1], field[2], field[3], field[4], field[5], field[6])
    out = np.empty(7)
    out[3], out[4], out[5] = flow_ahead(p, ubar, scale, tp, tv, dt, f, vecs, ipow, scal, active, coeffs)
    out[0], out[1], out[2], out[6] = ubar[0], ubar[1], ubar[2], norm
    return out
