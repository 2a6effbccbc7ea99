"""The oracle (sim/oracle/): answers known by hand, and the independent replay check."""

import casadi as ca
import numpy as np
import pytest

from flowtrack.planner.types import ObstacleGeometry, Shape
from flowtrack.sim.oracle.core import build_problem, solve_oracle
from flowtrack.sim.oracle.nlp import clearance_lower_bound
from flowtrack.sim.oracle.replay import check_path, histories, replay
from flowtrack.sim.run.loop import run_scenario, uav_limits
from flowtrack.sim.scenario.loader import load_scenario
from flowtrack.sim.world.clearance import signed_distance
from flowtrack.sim.world.truth import ObstacleTruth, TargetTruth

SCENARIO = """format = 1
name = "oracle-test"
description = "A parked target, the UAV starting outside its loiter circle."
duration_s = 150.0
seed = 1

[uav]
model = "point-mass"
position_m = [-500.0, -500.0, 100.0]
heading_deg = 45.0
speed_mps = 20.0

[target]
position_m = [0.0, 0.0, 0.0]
velocity_mps = [0.0, 0.0, 0.0]

[planner]
standoff_radius_m = 150.0
standoff_height_m = 100.0
{avoidance}

[expect]
settle_s = 70.0
{obstacle}
"""

# A tall cylinder of radius 180 m around the target: the UAV must stay at least 190 m from the
# target's axis (radius + the 10 m safety margin), so its standoff error is at least 40 m at
# every instant, and circling at 190 m plus the oracle's node buffer is possible (turn radius
# 70 m at 30° bank): the settled standoff RMS lies in [40, 43] m by hand.
ENCLOSING = """
[[obstacles]]
name = "silo"
shape = "cylinder"
base_m = [0.0, 0.0, 0.0]
radius_m = 180.0
height_m = 1000.0
"""


def _scenario(tmp_path, obstacle: str = "", avoidance: str = 'avoidance = "none"'):
    path = tmp_path / "oracle-test.toml"
    path.write_text(SCENARIO.format(obstacle=obstacle, avoidance=avoidance))
    return load_scenario(path)


def test_without_obstacles_the_settled_standoff_error_is_near_zero(tmp_path):
    res = solve_oracle(_scenario(tmp_path), starts=("circle",), workers=1)
    assert res.run is not None and res.best == "circle"
    m = res.run.metrics
    assert m.standoff_error_rms_m <= 1.0  # acceptance criterion
    assert m.height_error_rms_m <= 1.0
    assert all(c.check.passed for c in res.candidates)
    assert res.max_node_gap_m < 0.05  # the 120 Hz replay lands on the NLP's nodes


def test_enclosing_obstacle_answer_is_bounded_by_hand_and_beats_the_flown_path(tmp_path):
    scenario = _scenario(tmp_path, ENCLOSING, avoidance="")
    flown = run_scenario(scenario)
    res = solve_oracle(scenario, flown=flown, starts=("flown",), workers=1)
    assert res.run is not None
    rms = res.run.metrics.standoff_error_rms_m
    assert 40.0 <= rms <= 43.0
    assert res.run.metrics.min_clearance_m >= scenario.planner.avoidance.safety_margin_m - 1e-3
    solved = next(c for c in res.candidates if c.name == "flown")
    as_flown = next(c for c in res.candidates if c.name == "flown-path")
    # Never worse than the flown path it started from (when that path is feasible, it is a
    # candidate; the solve from it improves on it).
    assert solved.check.passed
    assert solved.objective_m2 <= as_flown.objective_m2
    assert rms <= flown.metrics.standoff_error_rms_m + 1e-9


SHAPES = [
    ObstacleGeometry(Shape.SPHERE, (10.0, -5.0, 30.0), radius_m=40.0),
    ObstacleGeometry(Shape.CYLINDER, (0.0, 0.0, 0.0), radius_m=25.0, height_m=120.0),
    ObstacleGeometry(Shape.BOX, (5.0, 5.0, 0.0), size_m=(60.0, 30.0, 90.0), yaw_rad=0.4),
    ObstacleGeometry(Shape.CONE, (0.0, 0.0, 0.0), radius_m=70.0, height_m=110.0),
    ObstacleGeometry(Shape.ELLIPSOID, (0.0, 0.0, 40.0), semi_axes_m=(50.0, 30.0, 70.0)),
    ObstacleGeometry(Shape.SUPERELLIPSOID, (0.0, 0.0, 40.0), semi_axes_m=(40.0, 50.0, 60.0), exponents=(2.0, 2.0, 2.0)),
    ObstacleGeometry(Shape.SUPERELLIPSOID, (0.0, 0.0, 40.0), semi_axes_m=(40.0, 50.0, 60.0), exponents=(1.0, 2.0, 3.0)),
]


