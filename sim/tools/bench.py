"""``flowtrack bench``: a fixed set of speed and cost measurements, as a table or one JSON object.

Speed targets are shown here, never asserted as wall-clock bounds inside tests.  Keys:

- ``planner_ms_mean``, ``planner_ms_p99``, ``planner_ms_max``: planner cycle time with
  optimisation on, point-mass, the cluttered scenario (``scenarios/obstacle-field.toml``);
  ``planner_ms_max_at_s`` the simulated time of the slowest cycle (the same cycle from run to
  run when the planner's own work sets the maximum, another when the machine does);
- ``point_mass_rtf``: simulated seconds per wall second of that scenario, point-mass;
- ``guard_us_per_cycle``: the turn guard's share of the planner cycle there (its seconds
  inside ``TurnGuard.prepare`` and ``TurnGuard.decide`` over the planner cycles, µs);
  ``guard_beside_share`` the share of its decisions computed beside the optimiser's last
  rollout of the cycle (on another kernel thread, inside ``choose``: their time is in the
  optimiser's share, not the guard's); ``optimizer_us_per_cycle`` the optimiser's
  (``RecedingHorizonOptimizer.choose``), ``full_opt_ms_mean`` the mean of its cycles that ran
  a full optimisation, ``optimizer_kernel_share`` the share of the optimiser's time spent
  inside its kernels (those beside the guard included), and ``planner_other_us_per_cycle``
  the rest of the cycle (EKF, LGVF, the flow at the UAV, diagnostics: Python);
  ``optimizer_kernel_us_per_cycle`` and ``optimizer_python_us_per_cycle`` the optimiser's
  share split by ``optimizer_kernel_share``;
- ``planner_ms_mean_lgvf_only`` and ``planner_ms_mean_without_optimizer``: the cycle budget's
  lower layers, each flown on its own (flowtrack.sim.tools.bench_budget);
- ``planner_ms_median``, and ``planner_ms_mean_guard_alone`` / ``planner_ms_median_guard_alone``:
  the median cycle, and the same run again in the same process with the turn guard deciding
  on its own after the optimiser instead of beside its last rollout (the same flight);
  ``guard_us_per_cycle_alone`` the guard's share of that run: its kernel's whole time, which
  ``guard_us_per_cycle`` leaves in the optimiser's share when it runs beside;
- ``kernel_threads``: the threads the optimiser's batches of rollouts are split over
  (flowtrack.planner.optimize.chunks.kernel_threads: numba's thread count, NUMBA_NUM_THREADS, at most
  4; the costs are the same bits on any count); ``kernel_serial_share`` the share of the kernel
  calls run on one thread all the same, the other cores being busy
  (flowtrack.planner.optimize.cores); ``planner_ms_mean_1_thread``, ``planner_ms_p99_1_thread``,
  ``planner_ms_max_1_thread``, ``full_opt_ms_mean_1_thread`` and
  ``ifds_ns_per_obstacle_eval_1_thread``: the same run again in the same process with
  numba's threads set to 1;
- ``planner_ms_mean_loaded_1``, ``planner_ms_max_loaded_1``, ``planner_ms_p99_loaded_1``,
  ``planner_ms_mean_1_thread_loaded_1``, ``planner_ms_max_1_thread_loaded_1`` and
  ``kernel_serial_share_loaded_1``: those keys again while one busy process
  (flowtrack.sim.tools.busy_load) shares the machine, from four more flights (configured, one
  thread, one thread, configured: a drift of the load cancels; each pair's cycles pooled);
  ``--load N`` (``--only planner``) measures only these, under N busy processes
  (``bench_load_processes`` N);
- ``ifds_ns_per_obstacle_eval``: seconds inside the optimiser's kernels (the batched rollouts,
  and the PSO, which is one kernel call) over their obstacle evaluations (particles × steps ×
  obstacles), amortised (LGVF, vehicle step, costs, the PSO's particle updates and the calls
  themselves included), on that run; the calls that also decide the turn guard are left out
  of both sums (they last as long as the guard's rollout); ``optimizer_evals_per_full_opt`` and
  ``pso_iterations_median``: the median rollouts and PSO iterations of a full optimisation
  (a cycle that ran the PSO);
- ``kernel_us_scalar_P{n}``, ``kernel_us_staged_P{n}``, ``kernel_us_P{n}``,
  ``kernel_costs_identical``: the rollout kernel batch by batch on one real problem
  (:func:`bench_kernels`);
- ``jsbsim_bare_steps_per_s``: the demo's aircraft stepped with no autopilot or planner;
- ``closed_loop_rtf_6dof``: the demo in 6-DOF, no recording;
- ``closed_loop_share_of_bare``: closed-loop FDM steps per second (the aircraft flying under
  its autopilot loops at 120 Hz, guidance commanded at 10 Hz) over bare FDM steps per second,
  measured in the same process;
- ``demo_share_of_bare``: the same ratio for the whole demo loop, planner (with optimisation),
  truth, sensor and histories included; the planner takes most of that time;
- ratios of keys of the same run (planner and 6dof parts): ``planner_cycle_bare_steps`` the
  planner cycle in bare JSBSim steps (planner_ms_mean × jsbsim_bare_steps_per_s / 1000),
  ``point_mass_rtf_share_of_bare`` point_mass_rtf over bare JSBSim's real-time factor
  (jsbsim_bare_steps_per_s / 120); and the cycle budget's layers in bare steps,
  ``planner_cycle_bare_steps_lgvf_only``, ``planner_cycle_bare_steps_without_optimizer``,
  ``optimizer_kernel_bare_steps`` and ``optimizer_python_bare_steps``;
- ``rrd_cost_share``: seconds to write the demo's recording over the seconds of its run;
- ``batch_runs_per_s_1``, ``batch_runs_per_s_2``, ``batch_scaling_2_workers``,
  ``peak_rss_mb_per_worker``: the batch engine (see sim/batch/);
- the clutter part's keys (set-up per obstacle by shape, the 10 000-building town):
  flowtrack.sim.tools.bench_clutter;
- ``gym_steps_per_s_point_mass``, ``gym_steps_per_s_6dof``, ``gym_reset_ms_point_mass``,
  ``gym_reset_ms_6dof``: the Gymnasium environment's steps per second and mean reset, on the demo
  with actions from its seeded action space (:mod:`flowtrack.gym.step_cost`; needs the ``gym``
  extra: left out of a full bench without it, an error with ``--only gym``);
- ``compile_start_s``, ``cold_start_s``, ``warm_start_s`` (with ``*_compiled`` counts, the ratios
  ``cold_over_warm_start`` and ``compile_over_warm_start``, and ``kernel_pack_mb``): the demo's
  first seconds in a new process from an empty numba cache folder, from a new folder holding only
  that one's pack (the cache travelled), and from that folder again
  (:mod:`flowtrack.sim.tools.coldstart`; the ``start`` part, about 1.5 minutes).
"""

