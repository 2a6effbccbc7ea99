"""The scenario loader (sim/scenario/loader.py) against the format contract and docs/scenario-format.md.

Every validation has a small bad file and the exact message the user must see: the file, the
key path and what is wrong.  Messages are compared whole, so a changed wording fails here first.
"""

from __future__ import annotations

import math
import re
from pathlib import Path

import pytest

from flowtrack.planner.config import PlannerConfig
from flowtrack.planner.types import Avoidance, HorizonMode, LgvfMode, MotionModel, Orbit, Shape
from flowtrack.sim.scenario.loader import load_scenario
from flowtrack.sim.scenario.paths import PROJECT_ROOT, SCENARIOS_DIR
from flowtrack.sim.scenario.spec import DEFAULT_VEHICLE_RATE_HZ, Expectations, ScenarioError, TargetMotion
from flowtrack.sim.vehicles.base import Turbulence

# Angle conversions go through sin/cos/atan2 of degrees; only rounding is allowed.
ANGLE_TOL_RAD = 1e-12
DOC_PATH = PROJECT_ROOT / "docs" / "scenario-format.md"

# The smallest valid scenario, in sections so a test can replace or extend one.
TOP = "format = 1\nduration_s = 60.0\n"
UAV = '[uav]\nmodel = "point-mass"\nposition_m = [0.0, -500.0, 100.0]\nheading_deg = 0.0\nspeed_mps = 20.0\n'
TARGET = "[target]\nposition_m = [0.0, 0.0, 0.0]\nvelocity_mps = [1.0, 0.0, 0.0]\n"
PLANNER = "[planner]\nstandoff_radius_m = 150.0\nstandoff_height_m = 100.0\n"
SPHERE = '[[obstacles]]\nname = "dome"\nshape = "sphere"\ncenter_m = [300.0, 0.0, 0.0]\nradius_m = 50.0\n'


def scenario_file(
    tmp_path: Path,
    *,
    top: str = TOP,
    uav: str = UAV,
    target: str = TARGET,
    planner: str = PLANNER,
    extra: str = "",
    name: str = "case",
) -> Path:
    """Write a scenario built from the sections above (``extra`` goes last) and return its path."""
    path = tmp_path / f"{name}.toml"
    path.write_text("\n".join(s for s in (top, uav, target, planner, extra) if s), encoding="utf-8")
    return path


def error_of(path: Path, **kwargs) -> str:
    with pytest.raises(ScenarioError) as exc:
        load_scenario(path, **kwargs)
    # The exception's str is the message too, so tracebacks (if ever shown) agree with the CLI.
    assert str(exc.value) == exc.value.message
    return exc.value.message


def uav_with(line: str) -> str:
    return UAV + line + "\n"


def planner_with(line: str) -> str:
    return PLANNER + line + "\n"


def needs_jsbsim_lookup():
    """Model-name checks ask the JSBSim adapter (sim/vehicles/jsbsim_fdm.py) whether an aircraft exists."""
    import flowtrack.sim.vehicles.jsbsim_fdm  # noqa: F401  (a declared part of the tree: a broken import fails)


# ----------------------------------------------------------------------------------------------
# The minimal file and its defaults


def test_minimal_file_loads_with_the_documented_defaults(tmp_path):
    path = scenario_file(tmp_path, name="my-first-run")
    s = load_scenario(path)
    assert s.path == path
    assert s.name == "my-first-run"  # the file's stem
    assert s.description == ""
    assert s.duration_s == 60.0
    assert s.seed == 0
    assert s.uav.rate_hz == DEFAULT_VEHICLE_RATE_HZ == 120
    assert (s.uav.max_bank_deg, s.uav.max_climb_deg, s.uav.max_dive_deg) == (None, None, None)
    assert (s.uav.min_altitude_m, s.uav.max_altitude_m) == (None, None)
    assert (s.sensor.rate_hz, s.sensor.position_noise_m) == (5.0, 5.0)
    assert s.obstacles == ()
    assert s.environment.wind_mps == (0.0, 0.0, 0.0)
    assert s.turbulence is Turbulence.NONE
    assert s.expect == Expectations()
    assert s.target.motion is TargetMotion.LEGS and s.target.legs == ()


def test_planner_defaults_are_the_planner_config_defaults(tmp_path):
    cfg = load_scenario(scenario_file(tmp_path)).planner
    reference = PlannerConfig.from_keys(standoff_radius_m=150.0, standoff_height_m=100.0)
    assert cfg == reference
    # The values the user page documents.
    t, e, a, o = cfg.tracking, cfg.estimation, cfg.avoidance, cfg.optimiser
    assert t.orbit is Orbit.CCW and t.rate_hz == 10.0 and a.law is Avoidance.IFDS
    assert o.enabled is True
    assert (a.rho0, a.sigma0, a.theta_rad, a.safety_margin_m) == (1.0, 1.0, 0.0, 10.0)
    assert t.height_scale_m == 40.0 and e.ekf_model is MotionModel.CONSTANT_VELOCITY
    assert e.ekf_accel_noise_mps2 == 0.5 and a.sensing_range_m == 400.0
    assert o.max_active_obstacles == 3
    assert (o.horizon_min_steps, o.horizon_max_steps, o.horizon_step_s) == (5, 30, 0.5)
    assert (o.pso_particles, o.pso_iterations) == (16, 12)
    assert (o.weight_track, o.weight_avoid, o.weight_altitude, o.weight_smooth) == (10.0, 10.0, 10.0, 0.1)
    assert o.avoid_shell_m == 25.0
    assert o.horizon_mode is HorizonMode.VARYING and o.work_budget == 3000
    assert (o.refine_iterations, o.period_s) == (12, 1.5)
    assert cfg.guard.enabled is True


def test_sensor_noise_reaches_the_planner_as_fix_noise(tmp_path):
    path = scenario_file(tmp_path, extra="[sensor]\nposition_noise_m = 2.5\n")
    s = load_scenario(path)
    assert s.sensor.position_noise_m == 2.5 and s.sensor.rate_hz == 5.0
    assert s.planner.estimation.fix_noise_m == 2.5


def test_every_planner_key_is_read(tmp_path):
    keys = (
        'orbit = "cw"\nrate_hz = 20.0\navoidance = "none"\noptimize = false\nrho0 = 2.0\n'
        "sigma0 = 0.5\ntheta_deg = 90.0\nsafety_margin_m = 3.0\nheight_scale_m = 80.0\n"
        'ekf_model = "ct"\nekf_accel_noise_mps2 = 1.5\nsensing_range_m = 900.0\n'
        "max_active_obstacles = 2\nhorizon_min_steps = 3\nhorizon_max_steps = 40\n"
        "horizon_step_s = 0.25\npso_particles = 30\npso_iterations = 20\nweight_track = 2.0\n"
        "weight_avoid = 20.0\nweight_altitude = 5.0\nweight_smooth = 0.0\navoid_shell_m = 12.0\n"
        'turn_guard = false\nlgvf_mode = "2d"\n'
    )
    cfg = load_scenario(scenario_file(tmp_path, planner=PLANNER + keys)).planner
    t, e, a, o = cfg.tracking, cfg.estimation, cfg.avoidance, cfg.optimiser
    assert t.orbit is Orbit.CW and t.rate_hz == 20.0 and a.law is Avoidance.NONE
    assert o.enabled is False and (a.rho0, a.sigma0) == (2.0, 0.5)
    assert abs(a.theta_rad - math.pi / 2) < ANGLE_TOL_RAD
    assert a.safety_margin_m == 3.0 and t.height_scale_m == 80.0
    assert e.ekf_model is MotionModel.COORDINATED_TURN and e.ekf_accel_noise_mps2 == 1.5
    assert a.sensing_range_m == 900.0 and o.max_active_obstacles == 2
    assert (o.horizon_min_steps, o.horizon_max_steps, o.horizon_step_s) == (3, 40, 0.25)
    assert (o.pso_particles, o.pso_iterations) == (30, 20)
    assert (o.weight_track, o.weight_avoid, o.weight_altitude, o.weight_smooth) == (2.0, 20.0, 5.0, 0.0)
    assert o.avoid_shell_m == 12.0
    assert cfg.guard.enabled is False
    assert t.lgvf_mode is LgvfMode.TWO_D


