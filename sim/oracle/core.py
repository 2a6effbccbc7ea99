"""The oracle of one scenario: problem set-up, guesses, solves, replay checks, best result."""

from __future__ import annotations

import math
import multiprocessing
import time
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, replace

import numpy as np

from flowtrack.planner.types import Orbit
from flowtrack.sim.oracle import guess as guesses
from flowtrack.sim.oracle.nlp import ObstacleNodes, Problem, solve
from flowtrack.sim.oracle.replay import PathCheck, check_path, histories, replay
from flowtrack.sim.run.loop import make_vehicle, run_scenario, uav_limits
from flowtrack.sim.run.metrics import compute_metrics, evaluate
from flowtrack.sim.run.results import RunResult, Termination
from flowtrack.sim.scenario.spec import POINT_MASS, Scenario
from flowtrack.sim.vehicles.pointmass import PointMassVehicle
from flowtrack.sim.world.truth import ObstacleTruth, TargetTruth

NODE_DT_S = 0.5  # shooting interval (60 ticks at 120 Hz)
# Extra clearance the nodes keep so that the path between nodes (10 m apart at 20 m/s) keeps
# the safety margin: the sag of an arc against a curved surface over one interval.
NODE_BUFFER_M = 1.0
SOLVE_BUDGET_S = 60.0  # IPOPT wall limit per start guess
# Starts are solved in this many worker processes at once (the machine has 2 cores): the two
# default starts take one budget of wall time.
SOLVE_WORKERS = 2
STARTS = ("pursuit", "flown")


@dataclass(frozen=True, slots=True)
class Candidate:
    """One start guess's outcome, after the replay check."""

    name: str
    status: str
    iterations: int
    solve_s: float
    objective_m2: float  # replayed: mean settled (standoff² + height²)
    standoff_rms_m: float | None
    check: PathCheck


@dataclass(frozen=True, slots=True)
class OracleResult:
    """The best feasible path (``run``) and how it was found.

    ``run`` is None when no candidate passed the replay: then there is no bound.
    """

    run: RunResult | None
    flown: RunResult
    candidates: tuple[Candidate, ...]
    best: str | None
    solve_s: float
    max_node_gap_m: float  # largest distance between the replay and the NLP's nodes (best)


def _objective(vehicle, scenario: Scenario) -> tuple[float, float | None]:
    t = vehicle.time_s
    after = t >= (scenario.expect.settle_s or 0.0)
    rel = vehicle.uav_position_m[after, :2] - vehicle.target_position_m[after, :2]
    e = np.hypot(rel[:, 0], rel[:, 1]) - scenario.planner.tracking.standoff_radius_m
    h = (
        vehicle.uav_position_m[after, 2]
        - vehicle.target_position_m[after, 2]
        - scenario.planner.tracking.standoff_height_m
    )
    if not after.any():
        return math.inf, None
    return float(np.mean(e * e + h * h)), float(np.sqrt(np.mean(e * e)))


def build_problem(
    scenario: Scenario, dt_s: float = NODE_DT_S, buffer_m: float = NODE_BUFFER_M
) -> tuple[Problem, int, int]:
    """The NLP of ``scenario`` flown point-mass; also the ticks per interval and the tick count."""
    limits = uav_limits(scenario)
    rate = scenario.uav.rate_hz
    m = max(1, int(round(dt_s * rate)))
    dt = m / rate
    n_ticks = int(math.floor(scenario.duration_s * rate + 1e-9)) + 1
    n = max(1, math.ceil((n_ticks - 1) / m))
    node_t = np.arange(n + 1) * dt
    target = TargetTruth(scenario.target, scenario.path)
    tgt = np.array([target.state(float(t))[0] for t in node_t])
    settle = scenario.expect.settle_s or 0.0
    weight = ((node_t >= settle) & (node_t <= scenario.duration_s + 1e-9)).astype(float)
    vehicle = make_vehicle(scenario, limits)
    assert isinstance(vehicle, PointMassVehicle), "the oracle's problem is flown point-mass"
    st = vehicle.state()
    start = np.array([*st.position_m, vehicle.heading])
    nodes = []
    fine = np.linspace(-dt, dt, 2 * m + 1)
    for ob in (ObstacleTruth(o) for o in scenario.obstacles):
        active = np.array([ob.presence(t + fine).any() for t in node_t])
        nodes.append(ObstacleNodes(ob.spec.name, ob.spec.geometry, ob.anchors(node_t), active))
    pb = Problem(
        dt,
        n,
        limits.speed_mps,
        (*scenario.environment.wind_mps,),  # a tuple of three, whatever sequence the scenario holds
        limits.max_turn_rate_rad_s,
        limits.max_climb_rad,
        limits.max_dive_rad,
        limits.min_altitude_m,
        limits.max_altitude_m,
        start,
        tgt,
        weight,
        scenario.planner.tracking.standoff_radius_m,
        scenario.planner.tracking.standoff_height_m,
        scenario.planner.avoidance.safety_margin_m + buffer_m,
        tuple(nodes),
    )
    return pb, m, n_ticks


