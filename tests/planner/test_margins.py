"""The keys that set where the planner's caution sits (issue 28): ``moving_margin_m`` inflates
only moving obstacles, ``turn_radius_margin_m`` only static round bodies narrower than the
turn, and ``horizon_reach_m`` (not the cost's ``avoid_shell_m``) is the reach of the horizon
rule."""

from __future__ import annotations

import math

import numpy as np
import pytest

import flowtrack.planner.optimize.optimizer as optimizer_module
from flowtrack.planner.avoidance.avoider import Avoider
from flowtrack.planner.avoidance.surrogate import ObstaclePack, cached_surrogate
from flowtrack.planner.config import PlannerConfig
from flowtrack.planner.estimation.tracker import TargetTracker
from flowtrack.planner.lgvf_ifds import LgvfIfdsPlanner
from flowtrack.planner.optimize.choice import OptimizerChoice
from flowtrack.planner.optimize.optimizer import RecedingHorizonOptimizer
from flowtrack.planner.types import (
    Fix,
    KnownObstacle,
    MotionModel,
    ObstacleGeometry,
    Shape,
    UavLimits,
    UavState,
)

LIMITS = UavLimits(20.0, math.radians(30.0), math.radians(15.0), math.radians(15.0), 20.0, 3000.0)
CIRCLE = {"standoff_radius_m": 150.0, "standoff_height_m": 100.0}


@pytest.mark.parametrize("extra", [0.0, 10.0])
def test_moving_margin_inflates_only_the_moving_obstacles(extra):
    ball = ObstacleGeometry(Shape.SPHERE, (300.0, 0.0, 100.0), radius_m=30.0)
    cfg = PlannerConfig.from_keys(CIRCLE, optimize=False, moving_margin_m=extra)
    av = Avoider(cfg, LIMITS, [KnownObstacle("still", ball), KnownObstacle("threat", ball, moving=True)])
    still, threat = av.surrogates
    assert still.semi_axes_m == cached_surrogate(ball, 10.0).semi_axes_m
    assert threat.semi_axes_m == cached_surrogate(ball, 10.0 + extra).semi_axes_m
    # a sphere's surrogate grows by about the margin (its enclosure factor is near 1)
    assert threat.semi_axes_m[0] - still.semi_axes_m[0] == pytest.approx(extra, abs=0.1 * extra + 1e-12)


def test_turn_radius_margin_inflates_only_static_round_bodies_narrower_than_the_turn():
    # LIMITS: 20 m/s at 30° bank, a turn radius of 20 / (g tan 30° / 20) = 70.6 m
    radius = LIMITS.speed_mps / LIMITS.max_turn_rate_rad_s
    small = ObstacleGeometry(Shape.SPHERE, (300.0, 0.0, 100.0), radius_m=57.0)  # 57 + 10 < 70.6
    big = ObstacleGeometry(Shape.SPHERE, (300.0, 400.0, 100.0), radius_m=80.0)  # wider than the turn
    pole = ObstacleGeometry(Shape.ELLIPSOID, (0.0, 400.0, 100.0), semi_axes_m=(21.0, 25.0, 47.0))
    tower = ObstacleGeometry(Shape.CYLINDER, (0.0, -400.0, 0.0), radius_m=20.0, height_m=150.0)
    obstacles = [
        KnownObstacle("small", small),
        KnownObstacle("big", big),
        KnownObstacle("pole", pole),
        KnownObstacle("tower", tower),
        KnownObstacle("threat", small, moving=True),
    ]
    cfg = PlannerConfig.from_keys(CIRCLE, optimize=False, turn_radius_margin_m=6.0)
    got = [s.semi_axes_m for s in Avoider(cfg, LIMITS, obstacles).surrogates]
    # the small sphere by the key's most, as far as the turn radius: min(6, 70.6 - 57 - 10) = 3.6 m
    assert got[0] == cached_surrogate(small, 10.0 + (radius - 67.0)).semi_axes_m
    assert radius - 67.0 < 6.0
    assert got[1] == cached_surrogate(big, 10.0).semi_axes_m  # already wider than the turn
    assert got[2] == cached_surrogate(pole, 16.0).semi_axes_m  # its narrower half-width, 21 m: the full 6 m
    assert got[3] == cached_surrogate(tower, 10.0).semi_axes_m  # not a round shape
    assert got[4] == cached_surrogate(small, 10.0).semi_axes_m  # moving: moving_margin_m's business
    # the default, 0, inflates nothing more (the same surrogates as without the key)
    plain = Avoider(PlannerConfig.from_keys(CIRCLE, optimize=False), LIMITS, obstacles).surrogates
    assert [s.semi_axes_m for s in plain][:4] == [
        cached_surrogate(g, 10.0).semi_axes_m for g in (small, big, pole, tower)
    ]