def test_integers_are_accepted_where_floats_are_expected(tmp_path):
    path = scenario_file(
        tmp_path,
        top="format = 1\nduration_s = 60\n",
        uav='[uav]\nmodel = "point-mass"\nposition_m = [0, -500, 100]\nheading_deg = 0\nspeed_mps = 20\n',
    )
    s = load_scenario(path)
    assert s.duration_s == 60.0 and isinstance(s.duration_s, float)
    assert s.uav.position_m == (0.0, -500.0, 100.0)


@pytest.mark.parametrize(
    "heading_deg, course_rad",
    [
        (0.0, math.pi / 2),  # north is +y
        (90.0, 0.0),  # east is +x
        (180.0, -math.pi / 2),  # south is -y
        (45.0, math.pi / 4),  # north-east
        (270.0, math.pi),  # west is -x (either sign of pi)
        (-90.0, math.pi),
    ],
)
def test_compass_heading_becomes_an_enu_course(tmp_path, heading_deg, course_rad):
    uav = UAV.replace("heading_deg = 0.0", f"heading_deg = {heading_deg}")
    s = load_scenario(scenario_file(tmp_path, uav=uav))
    assert s.uav.heading_deg == heading_deg
    diff = (s.uav.course_rad - course_rad + math.pi) % (2 * math.pi) - math.pi
    assert abs(diff) < ANGLE_TOL_RAD


def test_angles_in_files_are_degrees_and_radians_inside(tmp_path):
    target = TARGET + "[[target.legs]]\nduration_s = 10.0\nturn_rate_deg_s = 3.0\n"
    box = (
        '[[obstacles]]\nname = "block"\nshape = "box"\nbase_m = [0.0, 300.0, 0.0]\n'
        "size_m = [10.0, 20.0, 30.0]\nyaw_deg = 30.0\n"
    )
    s = load_scenario(scenario_file(tmp_path, target=target, extra=box))
    assert abs(s.target.legs[0].turn_rate_rad_s - math.radians(3.0)) < ANGLE_TOL_RAD
    assert abs(s.obstacles[0].geometry.yaw_rad - math.radians(30.0)) < ANGLE_TOL_RAD
    assert s.obstacles[0].geometry.shape is Shape.BOX
    assert s.obstacles[0].geometry.anchor_m == (0.0, 300.0, 0.0)
    assert s.obstacles[0].geometry.size_m == (10.0, 20.0, 30.0)


def test_every_shape_loads_with_its_keys(tmp_path):
    extra = (
        '[[obstacles]]\nname = "s"\nshape = "sphere"\ncenter_m = [0.0, 900.0, 0.0]\nradius_m = 5.0\n'
        '[[obstacles]]\nname = "e"\nshape = "ellipsoid"\ncenter_m = [0.0, 1000.0, 0.0]\nsemi_axes_m = [1.0, 2.0, 3.0]\n'
        '[[obstacles]]\nname = "cy"\nshape = "cylinder"\nbase_m = [0.0, 1100.0, 0.0]\nradius_m = 4.0\nheight_m = 9.0\n'
        '[[obstacles]]\nname = "co"\nshape = "cone"\nbase_m = [0.0, 1200.0, 0.0]\nradius_m = 4.0\nheight_m = 9.0\n'
        '[[obstacles]]\nname = "b"\nshape = "box"\nbase_m = [0.0, 1300.0, 0.0]\nsize_m = [1.0, 2.0, 3.0]\n'
        '[[obstacles]]\nname = "se"\nshape = "superellipsoid"\ncenter_m = [0.0, 1400.0, 0.0]\n'
        "semi_axes_m = [1.0, 2.0, 3.0]\nexponents = [1.0, 2.0, 0.5]\n"
    )
    obs = load_scenario(scenario_file(tmp_path, extra=extra)).obstacles
    assert [o.geometry.shape for o in obs] == [
        Shape.SPHERE,
        Shape.ELLIPSOID,
        Shape.CYLINDER,
        Shape.CONE,
        Shape.BOX,
        Shape.SUPERELLIPSOID,
    ]
    assert obs[0].geometry.radius_m == 5.0
    assert obs[1].geometry.semi_axes_m == (1.0, 2.0, 3.0)
    assert (obs[2].geometry.radius_m, obs[2].geometry.height_m) == (4.0, 9.0)
    assert obs[4].geometry.yaw_rad == 0.0  # yaw_deg defaults to 0
    assert obs[5].geometry.exponents == (1.0, 2.0, 0.5)
    assert not any(o.moving for o in obs)
    assert all(o.appear_s is None and o.disappear_s is None for o in obs)


def test_moving_and_popup_obstacles_tell_the_planner_only_shape_and_window(tmp_path):
    extra = (
        SPHERE + "velocity_mps = [0.0, 2.0, 0.0]\nappear_s = 10.0\ndisappear_s = 30.0\n"
        '[[obstacles]]\nname = "patrol"\nshape = "cylinder"\nbase_m = [0.0, 600.0, 0.0]\nradius_m = 20.0\n'
        "height_m = 100.0\nwaypoints_m = [[100.0, 600.0, 0.0]]\nspeed_mps = 3.0\nloop = true\n"
    )
    dome, patrol = load_scenario(scenario_file(tmp_path, extra=extra)).obstacles
    assert dome.moving and dome.velocity_mps == (0.0, 2.0, 0.0)
    assert patrol.moving and patrol.waypoints_m == ((100.0, 600.0, 0.0),) and patrol.loop
    known = dome.known()
    assert (known.name, known.moving, known.appear_s, known.disappear_s) == ("dome", True, 10.0, 30.0)
    assert known.geometry == dome.geometry
    assert [known.known_at(t) for t in (9.99, 10.0, 29.99, 30.0)] == [False, True, True, False]


def test_waypoint_target_form(tmp_path):
    target = (
        "[target]\nposition_m = [0.0, 0.0, 0.0]\nwaypoints_m = [[100.0, 0.0, 0.0], [100.0, 100.0, 0.0]]\n"
        "speed_mps = 4.0\n"
    )
    t = load_scenario(scenario_file(tmp_path, target=target)).target
    assert t.motion is TargetMotion.WAYPOINTS
    assert t.waypoints_m == ((100.0, 0.0, 0.0), (100.0, 100.0, 0.0))
    assert (t.speed_mps, t.loop) == (4.0, False)


# ----------------------------------------------------------------------------------------------
# [expect] and [expect.<model>]


EXPECT = (
    "[expect]\ncollisions = 0\nmin_clearance_m = 5.0\nsettle_s = 80.0\nstandoff_error_rms_m = 30.0\n"
    "standoff_error_max_m = 60.0\nheight_error_rms_m = 10.0\n"
)


def test_expect_reads_every_bound(tmp_path):
    e = load_scenario(scenario_file(tmp_path, extra=EXPECT)).expect
    assert e == Expectations(0, 5.0, 80.0, 30.0, 60.0, 10.0)


