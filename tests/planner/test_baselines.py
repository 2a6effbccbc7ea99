"""The baseline planners (planner/baselines/): the radial distance, the APF repulsion, the L1
reference point and the climb-over / turn-away rule, the UAV's limits, and docs/method.md §12."""

from __future__ import annotations

import math
import re
from pathlib import Path

import numpy as np
import pytest

from flowtrack.planner import (
    Fix,
    KnownObstacle,
    ObstacleGeometry,
    PlannerConfig,
    Shape,
    UavLimits,
    UavState,
    build_planner,
)
from flowtrack.planner.avoidance.surrogate import Surrogate
from flowtrack.planner.baselines.common import gamma_of, radial_distance
from flowtrack.planner.baselines.l1_avoid import L1_DAMPING, LOOKAHEAD_SAMPLES, L1AvoidPlanner, reference_point
from flowtrack.planner.baselines.lgvf_apf import LgvfApfPlanner

DOC = Path(__file__).resolve().parents[2] / "docs" / "method.md"
LIMITS = UavLimits(20.0, math.radians(30.0), math.radians(15.0), math.radians(15.0), 20.0, 3000.0)
CONFIG = PlannerConfig.from_keys(standoff_radius_m=150.0, standoff_height_m=100.0, fix_noise_m=1.0)


def _uav(position, course=0.0) -> UavState:
    v = (20.0 * math.cos(course), 20.0 * math.sin(course), 0.0)
    return UavState(0.0, tuple(position), v, 20.0, course, 0.0)


def _fly(planner, uav: UavState, target=(0.0, 0.0, 0.0)):
    planner.update(0.0, uav, Fix(0.0, target), {})
    planner.update(0.5, uav, Fix(0.5, target), {})
    return planner.update(1.0, uav, Fix(1.0, target), {})


def test_radial_distance_is_the_surface_along_the_ray():
    sphere = Surrogate((0.0, 0.0, 0.0), (50.0, 50.0, 50.0), (1.0, 1.0, 1.0))
    assert radial_distance(sphere, np.array([60.0, 80.0, 0.0])) == pytest.approx(50.0, abs=1e-9)
    assert radial_distance(sphere, np.array([0.0, 0.0, 20.0])) == pytest.approx(-30.0, abs=1e-9)
    tall = Surrogate((5.0, 3.0, 0.0), (50.0, 30.0, 80.0), (1.0, 1.0, 4.0), 0.5)
    for p in ([70.0, 10.0, 20.0], [10.0, 5.0, 3.0], [-40.0, 60.0, 75.0]):
        p = np.array(p)
        c = np.array(tall.center_m)
        rho = radial_distance(tall, p)
        lam = 1.0 - rho / np.linalg.norm(p - c)
        assert gamma_of(tall, c + lam * (p - c)) == pytest.approx(1.0, abs=1e-9)
        assert (rho < 0) == (gamma_of(tall, p) < 1.0)


def test_apf_pushes_away_inside_its_influence_only():
    tower = KnownObstacle("tower", ObstacleGeometry(Shape.CYLINDER, (0.0, -210.0, 0.0), radius_m=30.0, height_m=300.0))
    uav = _uav((-100.0, -250.0, 100.0))  # south-west of the tower, the field flying it east
    free = _fly(build_planner(CONFIG, LIMITS, [], kind="lgvf-apf"), uav)
    near = _fly(build_planner(CONFIG, LIMITS, [tower], kind="lgvf-apf"), uav)
    # The tower's surrogate (radius 30 + 10 m margin, scaled by κ) is ~60 m north-east: pushed south.
    assert near.velocity_mps[1] < free.velocity_mps[1] - 5.0
    far = LgvfApfPlanner(CONFIG, LIMITS, [tower], options=LgvfApfPlanner.Options(influence_m=20.0))
    assert _fly(far, uav).velocity_mps == free.velocity_mps