@pytest.mark.parametrize("geometry", SHAPES, ids=lambda g: g.shape.value)
def test_smooth_clearance_never_exceeds_the_exact_distance(geometry):
    rng = np.random.default_rng(3)
    pts = rng.uniform(-150.0, 150.0, (4000, 3)) + np.array([0.0, 0.0, 60.0])
    p, a = ca.SX.sym("p", 3), ca.SX.sym("a", 3)
    f = ca.Function("f", [p, a], [clearance_lower_bound(geometry, p, a)]).map(len(pts))
    lower = np.asarray(f(pts.T, np.tile(geometry.anchor_m, (len(pts), 1)).T)).ravel()
    exact = signed_distance(geometry, pts)
    outside = exact > 0.0
    # A lower bound where it matters (f ≥ c > 0 must mean clear); at most 2 mm above from the
    # sqrt floors, and not far below where the surface is smooth and the point is near.
    assert np.all(lower[outside] <= exact[outside] + 2e-3)
    assert np.all(lower[~outside] < 1.0)
    near = outside & (exact < 30.0)
    assert np.median(exact[near] - lower[near]) < 6.0


def _straight(tmp_path, controls_value, obstacle=""):
    scenario = _scenario(tmp_path, obstacle, avoidance="")
    pb, m, n_ticks = build_problem(scenario)
    controls = np.tile(controls_value, (pb.n_intervals, 1))
    pos, psi, r, g = replay(pb.start_state, controls, m, scenario.uav.rate_hz, n_ticks, pb.speed_mps, pb.wind_mps)
    obstacles = [ObstacleTruth(o) for o in scenario.obstacles]
    _, _, tracks, _, _ = histories(
        pos,
        psi,
        r,
        g,
        scenario.uav.rate_hz,
        pb.speed_mps,
        pb.wind_mps,
        TargetTruth(scenario.target, scenario.path),
        obstacles,
    )
    return check_path(
        pos, scenario.uav.rate_hz, uav_limits(scenario), pb.wind_mps, tracks, scenario.planner.avoidance.safety_margin_m
    ), scenario


def test_replay_catches_planted_violations(tmp_path):
    # Flying straight on from (-500, -500) at 45° passes over the target: through the silo.
    chk, _ = _straight(tmp_path, (0.0, 0.0), ENCLOSING)
    assert not chk.passed and any("clearance to silo" in f for f in chk.failures)
    # The same straight line without the obstacle passes.
    chk, scenario = _straight(tmp_path, (0.0, 0.0))
    assert chk.passed, chk.failures
    limits = uav_limits(scenario)
    chk, _ = _straight(tmp_path, (1.2 * limits.max_turn_rate_rad_s, 0.0))
    assert [f for f in chk.failures if f.startswith("turn rate")]
    chk, _ = _straight(tmp_path, (0.0, -limits.max_dive_rad))  # dives through the floor
    assert any(f.startswith("altitude") for f in chk.failures)
    chk, _ = _straight(tmp_path, (0.0, 1.5 * limits.max_climb_rad))
    assert any(f.startswith("climb") for f in chk.failures)


def test_command_writes_a_run_with_the_metric_names_and_kind_oracle(tmp_path, monkeypatch):
    import json

    from flowtrack.sim.tools.cli import main

    path = tmp_path / "oracle-test.toml"
    path.write_text(SCENARIO.format(obstacle="", avoidance='avoidance = "none"'))
    monkeypatch.chdir(tmp_path)  # the command's cache goes to ./runs/
    assert main(["oracle", str(path), "--out", str(tmp_path / "out"), "--no-rrd"]) == 0
    payload = json.loads((tmp_path / "out" / "metrics.json").read_text())
    assert payload["kind"] == "oracle" and payload["model"] == "oracle" and payload["solve_s"] > 0
    assert payload["metrics"]["standoff_error_rms_m"] <= 1.0
    assert {c["name"] for c in payload["candidates"]} == {"pursuit", "flown", "flown-path"}
    header = (tmp_path / "out" / "trajectory.csv").read_text().splitlines()[0].split(",")
    assert header[:4] == ["time_s", "uav_x_m", "uav_y_m", "uav_z_m"] and "yaw_rad" in header
    cache = json.loads((tmp_path / "runs" / "oracle-cache.json").read_text())
    assert [v["oracle_m"] for v in cache.values()] == [payload["metrics"]["standoff_error_rms_m"]]


def test_cache_key_belongs_to_the_scenario_the_seed_and_the_code(tmp_path, monkeypatch):
    """The oracle starts from a flight of the planner: a result cached by other code is not
    reused (and the key changes with the scenario file and the seed as before)."""
    from flowtrack.sim.oracle import command

    path = tmp_path / "s.toml"
    path.write_text("a = 1\n")
    key = command._cache_key(path, 3)  # private on purpose: the cache key's inputs, one by one
    assert key == command._cache_key(path, 3)
    assert key != command._cache_key(path, 4)
    assert command.code_digest() in key and len(command.code_digest()) == 16
    path.write_text("a = 2\n")
    assert command._cache_key(path, 3) != key
    path.write_text("a = 1\n")
    assert command._cache_key(path, 3) == key
    monkeypatch.setattr(command, "code_digest", lambda: "0123456789abcdef")
    assert command._cache_key(path, 3) != key


def test_a_run_without_settled_samples_is_no_score(tmp_path):
    from types import SimpleNamespace

    from flowtrack.sim.oracle import command

    run = SimpleNamespace(metrics=SimpleNamespace(standoff_error_rms_m=None))
    # private on purpose: the scoring step that refuses such a run
    with pytest.raises(
        command.OracleFailed, match=r"^x\.toml: the planner run has no settled samples \(no standoff error RMS\)$"
    ):
        command._settled_rms(run, "x.toml", "planner")