from __future__ import annotations

import json
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from flowtrack.sim.scenario.overrides import parse_set_items
from flowtrack.sim.scenario.paths import DEFAULT_SCENARIO
from flowtrack.sim.scenario.spec import ScenarioError
from flowtrack.sim.tools.bench_budget import bench_budget, budget_ratios, optimizer_split
from flowtrack.sim.tools.bench_kernels import CLUTTERED_SCENARIO, bench_kernels


def bench_planner(path: Path = CLUTTERED_SCENARIO, load: int = 0, overrides: dict | None = None) -> dict[str, float]:
    """The planner's keys (module docstring); with ``load`` busy processes on the machine only
    those of flowtrack.sim.tools.busy_load.loaded_flights, under them; without, those also under one
    busy process (``*_loaded_1``).  ``overrides`` (``--set``) apply to the flown scenario."""
    from flowtrack.sim.run.loop import run_scenario
    from flowtrack.sim.scenario.loader import load_scenario
    from flowtrack.sim.tools.busy_load import busy_processes, loaded_flights

    sets = overrides or {}
    scenario = load_scenario(path, model="point-mass", overrides={"planner.optimize": True, **sets})
    run_scenario(load_scenario(path, model="point-mass", overrides={**sets, "duration_s": 2.0}))  # JIT warm-up
    if load:
        with busy_processes(load):
            return {**loaded_flights(scenario), "bench_load_processes": float(load)}
    out = _planner_flights(scenario)
    out.update(bench_budget(path, sets))
    with busy_processes(1):
        out.update({f"{key}_loaded_1": v for key, v in loaded_flights(scenario).items() if key != "kernel_threads"})
    return out


