"""The multi-rate closed loop: truth, sensor, planner and vehicle on integer tick counts.

Everything runs on the vehicle's tick (``uav.rate_hz``, 120 Hz by default).  The sensor fires
every ``rate / sensor.rate_hz`` ticks and the planner every ``rate / planner.rate_hz`` ticks
(the loader guarantees both are integers).  Time is always ``tick / rate``, never accumulated.
"""

from __future__ import annotations

import gc
import math
import time
from typing import Callable

import numpy as np

from flowtrack.planner.interface import GuidancePlanner, build_planner, guidance_problem
from flowtrack.planner.types import EscapeTurn, Guidance, UavLimits
from flowtrack.sim.run.histories import obstacle_tracks, planner_history
from flowtrack.sim.run.metrics import compute_metrics, evaluate
from flowtrack.sim.run.results import (
    Event,
    EventKind,
    RunResult,
    Termination,
    VehicleHistory,
)
from flowtrack.sim.scenario.sections import uav_limits as limits_of_uav
from flowtrack.sim.scenario.spec import POINT_MASS, POINT_MASS_DEFAULTS, Scenario  # noqa: F401 (re-exported)
from flowtrack.sim.vehicles.base import BatchedVehicle, InitialCondition, Limit, StateRecorder, Vehicle, VehicleDiverged
from flowtrack.sim.vehicles.pointmass import PointMassVehicle
from flowtrack.sim.world.sensor import PositionSensor
from flowtrack.sim.world.truth import ObstacleTruth, TargetTruth


def uav_limits(scenario: Scenario) -> UavLimits:
    """The flight envelope: the scenario's limits, else the model's own defaults (the loader's rule)."""
    return limits_of_uav(scenario.uav)


def tick_count(duration_s: float, rate_hz: float) -> int:
    """The ticks of a run of ``duration_s`` at ``rate_hz``: 0 .. the last whole tick, both included
    (the last tick's time is ``(tick_count - 1) / rate_hz``)."""
    return int(math.floor(duration_s * rate_hz + 1e-9)) + 1


def make_vehicle(scenario: Scenario, limits: UavLimits) -> Vehicle:
    uav = scenario.uav
    initial = InitialCondition(uav.position_m, uav.course_rad, uav.speed_mps)
    if uav.model == POINT_MASS:
        return PointMassVehicle(initial, limits, uav.rate_hz, scenario.environment.wind_mps)
    from flowtrack.sim.vehicles.jsbsim_fdm import JsbsimVehicle

    return JsbsimVehicle(uav.model, initial, scenario.environment, scenario.seed, limits, rate_hz=uav.rate_hz)


class _Columns:
    """Preallocated per-tick columns (no per-step allocation beyond the state objects)."""

    def __init__(self, n: int):
        self.time = np.zeros(n)
        self.pos = np.zeros((n, 3))
        self.vel = np.zeros((n, 3))
        self.airspeed = np.zeros(n)
        self.course = np.zeros(n)
        self.climb = np.zeros(n)
        self.att = np.zeros((n, 3))
        self.tpos = np.zeros((n, 3))
        self.tvel = np.zeros((n, 3))
        self.est = np.full((n, 3), np.nan)


