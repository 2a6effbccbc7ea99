"""Rerun recordings: written from fabricated RunResults and read back with rerun.chunk.RrdReader."""

from __future__ import annotations

import argparse
import math
from pathlib import Path

import numpy as np
import pyarrow as pa
import pytest
from rerun.chunk import RrdReader

from flowtrack.planner.avoidance.surrogate import superellipsoid_radial_points
from flowtrack.planner.types import ObstacleGeometry, Shape
from flowtrack.sim.recording import layout as recording_layout
from flowtrack.sim.recording import view
from flowtrack.sim.recording import writer as recording
from flowtrack.sim.run.results import (
    Event,
    EventKind,
    Metrics,
    ObstacleTrack,
    PlannerHistory,
    RunResult,
    Termination,
    VehicleHistory,
)
from flowtrack.sim.scenario.spec import Expectations

VEHICLE_HZ = 120
ROOT_SCENARIOS = Path(__file__).resolve().parents[2] / "scenarios"
PLANNER_HZ = 10
DURATION_S = 20.0
STANDOFF_RADIUS_M = 100.0
STANDOFF_HEIGHT_M = 50.0
POPUP_APPEAR_S = 7.5
POPUP_DISAPPEAR_S = 15.0
# Rerun stores durations as integer nanoseconds; the writer rounds to the nearest one.
TIME_TOL_S = 1e-9
# Tolerance for geometric checks on surfaces found by bisection (48 halvings of ~100 m).
SURFACE_TOL = 1e-6


def _metrics(duration_s: float) -> Metrics:
    return Metrics(
        collisions=0,
        min_clearance_m=None,
        min_clearance_by_obstacle_m={},
        standoff_error_rms_m=None,
        standoff_error_max_m=None,
        height_error_rms_m=None,
        settle_time_s=None,
        path_length_m=0.0,
        target_estimate_rmse_m=None,
        planner_ms_mean=1.0,
        planner_ms_max=2.0,
        sim_time_s=duration_s,
        wall_time_s=1.0,
        real_time_factor=duration_s,
    )


OBSTACLES = (
    ("sphere", ObstacleGeometry(Shape.SPHERE, (150.0, 0.0, 60.0), radius_m=20.0)),
    ("ellipsoid", ObstacleGeometry(Shape.ELLIPSOID, (-150.0, 0.0, 60.0), semi_axes_m=(30.0, 15.0, 10.0))),
    ("cylinder", ObstacleGeometry(Shape.CYLINDER, (0.0, 150.0, 0.0), radius_m=15.0, height_m=120.0)),
    ("cone", ObstacleGeometry(Shape.CONE, (0.0, -150.0, 0.0), radius_m=25.0, height_m=90.0)),
    ("box", ObstacleGeometry(Shape.BOX, (200.0, 200.0, 0.0), size_m=(40.0, 20.0, 80.0), yaw_rad=0.6)),
    (
        "superellipsoid",
        ObstacleGeometry(
            Shape.SUPERELLIPSOID, (-200.0, -200.0, 60.0), semi_axes_m=(25.0, 20.0, 30.0), exponents=(2.0, 2.0, 1.0)
        ),
    ),
)
MOVING = "mover"
POPUP = "popup"


