"""Properties of the 3-D LGVF (planner/guidance/lgvf.py): speed, convergence, direction, Lyapunov, guards."""

from __future__ import annotations

import doctest
import math

import numpy as np
import pytest
from numba import njit

import flowtrack.planner.guidance.lgvf as lgvf_module
from flowtrack.planner.guidance.field import course_rate_feedforward, lgvf_velocity
from flowtrack.planner.guidance.lgvf import (
    CLIMB_SPEED_CLIP,
    MODE_3D,
    TARGET_SPEED_CLIP,
    LgvfField,
    lgvf_kernel,
)
from flowtrack.planner.types import LgvfMode, Orbit

R_D_M = 150.0
H_STAR_M = 100.0
H_S_M = 40.0
GAMMA_C_RAD = math.radians(15.0)
V0_MPS = 20.0

SPEED_REL_TOL = 1e-12  # ‖u‖ = V0 is exact algebra; only rounding is allowed
EULER_DT_S = 0.02  # test-local point mass: small enough that the Euler orbit offset is far below the bound
STANDOFF_RMS_FRAC = 0.02  # acceptance: standoff error RMS after settling <= 2 % of r_d
HEIGHT_RMS_M = 1.0  # acceptance: height error RMS after settling <= 1 m
# dV/dt is a sum of non-positive terms; allow rounding relative to the size of the terms.
LYAPUNOV_REL_TOL = 1e-12


def field(p, tp=(0.0, 0.0, 0.0), tv=(0.0, 0.0, 0.0), orbit=Orbit.CCW, **kw):
    args = dict(
        standoff_radius_m=R_D_M,
        standoff_height_m=H_STAR_M,
        height_scale_m=H_S_M,
        max_climb_rad=GAMMA_C_RAD,
        speed_mps=V0_MPS,
        orbit=orbit,
    )
    args.update(kw)
    return lgvf_velocity(p, tp, tv, **args)


@njit(cache=True)
def _euler_flight(p0, tv, sign, tan_c, n):
    """Jitted on purpose: the kernel must compose inside numba code, as in the planner's rollouts."""
    p = p0.copy()
    tp = np.zeros(3)
    rel = np.empty((n, 3))
    vel = np.empty((n, 3))
    for k in range(n):
        ux, uy, uz = lgvf_kernel(
            p[0],
            p[1],
            p[2],
            (tp[0], tp[1], tp[2], tv[0], tv[1], tv[2]),
            LgvfField(R_D_M, H_STAR_M, H_S_M, tan_c, V0_MPS, sign, MODE_3D),
        )
        rel[k] = p - tp
        vel[k, 0], vel[k, 1], vel[k, 2] = ux, uy, uz
        p[0] += EULER_DT_S * ux
        p[1] += EULER_DT_S * uy
        p[2] += EULER_DT_S * uz
        tp += EULER_DT_S * tv
    return rel, vel


def fly(p0, orbit=Orbit.CCW, target_velocity=(0.0, 0.0, 0.0), duration_s=300.0):
    """Euler point mass that follows the field exactly; returns positions relative to the target."""
    n = int(round(duration_s / EULER_DT_S))
    sign = 1.0 if orbit is Orbit.CCW else -1.0
    return _euler_flight(
        np.array(p0, dtype=float), np.array(target_velocity, dtype=float), sign, math.tan(GAMMA_C_RAD), n
    )


def random_states(rng, n):
    """UAV positions inside/outside the circle, above/below h*, targets slow and fast."""
    p = np.column_stack([rng.uniform(-800, 800, n), rng.uniform(-800, 800, n), rng.uniform(-200, 600, n)])
    tp = rng.uniform(-100, 100, (n, 3))
    speed = rng.choice([0.0, 5.0, 15.0, 19.9, 20.0, 35.0], n)
    direction = rng.normal(size=(n, 3))
    direction /= np.linalg.norm(direction, axis=1, keepdims=True)
    tv = direction * speed[:, None]
    # a tenth of the samples exactly above the target (r = 0)
    above = rng.random(n) < 0.1
    p[above, :2] = tp[above, :2]
    return p, tp, tv