def _planner_flights(scenario) -> dict[str, float]:
    """The planner's keys from flights of ``scenario`` in this process: as configured, with
    the turn guard alone, and on one kernel thread."""
    import numba

    from flowtrack.sim.run.loop import run_scenario

    optimizers = []
    guards = []

    def keep(planner):
        optimizers.append(planner.avoid.optimizer)
        guards.append(planner.avoid.guard)

    result = run_scenario(scenario, on_planner=keep)
    ms = result.planner.planner_ms
    kernel = optimizers[0]._kernel
    out = {
        "planner_ms_mean": float(np.mean(ms)),
        "guard_us_per_cycle": (guards[0].seconds / len(ms) * 1e6) if guards[0] is not None else 0.0,
        "guard_beside_share": (guards[0].beside / max(guards[0].decisions, 1)) if guards[0] is not None else 0.0,
        **_breakdown(optimizers[0].stats, len(ms)),
        "planner_ms_p99": float(np.percentile(ms, 99)),
        "planner_ms_max": float(np.max(ms)),
        "planner_ms_max_at_s": float(result.planner.time_s[int(np.argmax(ms))]),
        "point_mass_rtf": result.metrics.real_time_factor,
        "kernel_threads": float(optimizers[0].kernel_threads),
        "kernel_serial_share": getattr(kernel, "serial_calls", 0) / max(getattr(kernel, "calls", 0), 1),
        **_kernel_fields(optimizers[0].stats, ""),
    }
    out["planner_other_us_per_cycle"] = (
        out["planner_ms_mean"] * 1e3 - out["guard_us_per_cycle"] - out["optimizer_us_per_cycle"]
    )
    out["planner_ms_median"] = float(np.median(ms))

    # The same run with the guard deciding on its own, after the optimiser (the same flight).
    def alone(planner):
        guards.append(planner.avoid.guard)
        if planner.avoid.optimizer is not None:
            planner.avoid.optimizer.guard_beside = False

    ms_alone = run_scenario(scenario, on_planner=alone).planner.planner_ms
    out["guard_us_per_cycle_alone"] = (guards[-1].seconds / len(ms_alone) * 1e6) if guards[-1] is not None else 0.0
    out["planner_ms_mean_guard_alone"] = float(np.mean(ms_alone))
    out["planner_ms_median_guard_alone"] = float(np.median(ms_alone))

    # The same run with the batches on one thread (the costs are the same bits on any count).
    before = numba.get_num_threads()
    numba.set_num_threads(1)
    try:
        one = run_scenario(scenario, on_planner=keep)
    finally:
        numba.set_num_threads(before)
    ms1 = one.planner.planner_ms
    out["planner_ms_mean_1_thread"] = float(np.mean(ms1))
    out["planner_ms_p99_1_thread"] = float(np.percentile(ms1, 99))
    out["planner_ms_max_1_thread"] = float(np.max(ms1))
    out["full_opt_ms_mean_1_thread"] = _breakdown(optimizers[-1].stats, len(ms1))["full_opt_ms_mean"]
    out["ifds_ns_per_obstacle_eval_1_thread"] = _kernel_fields(optimizers[-1].stats, "")["ifds_ns_per_obstacle_eval"]
    return out