def test_expect_for_the_flown_model_overrides_only_what_it_sets(tmp_path):
    extra = EXPECT + "[expect.point-mass]\nstandoff_error_rms_m = 12.0\nmin_clearance_m = 8.0\n"
    s = load_scenario(scenario_file(tmp_path, extra=extra))
    assert s.expect_base == Expectations(0, 5.0, 80.0, 30.0, 60.0, 10.0)
    assert s.expect == Expectations(0, 8.0, 80.0, 12.0, 60.0, 10.0)


def test_expect_for_another_model_does_not_apply(tmp_path):
    extra = EXPECT + "[expect.c172p]\nstandoff_error_rms_m = 45.0\n"
    s = load_scenario(scenario_file(tmp_path, extra=extra))
    assert s.uav.model == "point-mass"
    assert s.expect == s.expect_base
    assert s.expect_by_model["c172p"] == Expectations(standoff_error_rms_m=45.0)


def test_expect_model_table_applies_to_the_model_argument(tmp_path):
    # The file flies c172p; flown as point-mass (model=...), the point-mass bounds apply.
    extra = EXPECT + "[expect.point-mass]\nstandoff_error_rms_m = 12.0\n"
    path = scenario_file(tmp_path, uav=UAV.replace('"point-mass"', '"no-such-aircraft"'), extra=extra)
    s = load_scenario(path, model="point-mass")  # the model argument replaces the bad name before validation
    assert s.uav.model == "point-mass"
    assert s.expect.standoff_error_rms_m == 12.0


# ----------------------------------------------------------------------------------------------
# model= and seed= arguments, overrides


def test_seed_argument_overrides_the_file(tmp_path):
    path = scenario_file(tmp_path, top=TOP + "seed = 3\n")
    assert load_scenario(path).seed == 3
    assert load_scenario(path, seed=11).seed == 11


def test_seed_argument_is_validated_like_the_file(tmp_path):
    path = scenario_file(tmp_path)
    assert error_of(path, seed=-1) == f"{path}: seed: must be >= 0, got -1"


def test_model_argument_is_validated_like_the_file(tmp_path):
    needs_jsbsim_lookup()
    path = scenario_file(tmp_path)
    assert error_of(path, model="no-such-aircraft") == (
        f'{path}: uav.model: unknown model "no-such-aircraft": not "point-mass", not in '
        f"{PROJECT_ROOT / 'aircraft'}, and not a stock JSBSim aircraft"
    )


def test_overrides_set_nested_and_indexed_keys(tmp_path):
    path = scenario_file(tmp_path, extra=SPHERE)
    s = load_scenario(
        path,
        overrides={
            "planner.rho0": 2.5,
            "obstacles[0].radius_m": 70.0,
            "environment.wind_mps": [1.0, 2.0, 0.0],
            "name": "renamed",
        },
    )
    assert s.planner.avoidance.rho0 == 2.5
    assert s.obstacles[0].geometry.radius_m == 70.0
    assert s.environment.wind_mps == (1.0, 2.0, 0.0)  # a missing table is created
    assert s.name == "renamed"
    # The file itself is untouched.
    assert load_scenario(path).obstacles[0].geometry.radius_m == 50.0


def test_overrides_apply_before_validation(tmp_path):
    # The same file name in two folders: one file has the bad value, the other gets it by override.
    (tmp_path / "file").mkdir()
    (tmp_path / "override").mkdir()
    bad = scenario_file(tmp_path / "file", planner=PLANNER.replace("150.0", "-5.0"))
    good = scenario_file(tmp_path / "override")
    from_file = error_of(bad)
    from_override = error_of(good, overrides={"planner.standoff_radius_m": -5.0})
    assert from_file == f"{bad}: planner.standoff_radius_m: must be >= 0.01, got -5"
    assert from_override == f"{good}: planner.standoff_radius_m: must be >= 0.01, got -5"
    assert from_override.removeprefix(str(good)) == from_file.removeprefix(str(bad))


def test_override_can_supply_a_missing_required_key(tmp_path):
    path = scenario_file(tmp_path, planner="[planner]\nstandoff_height_m = 100.0\n")
    assert error_of(path) == f"{path}: planner.standoff_radius_m: required key is missing"
    assert (
        load_scenario(path, overrides={"planner.standoff_radius_m": 120.0}).planner.tracking.standoff_radius_m == 120.0
    )


def test_override_of_an_unknown_key_is_an_unknown_key(tmp_path):
    path = scenario_file(tmp_path)
    assert error_of(path, overrides={"planner.rh0": 1.0}) == f"{path}: planner.rh0: unknown key; did you mean 'rho0'?"


@pytest.mark.parametrize(
    "key, problem",
    [
        ("obstacles[5].radius_m", "obstacles has 1 entries, no [5]"),
        ("obstacles[-2].radius_m", "obstacles has 1 entries, no [-2]"),
        ("target.legs[0].duration_s", "legs has 0 entries, no [0]"),
        ("obstacles[x].radius_m", "bad index [x] in override"),
        ("planner..rho0", "empty key in override"),
        ("duration_s.seconds", "duration_s is a number, not a table, so it has no key 'seconds'"),
        # Through an array element that is a number (a traceback before: AttributeError/TypeError).
        ("uav.position_m[0].x", "uav.position_m[0] is a number, not a table, so it has no key 'x'"),
        ("uav.position_m[1].x.y", "uav.position_m[1] is a number, not a table, so it has no key 'x'"),
        ("target.velocity_mps[0].x", "target.velocity_mps[0] is a number, not a table, so it has no key 'x'"),
        ("obstacles[0].center_m[2].z", "obstacles[0].center_m[2] is a number, not a table, so it has no key 'z'"),
    ],
)
def test_bad_override_paths(tmp_path, key, problem):
    path = scenario_file(tmp_path, extra=SPHERE)
    assert error_of(path, overrides={key: 1.0}) == f"{path}: {key}: {problem}"


def test_override_into_a_file_without_obstacles(tmp_path):
    path = scenario_file(tmp_path)
    assert error_of(path, overrides={"obstacles[5].radius_m": 1.0}) == (
        f"{path}: obstacles[5].radius_m: obstacles has 0 entries, no [5]"
    )


# ----------------------------------------------------------------------------------------------
# Reading the file


def test_missing_file(tmp_path):
    path = tmp_path / "nowhere.toml"
    assert error_of(path) == f"{path}: no such scenario file"


def test_a_directory_is_not_a_scenario(tmp_path):
    assert error_of(tmp_path) == f"{tmp_path}: cannot read: Is a directory"


def test_non_utf8_file(tmp_path):
    path = tmp_path / "latin1.toml"
    path.write_bytes(b'format = 1\nname = "caf\xe9"\n')
    assert error_of(path) == f"{path}: not UTF-8 text: invalid continuation byte at byte 22"


@pytest.mark.parametrize(
    "text, problem",
    [
        ("format = 1\nduration_s = \n", "Invalid value (at line 2, column 14)"),
        ("format = 1\n[uav\n", "Expected ']' at the end of a table declaration (at line 2, column 5)"),
    ],
)
def test_invalid_toml(tmp_path, text, problem):
    path = tmp_path / "broken.toml"
    path.write_text(text, encoding="utf-8")
    assert error_of(path) == f"{path}: not valid TOML: {problem}"


# ----------------------------------------------------------------------------------------------
# Conventions: unknown keys