def test_docstring_examples_run():
    result = doctest.testmod(lgvf_module)
    assert result.failed == 0 and result.attempted > 0


def test_speed_is_v0_everywhere():
    rng = np.random.default_rng(1)
    p, tp, tv = random_states(rng, 5000)
    orbits = [Orbit.CCW, Orbit.CW]
    for i in range(len(p)):
        u = field(p[i], tp[i], tv[i], orbit=orbits[i % 2])
        assert np.all(np.isfinite(u))
        assert np.linalg.norm(u) == pytest.approx(V0_MPS, rel=SPEED_REL_TOL), (p[i], tp[i], tv[i])


@pytest.mark.parametrize(
    "tv", [(0.0, 0.0, 0.0), (6.0, -3.0, 0.0), (25.0, 0.0, 0.0), (20.0, 0.0, 0.0), (0.0, 0.0, 30.0), (1e300, 1e300, 0.0)]
)
@pytest.mark.parametrize("orbit", [Orbit.CCW, Orbit.CW])
def test_no_nan_at_r_zero_and_fast_targets(tv, orbit):
    for p in [(0.0, 0.0, 100.0), (0.0, 0.0, 0.0), (0.0, 0.0, -50.0), (1e-12, -1e-12, 100.0), (300.0, 0.0, 100.0)]:
        u = field(p, (0.0, 0.0, 0.0), tv, orbit=orbit)
        assert np.all(np.isfinite(u)), (p, tv, u)
        assert np.linalg.norm(u) == pytest.approx(V0_MPS, rel=SPEED_REL_TOL)


def test_r_zero_fallback_is_documented_direction():
    # stationary target: straight out to the east; moving target: out along its ground track
    u = field((0.0, 0.0, H_STAR_M))
    assert u == pytest.approx((V0_MPS, 0.0, 0.0), abs=1e-12)
    u = field((0.0, 0.0, H_STAR_M), tv=(0.0, 5.0, 0.0))
    assert u[0] == pytest.approx(0.0, abs=1e-12) and u[1] == pytest.approx(V0_MPS, abs=1e-12)
    # the fallback is the continuous limit of "straight out" approaching along that bearing
    # (the circulating part there is V0·2r/r_d ≈ 3e-4 m/s at r = 1 mm)
    near = field((1e-3, 0.0, H_STAR_M))
    assert near == pytest.approx(field((0.0, 0.0, H_STAR_M)), abs=1e-3)


def test_fast_target_is_clipped_continuously():
    """Above the clip the field only depends on the direction of v_T (the fast-target clip)."""
    p = (220.0, -40.0, 130.0)
    at_clip = field(p, tv=(TARGET_SPEED_CLIP * V0_MPS, 0.0, 0.0))
    faster = field(p, tv=(3.0 * V0_MPS, 0.0, 0.0))
    just_below = field(p, tv=(TARGET_SPEED_CLIP * V0_MPS * (1 - 1e-9), 0.0, 0.0))
    assert faster == pytest.approx(at_clip, abs=1e-12)
    assert just_below == pytest.approx(at_clip, abs=1e-6)