def _breakdown(stats, cycles: int) -> dict[str, float]:
    """Where the optimiser's part of the planner cycle goes (one run)."""
    n_full = len(stats.full)
    us = stats.choose_s / max(cycles, 1) * 1e6
    share = (stats.kernel_s + stats.beside_s) / stats.choose_s if stats.choose_s > 0 else 0.0
    return {
        "optimizer_us_per_cycle": us,
        "full_opt_ms_mean": stats.full_s / n_full * 1e3 if n_full else 0.0,
        "optimizer_kernel_share": share,
        **optimizer_split(us, share),
    }


def _kernel_fields(stats, suffix: str) -> dict[str, float]:
    full = np.array(stats.full, float).reshape(-1, 2)
    return {
        "ifds_ns_per_obstacle_eval" + suffix: stats.kernel_s / max(stats.obstacle_evals, 1) * 1e9,
        "optimizer_evals_per_full_opt" + suffix: float(np.median(full[:, 0])) if len(full) else 0.0,
        "pso_iterations_median" + suffix: float(np.median(full[:, 1])) if len(full) else 0.0,
    }


def bench_6dof(path: Path = DEFAULT_SCENARIO) -> dict[str, float]:
    from flowtrack.sim.recording.writer import write_recording
    from flowtrack.sim.run.loop import run_scenario
    from flowtrack.sim.scenario.loader import load_scenario
    from flowtrack.sim.scenario.spec import POINT_MASS
    from flowtrack.sim.vehicles.envelope import bench_bare_steps_per_s, bench_closed_loop_steps_per_s

    scenario = load_scenario(path)
    out: dict[str, float] = {}
    run_scenario(load_scenario(path, overrides={"duration_s": 2.0}))  # JIT and data warm-up
    t0 = time.perf_counter()
    result = run_scenario(scenario)
    run_s = time.perf_counter() - t0
    with tempfile.TemporaryDirectory() as tmp:
        stats = write_recording(
            result,
            Path(tmp) / "run.rrd",
            standoff_radius_m=scenario.planner.tracking.standoff_radius_m,
            standoff_height_m=scenario.planner.tracking.standoff_height_m,
            safety_margin_m=scenario.planner.avoidance.safety_margin_m,
            expect=scenario.expect,
        )
    out["rrd_cost_share"] = stats.seconds / run_s
    if scenario.uav.model != POINT_MASS:
        model = scenario.uav.model
        bare = bench_bare_steps_per_s(model)
        closed = bench_closed_loop_steps_per_s(model)
        demo = result.metrics.sim_time_s * scenario.uav.rate_hz / run_s
        out["jsbsim_bare_steps_per_s"] = bare
        out["closed_loop_steps_per_s"] = closed
        out["closed_loop_share_of_bare"] = closed / bare
        out["closed_loop_rtf_6dof"] = result.metrics.sim_time_s / run_s
        out["demo_share_of_bare"] = demo / bare
        out["demo_planner_share"] = float(result.planner.planner_ms.sum() / 1e3 / run_s)
    return out


BARE_RATE_HZ = 120.0
"""The FDM rate of jsbsim_bare_steps_per_s (the demo aircraft's ``uav.rate_hz``): bare steps
per second over it are bare JSBSim's real-time factor."""