@pytest.mark.parametrize(
    "sections, key, problem",
    [
        (dict(top=TOP + "colour = 1\n"), "colour", "unknown key"),
        (dict(uav=uav_with("max_bank = 30.0")), "uav.max_bank", "unknown key; did you mean 'max_bank_deg'?"),
        (dict(target=TARGET + "accel_mps2 = 1.0\n"), "target.accel_mps2", "unknown key"),
        (
            dict(target=TARGET + "[[target.legs]]\nduration_s = 5.0\nturn_rate_deg = 2.0\n"),
            "target.legs[0].turn_rate_deg",
            "unknown key; did you mean 'turn_rate_deg_s'?",
        ),
        (dict(planner=planner_with("rho = 1.0")), "planner.rho", "unknown key; did you mean 'rho0'?"),
        (dict(planner=planner_with("RHO0 = 1.0")), "planner.RHO0", "unknown key; did you mean 'rho0'?"),
        (dict(extra="[sensor]\nnoise_m = 1.0\n"), "sensor.noise_m", "unknown key; did you mean 'position_noise_m'?"),
        (dict(extra=SPHERE + 'colour = "red"\n'), "obstacles[0].colour", "unknown key"),
        (
            dict(extra="[environment]\nwind = [1.0, 0.0, 0.0]\n"),
            "environment.wind",
            "unknown key; did you mean 'wind_mps'?",
        ),
        (dict(extra="[expect]\ncollision = 0\n"), "expect.collision", "unknown key; did you mean 'collisions'?"),
        (
            dict(extra="[expect.point-mass]\nsettle = 10.0\n"),
            "expect.point-mass.settle",
            "unknown key; did you mean 'settle_s'?",
        ),
        (dict(extra="[expect.point-mass.c172p]\nsettle_s = 10.0\n"), "expect.point-mass.c172p", "unknown table"),
        (dict(extra="[planer]\nrho0 = 1.0\n"), "planer", "unknown table; did you mean 'planner'?"),
    ],
)
def test_unknown_keys(tmp_path, sections, key, problem):
    path = scenario_file(tmp_path, **sections)
    assert error_of(path) == f"{path}: {key}: {problem}"


def test_unknown_expect_model_table(tmp_path):
    # A misspelt model name would otherwise be a silently ignored table of bounds.
    needs_jsbsim_lookup()
    path = scenario_file(tmp_path, extra="[expect.pointmass]\nsettle_s = 10.0\n")
    assert error_of(path) == (
        f'{path}: expect.pointmass: unknown model "pointmass": not "point-mass", not in '
        f"{PROJECT_ROOT / 'aircraft'}, and not a stock JSBSim aircraft"
    )


# ----------------------------------------------------------------------------------------------
# Conventions: wrong types


@pytest.mark.parametrize(
    "sections, key, problem",
    [
        (dict(top='format = 1\nduration_s = "60"\n'), "duration_s", "must be a number, got a string"),
        (dict(top="format = 1\nduration_s = true\n"), "duration_s", "must be a number, got a boolean"),
        (dict(top='format = "1"\nduration_s = 60.0\n'), "format", "must be an integer, got a string"),
        (dict(top="format = 1.0\nduration_s = 60.0\n"), "format", "must be an integer, got a number"),
        (dict(top=TOP + "seed = 1.5\n"), "seed", "must be an integer, got a number"),
        (dict(top=TOP + "seed = true\n"), "seed", "must be an integer, got a boolean"),
        (dict(top=TOP + "name = 7\n"), "name", "must be a string, got an integer"),
        (dict(top=TOP + 'description = ["a"]\n'), "description", "must be a string, got an array"),
        (dict(top=TOP + "uav = 5\n", uav=""), "uav", "must be a table, got an integer"),
        (dict(uav=UAV.replace('"point-mass"', "1")), "uav.model", "must be a string, got an integer"),
        (
            dict(uav=UAV.replace("speed_mps = 20.0", 'speed_mps = "fast"')),
            "uav.speed_mps",
            "must be a number, got a string",
        ),
        (
            dict(uav=UAV.replace("speed_mps = 20.0", "speed_mps = false")),
            "uav.speed_mps",
            "must be a number, got a boolean",
        ),
        (
            dict(uav=UAV.replace("[0.0, -500.0, 100.0]", "100.0")),
            "uav.position_m",
            "must be an array of 3 numbers [x, y, z], got a number",
        ),
        (
            dict(uav=UAV.replace("[0.0, -500.0, 100.0]", "100")),
            "uav.position_m",
            "must be an array of 3 numbers [x, y, z], got an integer",
        ),
        (
            dict(uav=UAV.replace("[0.0, -500.0, 100.0]", "[0.0, -500.0]")),
            "uav.position_m",
            "must be an array of 3 numbers [x, y, z], got an array of 2",
        ),
        (
            dict(uav=UAV.replace("[0.0, -500.0, 100.0]", "[0.0, -500.0, 100.0, 1.0]")),
            "uav.position_m",
            "must be an array of 3 numbers [x, y, z], got an array of 4",
        ),
        (
            dict(uav=UAV.replace("[0.0, -500.0, 100.0]", '[0.0, "south", 100.0]')),
            "uav.position_m[1]",
            "must be a number, got a string",
        ),
        (
            dict(uav=UAV.replace("[0.0, -500.0, 100.0]", "[0.0, -500.0, true]")),
            "uav.position_m[2]",
            "must be a number, got a boolean",
        ),
        (
            dict(uav=UAV.replace("[0.0, -500.0, 100.0]", "{x = 0.0}")),
            "uav.position_m",
            "must be an array of 3 numbers [x, y, z], got a table",
        ),
        (dict(uav=uav_with("rate_hz = 100.5")), "uav.rate_hz", "must be an integer, got a number"),
        (
            dict(target=TARGET + '[[target.legs]]\nduration_s = "long"\n'),
            "target.legs[0].duration_s",
            "must be a number, got a string",
        ),
        (
            dict(target=TARGET + "[[target.legs]]\nduration_s = 5.0\nvelocity_mps = [1.0, 2.0]\n"),
            "target.legs[0].velocity_mps",
            "must be an array of 3 numbers [x, y, z], got an array of 2",
        ),
        (
            dict(target=TARGET + "legs = 3\n"),
            "target.legs",
            "must be an array of tables ([[target.legs]]), got an integer",
        ),
        (dict(target=TARGET + "legs = [1]\n"), "target.legs[0]", "must be a table, got an integer"),
        (
            dict(target="[target]\nposition_m = [0.0, 0.0, 0.0]\nwaypoints_m = [1.0, 2.0, 3.0]\nspeed_mps = 1.0\n"),
            "target.waypoints_m[0]",
            "must be an array of 3 numbers [x, y, z], got a number",
        ),
        (
            dict(target="[target]\nposition_m = [0.0, 0.0, 0.0]\nwaypoints_m = []\nspeed_mps = 1.0\n"),
            "target.waypoints_m",
            "must be a non-empty array of [x, y, z] points, got an array of 0",
        ),
        (
            dict(
                target="[target]\nposition_m = [0.0, 0.0, 0.0]\nwaypoints_m = [[1.0, 2.0, 3.0]]\nspeed_mps = 1.0\n"
                'loop = "yes"\n'
            ),
            "target.loop",
            "must be true or false, got a string",
        ),
        (dict(planner=planner_with("optimize = 1")), "planner.optimize", "must be true or false, got an integer"),
        (dict(planner=planner_with('turn_guard = "yes"')), "planner.turn_guard", "must be true or false, got a string"),
        (
            dict(planner=planner_with("max_active_obstacles = 2.0")),
            "planner.max_active_obstacles",
            "must be an integer, got a number",
        ),
        (dict(planner=planner_with("orbit = 1")), "planner.orbit", "must be one of 'ccw', 'cw', got an integer"),
        (dict(extra='[sensor]\nrate_hz = "5"\n'), "sensor.rate_hz", "must be a number, got a string"),
        (dict(top=TOP + "sensor = 5\n"), "sensor", "must be a table, got an integer"),
        (
            dict(extra='[obstacles]\nname = "a"\n'),
            "obstacles",
            "must be an array of tables ([[obstacles]]), got a table",
        ),
        (
            dict(extra=SPHERE.replace("radius_m = 50.0", 'radius_m = "50"')),
            "obstacles[0].radius_m",
            "must be a number, got a string",
        ),
        (
            dict(extra=SPHERE.replace("[300.0, 0.0, 0.0]", "300")),
            "obstacles[0].center_m",
            "must be an array of 3 numbers [x, y, z], got an integer",
        ),
        (dict(extra=SPHERE.replace('"dome"', "3")), "obstacles[0].name", "must be a string, got an integer"),
        (
            dict(extra=SPHERE + "velocity_mps = [1.0, 0.0]\n"),
            "obstacles[0].velocity_mps",
            "must be an array of 3 numbers [x, y, z], got an array of 2",
        ),
        (dict(extra="[expect]\ncollisions = 0.5\n"), "expect.collisions", "must be an integer, got a number"),
        (dict(extra='[expect]\nmin_clearance_m = "5"\n'), "expect.min_clearance_m", "must be a number, got a string"),
        (
            dict(extra="[environment]\nwind_mps = 3.0\n"),
            "environment.wind_mps",
            "must be an array of 3 numbers [x, y, z], got a number",
        ),
    ],
)
def test_wrong_types(tmp_path, sections, key, problem):
    path = scenario_file(tmp_path, **sections)
    assert error_of(path) == f"{path}: {key}: {problem}"


