"""Height-augmented 3-D Lyapunov guidance vector field (LGVF) for a moving target.

This is the height-augmented field of docs/method.md §3 (Form B) with its constant-speed rescaling: the
"original fluid" that IFDS later deforms.  The UAV flows onto a horizontal circle of radius
r_d centred on the target, at height h* above it, always at speed V0.

Construction (all in the ENU frame; see the symbols table)::

    c, s  = x_r / r, y_r / r                                   (bearing of the UAV from the target)
    ĝ_xy  = -[ c k1 + σ s k2 ;  s k1 - σ c k2 ],   k1 = (r² - r_d²)/(r² + r_d²),  k2 = 2 r r_d/(r² + r_d²)
    s_z   = -tan γ_c · tanh(e / H_s),              e = z - (z_T + h*)
    d     = [ĝ_xy ; s_z] / sqrt(1 + s_z²)          (unit; climb of d *relative to the target* ≤ γ_c)
    α     = -(d·v_T) + sqrt((d·v_T)² + V0² - ‖v_T‖²)
    u     = α d + v_T                               ⇒ ‖u‖ = V0 exactly

ĝ_xy is the classic Lawrence/Frew LGVF direction divided by r, so k1² + k2² = 1 and it
is a unit vector for every r > 0.

**Climb limit over the ground.**  d's climb is bounded, but u = α d + v_T is the *ground*
velocity, and a moving target tilts it: a target running against d_xy shortens u's
horizontal part (up to 4.5° over γ_c at 6 m/s, 12.7° at 17 m/s with γ_c = 15°, V0 = 20 m/s), a
climbing target adds to u_z.  A vehicle that clips the climb no longer follows u.  So where
|u_z| > tan γ_c ‖u_xy‖ the kernel replaces u by the limit-climb field (T = ±tan γ_c the sign
of u_z, v_xy, v_z the horizontal and vertical parts of the clipped v_T)::

    H     = V0 / sqrt(1 + T²) = V0 cos γ_c          (horizontal ground speed at climb T)
    w_z   = T H - v_z,  set to 0 if w_z · e > 0     (relative climb, never away from e = 0)
    u_z   = v_z + w_z,  H_u = sqrt(V0² - u_z²)      (H_u = H unless w_z was set to 0)
    A     = -(ĝ·v_xy) + sqrt((ĝ·v_xy)² + H_u² - ‖v_xy‖²)    (> 0 as ‖v_xy‖ < H ≤ H_u)
    u     = [A ĝ + v_xy ; u_z]                       ⇒ ‖u‖ = V0, |u_z| ≤ tan γ_c ‖u_xy‖

Its ground climb is at the limit (or below it, |v_z|/H_u, when w_z was zeroed; |v_z| ≤ V0 sin γ_c
after the clip makes that ≤ γ_c).  At the switch |u_z| = V0 sin γ_c the two forms agree (the
old relative velocity α d has horizontal part (α/‖[ĝ; s_z]‖) ĝ, the positive root A, and
vertical part T H - v_z), so u is continuous.  For a stationary target u = V0 d never
exceeds γ_c and nothing changes.

**Lyapunov argument.**  For a target moving at constant v_T (the clipped one) the relative
velocity is u - v_T.  With

    V_B = (r² - r_d²)² + C H_s² ln cosh(e / H_s)          (any C > 0),

ĝ·(c, s) = -k1 and ṙ = (c, s)·(u_xy - v_xy), ė = u_z - v_z, so

    dV_B/dt = -4 r (r² - r_d²) k1 · a_h + C H_s tanh(e/H_s) · w_z,

with a_h the (positive) coefficient of ĝ in u_xy - v_xy and w_z = u_z - v_z:

- regular form: a_h = α/‖[ĝ; s_z]‖, w_z = α s_z/‖[ĝ; s_z]‖, so
  dV_B/dt = α/‖[ĝ; s_z]‖ · ( -4 r (r² - r_d²)² / (r² + r_d²) - C H_s tan γ_c tanh²(e/H_s) ) ≤ 0;
- limit-climb form: a_h = A > 0 gives the same radial term, -4 A r (r² - r_d²)²/(r² + r_d²) ≤ 0,
  and w_z · e ≤ 0 (by the clamp) makes the height term ≤ 0.

So V_B never increases along the flow, for a moving target too, not only a stationary one,
and the UAV can fly the flow (its ground climb is within γ_c).  The limit-climb form trades
the height term's strict decrease for feasibility where the target outruns the UAV's climb.

**2-D mode** (``mode = MODE_2D``, planner key ``lgvf_mode = "2d"``, docs/method.md §3.1).  The
classic planar field steers the course and a separate altitude law sets the climb over the
ground::

    γ     = -γ_c · clip(e / H_s, -1, 1)                 (saturating linear altitude law)
    u_xy  = A ĝ + v_xy,  ‖u_xy‖ = V0 cos γ              (A > 0 the root, as in the limit-climb form)
    u_z   = V0 sin γ                                     ⇒ ‖u‖ = V0, ground climb = γ

The radial Lyapunov term is the same, -4 A r (r² - r_d²)²/(r² + r_d²) ≤ 0; the height holds
for a target at constant height (ė = V0 sin γ has the sign of -e) but lags a climbing one.

Guards (docs/method.md §3):

- **r = 0** (UAV straight above the target).  The bearing (c, s) is undefined there;
  for r < ``R_EPS_M`` the kernel uses the direction of the target's horizontal velocity (so the
  UAV breaks out ahead of the target), or east (+x) when the target is (nearly) stationary.
  The kernel is a pure function, so "keep the previous heading" is left to the caller.
  Off r = 0 exactly the formula above is finite for every r > 0 (no 1/r appears).
- **Target as fast as or faster than the UAV**.  ‖v_T‖ is clipped to
  min(``TARGET_SPEED_CLIP``, ``CLIMB_SPEED_CLIP`` cos γ_c) · V0 (0.9 V0 for γ_c ≤ 18.7°),
  keeping its direction, and then |v_T,z| to ``CLIMB_SPEED_CLIP`` · V0 sin γ_c (a target
  climbing faster than the UAV can at γ_c cannot be followed; the limit-climb form needs
  ‖v_xy‖ < V0 cos γ_c and |v_z| ≤ V0 sin γ_c).  Chosen over the pure-pursuit
  switch because clipping is continuous in v_T (the field does not jump when the estimate
  crosses the threshold) and it keeps the circulating shape; then V0² - ‖v_T‖² ≥ 0.19 V0² > 0,
  so α > 0 always.  Above the clip the UAV simply cannot hold the standoff; it follows the
  target's direction while still being pulled toward the circle.
- V0 ≤ 0 gives the zero vector; H_s is floored at ``H_S_FLOOR_M`` (e = 0, H_s = 0 would be 0/0).

Symbols (docs/method.md §3)
----------------------
===============  ==========  ==========================================================  ========
kernel name      symbol      meaning                                                      unit
===============  ==========  ==========================================================  ========
px, py, pz       P           UAV position (ENU)                                           m
tx, ty, tz       P_T         (estimated) target position (ENU)                            m
tvx, tvy, tvz    v_T         (estimated) target velocity (ENU)                            m/s
xr, yr, r        x_r, y_r, r horizontal position relative to the target, its norm         m
r_d              r_d         standoff (loiter circle) radius                              m
h_star           h*          desired height above the target: z_d = z_T + h*              m
H_s              H_s         height scale of the tanh climb law (Form B)                  m
tan_gamma_c      tan γ_c     tangent of the largest climb/dive angle of u over the ground  --
V0               V0          UAV (ground) speed, ‖u‖                                      m/s
orbit_sign       σ           +1 counter-clockwise (Orbit.CCW), -1 clockwise (Orbit.CW)     --
k1, k2           --          radial and circulating weights of the 2-D LGVF, k1²+k2² = 1  --
e                z - z_d     height error                                                 m
s_z              s_z         vertical slope of the unnormalised direction                 --
d                d           unit direction of the field relative to the target           --
alpha            α           speed of the UAV relative to the target, ‖u‖ = V0            m/s
ux, uy, uz       u           guidance velocity (ENU)                                      m/s
===============  ==========  ==========================================================  ========
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numba import njit

from flowtrack.planner.types import LgvfMode, Orbit

__all__ = [
    "R_EPS_M",
    "TARGET_SPEED_CLIP",
    "CLIMB_SPEED_CLIP",
    "H_S_FLOOR_M",
    "COURSE_RATE_STEP_S",
    "MODE_3D",
    "MODE_2D",
    "LgvfField",
    "lgvf_field",
    "lgvf_kernel",
    "course_rate_kernel",
    "orbit_sign_of",
]

R_EPS_M = 1e-6
"""Below this horizontal distance to the target (m) the bearing is taken as undefined."""

TARGET_SPEED_CLIP = 0.9
"""‖v_T‖ is clipped to this fraction of V0 (otherwise a target as fast as the UAV leaves no solution for α)."""

CLIMB_SPEED_CLIP = 0.95
"""‖v_T‖ is also clipped to this × V0 cos γ_c, and |v_T,z| to this × V0 sin γ_c: the speeds at
which the UAV can still keep pace over the ground at the climb limit γ_c."""

H_S_FLOOR_M = 1e-9
"""Smallest height scale used (m): keeps e/H_s finite when the caller passes H_s = 0."""

COURSE_RATE_STEP_S = 0.05
"""Half-width of the central difference along the flow used for the course-rate feed-forward (s).
At 20 m/s this is a 1 m step, small against r_d, so the truncation error is O((V0 δ / r_d)²)."""

MODE_3D = LgvfMode.THREE_D.code
"""``mode`` of the kernels: the height-augmented 3-D field (Form B)."""

MODE_2D = LgvfMode.TWO_D.code
"""``mode`` of the kernels: the planar field with the saturating altitude law (§3.1)."""

_V_EPS_MPS = 1e-9  # horizontal target speed below which its direction is not used as a fallback


def orbit_sign_of(orbit: Orbit) -> float:
    """σ of the kernel: +1.0 for :attr:`Orbit.CCW`, -1.0 for :attr:`Orbit.CW`."""
    return 1.0 if orbit is Orbit.CCW else -1.0


class LgvfField(NamedTuple):
    """The field's settings as the kernels take them (symbols in the module docstring):
    standoff radius ``r_d`` m, height ``h_star`` m above the target, height scale ``H_s`` m,
    ``tan_gc`` = tan γ_c, the UAV's ground speed ``V0`` m/s, ``orbit_sign`` σ (+1 CCW, -1 CW)
    and ``mode`` (:data:`MODE_3D` or :data:`MODE_2D`).  Every field is required (numba does
    not apply a NamedTuple's defaults)."""

    r_d: float
    h_star: float
    H_s: float
    tan_gc: float
    V0: float
    orbit_sign: float
    mode: int


@njit(cache=True, inline="always")
def lgvf_field(lgvf, V0):
    """The :class:`LgvfField` of an LgvfParams ``lgvf`` (the rollouts' record) flown at ``V0`` m/s."""
    return LgvfField(lgvf.r_d, lgvf.h_star, lgvf.H_s, lgvf.tan_gc, V0, lgvf.orbit_sign, lgvf.mode)


@njit(cache=True)
def _horizontal(gx, gy, vx, vy, H):
    """A ĝ + v_h with A > 0 the root of ‖A ĝ + v_h‖ = H (needs ‖v_h‖ < H, ‖ĝ‖ = 1)."""
    b = gx * vx + gy * vy
    q = H * H - (vx * vx + vy * vy)
    root = math.sqrt(b * b + q)
    # Two algebraically equal forms of -b + root; pick the one without cancellation.
    if b > 0.0:
        A = q / (b + root)
    else:
        A = root - b
    return A * gx + vx, A * gy + vy


@njit(cache=True)
def lgvf_kernel(px, py, pz, target, field):
    """LGVF guidance velocity u (moving target, constant speed V0, ground climb ≤ γ_c).

    ``(px, py, pz)`` the UAV (m, ENU); ``target`` the tuple ``(tx, ty, tz, tvx, tvy, tvz)``, its
    position (m) and velocity (m/s); ``field`` an :class:`LgvfField` (its ``mode``
    :data:`MODE_3D`, Form B, or :data:`MODE_2D`, the planar field and altitude law).  Symbols
    as in the module docstring.  Returns ``(ux, uy, uz)`` in m/s (ENU) with
    ``hypot(ux, uy, uz) == V0`` to rounding, finite for all finite inputs.

    >>> f = LgvfField(150.0, 100.0, 40.0, 0.26, 20.0, 1.0, MODE_3D)
    >>> [round(v, 9) + 0.0 for v in lgvf_kernel(150.0, 0.0, 100.0, (0.0,) * 6, f)]
    [0.0, 20.0, 0.0]
    """
    tx, ty, tz, tvx, tvy, tvz = target
    r_d = field.r_d
    h_star = field.h_star
    H_s = field.H_s
    tan_gamma_c = field.tan_gc
    V0 = field.V0
    orbit_sign = field.orbit_sign
    mode = field.mode
    if not (V0 > 0.0):
        return 0.0, 0.0, 0.0

    tg = abs(tan_gamma_c)
    cos_gc = 1.0 / math.sqrt(1.0 + tg * tg)
    sin_gc = tg * cos_gc
    # Clip the target speed so that every root below is positive (module docstring, Guards).
    vT2 = tvx * tvx + tvy * tvy + tvz * tvz
    vT_max = min(TARGET_SPEED_CLIP, CLIMB_SPEED_CLIP * cos_gc) * V0
    if vT2 > vT_max * vT_max:
        scale = vT_max / math.sqrt(vT2)
        tvx *= scale
        tvy *= scale
        tvz *= scale
    vz_max = CLIMB_SPEED_CLIP * sin_gc * V0
    if abs(tvz) > vz_max:
        tvz = math.copysign(vz_max, tvz)
    vT2 = tvx * tvx + tvy * tvy + tvz * tvz

    xr = px - tx
    yr = py - ty
    r = math.sqrt(xr * xr + yr * yr)
    if r > R_EPS_M:
        c = xr / r
        s = yr / r
    else:
        # The bearing is undefined straight above the target; deterministic fallback.
        vh = math.sqrt(tvx * tvx + tvy * tvy)
        if vh > _V_EPS_MPS:
            c = tvx / vh
            s = tvy / vh
        else:
            c = 1.0
            s = 0.0

    rd = abs(r_d)
    den = r * r + rd * rd
    if den > 0.0:
        k1 = (r * r - rd * rd) / den
        k2 = orbit_sign * 2.0 * r * rd / den
    else:  # r = r_d = 0: no circle to fly, head out along the fallback bearing
        k1 = 1.0
        k2 = 0.0
    gx = -(c * k1 + s * k2)
    gy = -(s * k1 - c * k2)
    # k1² + k2² = 1 already for |orbit_sign| = 1; renormalise so any sign magnitude is safe.
    gn = math.sqrt(gx * gx + gy * gy)
    gx /= gn
    gy /= gn

    e = pz - (tz + h_star)
    hs = H_s if H_s > H_S_FLOOR_M else H_S_FLOOR_M

    if mode == MODE_2D:
        # The planar field steers the course; the climb is the altitude law's, over the ground.
        gam = -math.atan(tg) * min(1.0, max(-1.0, e / hs))
        ux, uy = _horizontal(gx, gy, tvx, tvy, V0 * math.cos(gam))
        return ux, uy, V0 * math.sin(gam)

    s_z = -tg * math.tanh(e / hs)
    n = math.sqrt(1.0 + s_z * s_z)
    dx = gx / n
    dy = gy / n
    dz = s_z / n

    b = dx * tvx + dy * tvy + dz * tvz
    q = V0 * V0 - vT2  # > 0 after the clip
    root = math.sqrt(b * b + q)
    if b > 0.0:
        alpha = q / (b + root)
    else:
        alpha = root - b
    ux = alpha * dx + tvx
    uy = alpha * dy + tvy
    uz = alpha * dz + tvz
    if uz * uz <= tg * tg * (ux * ux + uy * uy):
        return ux, uy, uz
    # The ground climb of u exceeds γ_c (a climbing target, or one whose horizontal motion
    # flattens u's horizontal part): fly the limit climb instead, keeping the relative
    # horizontal velocity along +ĝ and the relative vertical velocity towards e = 0.
    w_z = math.copysign(sin_gc * V0, uz) - tvz
    if w_z * e > 0.0:
        w_z = 0.0
    uz = tvz + w_z
    ux, uy = _horizontal(gx, gy, tvx, tvy, math.sqrt(max(V0 * V0 - uz * uz, 0.0)))
    return ux, uy, uz


@njit(cache=True)
def course_rate_kernel(px, py, pz, target, field, step_s):
    """Rate of change of the field's course χ = atan2(u_y, u_x) along the flow (rad/s).

    Arguments as in :func:`lgvf_kernel`.  The UAV is moved along u and the target along v_T
    (its real predicted motion, unclipped) by ±``step_s``; the course change between the two
    ends over 2·step_s is the central difference of χ.  Positive = counter-clockwise (left
    turn), as ``Guidance.course_rate_rad_s``.  Returns 0 where the field has no horizontal
    component.
    """
    tx, ty, tz, tvx, tvy, tvz = target
    ux, uy, uz = lgvf_kernel(px, py, pz, target, field)
    h = step_s
    ax, ay, _ = lgvf_kernel(
        px - ux * h, py - uy * h, pz - uz * h, (tx - tvx * h, ty - tvy * h, tz - tvz * h, tvx, tvy, tvz), field
    )
    bx, by, _ = lgvf_kernel(
        px + ux * h, py + uy * h, pz + uz * h, (tx + tvx * h, ty + tvy * h, tz + tvz * h, tvx, tvy, tvz), field
    )
    cross = ax * by - ay * bx
    dot = ax * bx + ay * by
    if cross == 0.0 and dot == 0.0:
        return 0.0
    # atan2(cross, dot) is the wrapped course change from end a to end b.
    return math.atan2(cross, dot) / (2.0 * h)


@njit(cache=True)
def lgvf_at(p, tp, tv, field):
    """:func:`lgvf_kernel` at the UAV ``p`` (3,) for the target at ``tp`` (3,) moving at ``tv``
    (3,), as a (3,) array; ``field`` an LgvfField's values as a plain tuple (a named tuple is
    typed field by field in Python at every call: this is the planner's per-cycle form)."""
    f = LgvfField(field[0], field[1], field[2], field[3], field[4], field[5], field[6])
    out = np.empty(3)
    out[0], out[1], out[2] = lgvf_kernel(p[0], p[1], p[2], (tp[0], tp[1], tp[2], tv[0], tv[1], tv[2]), f)
    return out