def _encounter_gap(monkeypatch, **keys) -> float:
    """The reach the optimiser's horizon rule is given (its ``gap``) in one full optimisation of a
    UAV flying towards a tower."""
    seen = []
    real = optimizer_module.encounter_horizon

    def spy(*args):
        seen.append(args[-1])
        return real(*args)

    monkeypatch.setattr(optimizer_module, "encounter_horizon", spy)
    cfg = PlannerConfig.from_keys(CIRCLE, **keys)
    trk = TargetTracker(MotionModel.CONSTANT_VELOCITY, 2.0, 0.5)
    for k in range(30):
        trk.update(Fix(0.2 * k, (0.0, 0.0, 0.0)))
    pack = ObstaclePack(
        np.array([[-200.0, -160.0, 0.0]]),
        np.array([[45.0, 45.0, 220.0]]),
        np.array([[1.0, 1.0, 4.0]]),
        np.zeros(1),
        np.zeros((1, 3)),
    )
    uav = UavState(6.0, (-420.0, -330.0, 100.0), (14.1, 14.1, 0.0), 20.0, math.radians(40.0), 0.0)
    coeffs = np.array([[cfg.avoidance.rho0, cfg.avoidance.sigma0, cfg.avoidance.theta_rad]])
    RecedingHorizonOptimizer(cfg, LIMITS).choose(6.0, uav, trk, pack, np.array([True]), coeffs)
    assert seen, "the horizon rule must have run"
    return float(seen[-1])


def test_the_horizon_rule_reaches_horizon_reach_m_whatever_the_cost_shell(monkeypatch):
    assert _encounter_gap(monkeypatch) == 25.0
    assert _encounter_gap(monkeypatch, avoid_shell_m=5.0) == 25.0  # the cost's shell no longer moves it
    assert _encounter_gap(monkeypatch, avoid_shell_m=5.0, horizon_reach_m=12.0) == 12.0


def _escaping_planner(holds: bool) -> LgvfIfdsPlanner:
    """A tower 100 m ahead of a UAV on a weak flow (ρ0 = 0.05, σ0 = 0), which the guard escapes:
    the optimiser is a stand-in whose choose() is counted and returns a new (still weak) table
    each call, so a held table is told from a fresh one."""
    cfg = PlannerConfig.from_keys(CIRCLE, rho0=0.05, sigma0=0.0, fix_noise_m=1.0, turn_guard_holds_coefficients=holds)
    tower = ObstacleGeometry(Shape.CYLINDER, (0.0, 0.0, 0.0), radius_m=40.0, height_m=300.0)
    p = LgvfIfdsPlanner(cfg, LIMITS, [KnownObstacle("tower", tower)])
    for k in range(5):
        p.tracker.update(Fix(0.2 * k, (1000.0, 0.0, 0.0)))

    class Counted:
        calls = 0

        def choose(self, time_s, uav, tracker, situation, active, coeffs, beside=None):
            self.calls += 1
            table = np.array(coeffs, float)
            table[:, 0] = 0.05 + 0.001 * self.calls
            return OptimizerChoice(table, np.zeros((0, 3)), 0, np.zeros(len(active), bool), 0.0, 0.0, 0, 0)

        def rebase(self, *args):
            pass

    p.avoid.optimizer = Counted()
    return p