# ----------------------------------------------------------------------------------------------
# Conventions: missing required keys


def _without(section: str, line_start: str) -> str:
    return "".join(line + "\n" for line in section.splitlines() if not line.startswith(line_start))


@pytest.mark.parametrize(
    "sections, key",
    [
        (dict(top="duration_s = 60.0\n"), "format"),
        (dict(top="format = 1\n"), "duration_s"),
        (dict(uav=""), "uav"),
        (dict(uav=_without(UAV, "model")), "uav.model"),
        (dict(uav=_without(UAV, "position_m")), "uav.position_m"),
        (dict(uav=_without(UAV, "heading_deg")), "uav.heading_deg"),
        (dict(uav=_without(UAV, "speed_mps")), "uav.speed_mps"),
        (dict(target=""), "target"),
        (dict(target=_without(TARGET, "position_m")), "target.position_m"),
        (dict(target=TARGET + "[[target.legs]]\nturn_rate_deg_s = 1.0\n"), "target.legs[0].duration_s"),
        (dict(target="[target]\nposition_m = [0.0, 0.0, 0.0]\nwaypoints_m = [[1.0, 2.0, 3.0]]\n"), "target.speed_mps"),
        (dict(planner=""), "planner"),
        (dict(planner=_without(PLANNER, "standoff_radius_m")), "planner.standoff_radius_m"),
        (dict(planner=_without(PLANNER, "standoff_height_m")), "planner.standoff_height_m"),
        (dict(extra=_without(SPHERE, "radius_m")), "obstacles[0].radius_m"),
        (dict(extra=_without(SPHERE, "center_m")), "obstacles[0].center_m"),
        (dict(extra=_without(SPHERE, "name")), "obstacles[0].name"),
        (dict(extra=_without(SPHERE, "shape")), "obstacles[0].shape"),
        (
            dict(extra='[[obstacles]]\nname = "t"\nshape = "cylinder"\nbase_m = [0.0, 0.0, 0.0]\nradius_m = 5.0\n'),
            "obstacles[0].height_m",
        ),
        (
            dict(extra='[[obstacles]]\nname = "t"\nshape = "cone"\nradius_m = 5.0\nheight_m = 5.0\n'),
            "obstacles[0].base_m",
        ),
        (dict(extra='[[obstacles]]\nname = "b"\nshape = "box"\nbase_m = [0.0, 0.0, 0.0]\n'), "obstacles[0].size_m"),
        (
            dict(extra='[[obstacles]]\nname = "e"\nshape = "ellipsoid"\ncenter_m = [0.0, 0.0, 0.0]\n'),
            "obstacles[0].semi_axes_m",
        ),
        (
            dict(
                extra='[[obstacles]]\nname = "se"\nshape = "superellipsoid"\ncenter_m = [0.0, 0.0, 0.0]\n'
                "semi_axes_m = [1.0, 1.0, 1.0]\n"
            ),
            "obstacles[0].exponents",
        ),
        (dict(extra=SPHERE + "waypoints_m = [[1.0, 2.0, 3.0]]\n"), "obstacles[0].speed_mps"),
    ],
)
def test_missing_required_keys(tmp_path, sections, key):
    path = scenario_file(tmp_path, **sections)
    assert error_of(path) == f"{path}: {key}: required key is missing"


# ----------------------------------------------------------------------------------------------
# Conventions: non-finite numbers


@pytest.mark.parametrize(
    "sections, key, shown",
    [
        (dict(top="format = 1\nduration_s = inf\n"), "duration_s", "inf"),
        (dict(top="format = 1\nduration_s = nan\n"), "duration_s", "nan"),
        (dict(uav=UAV.replace("heading_deg = 0.0", "heading_deg = -inf")), "uav.heading_deg", "-inf"),
        (dict(uav=UAV.replace("[0.0, -500.0, 100.0]", "[0.0, -500.0, nan]")), "uav.position_m[2]", "nan"),
        (dict(target=TARGET.replace("[1.0, 0.0, 0.0]", "[inf, 0.0, 0.0]")), "target.velocity_mps[0]", "inf"),
        (dict(planner=planner_with("rho0 = nan")), "planner.rho0", "nan"),
        (dict(extra=SPHERE.replace("radius_m = 50.0", "radius_m = inf")), "obstacles[0].radius_m", "inf"),
        (dict(extra="[expect]\nmin_clearance_m = -inf\n"), "expect.min_clearance_m", "-inf"),
    ],
)
def test_non_finite_numbers(tmp_path, sections, key, shown):
    path = scenario_file(tmp_path, **sections)
    assert error_of(path) == f"{path}: {key}: must be finite, got {shown}"


# ----------------------------------------------------------------------------------------------
# Conventions: values out of range