def make_result(
    duration_s: float = DURATION_S,
    vehicle_hz: int = VEHICLE_HZ,
    planner_hz: int = PLANNER_HZ,
    *,
    path_points: int = 20,
    scenario: str = "synthetic",
    seed: int = 7,
) -> RunResult:
    """A RunResult of a UAV circling a slowly moving target among one obstacle of each shape,
    one moving sphere and one pop-up cylinder (present from POPUP_APPEAR_S to POPUP_DISAPPEAR_S)."""
    n = int(round(duration_s * vehicle_hz))
    t = np.arange(n) / vehicle_hz
    omega = 25.0 / STANDOFF_RADIUS_M
    tgt = np.column_stack([2.0 * t, np.zeros(n), np.zeros(n)])
    ang = omega * t
    uav = tgt + np.column_stack([STANDOFF_RADIUS_M * np.cos(ang), STANDOFF_RADIUS_M * np.sin(ang), np.full(n, 50.0)])
    vel = np.gradient(uav, axis=0) * vehicle_hz if n > 1 else np.zeros((n, 3))
    course = np.arctan2(vel[:, 1], vel[:, 0])
    att = np.column_stack([np.full(n, math.radians(25.0)), np.full(n, 0.02), course])
    veh = VehicleHistory(
        time_s=t,
        uav_position_m=uav,
        uav_velocity_mps=vel,
        airspeed_mps=np.full(n, 25.0),
        course_rad=course,
        climb_rad=np.zeros(n),
        attitude_rad=att,
        target_position_m=tgt,
        target_velocity_mps=np.tile([2.0, 0, 0], (n, 1)),
        target_estimate_m=tgt + 1.0,
    )

    tracks = []
    for name, g in OBSTACLES:
        d = np.linalg.norm(uav - np.asarray(g.anchor_m), axis=1) - 20.0
        tracks.append(ObstacleTrack(name, g, False, np.tile(g.anchor_m, (n, 1)), np.ones(n, bool), d))
    mover_anchor = np.column_stack([-100.0 + 3.0 * t, 50.0 * np.ones(n), 60.0 * np.ones(n)])
    tracks.append(
        ObstacleTrack(
            MOVING,
            ObstacleGeometry(Shape.SPHERE, tuple(mover_anchor[0]), radius_m=10.0),
            True,
            mover_anchor,
            np.ones(n, bool),
            np.linalg.norm(uav - mover_anchor, axis=1) - 10.0,
        )
    )
    present = (t >= POPUP_APPEAR_S) & (t < POPUP_DISAPPEAR_S)
    g = ObstacleGeometry(Shape.CYLINDER, (50.0, -50.0, 0.0), radius_m=10.0, height_m=100.0)
    clear = np.where(present, np.hypot(uav[:, 0] - 50.0, uav[:, 1] + 50.0) - 10.0, np.nan)
    tracks.append(ObstacleTrack(POPUP, g, False, np.tile(g.anchor_m, (n, 1)), present, clear))

    m = int(round(duration_s * planner_hz))
    tp = np.arange(m) / planner_hz
    k = np.minimum(np.searchsorted(t, tp), n - 1)
    names = tuple(tr.name for tr in tracks)
    coeff = np.full((m, len(names), 3), np.nan)
    coeff[:, 0, :] = np.column_stack([1.0 + 0.1 * np.sin(tp), 1.0 + 0.1 * np.cos(tp), 0.1 * np.sin(tp)])
    cov = np.tile(np.diag([4.0, 9.0, 1.0]), (m, 1, 1))
    lead = np.linspace(0.0, 1.0, path_points)[:, None]
    planned = [uav[i] + lead * vel[i] * 5.0 for i in k]
    predicted = [tgt[i] + lead * np.array([2.0, 0.0, 0.0]) * 5.0 for i in k]
    if m:
        planned[0] = np.zeros((0, 3))  # the first cycle has no plan yet
    plan = PlannerHistory(
        time_s=tp,
        guidance_velocity_mps=vel[k],
        course_cmd_rad=course[k] + 0.05,
        climb_cmd_rad=np.zeros(m),
        course_rate_cmd_rad_s=np.full(m, omega),
        target_estimate_m=tgt[k] + 1.0,
        target_cov_m2=cov,
        planner_ms=np.full(m, 3.0),
        horizon_steps=np.full(m, 10),
        coefficients=coeff,
        obstacle_names=names,
        planned_paths_m=planned,
        predicted_target_m=predicted,
    )
    events = (
        Event(POPUP_APPEAR_S, EventKind.POPUP_APPEARS, f"{POPUP} appears"),
        Event(POPUP_DISAPPEAR_S, EventKind.POPUP_DISAPPEARS, f"{POPUP} disappears"),
        Event(12.0, EventKind.SATURATION, "bank limit reached"),
        Event(float(t[-1]), EventKind.TERMINATION, "completed"),
    )
    return RunResult(
        scenario,
        "point-mass",
        seed,
        Termination.COMPLETED,
        "",
        _metrics(duration_s),
        (),
        veh,
        plan,
        tuple(tracks),
        events,
    )


def write(result: RunResult, path: Path, **kw) -> recording.RecordingStats:
    return recording.write_recording(
        result, path, standoff_radius_m=STANDOFF_RADIUS_M, standoff_height_m=STANDOFF_HEIGHT_M, **kw
    )


def read_chunks(path: Path) -> dict[str, list]:
    by_entity: dict[str, list] = {}
    for chunk in RrdReader(path).stream():
        by_entity.setdefault(chunk.entity_path, []).append(chunk)
    return by_entity


def temporal_rows(chunks) -> int:
    return sum(c.num_rows for c in chunks if not c.is_static)


def times_s(chunks) -> np.ndarray:
    out = []
    for c in chunks:
        if c.is_static:
            continue
        col = c.to_record_batch().column(recording.TIMELINE)
        out.append(col.cast(pa.int64()).to_numpy() * 1e-9)
    return np.sort(np.concatenate(out)) if out else np.zeros(0)


@pytest.fixture(scope="module")
def written(tmp_path_factory):
    result = make_result()
    path = tmp_path_factory.mktemp("rec") / "run.rrd"
    stats = write(result, path)
    return result, path, stats, read_chunks(path)


def scalar_values(chunks) -> tuple[np.ndarray, np.ndarray]:
    """(times_s, values) of a Scalars entity, sorted by time."""
    ts, vs = [], []
    for c in chunks:
        if c.is_static:
            continue
        rb = c.to_record_batch()
        ts.append(rb.column(recording.TIMELINE).cast(pa.int64()).to_numpy() * 1e-9)
        vs.append(np.asarray(rb.column("Scalars:scalars").to_pylist(), dtype=float)[:, 0])
    t, v = np.concatenate(ts), np.concatenate(vs)
    order = np.argsort(t)
    return t[order], v[order]


def expected_log_rows(n_ticks: int, vehicle_hz: int, log_rate_hz: float) -> int:
    # Uniform ticks, log rate dividing the tick rate: one row every vehicle_hz / log_rate_hz ticks.
    return math.ceil(n_ticks / (vehicle_hz / log_rate_hz))


