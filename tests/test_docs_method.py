"""docs/method.md stays true: its stated constants, defaults, κ values and equations vs the code.

If a test here fails after a deliberate code change, update docs/method.md (and this file).
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from flowtrack.planner import estimation, guard, ifds, lgvf, optimize
from flowtrack.planner import planner as planner_module
from flowtrack.planner.planner import Planner
from flowtrack.planner.surrogate import SCALE_PAD, surrogate_from_geometry
from flowtrack.planner.types import ObstacleGeometry, Orbit, PlannerConfig, Shape, UavLimits
from flowtrack.sim import metrics
from flowtrack.sim.vehicles import pointmass

DOC = Path(__file__).resolve().parents[1] / "docs" / "method.md"

# κ is printed to 3 decimals in the doc; the pad and sampling move it by < 5e-4.
KAPPA_ABS_TOL = 6e-4
# The doc's dV/dt expression is exact algebra; a central difference of V along u with a
# 1e-3 s step has relative truncation error ~1e-6 on these magnitudes.
LYAPUNOV_REL_TOL = 1e-5


def test_doc_exists_and_names_the_tags():
    text = DOC.read_text(encoding="utf-8")
    assert "**paper**" in text and "**ours**" in text
    for needle in ("weight_track", "κ", "Γ_safe", "t_cpa", "settle_time_s"):
        assert needle in text


def test_planner_config_defaults_match_the_doc():
    c = PlannerConfig(standoff_radius_m=150.0, standoff_height_m=100.0)
    assert (c.weight_track, c.weight_avoid, c.weight_altitude, c.weight_smooth) == (10.0, 10.0, 10.0, 0.1)
    assert (c.rho0, c.sigma0, c.theta_rad) == (1.0, 1.0, 0.0)
    assert (c.safety_margin_m, c.height_scale_m, c.sensing_range_m) == (10.0, 40.0, 400.0)
    assert (c.max_active_obstacles, c.horizon_min_steps, c.horizon_max_steps) == (3, 5, 30)
    assert (c.horizon_step_s, c.pso_particles, c.pso_iterations, c.rate_hz) == (0.5, 16, 12, 10.0)
    assert c.orbit is Orbit.CCW and c.ekf_accel_noise_mps2 == 0.5


def test_constants_match_the_doc():
    assert (guard.HORIZON_T90, guard.ESCAPE_T90, guard.STEP_S) == (1.5, (0.2, 0.4, 0.6, 0.8, 1.1), 0.2)
    assert guard.GRAZE_FRACTION == 0.25
    assert planner_module.ESCAPE_LEAD_RAD == math.pi / 4
    assert PlannerConfig(standoff_radius_m=150.0, standoff_height_m=100.0).turn_guard is True
    assert optimize.COLLISION_PENALTY == 1e3 and optimize.AVOID_SHELL_M == 35.0
    assert optimize.ALTITUDE_MARGIN_M == 10.0
    assert optimize.RHO0_BOUNDS == (0.1, 3.0) and optimize.SIGMA0_BOUNDS == (0.05, 3.0)
    assert optimize.THETA_BOUNDS == (-math.pi, math.pi)
    assert (optimize.INFLUENCE_EPS, optimize.RELEVANCE_EPS) == (0.02, 0.005)
    assert (optimize.PSO_INERTIA, optimize.PSO_C1, optimize.PSO_C2) == (0.729, 1.494, 1.494)
    assert optimize.PSO_VMAX_FRACTION == 0.5 and optimize.WORK_BUDGET == 3000
    assert (optimize.EARLY_STOP_TOL, optimize.EARLY_STOP_PATIENCE) == (1e-3, 2)
    assert (optimize.HYSTERESIS_REL, optimize.HYSTERESIS_ABS) == (0.02, 1e-3)
    assert optimize.MIN_PSO_ITERATIONS == 2 and optimize.DEFAULT_SEED == 20150937
    assert ifds.ACTIVATION_WIDTH == 0.2 and ifds.GAIN_MAX == 100.0
    assert ifds.SCHEDULE_EXP_MIN == -3.0
    assert lgvf.TARGET_SPEED_CLIP == 0.9
    assert estimation.SERIES_THRESHOLD == 1e-2 and estimation.CT_MAX_STEP_S == 1.0
    assert estimation.FIX_NOISE_FLOOR_M == 0.1
    assert planner_module.FEEDFORWARD_STEP_S == 0.5 and planner_module.STALL_SPEED_FRACTION == 1e-3
    assert pointmass.COURSE_GAIN_PER_S == 2.0 and pointmass.CLIMB_GAIN_PER_S == 2.0
    assert metrics.SETTLE_BAND_FRACTION == 0.10
    assert SCALE_PAD == 1e-3


def test_planner_target_tracker_is_not_a_ground_target():
    """The doc says the planner does not enable the tracker's ground-target option."""
    lim = UavLimits(20.0, math.radians(30), math.radians(15), math.radians(15), 20.0, 3000.0)
    p = Planner(PlannerConfig(standoff_radius_m=150.0, standoff_height_m=100.0), lim, [])
    assert p.tracker.ground_target is False