def run_bench(parts: list[str], load: int = 0, overrides: dict | None = None) -> dict[str, float]:
    results: dict[str, float] = {}
    if "planner" in parts:
        results.update(bench_planner(load=load, overrides=overrides))
    if "kernels" in parts:
        results.update(bench_kernels())
    if "6dof" in parts:
        results.update(bench_6dof())
    if "batch" in parts:
        from flowtrack.sim.batch.throughput import bench_batch

        results.update(bench_batch())
    if "clutter" in parts:
        from flowtrack.sim.tools.bench_clutter import bench_clutter

        results.update(bench_clutter())
    if "gym" in parts:
        from flowtrack.gym.step_cost import bench_gym

        results.update(bench_gym())
    if "start" in parts:
        from flowtrack.sim.tools.coldstart import bench_start

        results.update(bench_start())
    results.update(_ratios(results))
    return results


def _ratios(r: dict[str, float]) -> dict[str, float]:
    """Ratios of keys measured in the same run: the planner cycle in bare JSBSim steps and
    the point-mass real-time factor over bare JSBSim's (when both parts ran)."""
    if "planner_ms_mean" not in r or "jsbsim_bare_steps_per_s" not in r:
        return {}
    bare = r["jsbsim_bare_steps_per_s"]
    return {
        "planner_cycle_bare_steps": r["planner_ms_mean"] * bare / 1000.0,
        "point_mass_rtf_share_of_bare": r["point_mass_rtf"] / (bare / BARE_RATE_HZ),
        **budget_ratios(r, bare),
    }


PARTS = ("planner", "kernels", "6dof", "batch", "clutter", "gym", "start")


def _has_gymnasium() -> bool:
    import importlib.util

    return importlib.util.find_spec("gymnasium") is not None


def cmd_bench(args) -> int:
    parts = args.only or list(PARTS)
    if "gym" in parts and not _has_gymnasium():
        if args.only:
            print("flowtrack bench: --only gym needs gymnasium: pip install 'flowtrack[gym]'", file=sys.stderr)
            return 2
        print(
            "flowtrack bench: gymnasium is not installed, the gym part is left out (pip install 'flowtrack[gym]')",
            file=sys.stderr,
        )
        parts = [p for p in parts if p != "gym"]
    if args.load < 0:
        print(f"flowtrack bench: --load must be a whole number >= 0, got {args.load}", file=sys.stderr)
        return 2
    if args.load and parts != ["planner"]:
        print("flowtrack bench: --load measures the planner part only: use it with --only planner", file=sys.stderr)
        return 2
    if args.set and parts != ["planner"]:
        print("flowtrack bench: --set changes the planner part only: use it with --only planner", file=sys.stderr)
        return 2
    try:
        overrides = parse_set_items(args.set)
        t0 = time.perf_counter()
        results = run_bench(parts, load=args.load, overrides=overrides)
    except ScenarioError as exc:
        print(f"flowtrack bench: {exc}", file=sys.stderr)
        return 2
    if args.json:
        print(json.dumps(results, indent=2, sort_keys=True))
    else:
        width = max(len(k) for k in results)
        for key in sorted(results):
            print(f"{key.ljust(width)}  {results[key]:.4g}")
        print(f"(measured in {time.perf_counter() - t0:.0f} s)", file=sys.stderr)
    return 0


def register_cli(subparsers) -> None:
    p = subparsers.add_parser(
        "bench",
        help="measure planner, 6-DOF, recording, batch and gym-env speed",
        description="Measure the planner cycle time, the point-mass and 6-DOF real-time "
        "factors, the cost of a recording, the batch engine's throughput and "
        "the Gymnasium environment's steps per second, and print them as a table "
        "(or one JSON object with --json). Takes a few minutes; every key is described in "
        "the docstring of flowtrack.sim.tools.bench (and docs/results.md).",
    )
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.add_argument("--only", action="append", choices=PARTS, help="measure only this part (repeatable)")
    p.add_argument(
        "--load",
        type=int,
        default=0,
        metavar="N",
        help="with --only planner: measure the planner while N busy processes (pure CPU "
        "spinners the bench starts and stops) share the machine",
    )
    p.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="with --only planner: override a key of the flown scenario (repeatable), e.g. planner.profile=tight",
    )
    p.set_defaults(func=cmd_bench)