VEHICLE_RATE_ENTITIES = (
    "/world/uav",
    "/world/target/true",
    "/world/obstacles/mover",
    "/plots/standoff_error_m",
    "/plots/height_error_m",
    "/plots/airspeed_mps",
    "/plots/bank_deg",
    "/plots/course_error_deg",
    "/plots/clearance_m/nearest",
    "/plots/clearance_m/sphere",
)
PLANNER_RATE_ENTITIES = (
    "/world/target/estimate",
    "/world/target/estimate/covariance",
    "/world/target/predicted",
    "/world/plan/path",
    "/world/plan/guidance",
    "/plots/planner_ms",
    "/plots/rho0/sphere",
    "/plots/sigma0/sphere",
    "/plots/theta_deg/sphere",
)


def test_entity_paths_are_all_present(written):
    result, _, stats, chunks = written
    expected = {
        "/world",
        "/world/uav/body",
        "/world/trace/uav",
        "/world/trace/target",
        "/events",
        *VEHICLE_RATE_ENTITIES,
        *PLANNER_RATE_ENTITIES,
    }
    for o in result.obstacles:
        expected |= {f"/world/obstacles/{o.name}", f"/world/obstacles/{o.name}/shape", f"/plots/clearance_m/{o.name}"}
    assert expected <= set(chunks), sorted(expected - set(chunks))
    # The stats count exactly what is in the file.
    assert {"/" + k for k in stats.rows_per_entity} == set(chunks)
    for entity, cs in chunks.items():
        assert stats.rows_per_entity[entity[1:]] == sum(c.num_rows for c in cs), entity


def test_vehicle_rate_rows_match_ticks_at_log_rate(written):
    result, _, _, chunks = written
    n = result.vehicle.time_s.size
    want = expected_log_rows(n, VEHICLE_HZ, 20.0)
    assert want == 400
    for entity in VEHICLE_RATE_ENTITIES:
        assert temporal_rows(chunks[entity]) == want, entity
        t = times_s(chunks[entity])
        np.testing.assert_allclose(np.diff(t), 1.0 / 20.0, atol=TIME_TOL_S, err_msg=entity)


def test_planner_rate_rows_are_one_per_cycle(written):
    result, _, _, chunks = written
    m = result.planner.time_s.size
    for entity in PLANNER_RATE_ENTITIES:
        assert temporal_rows(chunks[entity]) == m, entity
        np.testing.assert_allclose(times_s(chunks[entity]), result.planner.time_s, atol=TIME_TOL_S, err_msg=entity)


def test_other_log_rate_and_decimation_indices():
    t = np.arange(1000) / 120.0
    idx = recording.decimation_indices(t, 7.0)
    # Independent reference: first tick of each 1/7 s bin, by a loop.
    ref, last_bin = [], -1
    for i, ti in enumerate(t):
        b = int(math.floor(ti * 7.0 + 1e-9))
        if b != last_bin:
            ref.append(i)
            last_bin = b
    assert idx.tolist() == ref
    assert recording.decimation_indices(t, 1000.0).tolist() == list(range(1000))
    with pytest.raises(ValueError):
        recording.decimation_indices(t, 0.0)


def test_static_obstacles_are_static_and_the_mover_moves(written):
    result, _, _, chunks = written
    for name, _ in OBSTACLES:
        for entity in (f"/world/obstacles/{name}", f"/world/obstacles/{name}/shape"):
            assert all(c.is_static for c in chunks[entity]), entity
    mover = chunks[f"/world/obstacles/{MOVING}"]
    assert not any(c.is_static for c in mover)
    tr = np.concatenate(
        [np.asarray(c.to_record_batch().column("Transform3D:translation").to_pylist())[:, 0] for c in mover]
    )
    anchor = next(o for o in result.obstacles if o.name == MOVING).anchor_m
    idx = recording.decimation_indices(result.vehicle.time_s, 20.0)
    np.testing.assert_allclose(tr, anchor[idx], atol=1e-4)  # float32 translation in the file


def test_popup_appears_at_its_time_and_is_cleared(written):
    result, _, _, chunks = written
    shape = chunks[f"/world/obstacles/{POPUP}/shape"]
    assert not any(c.is_static for c in shape)
    rows = []
    for c in shape:
        rb = c.to_record_batch()
        t = rb.column(recording.TIMELINE).cast(pa.int64()).to_numpy() * 1e-9
        for i, ti in enumerate(t):
            rows.append(
                (
                    ti,
                    "Cylinders3D:radii" in rb.schema.names and rb.column("Cylinders3D:radii")[i].is_valid,
                    "Clear:is_recursive" in rb.schema.names,
                )
            )
    rows.sort()
    present_t = result.vehicle.time_s[next(o for o in result.obstacles if o.name == POPUP).present]
    assert len(rows) == 2
    (t_on, drawn, _), (t_off, _, cleared) = rows
    assert drawn and cleared
    assert abs(t_on - present_t[0]) < TIME_TOL_S
    assert abs(t_on - POPUP_APPEAR_S) < TIME_TOL_S
    assert abs(t_off - POPUP_DISAPPEAR_S) < TIME_TOL_S