def test_l1_reference_point_geometry():
    centre, r, l1 = np.zeros(2), 150.0, 81.0
    p = np.array([200.0, 0.0])  # the two circles meet
    ref = reference_point(p, centre, r, l1, 1.0)
    assert np.linalg.norm(ref - centre) == pytest.approx(r) and np.linalg.norm(ref - p) == pytest.approx(l1)
    assert ref[1] > 0.0  # counter-clockwise: ahead is north of the +x axis
    far = np.array([1000.0, 0.0])  # beyond: the tangent point, perpendicular to the line of sight
    ref = reference_point(far, centre, r, l1, -1.0)
    assert np.dot(ref - centre, ref - far) == pytest.approx(0.0, abs=1e-6) and ref[1] < 0.0


def test_l1_climbs_over_a_low_dome_and_turns_away_from_a_tall_tower():
    uav = _uav((-600.0, 20.0, 100.0))  # far west of the target circle at h*, flying east along y = 20
    dome = KnownObstacle("dome", ObstacleGeometry(Shape.SPHERE, (-450.0, 0.0, 80.0), radius_m=30.0))  # top 120 m
    tower = KnownObstacle("tower", ObstacleGeometry(Shape.CYLINDER, (-450.0, 0.0, 0.0), radius_m=30.0, height_m=2990.0))
    free = _fly(build_planner(CONFIG, LIMITS, [], kind="l1-avoid"), uav)
    over = _fly(build_planner(CONFIG, LIMITS, [dome], kind="l1-avoid"), uav)
    assert over.climb_rad == pytest.approx(LIMITS.max_climb_rad) and over.course_rad == free.course_rad
    away = _fly(build_planner(CONFIG, LIMITS, [tower], kind="l1-avoid"), uav)
    # The tower's centre is to the right (south) of the UAV's course: it turns left, at the full rate.
    assert away.course_rad == pytest.approx(math.pi / 2) and away.course_rate_rad_s == pytest.approx(
        LIMITS.max_turn_rate_rad_s
    )


@pytest.mark.parametrize("kind", ["lgvf-apf", "l1-avoid"])
def test_guidance_inside_the_limits(kind):
    rng = np.random.default_rng(3)
    dome = KnownObstacle("dome", ObstacleGeometry(Shape.SPHERE, (100.0, 0.0, 60.0), radius_m=40.0))
    planner = build_planner(CONFIG, LIMITS, [dome], kind=kind)
    for i in range(200):
        p = rng.uniform([-400, -400, 5], [400, 400, 3100])
        uav = _uav(p, rng.uniform(-math.pi, math.pi))
        g = planner.update(0.1 * i, uav, Fix(0.1 * i, tuple(rng.uniform(-50, 50, 3))), {})
        assert np.linalg.norm(g.velocity_mps) == pytest.approx(LIMITS.speed_mps) and g.speed_mps == LIMITS.speed_mps
        assert -LIMITS.max_dive_rad - 1e-12 <= g.climb_rad <= LIMITS.max_climb_rad + 1e-12
        assert abs(g.course_rate_rad_s) <= LIMITS.max_turn_rate_rad_s + 1e-12
        if p[2] <= LIMITS.min_altitude_m:
            assert g.climb_rad >= 0.0
        if p[2] >= LIMITS.max_altitude_m:
            assert g.climb_rad <= 0.0


def test_docs_state_the_baselines_constants():
    text = DOC.read_text(encoding="utf-8").split("## 12. Baseline planners", 1)[1]
    rows = dict(re.findall(r"^\| [^|]+ \| `(\w+)` \| ([\d.]+)(?: m| s)? \|", text, re.M))
    options = {
        **{f.metadata["key"].name: f.default for f in LgvfApfPlanner.Options.__dataclass_fields__.values()},
        **{f.metadata["key"].name: f.default for f in L1AvoidPlanner.Options.__dataclass_fields__.values()},
    }
    from flowtrack.planner.baselines.common import MIN_DISTANCE_M

    code = {
        **options,
        "MIN_DISTANCE_M": MIN_DISTANCE_M,
        "L1_DAMPING": L1_DAMPING,
        "LOOKAHEAD_SAMPLES": LOOKAHEAD_SAMPLES,
    }
    assert set(rows) == set(code)
    assert {k: float(v) for k, v in rows.items()} == {k: float(v) for k, v in code.items()}