@pytest.mark.parametrize(
    "start",
    [
        (20.0, 10.0, 40.0),  # inside the circle, below h*
        (-600.0, 350.0, 260.0),  # outside, above h*
        (0.0, 0.0, 100.0),  # straight above the target
    ],
)
@pytest.mark.parametrize("orbit", [Orbit.CCW, Orbit.CW])
def test_converges_to_standoff_and_height(start, orbit):
    rel, vel = fly(start, orbit)
    settled = slice(len(rel) // 2, None)  # last 150 s of 300 s
    r = np.hypot(rel[settled, 0], rel[settled, 1])
    standoff_rms = math.sqrt(np.mean((r - R_D_M) ** 2))
    height_rms = math.sqrt(np.mean((rel[settled, 2] - H_STAR_M) ** 2))
    assert standoff_rms <= STANDOFF_RMS_FRAC * R_D_M, standoff_rms
    assert height_rms <= HEIGHT_RMS_M, height_rms
    # direction of circulation: sign of the vertical angular momentum about the target
    h_z = rel[settled, 0] * vel[settled, 1] - rel[settled, 1] * vel[settled, 0]
    if orbit is Orbit.CCW:
        assert np.all(h_z > 0)
    else:
        assert np.all(h_z < 0)


def test_converges_on_moving_target():
    """Relative flow is α·d, so a constant-velocity target converges like a stationary one."""
    rel, _ = fly((-500.0, 200.0, 300.0), target_velocity=(6.0, 2.0, 0.0))
    settled = slice(len(rel) // 2, None)
    r = np.hypot(rel[settled, 0], rel[settled, 1])
    assert math.sqrt(np.mean((r - R_D_M) ** 2)) <= STANDOFF_RMS_FRAC * R_D_M
    assert math.sqrt(np.mean((rel[settled, 2] - H_STAR_M) ** 2)) <= HEIGHT_RMS_M


def lyapunov_rate(p, tp, tv, orbit):
    """dV_B/dt along the relative flow u - v_T, and the magnitude of its terms (C = 1)."""
    u = field(p, tp, tv, orbit=orbit)
    xr, yr, zr = np.subtract(p, tp)
    r2 = xr * xr + yr * yr
    e = zr - H_STAR_M
    grad = np.array([4 * (r2 - R_D_M**2) * xr, 4 * (r2 - R_D_M**2) * yr, H_S_M * math.tanh(e / H_S_M)])
    terms = grad * (u - np.asarray(tv))
    return float(terms.sum()), float(np.abs(terms).sum())


@pytest.mark.parametrize("moving", [False, True])
def test_lyapunov_derivative_non_positive(moving):
    rng = np.random.default_rng(2)
    p, tp, _ = random_states(rng, 3000)
    tv = np.zeros(3)
    for i in range(len(p)):
        if moving:  # any constant velocity below the clips (a clip changes the relative flow)
            tv = np.append(rng.uniform(-10, 10, 2), rng.uniform(-4.5, 4.5))
        rate, scale = lyapunov_rate(p[i], tp[i], tv, Orbit.CCW if i % 2 else Orbit.CW)
        assert rate <= LYAPUNOV_REL_TOL * scale, (p[i], tp[i], tv, rate)


def test_lyapunov_strictly_decreasing_off_the_limit_cycle():
    rate, _ = lyapunov_rate((400.0, 0.0, 100.0), (0, 0, 0), (0, 0, 0), Orbit.CCW)
    assert rate < 0
    rate, _ = lyapunov_rate((150.0, 0.0, 160.0), (0, 0, 0), (0, 0, 0), Orbit.CCW)
    assert rate < 0


def test_climb_angle_bounded_for_stationary_target():
    for z in (-1000.0, 0.0, 99.0, 101.0, 5000.0):
        u = field((300.0, 100.0, z))
        climb = math.atan2(u[2], math.hypot(u[0], u[1]))
        assert abs(climb) <= GAMMA_C_RAD + 1e-12


# Central-difference truncation at step 0.05 s on r_d = 150 m is ~ (V0 δ/r_d)²/6 ≈ 1e-5 relative.
COURSE_RATE_REL_TOL = 1e-4


@pytest.mark.parametrize("orbit, sign", [(Orbit.CCW, 1.0), (Orbit.CW, -1.0)])
def test_course_rate_on_circle_is_v0_over_rd(orbit, sign):
    for bearing in np.linspace(0, 2 * math.pi, 7):
        p = (R_D_M * math.cos(bearing), R_D_M * math.sin(bearing), H_STAR_M)
        rate = course_rate_feedforward(p, (0, 0, 0), (0, 0, 0), R_D_M, H_STAR_M, H_S_M, GAMMA_C_RAD, V0_MPS, orbit)
        assert rate == pytest.approx(sign * V0_MPS / R_D_M, rel=COURSE_RATE_REL_TOL)


def test_course_rate_matches_course_change_along_flown_path():
    """Off the circle, with a moving target: compare with the course history of a fine Euler flight."""
    dt = 1e-4
    p = np.array([-420.0, 130.0, 240.0])
    tp = np.array([5.0, -3.0, 0.0])
    tv = np.array([4.0, 3.0, 0.0])
    courses = []
    for k in range(2001):  # 0.2 s; the mean rate over it is the rate at its midpoint + O(T²)
        if k == 1000:
            predicted = course_rate_feedforward(p, tp, tv, R_D_M, H_STAR_M, H_S_M, GAMMA_C_RAD, V0_MPS, Orbit.CCW)
        u = field(p, tp, tv)
        courses.append(math.atan2(u[1], u[0]))
        p = p + dt * u
        tp = tp + dt * tv
    flown = (courses[-1] - courses[0]) / (dt * (len(courses) - 1))
    assert abs(predicted) > 1e-3  # a case with a real turn
    assert predicted == pytest.approx(flown, rel=COURSE_RATE_REL_TOL)


# --- the climb limit over the ground (moving targets) -----------------------------------------
CLIMB_ABS_TOL_RAD = 1e-9


def ground_climb(u):
    return math.atan2(u[2], math.hypot(u[0], u[1]))


def target_velocities(rng, n):
    """Constant target velocities up to the clips: horizontal up to 0.9 V0 (the speed clip
    for γ_c = 15°), vertical up to 0.95 V0 sin γ_c, and a tenth far beyond both."""
    speed = rng.uniform(0.0, TARGET_SPEED_CLIP * V0_MPS, n)
    ang = rng.uniform(-math.pi, math.pi, n)
    vz_max = CLIMB_SPEED_CLIP * V0_MPS * math.sin(GAMMA_C_RAD)
    tv = np.column_stack([speed * np.cos(ang), speed * np.sin(ang), rng.uniform(-vz_max, vz_max, n)])
    # keep ‖v_T‖ itself inside the clip (the Lyapunov test needs the unclipped velocity)
    norm = np.linalg.norm(tv, axis=1)
    over = norm > TARGET_SPEED_CLIP * V0_MPS
    tv[over] *= (TARGET_SPEED_CLIP * V0_MPS / norm[over])[:, None]
    far = rng.random(n) < 0.1
    tv[far] *= 4.0
    return tv, ~far


def old_field(p, tp, tv, orbit_sign=1.0):
    """The field before the ground-climb limit (u = α d + v_T), written out for the oracle."""
    xr, yr = p[0] - tp[0], p[1] - tp[1]
    r = math.hypot(xr, yr)
    c, s = (xr / r, yr / r) if r > 1e-6 else (1.0, 0.0)
    k1 = (r * r - R_D_M**2) / (r * r + R_D_M**2)
    k2 = orbit_sign * 2 * r * R_D_M / (r * r + R_D_M**2)
    g = np.array([-(c * k1 + s * k2), -(s * k1 - c * k2)])
    g /= np.linalg.norm(g)
    s_z = -math.tan(GAMMA_C_RAD) * math.tanh((p[2] - tp[2] - H_STAR_M) / H_S_M)
    d = np.array([g[0], g[1], s_z]) / math.sqrt(1 + s_z * s_z)
    tv = np.asarray(tv, float)
    b = d @ tv
    alpha = -b + math.sqrt(b * b + V0_MPS**2 - tv @ tv)
    return alpha * d + tv


def test_old_field_exceeds_the_climb_limit_for_a_moving_target():
    """The problem the limit-climb form fixes: u = α d + v_T climbs steeper than γ_c."""
    rng = np.random.default_rng(5)
    p, tp, _ = random_states(rng, 2000)
    worst = max(ground_climb(old_field(p[i], tp[i], (17.0, 0.0, 0.0))) for i in range(len(p)))
    assert worst > GAMMA_C_RAD + math.radians(5.0)


def test_ground_climb_within_limit_and_speed_v0_for_moving_targets():
    rng = np.random.default_rng(11)
    p, tp, _ = random_states(rng, 4000)
    tv, _ = target_velocities(rng, len(p))
    limited = 0
    for i in range(len(p)):
        u = field(p[i], tp[i], tv[i], orbit=Orbit.CCW if i % 2 else Orbit.CW)
        assert abs(ground_climb(u)) <= GAMMA_C_RAD + CLIMB_ABS_TOL_RAD, (p[i], tp[i], tv[i])
        assert np.linalg.norm(u) == pytest.approx(V0_MPS, rel=SPEED_REL_TOL)
        limited += abs(ground_climb(u)) >= GAMMA_C_RAD - 1e-12
    assert limited > 200  # the limit-climb form is exercised, not only the regular one


def test_lyapunov_non_positive_where_the_climb_is_limited():
    """dV_B/dt ≤ 0 for targets at constant velocity, in both forms; each term on its own."""
    rng = np.random.default_rng(12)
    p, tp, _ = random_states(rng, 4000)
    tv, inside_clip = target_velocities(rng, len(p))
    limited = 0
    for i in np.flatnonzero(inside_clip):
        u = field(p[i], tp[i], tv[i])
        xr, yr, zr = np.subtract(p[i], tp[i])
        r2 = xr * xr + yr * yr
        rel = u - tv[i]
        radial = 4 * (r2 - R_D_M**2) * (xr * rel[0] + yr * rel[1])
        height = H_S_M * math.tanh((zr - H_STAR_M) / H_S_M) * rel[2]
        assert radial <= 1e-12 * (abs(radial) + 1.0) and height <= 1e-12, (p[i], tp[i], tv[i])
        limited += abs(ground_climb(u)) >= GAMMA_C_RAD - 1e-12
    assert limited > 200


def test_lyapunov_decreases_along_a_flight_after_a_climbing_moving_target():
    """A point mass following u after a target at 15 m/s climbing at 4 m/s: V_B never grows and
    the ground climb never exceeds γ_c."""
    tv = np.array([12.0, -9.0, 4.0])
    rel, vel = fly((-300.0, 250.0, 20.0), target_velocity=tv, duration_s=200.0)
    r2 = rel[:, 0] ** 2 + rel[:, 1] ** 2
    e = rel[:, 2] - H_STAR_M
    V = (r2 - R_D_M**2) ** 2 + 1e6 * H_S_M**2 * np.log(np.cosh(e / H_S_M))
    climbs = np.arctan2(vel[:, 2], np.hypot(vel[:, 0], vel[:, 1]))
    assert climbs.max() <= GAMMA_C_RAD + CLIMB_ABS_TOL_RAD
    assert climbs.max() >= GAMMA_C_RAD - 1e-9  # the climb limit was flown
    # Euler steps follow the flow to O(dt²): V_B may rise by rounding-size amounts only
    assert np.all(np.diff(V) <= 1e-6 * V[:-1] + 1e-6)
    assert V[-1] < 1e-3 * V[0]


def test_stationary_target_unchanged():
    rng = np.random.default_rng(13)
    p, tp, _ = random_states(rng, 2000)
    for i in range(len(p)):
        sign = 1.0 if i % 2 else -1.0
        u = field(p[i], tp[i], (0.0, 0.0, 0.0), orbit=Orbit.CCW if sign > 0 else Orbit.CW)
        assert np.max(np.abs(u - old_field(p[i], tp[i], (0.0, 0.0, 0.0), sign))) <= 1e-12


def test_limit_climb_form_is_continuous_at_the_switch():
    """Sweeping the target speed through the switch moves u by O(step), with no jump."""
    p, tp = (420.0, -60.0, 20.0), (0.0, 0.0, 0.0)  # far below h*: d climbs at ~γ_c
    speeds = np.linspace(0.0, 17.0, 3401)
    us = np.array([field(p, tp, (v, 0.0, 0.0)) for v in speeds])  # towards the UAV
    climbs = np.array([ground_climb(u) for u in us])
    assert climbs.min() < GAMMA_C_RAD - 1e-3 and climbs.max() == pytest.approx(GAMMA_C_RAD, abs=1e-12)
    assert np.max(np.linalg.norm(np.diff(us, axis=0), axis=1)) < 0.02


# --- the 2-D mode: planar field and altitude law --------------------------------------------------
def planar_direction(p, tp, orbit_sign=1.0):
    """ĝ of the Lawrence/Frew field, written out (unit, horizontal)."""
    xr, yr = p[0] - tp[0], p[1] - tp[1]
    r = math.hypot(xr, yr)
    c, s = xr / r, yr / r
    k1 = (r * r - R_D_M**2) / (r * r + R_D_M**2)
    k2 = orbit_sign * 2 * r * R_D_M / (r * r + R_D_M**2)
    return np.array([-(c * k1 + s * k2), -(s * k1 - c * k2)])


def test_2d_mode_climb_is_the_altitude_law_and_speed_v0():
    rng = np.random.default_rng(21)
    p, tp, _ = random_states(rng, 3000)
    tv, _ = target_velocities(rng, len(p))
    for i in range(len(p)):
        u = field(p[i], tp[i], tv[i], mode=LgvfMode.TWO_D)
        e = p[i][2] - tp[i][2] - H_STAR_M
        law = -GAMMA_C_RAD * min(1.0, max(-1.0, e / H_S_M))
        assert ground_climb(u) == pytest.approx(law, abs=1e-12), (p[i], tp[i], tv[i])
        assert np.linalg.norm(u) == pytest.approx(V0_MPS, rel=SPEED_REL_TOL)


def test_2d_mode_horizontal_direction_is_the_planar_field():
    rng = np.random.default_rng(22)
    p, tp, _ = random_states(rng, 2000)
    p[:, :2] += 1.0  # off r = 0, where the bearing is the fallback's
    tv, inside = target_velocities(rng, len(p))
    tv[:, 2] = 0.0
    for i in range(len(p)):
        sign = 1.0 if i % 2 else -1.0
        orbit = Orbit.CCW if sign > 0 else Orbit.CW
        g = planar_direction(p[i], tp[i], sign)
        still = field(p[i], tp[i], (0.0, 0.0, 0.0), orbit=orbit, mode=LgvfMode.TWO_D)
        assert still[:2] / np.linalg.norm(still[:2]) == pytest.approx(g, abs=1e-12)
        if inside[i]:  # moving target: the relative horizontal velocity is a positive multiple of ĝ
            rel = field(p[i], tp[i], tv[i], orbit=orbit, mode=LgvfMode.TWO_D)[:2] - tv[i][:2]
            assert rel @ g > 0.0
            assert abs(rel[0] * g[1] - rel[1] * g[0]) <= 1e-9 * np.linalg.norm(rel)


def test_2d_mode_differs_from_3d_only_by_the_height_law():
    """On the circle at h* both modes fly the same velocity; off h* the climbs differ."""
    on = (R_D_M, 0.0, H_STAR_M)
    assert field(on, mode=LgvfMode.TWO_D) == pytest.approx(field(on), abs=1e-12)
    below = (R_D_M, 0.0, H_STAR_M - 20.0)
    u2, u3 = field(below, mode=LgvfMode.TWO_D), field(below)
    assert ground_climb(u2) == pytest.approx(0.5 * GAMMA_C_RAD, abs=1e-12)
    assert ground_climb(u3) == pytest.approx(math.atan(math.tan(GAMMA_C_RAD) * math.tanh(0.5)), abs=1e-12)