def _as_run(scenario: Scenario, pos, psi, rate_r, climb, solve_s: float) -> tuple[RunResult, PathCheck]:
    limits = uav_limits(scenario)
    target = TargetTruth(scenario.target, scenario.path)
    obstacles = [ObstacleTruth(o) for o in scenario.obstacles]
    wind = scenario.environment.wind_mps
    vehicle, planner, tracks, collisions, events = histories(
        pos, psi, rate_r, climb, scenario.uav.rate_hz, limits.speed_mps, wind, target, obstacles
    )
    check = check_path(pos, scenario.uav.rate_hz, limits, wind, tracks, scenario.planner.avoidance.safety_margin_m)
    metrics = compute_metrics(
        vehicle,
        planner,
        tracks,
        standoff_radius_m=scenario.planner.tracking.standoff_radius_m,
        standoff_height_m=scenario.planner.tracking.standoff_height_m,
        settle_s=scenario.expect.settle_s,
        collisions=collisions,
        wall_time_s=solve_s,
    )
    termination = Termination.COMPLETED if check.passed else Termination.ERROR
    message = "" if check.passed else "replay check failed: " + "; ".join(check.failures)
    run = RunResult(
        scenario.name,
        "oracle",
        scenario.seed,
        termination,
        message,
        metrics,
        evaluate(scenario.expect, metrics),
        vehicle,
        planner,
        tracks,
        tuple(events),
    )
    return run, check


def solve_oracle(
    scenario: Scenario,
    *,
    flown: RunResult | None = None,
    dt_s: float = NODE_DT_S,
    buffer_m: float = NODE_BUFFER_M,
    budget_s: float = SOLVE_BUDGET_S,
    starts: tuple[str, ...] = STARTS,
    workers: int = SOLVE_WORKERS,
) -> OracleResult:
    """Best replay-checked path of ``scenario``'s point-mass UAV with clairvoyant knowledge.

    Parameters
    ----------
    scenario : any scenario; it is flown with the point-mass model whatever its ``uav.model``.
    flown : the planner's flown point-mass run to start from (flown here when None).
    dt_s, buffer_m : shooting interval and the extra node clearance (see module constants).
    budget_s : IPOPT wall-time limit per start.
    starts : which start guesses to solve from: "flown" (the flown path), "circle" (the
        ideal loiter circle after the settle time, pushed out of the obstacles) and "pursuit"
        (a flyable pursuit of that circle).
    workers : processes that solve starts at once (1: in this process).  They are spawned,
        so a script calling this with workers > 1 needs the ``if __name__ == "__main__":`` guard.

    Returns
    -------
    OracleResult; its ``run`` is the best candidate that passed the replay (the flown path
    itself is a candidate too), or None when none did.
    """
    if scenario.uav.model != POINT_MASS:
        scenario = replace(scenario, uav=replace(scenario.uav, model=POINT_MASS))
    if flown is None:
        flown = run_scenario(scenario)
    pb, m, n_ticks = build_problem(scenario, dt_s, buffer_m)
    node_t = np.arange(pb.n_intervals + 1) * pb.dt_s
    obstacles = [ObstacleTruth(o) for o in scenario.obstacles]
    flown_states, flown_controls = guesses.flown_guess(pb, flown.vehicle, m)
    start_guesses = {}
    if "flown" in starts:
        start_guesses["flown"] = (flown_states, flown_controls)
    switch = min(scenario.expect.settle_s or 60.0, 60.0)
    ccw = scenario.planner.tracking.orbit is Orbit.CCW
    for name in ("circle", "pursuit"):
        if name in starts:
            start_guesses[name] = guesses.circle_guess(
                pb, flown_states, node_t, switch, ccw, obstacles, flyable=name == "pursuit"
            )
    rate, speed, wind = scenario.uav.rate_hz, pb.speed_mps, pb.wind_mps
    results: list[tuple[Candidate, RunResult, float]] = []
    started = time.perf_counter()
    names = list(start_guesses)
    if workers > 1 and len(names) > 1:
        ctx = multiprocessing.get_context("spawn")
        with ProcessPoolExecutor(max_workers=min(workers, len(names)), mp_context=ctx) as pool:
            futures = [pool.submit(solve, pb, *start_guesses[k], max_wall_s=budget_s) for k in names]
            sols = [f.result() for f in futures]
    else:
        sols = [solve(pb, *start_guesses[k], max_wall_s=budget_s) for k in names]
    total = time.perf_counter() - started
    for name, sol in zip(names, sols):
        pos, psi, r, g = replay(pb.start_state, sol.controls, m, rate, n_ticks, speed, wind)
        nodes = np.minimum(np.arange(pb.n_intervals + 1) * m, n_ticks - 1)
        gap = float(np.max(np.linalg.norm(pos[nodes] - sol.states[: len(nodes), :3], axis=1)))
        run, check = _as_run(scenario, pos, psi, r, g, sol.solve_s)
        obj, rms = _objective(run.vehicle, scenario)
        results.append((Candidate(name, sol.status, sol.iterations, sol.solve_s, obj, rms, check), run, gap))
    # The flown path is a candidate too: the oracle is never worse than a feasible flown path.
    fv = flown.vehicle
    run, check = _as_run(
        scenario,
        fv.uav_position_m,
        np.unwrap(fv.attitude_rad[:, 2]),
        -np.tan(fv.attitude_rad[:, 0]) * 9.80665 / speed,
        fv.attitude_rad[:, 1],
        0.0,
    )
    obj, rms = _objective(fv, scenario)
    results.append((Candidate("flown-path", "as flown", 0, 0.0, obj, rms, check), run, 0.0))
    ok = [r for r in results if r[0].check.passed and math.isfinite(r[0].objective_m2)]
    best = min(ok, key=lambda r: r[0].objective_m2) if ok else None
    if best is None:
        return OracleResult(None, flown, tuple(r[0] for r in results), None, total, math.nan)
    run = replace(
        best[1],
        metrics=replace(
            best[1].metrics,
            wall_time_s=total,
            real_time_factor=best[1].metrics.sim_time_s / total if total > 0 else math.inf,
        ),
    )
    return OracleResult(run, flown, tuple(r[0] for r in results), best[0].name, total, best[2])