def test_blueprint_is_present_with_3d_view_and_plots(written):
    _, path, _, _ = written
    reader = RrdReader(path)
    assert len(reader.recordings()) == 1
    assert len(reader.blueprints()) == 1  # save(default_blueprint=...) only, no second store
    kinds = []
    for c in reader.stream(store=reader.blueprints()[0]):
        rb = c.to_record_batch()
        if "ViewBlueprint:class_identifier" in rb.schema.names:
            kinds += [v[0] for v in rb.column("ViewBlueprint:class_identifier").to_pylist()]
    assert "3D" in kinds and "TextLog" in kinds and kinds.count("TimeSeries") >= 5


def test_no_log_time_or_tick_timelines(written):
    _, _, _, chunks = written
    names = {n for cs in chunks.values() for c in cs for n in c.timeline_names}
    assert names == {recording.TIMELINE}


def test_series_values_follow_their_definitions(written):
    result, _, _, chunks = written
    # The synthetic UAV flies exactly on the standoff circle, STANDOFF_HEIGHT_M above the target.
    for entity in ("/plots/standoff_error_m", "/plots/height_error_m"):
        _, v = scalar_values(chunks[entity])
        assert np.max(np.abs(v)) < 1e-6, entity
    # Course command = course + 0.05 rad at each cycle, held for 1/PLANNER_HZ s while the course
    # turns at ω = 0.25 rad/s: the error (cmd − course) lies in [0.05 − ω/PLANNER_HZ, 0.05].
    _, v = scalar_values(chunks["/plots/course_error_deg"])
    omega = 25.0 / STANDOFF_RADIUS_M
    assert np.all(v <= math.degrees(0.05) + 1e-6)
    assert np.all(v >= math.degrees(0.05 - omega / PLANNER_HZ) - 1e-6)
    _, bank = scalar_values(chunks["/plots/bank_deg"])
    np.testing.assert_allclose(bank, 25.0, atol=1e-9)


def test_clearance_keeps_the_worst_case_of_each_bin(written):
    result, _, _, chunks = written
    clear = np.vstack([o.clearance_m for o in result.obstacles])
    true_min = np.nanmin(clear)
    _, v = scalar_values(chunks["/plots/clearance_m/nearest"])
    assert v.min() == pytest.approx(true_min, abs=1e-9)
    _, popup = scalar_values(chunks[f"/plots/clearance_m/{POPUP}"])
    assert popup.size == expected_log_rows(int((POPUP_DISAPPEAR_S - POPUP_APPEAR_S) * VEHICLE_HZ), VEHICLE_HZ, 20.0)


def test_events_are_text_log_rows(written):
    result, _, _, chunks = written
    rb = chunks["/events"][0].to_record_batch()
    texts = [v[0] for v in rb.column("TextLog:text").to_pylist()]
    levels = [v[0] for v in rb.column("TextLog:level").to_pylist()]
    assert len(texts) == len(result.events)
    assert texts[0].startswith("[popup-appears]") and "WARN" in levels


def test_same_input_gives_chunk_identical_recording(tmp_path):
    result = make_result(duration_s=3.0)
    a, b = tmp_path / "a.rrd", tmp_path / "b.rrd"
    write(result, a)
    write(result, b)

    def content(path):
        out = []
        for c in RrdReader(path).stream():
            rb = c.to_record_batch()
            # Row ids and chunk ids are fresh TUIDs on every write: compare everything else.
            rb = rb.drop_columns([rb.schema.names[0]]).replace_schema_metadata(None)
            cols = {
                n: (col.cast(pa.int64()) if pa.types.is_duration(col.type) else col).to_pylist()
                for n, col in zip(rb.schema.names, rb.columns)
            }
            out.append((c.entity_path, c.is_static, cols))
        return sorted(out, key=lambda x: (x[0], x[1], repr(x[2])))

    assert content(a) == content(b)
    ra, rb_ = RrdReader(a).recordings()[0], RrdReader(b).recordings()[0]
    assert ra.recording_id == rb_.recording_id == recording.recording_id_for(result)


def test_recording_id_depends_on_scenario_model_and_seed():
    a = make_result(duration_s=0.5)
    b = make_result(duration_s=0.5, seed=8)
    c = make_result(duration_s=0.5, scenario="other")
    ids = {recording.recording_id_for(r) for r in (a, b, c)}
    assert len(ids) == 3
    assert recording.recording_id_for(a) == recording.recording_id_for(make_result(duration_s=1.0))


# ---------------------------------------------------------------------------------------------
# Geometry helpers
# ---------------------------------------------------------------------------------------------


def test_attitude_quaternions_follow_enu_flu_conventions():
    from scipy.spatial.transform import Rotation

    def body_axes(roll, pitch, yaw):
        q = recording.attitude_quaternions_xyzw(np.array([[roll, pitch, yaw]]))
        return Rotation.from_quat(q[0]).as_matrix()  # columns: body x (nose), y (left), z (up) in ENU

    r = body_axes(0.0, 0.0, math.pi / 2.0)
    np.testing.assert_allclose(r[:, 0], [0, 1, 0], atol=1e-12)  # yaw 90° ENU: nose north
    r = body_axes(0.0, 0.3, 0.0)
    assert r[2, 0] == pytest.approx(math.sin(0.3))  # positive pitch: nose up
    r = body_axes(0.4, 0.0, 0.0)
    assert -r[2, 1] == pytest.approx(-math.sin(0.4))  # positive roll: right wing (−y) down