@pytest.mark.parametrize("geometry, kappa", [
    (ObstacleGeometry(Shape.SPHERE, (0, 0, 0), radius_m=50), 1.001),
    (ObstacleGeometry(Shape.CYLINDER, (0, 0, 0), radius_m=40, height_m=180), 1.146),
    (ObstacleGeometry(Shape.BOX, (0, 0, 0), size_m=(100, 60, 120)), 1.237),
    (ObstacleGeometry(Shape.CONE, (0, 0, 0), radius_m=120, height_m=250), 1.003),
    (ObstacleGeometry(Shape.ELLIPSOID, (0, 0, 0), semi_axes_m=(200, 50, 50)), 1.019),
    (ObstacleGeometry(Shape.ELLIPSOID, (0, 0, 0), semi_axes_m=(60, 40, 50)), 1.004),
])
def test_kappa_table(geometry, kappa):
    assert surrogate_from_geometry(geometry, 10.0).scale == pytest.approx(kappa, abs=KAPPA_ABS_TOL)


def _V(rel, r_d, H_s, C=1.0):
    r2 = rel[0] ** 2 + rel[1] ** 2
    return (r2 - r_d**2) ** 2 + C * H_s**2 * math.log(math.cosh(rel[2] / H_s))


@pytest.mark.parametrize("p, tv", [
    ((400.0, -250.0, 180.0), (0.0, 0.0, 0.0)),
    ((60.0, 30.0, 40.0), (5.0, -3.0, 0.0)),
    ((-170.0, 90.0, 130.0), (-6.0, 2.0, 0.0)),
])
def test_lyapunov_derivative_formula_of_section_3(p, tv):
    """dV/dt = α/√(1+s_z²)·(−4r(r²−r_d²)²/(r²+r_d²) − C H_s tanγ_c tanh²(e/H_s)), C = 1."""
    r_d, h_star, H_s, gc, V0 = 150.0, 100.0, 40.0, math.radians(15.0), 20.0
    tv = np.array(tv)
    u = lgvf.lgvf_velocity(p, (0.0, 0.0, 0.0), tv, r_d, h_star, H_s, gc, V0, Orbit.CCW)
    rel0 = np.array(p) - np.array([0.0, 0.0, h_star])  # height error e in the z slot
    w = u - tv  # the relative velocity α d
    h = 1e-3
    numeric = (_V(rel0 + h * w, r_d, H_s) - _V(rel0 - h * w, r_d, H_s)) / (2 * h)
    r = math.hypot(rel0[0], rel0[1])
    e = rel0[2]
    s_z = -math.tan(gc) * math.tanh(e / H_s)
    alpha = float(np.linalg.norm(w))  # ‖α d‖ = α since d is a unit vector
    analytic = alpha / math.sqrt(1 + s_z**2) * (
        -4 * r * (r * r - r_d**2) ** 2 / (r * r + r_d**2)
        - H_s * math.tan(gc) * math.tanh(e / H_s) ** 2)
    assert analytic <= 0.0
    assert numeric == pytest.approx(analytic, rel=LYAPUNOV_REL_TOL)