@pytest.mark.parametrize(
    "sections, key, problem",
    [
        (dict(top="format = 1\nduration_s = 0.0\n"), "duration_s", "must be > 0, got 0"),
        (dict(top="format = 1\nduration_s = -10\n"), "duration_s", "must be > 0, got -10"),
        (dict(top=TOP + "seed = -1\n"), "seed", "must be >= 0, got -1"),
        (
            dict(planner=planner_with("optimizer_work_budget = 0")),
            "planner.optimizer_work_budget",
            "must be >= 1, got 0",
        ),
        (
            dict(planner=planner_with("optimizer_refine_iterations = -1")),
            "planner.optimizer_refine_iterations",
            "must be >= 0, got -1",
        ),
        (
            dict(planner=planner_with("optimizer_period_s = 0.0")),
            "planner.optimizer_period_s",
            "must be >= 0.001, got 0",
        ),
        (dict(uav=UAV.replace("speed_mps = 20.0", "speed_mps = 0.0")), "uav.speed_mps", "must be >= 1, got 0"),
        (dict(uav=UAV.replace("speed_mps = 20.0", "speed_mps = -3.5")), "uav.speed_mps", "must be >= 1, got -3.5"),
        (dict(uav=uav_with("max_bank_deg = 90.0")), "uav.max_bank_deg", "must be <= 80, got 90"),
        (dict(uav=uav_with("max_bank_deg = 0.0")), "uav.max_bank_deg", "must be >= 1, got 0"),
        (dict(uav=uav_with("max_climb_deg = 95.0")), "uav.max_climb_deg", "must be <= 80, got 95"),
        (dict(uav=uav_with("max_dive_deg = -10.0")), "uav.max_dive_deg", "must be >= 1, got -10"),
        (
            dict(uav=uav_with("min_altitude_m = 500.0\nmax_altitude_m = 400.0")),
            "uav.max_altitude_m",
            "must be > min_altitude_m (500), got 400",
        ),
        (
            dict(uav=uav_with("min_altitude_m = 500.0\nmax_altitude_m = 500.0")),
            "uav.max_altitude_m",
            "must be > min_altitude_m (500), got 500",
        ),
        (dict(uav=uav_with("rate_hz = 0")), "uav.rate_hz", "must be >= 1, got 0"),
        (
            dict(target=TARGET + "[[target.legs]]\nduration_s = 0.0\n"),
            "target.legs[0].duration_s",
            "must be > 0, got 0",
        ),
        (
            dict(target="[target]\nposition_m = [0.0, 0.0, 0.0]\nwaypoints_m = [[1.0, 2.0, 3.0]]\nspeed_mps = 0.0\n"),
            "target.speed_mps",
            "must be > 0, got 0",
        ),
        (dict(extra="[sensor]\nrate_hz = 0.0\n"), "sensor.rate_hz", "must be >= 0.001, got 0"),
        (dict(extra="[sensor]\nposition_noise_m = -1.0\n"), "sensor.position_noise_m", "must be >= 0, got -1"),
        (
            dict(planner=PLANNER.replace("standoff_height_m = 100.0", "standoff_height_m = 0.0")),
            "planner.standoff_height_m",
            "must be >= 0.01, got 0",
        ),
        (dict(planner=planner_with("rate_hz = -10.0")), "planner.rate_hz", "must be >= 0.001, got -10"),
        (dict(planner=planner_with("theta_deg = 181.0")), "planner.theta_deg", "must be <= 180, got 181"),
        (dict(planner=planner_with("theta_deg = -180.5")), "planner.theta_deg", "must be >= -180, got -180.5"),
        (dict(planner=planner_with("rho0 = 0.0")), "planner.rho0", "must be > 0, got 0"),
        (dict(planner=planner_with("sigma0 = -0.1")), "planner.sigma0", "must be >= 0, got -0.1"),
        (dict(planner=planner_with("safety_margin_m = -1.0")), "planner.safety_margin_m", "must be >= 0, got -1"),
        (dict(planner=planner_with("height_scale_m = 0.0")), "planner.height_scale_m", "must be >= 0.1, got 0"),
        (
            dict(planner=planner_with("ekf_accel_noise_mps2 = 0.0")),
            "planner.ekf_accel_noise_mps2",
            "must be >= 0.001, got 0",
        ),
        (dict(planner=planner_with("sensing_range_m = 0.0")), "planner.sensing_range_m", "must be >= 0.01, got 0"),
        (dict(planner=planner_with("max_active_obstacles = 0")), "planner.max_active_obstacles", "must be >= 1, got 0"),
        (dict(planner=planner_with("horizon_min_steps = 0")), "planner.horizon_min_steps", "must be >= 1, got 0"),
        (
            dict(planner=planner_with("horizon_min_steps = 10\nhorizon_max_steps = 9")),
            "planner.horizon_max_steps",
            "must be >= horizon_min_steps (10), got 9",
        ),
        (dict(planner=planner_with("horizon_step_s = 0.0")), "planner.horizon_step_s", "must be >= 0.001, got 0"),
        (dict(planner=planner_with("pso_particles = 1")), "planner.pso_particles", "must be >= 2, got 1"),
        (dict(planner=planner_with("pso_iterations = 0")), "planner.pso_iterations", "must be >= 1, got 0"),
        (dict(planner=planner_with("weight_avoid = -1.0")), "planner.weight_avoid", "must be >= 0, got -1"),
        (
            dict(extra=SPHERE.replace("radius_m = 50.0", "radius_m = 0.0")),
            "obstacles[0].radius_m",
            "must be >= 0.01, got 0",
        ),
        (
            dict(
                extra='[[obstacles]]\nname = "t"\nshape = "cylinder"\nbase_m = [0.0, 0.0, 0.0]\nradius_m = 5.0\n'
                "height_m = -1.0\n"
            ),
            "obstacles[0].height_m",
            "must be >= 0.01, got -1",
        ),
        (
            dict(
                extra='[[obstacles]]\nname = "e"\nshape = "ellipsoid"\ncenter_m = [0.0, 0.0, 0.0]\n'
                "semi_axes_m = [1.0, 0.0, 1.0]\n"
            ),
            "obstacles[0].semi_axes_m[1]",
            "must be > 0, got 0",
        ),
        (
            dict(
                extra='[[obstacles]]\nname = "b"\nshape = "box"\nbase_m = [0.0, 0.0, 0.0]\nsize_m = [1.0, 1.0, -2.0]\n'
            ),
            "obstacles[0].size_m[2]",
            "must be > 0, got -2",
        ),
        (
            dict(
                extra='[[obstacles]]\nname = "se"\nshape = "superellipsoid"\ncenter_m = [0.0, 0.0, 0.0]\n'
                "semi_axes_m = [1.0, 1.0, 1.0]\nexponents = [1.0, 0.25, 1.0]\n"
            ),
            "obstacles[0].exponents[1]",
            "must be >= 0.5 (a convex-enough surface), got 0.25",
        ),
        (dict(extra=SPHERE + "appear_s = -1.0\n"), "obstacles[0].appear_s", "must be >= 0, got -1"),
        (dict(extra=SPHERE + "disappear_s = -1.0\n"), "obstacles[0].disappear_s", "must be >= 0, got -1"),
        (
            dict(extra=SPHERE + "appear_s = 20.0\ndisappear_s = 20.0\n"),
            "obstacles[0].disappear_s",
            "must be > appear_s (20), got 20",
        ),
        (
            dict(extra=SPHERE + "appear_s = 20.0\ndisappear_s = 5.0\n"),
            "obstacles[0].disappear_s",
            "must be > appear_s (20), got 5",
        ),
        (
            dict(extra=SPHERE + "waypoints_m = [[1.0, 2.0, 3.0]]\nspeed_mps = 0.0\n"),
            "obstacles[0].speed_mps",
            "must be > 0, got 0",
        ),
        (dict(extra="[expect]\ncollisions = -1\n"), "expect.collisions", "must be >= 0, got -1"),
        (dict(extra="[expect]\nsettle_s = -1.0\n"), "expect.settle_s", "must be >= 0, got -1"),
        (dict(extra="[expect]\nstandoff_error_rms_m = -1.0\n"), "expect.standoff_error_rms_m", "must be >= 0, got -1"),
        (
            dict(extra="[expect.point-mass]\nheight_error_rms_m = -2.0\n"),
            "expect.point-mass.height_error_rms_m",
            "must be >= 0, got -2",
        ),
    ],
)
def test_values_out_of_range(tmp_path, sections, key, problem):
    path = scenario_file(tmp_path, **sections)
    assert error_of(path) == f"{path}: {key}: {problem}"


def test_ranges_are_inclusive_where_documented(tmp_path):
    # The boundary values that are allowed: noise 0, theta ±180, sigma0 0, margin 0, appear 0.
    path = scenario_file(
        tmp_path,
        planner=planner_with("theta_deg = -180.0\nsigma0 = 0.0\nsafety_margin_m = 0.0"),
        extra="[sensor]\nposition_noise_m = 0.0\n" + SPHERE + "appear_s = 0.0\n",
    )
    s = load_scenario(path)
    assert s.sensor.position_noise_m == 0.0 and s.obstacles[0].appear_s == 0.0
    assert abs(s.planner.avoidance.theta_rad + math.pi) < ANGLE_TOL_RAD


# ----------------------------------------------------------------------------------------------
# Format version, shapes, names, target forms, enums, rates, models