def test_covariance_ellipsoid_reproduces_the_covariance():
    rng = np.random.default_rng(0)
    a = rng.normal(size=(50, 3, 3))
    cov = a @ np.swapaxes(a, 1, 2) + 0.1 * np.eye(3)
    half, quat = recording.covariance_ellipsoids(cov, sigma=2.0)
    from scipy.spatial.transform import Rotation

    r = Rotation.from_quat(quat).as_matrix()
    back = r @ (np.eye(3) * (half[:, None, :] / 2.0) ** 2) @ np.swapaxes(r, 1, 2)
    np.testing.assert_allclose(back, cov, rtol=1e-9, atol=1e-9)


@pytest.mark.parametrize("exponents", [(1.0, 1.0, 1.0), (2.0, 2.0, 1.0), (3.0, 1.0, 2.0)])
def test_superellipsoid_points_lie_on_the_surface(exponents):
    axes = (25.0, 20.0, 30.0)
    rng = np.random.default_rng(1)
    d = rng.normal(size=(200, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    p = superellipsoid_radial_points(axes, exponents, d)
    gamma = np.sum((np.abs(p) / axes) ** (2.0 * np.asarray(exponents)), axis=1)
    np.testing.assert_allclose(gamma, 1.0, atol=SURFACE_TOL)
    np.testing.assert_allclose(p / np.linalg.norm(p, axis=1, keepdims=True), d, atol=1e-12)  # radial
    # the recording's wireframe is drawn with the same routine
    geometry = ObstacleGeometry(Shape.SUPERELLIPSOID, (0.0, 0.0, 0.0), semi_axes_m=axes, exponents=exponents)
    strips = np.vstack(recording.superellipsoid_strips(geometry))
    gamma = np.sum((np.abs(strips) / axes) ** (2.0 * np.asarray(exponents)), axis=1)
    np.testing.assert_allclose(gamma, 1.0, atol=SURFACE_TOL)


@pytest.mark.parametrize("name,geometry", OBSTACLES)
def test_every_shape_has_a_drawing(name, geometry):
    import rerun as rr

    arch = recording.obstacle_archetype(geometry, (1, 2, 3))
    kind = {
        Shape.SPHERE: rr.Ellipsoids3D,
        Shape.ELLIPSOID: rr.Ellipsoids3D,
        Shape.CYLINDER: rr.Cylinders3D,
        Shape.CONE: rr.LineStrips3D,
        Shape.BOX: rr.Boxes3D,
        Shape.SUPERELLIPSOID: rr.LineStrips3D,
    }[geometry.shape]
    assert isinstance(arch, kind)


# ---------------------------------------------------------------------------------------------
# view / CLI
# ---------------------------------------------------------------------------------------------


def test_view_missing_file_returns_2(tmp_path, capsys):
    assert view.view(tmp_path / "nope.rrd") == 2
    assert "no recording" in capsys.readouterr().err
    assert view.view(tmp_path) == 2  # a directory without run.rrd
    assert "run.rrd" in capsys.readouterr().err


def test_view_without_display_prints_how_to_view(written, monkeypatch, capsys):
    _, path, _, _ = written
    monkeypatch.setattr(view.sys, "platform", "linux")
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    called = []
    monkeypatch.setattr(view.subprocess, "call", lambda *a, **k: called.append(a) or 0)
    assert view.view(path.parent) == 0  # run directory → its run.rrd
    out = capsys.readouterr().out
    assert f"rerun {path}" in out
    assert not called


def test_view_with_display_launches_the_viewer_on_run_rrd(written, monkeypatch):
    _, path, _, _ = written
    monkeypatch.setenv("DISPLAY", ":0")
    called = []
    monkeypatch.setattr(view.subprocess, "call", lambda args: called.append(args) or 0)
    assert view.view(path.parent) == 0
    assert called and called[0][-1] == str(path)


def test_register_cli_adds_view_subcommand(tmp_path):
    parser = argparse.ArgumentParser()
    view.register_cli(parser.add_subparsers(dest="command"))
    args = parser.parse_args(["view", str(tmp_path / "missing.rrd")])
    assert args.target == tmp_path / "missing.rrd"
    assert args.func(args) == 2


def test_planned_paths_round_trip(written):
    result, _, _, chunks = written
    rows = []
    for c in chunks["/world/plan/path"]:
        if c.is_static:
            continue
        rb = c.to_record_batch()
        rows += rb.column("LineStrips3D:strips").to_pylist()
    assert len(rows) == len(result.planner.planned_paths_m)
    assert rows[0] == []  # the empty first plan is an empty row, not a degenerate strip
    for k in (1, len(rows) // 2, len(rows) - 1):
        np.testing.assert_allclose(np.asarray(rows[k][0]), result.planner.planned_paths_m[k], rtol=1e-6)  # float32


def test_run_that_ends_before_the_first_planning_cycle(tmp_path):
    # 6 ticks at 120 Hz (0.05 s) and no planner row: a run that diverged at once still records.
    result = make_result(duration_s=0.05)
    assert result.planner.time_s.size == 0
    chunks = read_chunks(write(result, tmp_path / "run.rrd").path)
    assert temporal_rows(chunks["/world/uav"]) == 1
    assert not any(e in chunks for e in PLANNER_RATE_ENTITIES)
    assert "/plots/course_error_deg" not in chunks  # no command yet, so no error to plot


def test_a_real_run_records_every_entity_at_its_rate(tmp_path):
    """The loop's own RunResult (not a fabricated one): a 20 s point-mass run with a pop-up and a
    moving obstacle records the vehicle at the log rate and the planner once per cycle."""
    from flowtrack.sim.run.loop import run_scenario
    from flowtrack.sim.scenario.loader import load_scenario

    scenario = load_scenario(
        ROOT_SCENARIOS / "popup-road.toml",
        model="point-mass",
        overrides={"duration_s": 20.0, "obstacles[0].appear_s": 10.0},
    )
    result = run_scenario(scenario)
    path = tmp_path / "run.rrd"
    recording.write_recording(result, path, standoff_radius_m=150.0, standoff_height_m=100.0)
    chunks = read_chunks(path)
    ticks = result.vehicle.time_s.size
    assert ticks == 20 * 120 + 1
    for entity in (
        "/world/uav",
        "/world/target/true",
        "/plots/standoff_error_m",
        "/plots/height_error_m",
        "/plots/airspeed_mps",
        "/plots/bank_deg",
        "/plots/course_error_deg",
    ):
        assert temporal_rows(chunks[entity]) == expected_log_rows(ticks, 120.0, 20.0), entity
    # Clearance exists only while the pop-up does: from 10 s to 20 s.
    assert temporal_rows(chunks["/plots/clearance_m/sam-site"]) in (201, 202)
    for entity in (
        "/world/target/estimate",
        "/world/target/estimate/covariance",
        "/world/target/predicted",
        "/world/plan/guidance",
        "/plots/planner_ms",
    ):
        assert temporal_rows(chunks[entity]) == result.planner.time_s.size == 20 * 10 + 1, entity
    shape = times_s(chunks["/world/obstacles/sam-site/shape"])
    assert shape.min() == pytest.approx(10.0, abs=1.0 / 120.0)


def test_turn_guard_escapes_are_plotted_and_logged(tmp_path):
    """turn-guard-tower (its guard escapes): plots/turn_guard holds the guard's decision once
    per planning cycle, and each escape start is a warning in the event log."""
    from flowtrack.sim.run.loop import run_scenario
    from flowtrack.sim.scenario.loader import load_scenario

    result = run_scenario(load_scenario(ROOT_SCENARIOS / "turn-guard-tower.toml", overrides={"duration_s": 60.0}))
    path = tmp_path / "run.rrd"
    recording.write_recording(result, path, standoff_radius_m=150.0, standoff_height_m=100.0, safety_margin_m=10.0)
    chunks = read_chunks(path)
    _, v = scalar_values(chunks["/plots/turn_guard"])
    np.testing.assert_array_equal(v, result.planner.escape_turn.astype(float))
    assert set(np.unique(v)) <= {-1.0, 0.0, 1.0} and np.any(v != 0.0)
    # The guard's look-ahead margins, where an obstacle was in reach (finite), and its graze line.
    for entity, margins in (("flow", result.planner.guard_flow_margin_m), ("chosen", result.planner.guard_margin_m)):
        t, m = scalar_values(chunks[f"/plots/guard_margin_m/{entity}"])
        finite = np.isfinite(margins)
        assert 0 < finite.sum() < margins.size
        np.testing.assert_allclose(t, result.planner.time_s[finite], atol=TIME_TOL_S)
        np.testing.assert_array_equal(m, margins[finite])
    _, graze = scalar_values(chunks["/plots/guard_margin_m/bounds/graze"])
    np.testing.assert_array_equal(graze, [-2.5, -2.5])
    rb = chunks["/events"][0].to_record_batch()
    texts = [t[0] for t in rb.column("TextLog:text").to_pylist()]
    levels = [lv[0] for lv in rb.column("TextLog:level").to_pylist()]
    guard = [(t, lv) for t, lv in zip(texts, levels) if t.startswith("[turn-guard]")]
    merged = [m for m in recording_layout.merge_events(result.events) if m.kind is EventKind.TURN_GUARD]
    assert len(guard) == len(merged) >= 1
    assert sum(m.count for m in merged) == sum(e.kind is EventKind.TURN_GUARD for e in result.events)
    assert all(lv == "WARN" for _, lv in guard)
    assert {"Turn guard", "Guard margin (m)"} <= {name for _, name, _, _ in blueprint_views(path)}


# --------------------------------------------------------------------------------------------
# Readability: covariance placement, colours, bound lines, growing traces, events, no empty views
# --------------------------------------------------------------------------------------------


def blueprint_views(path: Path) -> list[tuple[str, str, str, list[str]]]:
    """(kind, name, origin, content queries) of every view in the recording's blueprint."""
    reader = RrdReader(path)
    info: dict[str, dict] = {}
    for c in reader.stream(store=reader.blueprints()[0]):
        parts = c.entity_path.strip("/").split("/")
        if parts[0] != "view":
            continue
        rb = c.to_record_batch()
        entry = info.setdefault(parts[1], {"queries": []})
        if "ViewBlueprint:class_identifier" in rb.schema.names:
            entry["kind"] = rb.column("ViewBlueprint:class_identifier").to_pylist()[-1][0]
            entry["name"] = rb.column("ViewBlueprint:display_name").to_pylist()[-1][0]
            entry["origin"] = rb.column("ViewBlueprint:space_origin").to_pylist()[-1][0]
        if "ViewContents:query" in rb.schema.names:
            entry["queries"] += rb.column("ViewContents:query").to_pylist()[-1]
    return [(v["kind"], v["name"], v["origin"], v["queries"]) for v in info.values()]


def column_rows(chunks, column: str) -> tuple[np.ndarray, list]:
    """(times_s, rows) of one component column of a temporal entity, sorted by time."""
    ts, rows = [], []
    for c in chunks:
        if c.is_static:
            continue
        rb = c.to_record_batch()
        ts += list(rb.column(recording.TIMELINE).cast(pa.int64()).to_numpy() * 1e-9)
        rows += rb.column(column).to_pylist()
    order = np.argsort(ts)
    return np.asarray(ts)[order], [rows[i] for i in order]


def test_covariance_ellipsoid_is_centred_on_the_estimate(written):
    result, _, _, chunks = written
    t_est, est = column_rows(chunks["/world/target/estimate"], "Points3D:positions")
    t_cov, centres = column_rows(chunks["/world/target/estimate/covariance"], "Ellipsoids3D:centers")
    np.testing.assert_allclose(t_cov, t_est, atol=TIME_TOL_S)
    m = len(t_est)
    for k in (0, m // 3, m // 2, m - 1):
        np.testing.assert_allclose(centres[k][0], est[k][0], rtol=0, atol=1e-9)
        np.testing.assert_allclose(centres[k][0], result.planner.target_estimate_m[k], atol=1e-4)  # float32
    # The synthetic target moves 2 m/s east: by the end the estimate is far from the origin,
    # so a centre left at the origin would fail here.
    assert np.linalg.norm(centres[-1][0]) > 30.0


def _color_rgba(packed: int) -> tuple[int, int, int, int]:
    return (packed >> 24) & 0xFF, (packed >> 16) & 0xFF, (packed >> 8) & 0xFF, packed & 0xFF


@pytest.fixture(scope="module")
def written_with_bounds(tmp_path_factory):
    result = make_result()
    path = tmp_path_factory.mktemp("rec") / "run.rrd"
    expect = Expectations(min_clearance_m=15.0, settle_s=5.0, standoff_error_rms_m=30.0, height_error_rms_m=8.0)
    write(result, path, safety_margin_m=10.0, expect=expect)
    return result, path, expect, read_chunks(path)


def test_every_series_has_a_visible_colour(written_with_bounds):
    _, _, _, chunks = written_with_bounds
    plots = [e for e in chunks if e.startswith("/plots/")]
    assert len(plots) > 20
    for entity in plots:
        static = [c for c in chunks[entity] if c.is_static]
        assert static, entity
        rb = static[0].to_record_batch()
        assert "SeriesLines:colors" in rb.schema.names, entity
        rgba = _color_rgba(rb.column("SeriesLines:colors").to_pylist()[0][0])
        # On the viewer's dark theme a colour darker than this cannot be told from the background.
        assert recording_layout.luminance(rgba) > 0.15, (entity, rgba)
        assert rgba[3] == 255, entity


def test_luminance_orders_black_grey_white():
    assert recording_layout.luminance((0, 0, 0)) == 0.0
    assert recording_layout.luminance((255, 255, 255)) == pytest.approx(1.0)
    assert 0.0 < recording_layout.luminance((40, 40, 40)) < 0.05


def test_bound_lines_sit_at_the_margin_and_the_expect_bounds(written_with_bounds):
    result, _, expect, chunks = written_with_bounds
    t_end = result.vehicle.time_s[recording.decimation_indices(result.vehicle.time_s, 20.0)][-1]
    cases = {
        "/plots/clearance_m/bounds/safety_margin": (10.0, 0.0),
        "/plots/clearance_m/bounds/expect_min": (15.0, 0.0),
        "/plots/standoff_error_m/bounds/rms_hi": (30.0, expect.settle_s),
        "/plots/standoff_error_m/bounds/rms_lo": (-30.0, expect.settle_s),
        "/plots/height_error_m/bounds/rms_hi": (8.0, expect.settle_s),
        "/plots/height_error_m/bounds/rms_lo": (-8.0, expect.settle_s),
    }
    for entity, (value, start) in cases.items():
        t, v = scalar_values(chunks[entity])
        np.testing.assert_allclose(v, value, err_msg=entity)
        np.testing.assert_allclose(t, [start, t_end], atol=TIME_TOL_S, err_msg=entity)
    # No bound that the scenario did not set.
    assert "/plots/standoff_error_m/bounds/max_hi" not in chunks


def test_without_bounds_no_bound_lines(written):
    _, _, _, chunks = written
    assert not [e for e in chunks if "/bounds/" in e]


def test_flown_trace_grows_one_segment_per_log_tick(written):
    result, path, _, chunks = written
    idx = recording.decimation_indices(result.vehicle.time_s, 20.0)
    p = result.vehicle.uav_position_m[idx]
    t, rows = column_rows(chunks["/world/trace/uav/flown"], "LineStrips3D:strips")
    np.testing.assert_allclose(t, result.vehicle.time_s[idx], atol=TIME_TOL_S)
    assert rows[0] == []
    for k in (1, len(rows) // 2, len(rows) - 1):
        np.testing.assert_allclose(np.asarray(rows[k][0]), p[k - 1 : k + 1], rtol=1e-6)
    # The full path stays as a static layer, and the blueprint shows every flown segment up to
    # the cursor (a visible time range override on the flown entity in the 3-D views).
    assert all(c.is_static for c in chunks["/world/trace/uav"])
    reader = RrdReader(path)
    overrides = [
        c.entity_path
        for c in reader.stream(store=reader.blueprints()[0])
        if "VisibleTimeRanges:ranges" in c.to_record_batch().schema.names
    ]
    assert any(o.endswith("/overrides/world/trace/uav/flown/visualizers") for o in overrides)


def test_follow_frame_is_the_uav_position_without_rotation(written):
    result, _, _, chunks = written
    idx = recording.decimation_indices(result.vehicle.time_s, 20.0)
    _, tr = column_rows(chunks["/world/follow"], "Transform3D:translation")
    np.testing.assert_allclose(np.asarray(tr)[:, 0], result.vehicle.uav_position_m[idx], atol=1e-4)
    rb = next(c for c in chunks["/world/follow"] if not c.is_static).to_record_batch()
    assert "Transform3D:quaternion" not in rb.schema.names


def test_merge_events_turns_a_lasting_saturation_into_one_event():
    per_cycle = [Event(10.0 + 0.1 * k, EventKind.SATURATION, "limit saturated: turn") for k in range(30)]
    later = [Event(30.0, EventKind.SATURATION, "limit saturated: turn")]
    other = [
        Event(11.0, EventKind.POPUP_APPEARS, "sam appears"),
        Event(12.0, EventKind.SATURATION, "limit saturated: throttle"),
    ]
    ends = [Event(40.0, EventKind.TERMINATION, "stall"), Event(40.0, EventKind.TERMINATION, "stall")]
    merged = recording_layout.merge_events(list(reversed(per_cycle + later + other + ends)))
    turn = [m for m in merged if m.message == "limit saturated: turn"]
    assert [(m.time_s, m.count) for m in turn] == [(10.0, 30), (30.0, 1)]
    assert turn[0].duration_s == pytest.approx(2.9)
    assert turn[1].duration_s == 0.0
    assert "30× over 2.9 s" in turn[0].text() and turn[1].text() == "[saturation] limit saturated: turn"
    # Other kinds and other limits stay separate; terminations are never merged.
    assert sum(m.kind is EventKind.SATURATION for m in merged) == 3
    assert sum(m.kind is EventKind.TERMINATION for m in merged) == 2
    assert [m.time_s for m in merged] == sorted(m.time_s for m in merged)
    with pytest.raises(ValueError):
        recording_layout.merge_events(per_cycle, gap_s=-1.0)


def test_recorded_events_are_merged_with_their_duration(tmp_path):
    base = make_result(duration_s=5.0)
    sat = tuple(Event(1.0 + 0.1 * k, EventKind.SATURATION, "limit saturated: turn") for k in range(20))
    result = RunResult(
        base.scenario_name,
        base.model,
        base.seed,
        base.termination,
        "",
        base.metrics,
        (),
        base.vehicle,
        base.planner,
        base.obstacles,
        sat,
    )
    chunks = read_chunks(write(result, tmp_path / "run.rrd").path)
    t, texts = column_rows(chunks["/events"], "TextLog:text")
    assert len(texts) == 1 and t[0] == pytest.approx(1.0)
    assert texts[0][0] == "[saturation] limit saturated: turn (20× over 1.9 s)"


def test_no_view_is_empty_and_the_idle_turn_guard_has_no_tab(written):
    result, path, _, chunks = written
    assert result.planner.escape_turn is None  # the guard never acted in this run
    views = blueprint_views(path)
    names = {name for _, name, _, _ in views}
    assert "Turn guard" not in names
    assert {
        "Follow UAV",
        "Whole run",
        "Standoff error (m)",
        "Height error (m)",
        "Clearance (m)",
        "Airspeed (m/s)",
        "Bank (°)",
        "Course error (°)",
        "Events",
    } <= names
    for kind, name, origin, queries in views:
        assert queries, name
        for q in queries:
            prefix = "/" + q.replace("$origin", origin.strip("/")).strip("/").removesuffix("/**")
            assert any(e == prefix or e.startswith(prefix + "/") for e in chunks), (name, q)


def test_a_run_without_obstacles_has_no_clearance_or_ifds_views(tmp_path):
    base = make_result(duration_s=3.0)
    plan = base.planner
    bare = PlannerHistory(
        **{
            **{f: getattr(plan, f) for f in plan.__slots__},
            "coefficients": np.zeros((plan.time_s.size, 0, 3)),
            "obstacle_names": (),
        }
    )
    result = RunResult(
        base.scenario_name,
        base.model,
        base.seed,
        base.termination,
        "",
        base.metrics,
        (),
        base.vehicle,
        bare,
        (),
        base.events,
    )
    path = write(result, tmp_path / "run.rrd").path
    names = {name for _, name, _, _ in blueprint_views(path)}
    assert "Clearance (m)" not in names and not any(n.startswith("IFDS") for n in names)
    assert "Standoff error (m)" in names
