"""Tests of the turn-feasibility guard (planner/avoidance/guard.py) and its use by the planner."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from conftest import flown_velocity

from flowtrack.planner.avoidance.guard import GRAZE_FRACTION, TurnGuard
from flowtrack.planner.avoidance.guard_kernel import (
    FLUID_SINK,
    GuardCycle,
    guard_choose,
    guard_scratch,
    rollout_margin,
)
from flowtrack.planner.avoidance.obstacles import gamma, obstacle_set
from flowtrack.planner.avoidance.surrogate import pack, surrogate_from_geometry
from flowtrack.planner.config import PlannerConfig
from flowtrack.planner.lgvf_ifds import ESCAPE_LEAD_RAD, LgvfIfdsPlanner
from flowtrack.planner.types import (
    Fix,
    Fluid,
    KnownObstacle,
    LgvfParams,
    ObstacleGeometry,
    Shape,
    UavLimits,
    UavState,
)
from flowtrack.sim.run.loop import run_scenario
from flowtrack.sim.run.results import EventKind
from flowtrack.sim.scenario.loader import load_scenario
from flowtrack.sim.world.clearance import signed_distance

TOWER = Path(__file__).resolve().parents[2] / "scenarios" / "turn-guard-tower.toml"

LIMITS = UavLimits(20.0, math.radians(30.0), math.radians(15.0), math.radians(15.0), -1e9, 1e9)
COEFFS = (2.0, 2.0, 0.0)
DT = 0.05

# Field 79 of the seeded Monte Carlo in tests/planner/test_ifds.py (seed 2015), where the flow alone
# cuts into the wall (box) and through its 10 m margin: the wall lies behind a corner of the
# flow bent by the two ellipsoids, and the 30°-bank point mass overruns the bend.
FIELD_79 = (
    ObstacleGeometry(
        Shape.ELLIPSOID, (1017.4107, -78.0527, 27.5300), semi_axes_m=(49.7385, 38.7030, 67.5530), yaw_rad=1.6208050
    ),
    ObstacleGeometry(
        Shape.ELLIPSOID, (913.1324, -48.0884, 26.4434), semi_axes_m=(32.2800, 28.7234, 42.8898), yaw_rad=0.0052867
    ),
    ObstacleGeometry(Shape.BOX, (721.7753, -108.7154, 0.0), size_m=(25.2005, 119.1848, 153.7135), yaw_rad=3.0506435),
    ObstacleGeometry(Shape.CYLINDER, (274.1673, 149.0549, 0.0), radius_m=66.4011, height_m=114.3713),
    ObstacleGeometry(Shape.SPHERE, (1156.2567, -56.8779, 17.8045), radius_m=24.3835),
)
START_79 = np.array([532.0081, -104.5631, 98.7164])
COURSE_79, CLIMB_79 = 0.0033736, -0.0107799
GOAL_79 = np.array([1500.0, -32.8120, 83.0558])


def _field(geoms):
    pk = pack([surrogate_from_geometry(g, 10.0) for g in geoms])
    K = pk.size
    return pk, np.tile(np.array(COEFFS), (K, 1)), np.ones(K, np.bool_)


def _choose(pk, C, A, p, course, climb, goal, prev=0, guard=None):
    """guard_choose with no graze tolerance unless ``guard`` has one (the decision rule is what
    these tests look at; the tolerance is measured by the Monte Carlo of tests/planner/test_ifds.py)."""
    g = guard or TurnGuard(LIMITS)
    tpos = np.asarray(goal, float)[None, :]
    obs = obstacle_set(pk.centers, pk.axes, pk.exps, pk.yaw, pk.velocities, active=A)
    cycle = GuardCycle.of(p, course, climb, prev, g.n_steps, FLUID_SINK, g.tolerance_m)
    return guard_choose(
        cycle, tpos, tpos, g.step_limits, LgvfParams(0.0, 0.0, 1.0, 0.0, 1.0), obs, guard_scratch(C), g.escape_steps
    )


def _fly(pk, C, A, geoms, guard: bool, n=900, margin_m=0.0):
    """Point mass (30° bank, ±15° climb) following ū towards GOAL_79, the guard (graze
    tolerance from ``margin_m``) deciding every 0.2 s; returns the path."""
    tg = TurnGuard(LIMITS, margin_m)
    w = LIMITS.max_turn_rate_rad_s
    p, psi, gam, sign = START_79.copy(), COURSE_79, CLIMB_79, 0
    path = []
    for k in range(n):
        path.append(p.copy())
        if guard and k % 4 == 0:
            sign = tg.check(
                p, psi, gam, Fluid.SINK, GOAL_79[None, :], GOAL_79[None, :], (0.0, 0.0, 1.0, 0.0, 1.0, 0), pk, C, A
            ).turn
        d = GOAL_79 - p
        u = 20.0 * d / np.linalg.norm(d)
        ub = flown_velocity(p, u, GOAL_79, pk.centers, pk.axes, pk.exps, pk.yaw, pk.velocities, C, A)
        dpsi = (math.atan2(ub[1], ub[0]) - psi + math.pi) % (2 * math.pi) - math.pi
        if sign:
            dpsi = sign * w * DT
        psi += max(-w * DT, min(w * DT, dpsi))
        gam = max(-LIMITS.max_dive_rad, min(LIMITS.max_climb_rad, math.atan2(ub[2], math.hypot(ub[0], ub[1]))))
        p = p + 20.0 * DT * np.array([math.cos(gam) * math.cos(psi), math.cos(gam) * math.sin(psi), math.sin(gam)])
    return np.array(path)


def test_horizon_and_escapes_scale_with_the_turn_rate():
    g = TurnGuard(LIMITS)
    t90 = 0.5 * math.pi / LIMITS.max_turn_rate_rad_s  # 5.55 s at 20 m/s, 30° bank
    assert g.n_steps * g.dt == pytest.approx(1.5 * t90, abs=g.dt)
    np.testing.assert_allclose(g.escape_steps * g.dt, np.array([0.2, 0.4, 0.6, 0.8, 1.1]) * t90, atol=g.dt)
    slow = TurnGuard(UavLimits(20.0, math.radians(15.0), 0.2, 0.2, 0.0, 1e3))
    assert slow.n_steps > g.n_steps  # a wider turn looks further ahead


def test_guard_escapes_where_the_flow_overruns_the_wall():
    pk, C, A = _field(FIELD_79)
    sign, steps, flow, chosen = _choose(pk, C, A, START_79, COURSE_79, CLIMB_79, GOAL_79)
    assert flow < 0.0  # following the flow at 30° bank enters a surrogate
    assert sign != 0 and steps > 0
    assert chosen > 0.0  # the escape it picked stays outside every surrogate

    alone = _fly(pk, C, A, FIELD_79, guard=False)
    guarded = _fly(pk, C, A, FIELD_79, guard=True)
    wall = FIELD_79[2]
    assert signed_distance(wall, alone).min() < 0.0  # collision without the guard
    clear = min(signed_distance(g, guarded).min() for g in FIELD_79)
    assert clear > 10.0 - 0.5  # keeps (nearly) the whole margin
    sur = [surrogate_from_geometry(g, 10.0) for g in FIELD_79]
    inside = [
        gamma(p, np.array(s.center_m), np.array(s.semi_axes_m), np.array(s.exponents), s.yaw_rad) < 1.0
        for p in guarded
        for s in sur
    ]
    assert not any(inside)
    # and it still gets past the field towards the goal
    assert guarded[-1, 0] > 1000.0
    # With the planner's graze tolerance (a quarter of the 10 m margin) it escapes later but
    # keeps at least the other three quarters.
    tolerant = _fly(pk, C, A, FIELD_79, guard=True, margin_m=10.0)
    assert min(signed_distance(g, tolerant).min() for g in FIELD_79) > 10.0 - 2.5
    assert tolerant[-1, 0] > 1000.0


def test_a_shallow_graze_is_tolerated():
    """The same state as the wall case: the flow's rollout grazes a surrogate by well under a
    quarter of a 10 m margin, so a guard with that margin does not escape yet (it does later,
    when the graze deepens: the guarded flight below it would otherwise fail)."""
    pk, C, A = _field(FIELD_79)
    sign, _, flow, _ = _choose(
        pk, C, A, START_79, COURSE_79, CLIMB_79, GOAL_79, guard=TurnGuard(LIMITS, safety_margin_m=10.0)
    )
    assert -2.5 < flow < 0.0 and sign == 0


def test_nothing_in_reach_needs_no_rollout():
    pk, C, A = _field([ObstacleGeometry(Shape.SPHERE, (3000.0, 0.0, 100.0), radius_m=50.0)])
    sign, steps, flow, chosen = _choose(pk, C, A, (0.0, 0.0, 100.0), 0.0, 0.0, (5000.0, 0, 100))
    assert (sign, steps) == (0, 0) and flow == math.inf and chosen == math.inf


def test_clear_flow_is_followed():
    # A sphere well off to the side, within reach: the rollout is flown and is clear.
    pk, C, A = _field([ObstacleGeometry(Shape.SPHERE, (120.0, 150.0, 100.0), radius_m=30.0)])
    sign, steps, flow, chosen = _choose(pk, C, A, (0.0, 0.0, 100.0), 0.0, 0.0, (2000.0, 0, 100))
    assert (sign, steps) == (0, 0)
    assert 0.0 < flow < math.inf and chosen == flow


def test_escape_side_keeps_the_previous_one_when_clear():
    # No deflection at all (ρ0 tiny, σ0 = 0): the flow runs into the sphere ahead and both
    # sides escape equally well; the previous side is kept.
    pk, _, A = _field([ObstacleGeometry(Shape.SPHERE, (200.0, 0.0, 100.0), radius_m=30.0)])
    C = np.array([[1e-3, 0.0, 0.0]])
    for prev in (1, -1):
        sign, steps, flow, chosen = _choose(pk, C, A, (0.0, 0.0, 100.0), 0.0, 0.0, (2000.0, 0.0, 100.0), prev=prev)
        assert flow < 0.0 < chosen
        assert sign == prev


def _planner(turn_guard: bool) -> LgvfIfdsPlanner:
    cfg = PlannerConfig.from_keys(
        standoff_radius_m=150.0,
        standoff_height_m=100.0,
        optimize=False,
        rho0=0.05,
        sigma0=0.0,
        turn_guard=turn_guard,
        fix_noise_m=1.0,
    )
    lim = UavLimits(20.0, math.radians(30.0), math.radians(15.0), math.radians(15.0), 20.0, 3000.0)
    tower = ObstacleGeometry(Shape.CYLINDER, (0.0, 0.0, 0.0), radius_m=40.0, height_m=300.0)
    p = LgvfIfdsPlanner(cfg, lim, [KnownObstacle("tower", tower)])
    for k in range(5):
        p.tracker.update(Fix(0.2 * k, (1000.0, 0.0, 0.0)))
    return p


@pytest.mark.parametrize("turn_guard", [True, False])
def test_planner_commands_the_escape_turn(turn_guard):
    """A weak flow (ρ0 = 0.05, σ0 = 0) heading for a tower 100 m ahead: with the guard the
    planner commands a full-rate turn, without it the flow's own course (≈ the LGVF's)."""
    p = _planner(turn_guard)
    uav = UavState(1.0, (-150.0, 5.0, 100.0), (20.0, 0.0, 0.0), 20.0, 0.0, 0.0)
    g = p.update(1.0, uav, None, {})
    rate = p.limits.max_turn_rate_rad_s
    if turn_guard:
        assert g.diagnostics.escape_turn in (1, -1)
        assert g.course_rate_rad_s == pytest.approx(g.diagnostics.escape_turn * rate)
        assert g.course_rad == pytest.approx(g.diagnostics.escape_turn * ESCAPE_LEAD_RAD)
    else:
        assert g.diagnostics.escape_turn == 0
        u = g.diagnostics.lgvf_velocity_mps  # the weak flow barely bends the LGVF
        assert abs(g.course_rate_rad_s) < 0.1 * rate
        assert g.course_rad == pytest.approx(math.atan2(u[1], u[0]), abs=0.05)


def test_turn_guard_tower_collides_without_the_guard_only():
    """End to end (point-mass through the sim loop): the weak flow alone hits the tower; with
    the guard the run is clear, its escape turns are in the planner history and the events."""
    on = run_scenario(load_scenario(TOWER))
    off = run_scenario(load_scenario(TOWER, {"planner.turn_guard": False}))
    assert off.metrics.collisions >= 1 and off.metrics.min_clearance_m < 0.0
    # the guard tolerates grazing the 10 m margin by up to a quarter of it
    assert on.metrics.collisions == 0 and on.metrics.min_clearance_m > 10.0 - 2.5
    assert np.any(on.planner.escape_turn != 0) and not np.any(off.planner.escape_turn != 0)
    starts = [e for e in on.events if e.kind is EventKind.TURN_GUARD]
    assert starts and "escape turn to the" in starts[0].message
    # The history keeps the guard's look-ahead margins (the recording's "Guard margin" plot): an
    # escape only where the flow's look-ahead fails the graze tolerance and the escape's is
    # better; following the flow, the margin flown is the flow's.  Without a guard: NaN.
    esc, flow, flown = on.planner.escape_turn, on.planner.guard_flow_margin_m, on.planner.guard_margin_m
    tolerance = GRAZE_FRACTION * 10.0
    assert np.all(flow[esc != 0] <= -tolerance) and np.all(flown[esc != 0] > flow[esc != 0])
    follow = (esc == 0) & np.isfinite(flow)
    assert follow.sum() > 100 and np.array_equal(flown[follow], flow[follow])
    assert np.any(flow[follow] < 0.0)  # a graze within the tolerance is followed, not escaped
    assert np.isinf(flow).any() and np.isnan(off.planner.guard_flow_margin_m).all()


def test_guard_counts_its_own_seconds_and_warm_up_does_not():
    pk, C, A = _field(FIELD_79)
    tg = TurnGuard(LIMITS, 10.0)
    tg.warm_up(pk, C)
    assert tg.seconds == 0.0
    for _ in range(3):
        tg.check(
            START_79,
            COURSE_79,
            CLIMB_79,
            Fluid.SINK,
            GOAL_79[None, :],
            GOAL_79[None, :],
            (0.0, 0.0, 1.0, 0.0, 1.0, 0),
            pk,
            C,
            A,
        )
    after_three = tg.seconds
    assert after_three > 0.0
    tg.check(
        START_79,
        COURSE_79,
        CLIMB_79,
        Fluid.SINK,
        GOAL_79[None, :],
        GOAL_79[None, :],
        (0.0, 0.0, 1.0, 0.0, 1.0, 0),
        pk,
        C,
        A,
    )
    assert tg.seconds > after_three


def test_flow_rollout_with_a_cut_keeps_every_decision():
    """rollout_margin(..., cut = −tolerance) (the guard's flow rollout) solves only where a
    point may be within the cut: it returns the exact minimum whenever that is at most the cut,
    and otherwise a lower bound of it above the cut, so the guard decides the same."""
    pk, C, A = _field(FIELD_79)
    g = TurnGuard(LIMITS, 10.0)
    obs = obstacle_set(pk.centers, pk.axes, pk.exps, pk.yaw, pk.velocities, active=A)
    tpos = GOAL_79[None, :]
    lg = LgvfParams(0.0, 0.0, 1.0, 0.0, 1.0)
    rng = np.random.default_rng(79)
    path = _fly(pk, C, A, FIELD_79, guard=False, n=600)
    cut = -g.tolerance_m
    below = above = 0
    for k in range(0, len(path), 3):
        p = path[k] + rng.normal(0.0, 15.0, 3)
        course = COURSE_79 + rng.normal(0.0, 0.6)
        s = guard_scratch(C)
        cycle = GuardCycle.of(p, course, 0.0, 0, g.n_steps, FLUID_SINK, g.tolerance_m)
        exact = rollout_margin(cycle, 0.0, 0, tpos, tpos, g.step_limits, lg, obs, s)
        lazy = rollout_margin(cycle, 0.0, 0, tpos, tpos, g.step_limits, lg, obs, s, cut)
        if exact <= cut:
            assert lazy == exact
            below += 1
        else:
            assert cut < lazy <= exact
            above += 1
    assert below >= 10 and above >= 10


@pytest.mark.parametrize("name, seconds, share", [("obstacle-field", 60.0, 0.9), ("moving-threat", 90.0, 0.2)])
def test_the_guard_decided_beside_the_optimisers_last_rollout_flies_the_same_flight(name, seconds, share, monkeypatch):
    """With two kernel threads the optimiser runs the guard's rollout beside its last rollout
    (flowtrack.planner.optimize.beside.evaluate_beside_guard); the planner takes that decision when
    the coefficients stand.  The flight is the one of the guard deciding on its own, bit for
    bit, and the beside decisions are the ones taken (forced on, so on any thread count)."""
    from flowtrack.planner.optimize import cores
    from flowtrack.planner.optimize.batched import BatchedKernel
    from flowtrack.sim.scenario.paths import SCENARIOS_DIR

    # The threads kept whatever the machine's load (flowtrack.planner.optimize.cores).
    monkeypatch.setattr(cores, "_MONITOR", cores.Pinned(True))
    sc = load_scenario(
        SCENARIOS_DIR / f"{name}.toml", model="point-mass", overrides={"planner.optimize": True, "duration_s": seconds}
    )
    flights, guards = {}, {}
    for beside in (True, False):
        monkeypatch.setattr(BatchedKernel, "runs_beside", property(lambda self, b=beside: b))
        r = run_scenario(sc, on_planner=lambda p, b=beside: guards.__setitem__(b, p.avoid.guard))
        flights[beside] = r
    on, off = flights[True], flights[False]
    assert np.array_equal(on.vehicle.uav_position_m, off.vehicle.uav_position_m)
    assert np.array_equal(on.planner.escape_turn, off.planner.escape_turn)
    assert np.array_equal(on.planner.coefficients, off.planner.coefficients, equal_nan=True)
    assert guards[False].beside == 0
    assert guards[True].decisions == guards[False].decisions > 100
    # Decisions are taken from beside in the cycles that optimise (not where nothing was
    # worth optimising, nor where the coefficients fell back to the defaults after it).
    assert guards[True].beside >= share * guards[True].decisions


@pytest.mark.parametrize("split", [True, False])
def test_the_beside_kernel_decides_an_escape_as_the_guard_alone(split, monkeypatch):
    """evaluate_beside_guard on a problem that escapes (FIELD_79): the guard's result and the
    rollout's costs are those of each kernel called alone.  With the other cores busy
    (flowtrack.planner.optimize.cores, pinned here) only the rollout runs, and the guard
    decides on its own: the same costs and the same decision."""
    from flowtrack.planner.avoidance.guard import guard_choose_packed
    from flowtrack.planner.optimize import cores
    from flowtrack.planner.optimize.backend import Problem
    from flowtrack.planner.optimize.optimizer import RecedingHorizonOptimizer
    from flowtrack.planner.optimize.packed import PackedObstacles
    from flowtrack.planner.optimize.situation import gamma_safe_of

    pk, C, A = _field(FIELD_79)
    g = TurnGuard(LIMITS)
    rows = np.tile(GOAL_79, (g.n_steps + 1, 1))
    job = g.prepare(START_79, COURSE_79, CLIMB_79, Fluid.SINK, rows, rows, (0.0, 0.0, 1.0, 0.0, 1.0, 0), pk, A)
    alone = guard_choose_packed(*job.head, np.ascontiguousarray(C), *job.tail)
    assert alone[0] != 0 and alone[2] < 0.0  # an escape, from a failing flow
    opt = RecedingHorizonOptimizer(PlannerConfig.from_keys(standoff_radius_m=150.0, standoff_height_m=100.0), LIMITS)
    sub = PackedObstacles.of(
        obstacle_set(pk.centers, pk.axes, pk.exps, pk.yaw, pk.velocities, gamma_safe_of(pk.axes, pk.exps))
    )
    n = 12
    tpos = np.tile(GOAL_79, (n + 1, 1))
    tvel = np.zeros((n + 1, 3))
    state = np.array([*START_79, COURSE_79, CLIMB_79])
    base = np.ascontiguousarray(C)
    X = np.array([[1.0, 0.5, 0.3], [3.0, 1.5, -2.0]])
    opt_idx = np.array([2], np.int64)
    prob = Problem(opt_idx, base, state, n, tpos, tvel, sub)
    costs_alone = opt._kernel.run(X, prob)[0].copy()
    monkeypatch.setattr(cores, "_MONITOR", cores.Pinned(split))
    costs = opt._kernel.run_beside(X, prob, job, C)[0]
    assert np.array_equal(costs, costs_alone)
    beside = split or opt.kernel_threads == 1  # one thread: the beside kernel, on it
    if beside:
        assert tuple(job.result) == tuple(float(v) for v in alone)
        assert job.key == np.ascontiguousarray(C, float).tobytes()
    else:
        assert job.key is None
    decision = g.decide(job, C)
    assert g.beside == int(beside) and int(decision.turn) == alone[0] and g.prev_sign == alone[0]
    assert (float(decision.flow_margin), float(decision.margin)) == (float(alone[2]), float(alone[3]))