def run_scenario(
    scenario: Scenario,
    *,
    progress: Callable[[float], None] | None = None,
    on_planner: Callable[[GuidancePlanner], None] | None = None,
    make_planner: Callable[..., GuidancePlanner] | None = None,
    hold_gc: bool = True,
) -> RunResult:
    """Fly one scenario headless and return its :class:`RunResult`.

    ``on_planner`` is called with the run's planner before the first tick (measurement tools
    read or swap its parts there).  ``make_planner(scenario, limits, known_obstacles)`` builds the
    planner instead of the scenario's kind (the Gymnasium environment flies its agent so); its
    ``update`` may raise :class:`StopFlight` to end the run early (termination ``stopped``).
    ``hold_gc=False`` leaves the garbage collector alone during the flight (the collector is the
    process's: a flight in a helper thread must not switch it off under its caller's code).
    """
    wall0 = time.perf_counter()
    rng = np.random.default_rng(scenario.seed)
    limits = uav_limits(scenario)
    vehicle = make_vehicle(scenario, limits)
    rate = vehicle.rate_hz
    planner_every = int(round(rate / scenario.planner.tracking.rate_hz))
    sensor_every = int(round(rate / scenario.sensor.rate_hz))
    n_ticks = tick_count(scenario.duration_s, rate)

    target = TargetTruth(scenario.target, scenario.path)
    obstacles = [ObstacleTruth(o) for o in scenario.obstacles]
    moving = [o for o in obstacles if o.spec.moving]
    sensor = PositionSensor(scenario.sensor.position_noise_m, rng)
    known = [o.spec.known() for o in obstacles]
    planner = (
        make_planner(scenario, limits, known)
        if make_planner is not None
        else build_planner(
            scenario.planner, limits, known, kind=scenario.planner_kind, options=scenario.planner_options
        )
    )
    names = tuple(o.spec.name for o in obstacles)
    if on_planner is not None:
        on_planner(planner)

    cols = _Columns(n_ticks)
    p_rows: list[tuple] = []
    events: list[Event] = []
    for o in obstacles:
        if o.spec.appear_s is not None and o.spec.appear_s <= scenario.duration_s:
            events.append(Event(o.spec.appear_s, EventKind.POPUP_APPEARS, f"{o.spec.name} appears"))
        if o.spec.disappear_s is not None and o.spec.disappear_s <= scenario.duration_s:
            events.append(Event(o.spec.disappear_s, EventKind.POPUP_DISAPPEARS, f"{o.spec.name} disappears"))

    termination, message = Termination.COMPLETED, ""
    # Everything built so far (modules, JIT-compiled kernels, the aircraft) lives for the whole
    # run: freeze it out of the collector so a full collection never scans it mid-flight.
    # Measured: gen-2 passes of 90-105 ms landed inside planner cycles without this.  Only the
    # young generations are collected first: a full pass costs ~0.1 s per run, and whatever
    # old garbage is frozen with the rest goes back to the collector at unfreeze.  Automatic
    # collection is off for the flight itself: its young-generation passes (0.1-1.7 ms each,
    # six gen-1 passes in a 300 s run of obstacle-field) landed inside planner cycles, and a
    # flight makes almost no cyclic garbage (those passes freed 7 objects in that run).  The
    # collector's state is restored after the flight, and it then collects as usual.
    was_enabled = gc.isenabled()
    if hold_gc:
        gc.collect(1)
        gc.freeze()
        gc.disable()
    try:
        label = scenario.planner_kind if make_planner is None else getattr(planner, "label", "custom planner")
        termination, message, last = _fly(
            vehicle,
            _Checked(planner, label),
            target,
            sensor,
            moving,
            cols,
            p_rows,
            events,
            planner_every,
            sensor_every,
            n_ticks,
            progress,
        )
    finally:
        if hold_gc:
            if was_enabled:
                gc.enable()
            gc.unfreeze()
    n = last + 1
    vehicle_hist = VehicleHistory(
        cols.time[:n],
        cols.pos[:n],
        cols.vel[:n],
        cols.airspeed[:n],
        cols.course[:n],
        cols.climb[:n],
        cols.att[:n],
        cols.tpos[:n],
        cols.tvel[:n],
        cols.est[:n],
    )
    planner_hist = planner_history(p_rows, names)
    tracks, collisions = obstacle_tracks(obstacles, vehicle_hist, events)
    wall = time.perf_counter() - wall0
    expect = scenario.expect
    metrics = compute_metrics(
        vehicle_hist,
        planner_hist,
        tracks,
        standoff_radius_m=scenario.planner.tracking.standoff_radius_m,
        standoff_height_m=scenario.planner.tracking.standoff_height_m,
        settle_s=expect.settle_s,
        collisions=collisions,
        wall_time_s=wall,
    )
    expectations = evaluate(expect, metrics)
    return RunResult(
        scenario.name,
        scenario.uav.model,
        scenario.seed,
        termination,
        message,
        metrics,
        expectations,
        vehicle_hist,
        planner_hist,
        tracks,
        tuple(sorted(events, key=lambda e: e.time_s)),
    )