@pytest.mark.parametrize("version", [0, 2])
def test_wrong_format_version(tmp_path, version):
    path = scenario_file(tmp_path, top=f"format = {version}\nduration_s = 60.0\n")
    assert error_of(path) == f"{path}: format: unsupported format {version}; this flowtrack reads format 1"


@pytest.mark.parametrize(
    "obstacle, key, shape, takes",
    [
        (
            'shape = "box"\nbase_m = [0.0, 0.0, 0.0]\nsize_m = [1.0, 1.0, 1.0]\nradius_m = 5.0\n',
            "radius_m",
            "box",
            "base_m, size_m, yaw_deg",
        ),
        (
            'shape = "sphere"\ncenter_m = [0.0, 0.0, 0.0]\nradius_m = 5.0\nheight_m = 5.0\n',
            "height_m",
            "sphere",
            "center_m, radius_m",
        ),
        ('shape = "sphere"\nbase_m = [0.0, 0.0, 0.0]\nradius_m = 5.0\n', "base_m", "sphere", "center_m, radius_m"),
        (
            'shape = "cylinder"\ncenter_m = [0.0, 0.0, 0.0]\nradius_m = 5.0\nheight_m = 5.0\n',
            "center_m",
            "cylinder",
            "base_m, radius_m, height_m",
        ),
        (
            'shape = "ellipsoid"\ncenter_m = [0.0, 0.0, 0.0]\nsemi_axes_m = [1.0, 1.0, 1.0]\nexponents = [1.0, 1.0, 1.0]\n',
            "exponents",
            "ellipsoid",
            "center_m, semi_axes_m",
        ),
        (
            'shape = "cone"\nbase_m = [0.0, 0.0, 0.0]\nradius_m = 5.0\nheight_m = 5.0\nyaw_deg = 10.0\n',
            "yaw_deg",
            "cone",
            "base_m, radius_m, height_m",
        ),
    ],
)
def test_keys_of_another_shape(tmp_path, obstacle, key, shape, takes):
    path = scenario_file(tmp_path, extra='[[obstacles]]\nname = "o"\n' + obstacle)
    assert error_of(path) == f'{path}: obstacles[0].{key}: not a key of shape "{shape}" (it takes {takes})'


def test_two_keys_of_another_shape_report_the_first_in_the_file(tmp_path):
    # The message must not depend on set iteration order (string hashing differs per process).
    obstacle = (
        '[[obstacles]]\nname = "o"\nshape = "box"\nbase_m = [0.0, 0.0, 0.0]\nsize_m = [1.0, 1.0, 1.0]\n'
        "semi_axes_m = [1.0, 1.0, 1.0]\nradius_m = 5.0\nheight_m = 5.0\nexponents = [1.0, 1.0, 1.0]\n"
    )
    path = scenario_file(tmp_path, extra=obstacle)
    assert (
        error_of(path)
        == f'{path}: obstacles[0].semi_axes_m: not a key of shape "box" (it takes base_m, size_m, yaw_deg)'
    )


def test_duplicate_obstacle_names(tmp_path):
    second = SPHERE.replace("[300.0, 0.0, 0.0]", "[0.0, 300.0, 0.0]")
    third = SPHERE.replace('"dome"', '"other"')
    path = scenario_file(tmp_path, extra=SPHERE + third + second)
    assert error_of(path) == f'{path}: obstacles[2].name: "dome" is already the name of obstacles[0]'


def test_both_target_forms(tmp_path):
    target = TARGET + "waypoints_m = [[1.0, 2.0, 3.0]]\nspeed_mps = 2.0\n"
    path = scenario_file(tmp_path, target=target)
    assert error_of(path) == (
        f"{path}: target.velocity_mps: give either waypoints_m (with speed_mps) or "
        "velocity_mps (with optional legs), not both"
    )


def test_neither_target_form(tmp_path):
    path = scenario_file(tmp_path, target="[target]\nposition_m = [0.0, 0.0, 0.0]\n")
    assert error_of(path) == (
        f"{path}: target.velocity_mps: required key is missing (a target needs either "
        "waypoints_m with speed_mps, or velocity_mps)"
    )


def test_legs_with_waypoints(tmp_path):
    target = (
        "[target]\nposition_m = [0.0, 0.0, 0.0]\nwaypoints_m = [[1.0, 2.0, 3.0]]\nspeed_mps = 2.0\n"
        "[[target.legs]]\nduration_s = 5.0\n"
    )
    path = scenario_file(tmp_path, target=target)
    assert error_of(path) == f"{path}: target.legs: legs belong to the velocity_mps form, not to waypoints_m"


@pytest.mark.parametrize("key", ["speed_mps = 2.0", "loop = true"])
def test_waypoint_keys_in_the_velocity_form(tmp_path, key):
    path = scenario_file(tmp_path, target=TARGET + key + "\n")
    name = key.split(" ")[0]
    assert error_of(path) == f"{path}: target.{name}: belongs to the waypoints_m form, not to velocity_mps"


def test_obstacle_with_both_motions(tmp_path):
    extra = SPHERE + "velocity_mps = [1.0, 0.0, 0.0]\nwaypoints_m = [[1.0, 2.0, 3.0]]\nspeed_mps = 1.0\n"
    path = scenario_file(tmp_path, extra=extra)
    assert error_of(path) == (
        f"{path}: obstacles[0].waypoints_m: give either velocity_mps or waypoints_m (with speed_mps), not both"
    )


@pytest.mark.parametrize("key", ["speed_mps = 2.0", "loop = true"])
def test_obstacle_waypoint_keys_without_waypoints(tmp_path, key):
    path = scenario_file(tmp_path, extra=SPHERE + "velocity_mps = [1.0, 0.0, 0.0]\n" + key + "\n")
    assert error_of(path) == f"{path}: obstacles[0].{key.split(' ')[0]}: only goes with waypoints_m"


@pytest.mark.parametrize(
    "sections, key, allowed, shown",
    [
        (dict(planner=planner_with('orbit = "left"')), "planner.orbit", "'ccw', 'cw'", '"left"'),
        (dict(planner=planner_with('orbit = "CCW"')), "planner.orbit", "'ccw', 'cw'", '"CCW"'),
        (dict(planner=planner_with('avoidance = "apf"')), "planner.avoidance", "'ifds', 'none'", '"apf"'),
        (dict(planner=planner_with("avoidance = false")), "planner.avoidance", "'ifds', 'none'", "a boolean"),
        (dict(planner=planner_with('ekf_model = "imm"')), "planner.ekf_model", "'cv', 'ct'", '"imm"'),
        (dict(planner=planner_with('lgvf_mode = "3D"')), "planner.lgvf_mode", "'3d', '2d'", '"3D"'),
        (dict(planner=planner_with("lgvf_mode = 2")), "planner.lgvf_mode", "'3d', '2d'", "an integer"),
        (
            dict(planner=planner_with('horizon_mode = "sometimes"')),
            "planner.horizon_mode",
            "'varying', 'fixed'",
            '"sometimes"',
        ),
        (
            dict(extra='[environment]\nturbulence = "strong"\n'),
            "environment.turbulence",
            "'none', 'light', 'moderate', 'severe'",
            '"strong"',
        ),
        (
            dict(extra=SPHERE.replace('"sphere"', '"pyramid"')),
            "obstacles[0].shape",
            "'sphere', 'ellipsoid', 'cylinder', 'cone', 'box', 'superellipsoid'",
            '"pyramid"',
        ),
    ],
)
def test_bad_enum_values(tmp_path, sections, key, allowed, shown):
    path = scenario_file(tmp_path, **sections)
    assert error_of(path) == f"{path}: {key}: must be one of {allowed}, got {shown}"