@pytest.mark.parametrize("holds", [False, True])
def test_a_clear_escape_holds_the_coefficients_it_was_chosen_against(holds):
    p = _escaping_planner(holds)
    guard = p.avoid.guard
    seen = []
    for k in range(4):  # four cycles of 0.1 s on the way to the tower
        t = 1.0 + 0.1 * k
        uav = UavState(t, (-150.0 + 2.0 * k, 5.0, 100.0), (20.0, 0.0, 0.0), 20.0, 0.0, 0.0)
        g = p.update(t, uav, None, {})
        seen.append((g.diagnostics.escape_turn, guard.escaping, p.avoid.coeffs.copy()))
    assert seen[0][0] != 0, "the guard must escape in this set-up"
    escaping_cycles = sum(1 for turn, clear, _ in seen[:-1] if turn != 0 and clear)
    assert escaping_cycles >= 1, "an escape that clears is needed for the test"
    if holds:
        # choose() ran in the first cycle and in no cycle after a clear escape; the coefficients held
        assert p.avoid.optimizer.calls == 4 - escaping_cycles
        for (turn, clear, before), (_, _, after) in zip(seen, seen[1:]):
            if turn != 0 and clear:
                np.testing.assert_array_equal(after, before)
    else:
        assert p.avoid.optimizer.calls == 4


def _held_loses(inner):
    """A rollout backend (test_optimize._Recording of ``inner``) whose held re-scores (two
    candidates: the held choice, the defaults) always lose: the held choice's cost is put above
    the defaults'; ``searches`` lists the ``t`` of each full optimisation's search."""
    from test_optimize import _Recording

    class HeldLoses(_Recording):
        def run(self, X, prob):
            costs, avoid = super().run(X, prob)
            if X.shape[0] == 2:
                costs = costs.copy()
                costs[0] = costs[1] + 1.0
            return costs, avoid

        def run_beside(self, X, prob, job, coeffs):
            return self.run(X, prob)

        def search(self, start, prob):
            self.searches.append(self.t)
            return super().search(start, prob)

    backend = HeldLoses(inner)
    backend.searches = []
    return backend


@pytest.mark.parametrize("after_loss", [False, True])
def test_after_a_lost_hold_the_defaults_fly_until_its_period_ends(after_loss):
    from test_optimize import _encounter  # a tower on the way to the circle, optimised at 6 s

    from flowtrack.planner.optimize.batched import BatchedKernel
    from flowtrack.planner.optimize.packed import rollout_params

    config = PlannerConfig.from_keys(**CIRCLE, optimizer_period_s=1.0, optimizer_defaults_after_loss=after_loss)
    probe = RecedingHorizonOptimizer(config, LIMITS)
    inner = BatchedKernel(rollout_params(probe.step_limits, probe.lgvf, probe.weights), probe.n_particles, 41)
    backend = _held_loses(inner)
    opt = RecedingHorizonOptimizer(config, LIMITS, backend=backend)
    trk, pack, uav, coeffs = _encounter()
    active = np.array([True, False, True])
    chosen = {}
    for t in (6.0, 6.1, 6.2, 6.9, 7.0):
        backend.t = t
        chosen[t] = opt.choose(t, uav, trk, pack, active, coeffs)
    assert chosen[6.0].iterations > 0 and not np.array_equal(chosen[6.0].coefficients, coeffs)
    if after_loss:  # the hold of 6.0 lost at 6.1: the defaults, no search, until 6.0 + 1 s
        assert backend.searches == [6.0, 7.0]
        for t in (6.1, 6.2, 6.9):
            np.testing.assert_array_equal(chosen[t].coefficients, coeffs)
            assert chosen[t].iterations == 0 and not chosen[t].optimised.any()
    else:  # every lost hold is optimised at once
        assert backend.searches == [6.0, 6.1, 6.2, 6.9, 7.0]