def _fly(
    vehicle, planner, target, sensor, moving, cols, p_rows, events, planner_every, sensor_every, n_ticks, progress
):
    """The tick loop; fills ``cols``, ``p_rows`` and ``events``; returns (termination, message, last tick).

    Python runs only on the ticks where something happens (a fix or a planner cycle); the
    vehicle flies the ticks in between with one ``advance`` call when it has one (the point
    mass), else tick by tick.  The target's truth is computed for all ticks at once.
    """
    rate = vehicle.rate_hz
    termination, message = Termination.COMPLETED, ""
    target_fix = None
    obstacle_fixes: dict = {}
    estimate = (math.nan, math.nan, math.nan)
    saturated: tuple[Limit, ...] = ()
    escaping = EscapeTurn.NONE
    last = n_ticks - 1
    times = np.arange(n_ticks) / rate
    tp_all, tv_all = target.states(times)
    # The fast paths the vehicle declares (flowtrack.sim.vehicles.base): many ticks in one call,
    # or tick by tick writing its state into the columns itself (no UavState).
    advance = vehicle.advance if isinstance(vehicle, BatchedVehicle) else None
    record = vehicle.record_state if isinstance(vehicle, StateRecorder) else None
    step_every = math.gcd(planner_every, sensor_every)
    progress_every = rate * 10
    for k in range(0, n_ticks, step_every):
        t = k / rate
        if k % sensor_every == 0:
            target_fix = sensor.fix(t, tp_all[k])
            obstacle_fixes = {o.spec.name: sensor.fix(t, o.anchor(t)) for o in moving}
        if k % planner_every == 0:
            state = vehicle.state()
            if not _finite_state(state):
                # A non-finite state cannot be flown on or measured: the run ends here, and the
                # ticks up to the last finite one are kept.
                termination, message = Termination.DIVERGED_NAN, f"non-finite vehicle state at t = {t:g} s"
                events.append(Event(t, EventKind.TERMINATION, f"{termination.value}: {message}"))
                # The ticks flown since the last cycle may have gone non-finite already.
                last = max(k - 1, 0)
                while last > 0 and not (np.isfinite(cols.pos[last]).all() and np.isfinite(cols.vel[last]).all()):
                    last -= 1
                break
            c0 = time.perf_counter()
            try:
                guidance = planner.update(t, state, target_fix, obstacle_fixes)
            except (PlannerFailed, StopFlight) as exc:
                # The run ends here with the state the planner was given as its last tick.
                termination = Termination.STOPPED if isinstance(exc, StopFlight) else Termination.PLANNER_ERROR
                message = f"{exc} at t = {t:g} s"
                events.append(Event(t, EventKind.TERMINATION, f"{termination.value}: {message}"))
                _record_state(cols, k, state)
                last = k
                break
            ms = (time.perf_counter() - c0) * 1e3
            target_fix, obstacle_fixes = None, {}
            vehicle.command(guidance)
            p_rows.append((t, guidance, ms))
            if guidance.diagnostics is not None:
                estimate = guidance.diagnostics.target_position_m
                escape = guidance.diagnostics.escape_turn
                if escape is not escaping:
                    if escape is not EscapeTurn.NONE:
                        side = "left" if escape is EscapeTurn.LEFT else "right"
                        events.append(
                            Event(
                                t,
                                EventKind.TURN_GUARD,
                                f"escape turn to the {side}: the avoidance flow would enter an inflated obstacle",
                            )
                        )
                    escaping = escape
        # Ticks k .. end-1 fly under this guidance (end = the next event tick, or past the last).
        end = min(k + step_every, n_ticks)
        cols.est[k:end] = estimate
        if advance is not None:
            # The last tick of the run is recorded but not stepped.
            n = end - k + (0 if end == n_ticks else 1)
            first_turn, first_alt = advance(n, k, cols.pos, cols.vel, cols.airspeed, cols.course, cols.climb, cols.att)
            if k % planner_every == 0 and k != last:
                now = ((Limit.TURN,) if first_turn else ()) + ((Limit.ALTITUDE,) if first_alt else ())
                if now and now != saturated:
                    events.append(Event(t, EventKind.SATURATION, "limit saturated: " + ", ".join(x.value for x in now)))
                saturated = now
            if progress is not None:
                for m in range(k, end):
                    if m % progress_every == 0 and m != last:
                        progress(m / rate)
            continue
        stop = False
        for m in range(k, end):
            if record is not None:
                record(m, cols.pos, cols.vel, cols.airspeed, cols.course, cols.climb, cols.att)
            else:
                _record_state(cols, m, vehicle.state())
            if m == last:
                stop = True
                break
            try:
                vehicle.step()
            except VehicleDiverged as exc:
                termination, message = exc.termination, exc.message
                events.append(Event(m / rate, EventKind.TERMINATION, f"{exc.termination.value}: {exc.message}"))
                last = m
                stop = True
                break
            if m % planner_every == 0:
                # Limits are looked at once per planning cycle, not every tick: an event needs no
                # finer time than the guidance that caused it.
                now = vehicle.saturated_limits()
                if now and now != saturated:
                    events.append(
                        Event(m / rate, EventKind.SATURATION, "limit saturated: " + ", ".join(x.value for x in now))
                    )
                saturated = now
            if progress is not None and m % progress_every == 0:
                progress(m / rate)
        if stop:
            break
    n = last + 1
    cols.time[:n] = times[:n]
    cols.tpos[:n] = tp_all[:n]
    cols.tvel[:n] = tv_all[:n]
    return termination, message, last