def test_unknown_model_name(tmp_path):
    needs_jsbsim_lookup()
    path = scenario_file(tmp_path, uav=UAV.replace('"point-mass"', '"pointmass"'))
    assert error_of(path) == (
        f'{path}: uav.model: unknown model "pointmass": not "point-mass", not in '
        f"{PROJECT_ROOT / 'aircraft'}, and not a stock JSBSim aircraft"
    )


def test_jsbsim_model_without_autopilot_data(tmp_path):
    # f16 is a stock JSBSim aircraft, but nothing here says how to fly it.
    needs_jsbsim_lookup()
    path = scenario_file(tmp_path, uav=UAV.replace('"point-mass"', '"f16"'))
    expected = (
        f'{path}: uav.model: JSBSim model "f16" has no autopilot data: expected '
        f"{PROJECT_ROOT / 'aircraft' / 'f16' / 'autopilot.toml'} (gains and an envelope; see docs/aircraft.md)"
    )
    assert error_of(path) == expected
    assert error_of(scenario_file(tmp_path), model="f16") == expected  # the same file, point-mass, --model f16


def test_jsbsim_model_with_bad_autopilot_data_is_refused_at_load(tmp_path, monkeypatch):
    needs_jsbsim_lookup()
    from flowtrack.sim.vehicles import aircraft_data

    aircraft = tmp_path / "aircraft"
    (aircraft / "f16").mkdir(parents=True)
    good = (PROJECT_ROOT / "aircraft" / "c172p" / "autopilot.toml").read_text(encoding="utf-8")
    (aircraft / "f16" / "autopilot.toml").write_text(good.replace("[loops]", "[loop]"), encoding="utf-8")
    monkeypatch.setattr(aircraft_data, "AIRCRAFT_DIR", aircraft)
    aircraft_data.load_aircraft_data.cache_clear()
    path = scenario_file(tmp_path)
    assert error_of(path, model="f16") == (
        f"{aircraft / 'f16' / 'autopilot.toml'}: loop: unknown table; did you mean 'loops'?"
    )


DIVISORS_120 = "1, 2, 3, 4, 5, 6, 8, 10, 12, 15, 20, 24, 30, 40, 60, 120"


@pytest.mark.parametrize(
    "sections, key, rate, vehicle, divisors",
    [
        (dict(planner=planner_with("rate_hz = 7.0")), "planner.rate_hz", "7", 120, DIVISORS_120),
        (dict(planner=planner_with("rate_hz = 240.0")), "planner.rate_hz", "240", 120, DIVISORS_120),
        (dict(extra="[sensor]\nrate_hz = 0.7\n"), "sensor.rate_hz", "0.7", 120, DIVISORS_120),
        (
            dict(uav=uav_with("rate_hz = 100"), extra="[sensor]\nrate_hz = 3.0\n"),
            "sensor.rate_hz",
            "3",
            100,
            "1, 2, 4, 5, 10, 20, 25, 50, 100",
        ),
        # The default planner rate (10 Hz) against a vehicle rate it does not divide.
        (dict(uav=uav_with("rate_hz = 25")), "planner.rate_hz", "10", 25, "1, 5, 25"),
    ],
)
def test_rates_must_divide_the_vehicle_rate(tmp_path, sections, key, rate, vehicle, divisors):
    path = scenario_file(tmp_path, **sections)
    assert error_of(path) == (
        f"{path}: {key}: {rate} Hz does not divide the vehicle rate {vehicle} Hz (uav.rate_hz); use one of {divisors}"
    )


def test_rates_that_divide_load(tmp_path):
    path = scenario_file(
        tmp_path,
        uav=uav_with("rate_hz = 100"),
        planner=planner_with("rate_hz = 20.0"),
        extra="[sensor]\nrate_hz = 0.5\n",
    )
    s = load_scenario(path)
    assert (s.uav.rate_hz, s.planner.tracking.rate_hz, s.sensor.rate_hz) == (100, 20.0, 0.5)


def test_accelerating_a_stopped_target_is_a_load_error(tmp_path):
    target = (
        "[target]\nposition_m = [0.0, 0.0, 0.0]\nvelocity_mps = [0.0, 0.0, 0.0]\n"
        "[[target.legs]]\nduration_s = 5.0\n[[target.legs]]\nduration_s = 5.0\naccel_mps2 = 0.5\n"
    )
    path = scenario_file(tmp_path, target=target)
    assert error_of(path) == (
        f"{path}: target.legs[1].accel_mps2: the target is stopped at the start of this leg, so acceleration "
        "along its velocity has no direction; set target.legs[1].velocity_mps"
    )


# ----------------------------------------------------------------------------------------------
# The project's own scenarios and the user page's examples


SCENARIO_FILES = sorted(SCENARIOS_DIR.glob("*.toml"))


def test_there_are_scenarios():
    assert SCENARIO_FILES, f"no scenario files in {SCENARIOS_DIR}"


@pytest.mark.parametrize("path", SCENARIO_FILES, ids=[p.name for p in SCENARIO_FILES])
def test_every_project_scenario_loads(path):
    s = load_scenario(path)
    assert s.path == path and s.name
    assert s.duration_s > 0


def doc_toml_blocks() -> list[str]:
    text = DOC_PATH.read_text(encoding="utf-8")
    return re.findall(r"^```toml\n(.*?)^```", text, flags=re.DOTALL | re.MULTILINE)


def test_every_example_of_the_user_page_loads(tmp_path):
    blocks = doc_toml_blocks()
    assert blocks, f"no ```toml blocks in {DOC_PATH}"
    for index, block in enumerate(blocks):
        path = tmp_path / f"doc-example-{index}.toml"
        path.write_text(block, encoding="utf-8")
        try:
            s = load_scenario(path)
        except ScenarioError as exc:
            pytest.fail(f"example {index} of {DOC_PATH.name} does not load: {exc.message}")
        assert s.duration_s > 0


# ----------------------------------------------------------------------------------------------
# The command line: one line on stderr, no traceback, exit status 2 (in this process; the console
# script end to end is tests/e2e/test_cli.py's)


@pytest.fixture
def run_cli(capsys, monkeypatch, tmp_path):
    """``flowtrack ARGS...`` through ``flowtrack.sim.tools.cli.main``: (exit status, stdout, stderr)."""
    from flowtrack.sim.tools.cli import main

    monkeypatch.chdir(tmp_path)
    capsys.readouterr()

    def call(*args: str) -> tuple[int, str, str]:
        code = main(list(args))
        out, err = capsys.readouterr()
        return code, out, err

    return call


def test_cli_reports_a_scenario_error_in_one_line(tmp_path, run_cli):
    path = scenario_file(tmp_path, top="format = 1\nduration_s = -5.0\n", name="bad")
    returncode, stdout, stderr = run_cli("run", str(path), "--no-rrd", "--out", str(tmp_path / "out"))
    assert returncode == 2
    assert stderr == f"flowtrack: error: {path}: duration_s: must be > 0, got -5\n"
    assert "Traceback" not in stdout + stderr
    assert not (tmp_path / "out").exists()  # no run started


def test_cli_reports_a_bad_seed_and_a_missing_file(tmp_path, run_cli):
    good = scenario_file(tmp_path)
    returncode, _, stderr = run_cli("run", str(good), "--seed", "-3", "--no-rrd", "--out", str(tmp_path / "out"))
    assert (returncode, stderr) == (2, f"flowtrack: error: {good}: seed: must be >= 0, got -3\n")
    missing = tmp_path / "missing.toml"
    returncode, _, stderr = run_cli("run", str(missing), "--no-rrd", "--out", str(tmp_path / "out"))
    assert (returncode, stderr) == (2, f"flowtrack: error: {missing}: no such scenario file\n")