class PlannerFailed(Exception):
    """The planner raised or returned guidance that cannot be flown; the message is one line and
    names the planner kind."""


class StopFlight(Exception):
    """Raised by a planner's ``update`` to end the run there (termination ``stopped``); the
    message says why."""


class _Checked:
    """A planner whose every cycle is checked: an exception it raises, or a Guidance that
    :func:`~flowtrack.planner.interface.guidance_problem` refuses, becomes :class:`PlannerFailed`."""

    def __init__(self, planner: GuidancePlanner, kind: str):
        self.planner, self.kind = planner, kind

    def update(self, t, state, target_fix, obstacle_fixes) -> Guidance:
        try:
            guidance = self.planner.update(t, state, target_fix, obstacle_fixes)
        except StopFlight:
            raise
        except Exception as exc:
            text = " ".join(str(exc).split())
            raise PlannerFailed(
                f"planner {self.kind}: raised {type(exc).__name__}" + (f": {text}" if text else "")
            ) from exc
        problem = guidance_problem(guidance)
        if problem is not None:
            raise PlannerFailed(f"planner {self.kind}: {problem}")
        return guidance


def _record_state(cols: _Columns, k: int, state) -> None:
    cols.pos[k] = state.position_m
    cols.vel[k] = state.velocity_mps
    cols.airspeed[k] = state.airspeed_mps
    cols.course[k] = state.course_rad
    cols.climb[k] = state.climb_rad
    cols.att[k] = (state.roll_rad, state.pitch_rad, state.yaw_rad)


def _finite_state(state) -> bool:
    return math.isfinite(state.position_m[0] + state.position_m[1] + state.position_m[2]) and math.isfinite(
        state.velocity_mps[0] + state.velocity_mps[1] + state.velocity_mps[2]
    )
