"""``flowtrack warmup``: compile the kernels a run uses into numba's cache, before the first run.

    flowtrack warmup                     # the demo's first seconds, point-mass and 6-DOF
    flowtrack warmup --model point-mass  # one vehicle model only
    flowtrack warmup --export k.zip      # then pack the cache for other machines (kernel_pack)
    flowtrack warmup --import k.zip      # first unpack such a pack: load instead of compile

It flies the bundled demo (the default planner, LGVF-IFDS with its optimiser and turn guard,
and the threat EKF) for :data:`WARMUP_DURATION_S` simulated seconds on each model: the planner's
own warm-up (flowtrack.planner.interface.build_planner) compiles every kernel a cycle can call,
the flight compiles the vehicle's and the metrics' (flowtrack.sim.world.clearance).  What it compiled
goes to the cache folder of flowtrack.planner.jit_cache, so the next run (or batch worker,
or test session) loads it in seconds.  :func:`warm_up` is also what a Dask worker runs once
when it joins a batch (flowtrack.sim.batch.dask_warmup).
"""

from __future__ import annotations

import os
import sys
import time
from dataclasses import dataclass

WARMUP_DURATION_S = 2.0
"""Simulated seconds flown per model: the first planner cycles (the kernels are warmed up before
the first cycle; the metrics run after the flight)."""

DEFAULT_MODELS = ("point-mass", None)
"""The models warmed by default: point-mass and the demo's own (6-DOF JSBSim)."""


@dataclass(frozen=True, slots=True)
class WarmupReport:
    """What :func:`warm_up` did: the cache folder, kernels compiled and loaded, seconds taken."""

    cache_dir: str
    compiled: int
    loaded: int
    seconds: float


def _kernel_stats() -> tuple[int, int]:
    """(cache misses, cache hits) summed over every numba dispatcher flowtrack has defined."""
    from numba.core.registry import CPUDispatcher

    misses = hits = 0
    for name, module in list(sys.modules.items()):
        if not name.startswith("flowtrack.") or module is None:
            continue
        for obj in vars(module).values():
            if isinstance(obj, CPUDispatcher) and obj.__module__ == name:
                misses += sum(obj.stats.cache_misses.values())
                hits += sum(obj.stats.cache_hits.values())
    return misses, hits


DEFAULT_JOBS = max(1, min(4, os.cpu_count() or 1))
"""Compile processes of ``flowtrack warmup`` (flowtrack.sim.tools.warmup_split): one per core, at most 4."""


def warm_up(models=DEFAULT_MODELS, duration_s: float = WARMUP_DURATION_S, jobs: int = 1) -> WarmupReport:
    """Fly the demo for ``duration_s`` on each of ``models`` (None: the file's own model); with
    ``jobs`` > 1 the planner's kernels are first compiled in that many processes at once
    (flowtrack.sim.tools.warmup_split.split_compile), and the flights load them."""
    from dataclasses import replace

    from flowtrack.planner.jit_cache import configure
    from flowtrack.sim.run.loop import run_scenario
    from flowtrack.sim.scenario.loader import load_scenario
    from flowtrack.sim.scenario.paths import DEFAULT_SCENARIO

    folder = configure()
    t0 = time.perf_counter()
    if jobs > 1:
        from flowtrack.sim.tools.warmup_split import split_compile

        split_compile(jobs, model=models[0] if models else None)
    misses0, hits0 = _kernel_stats()
    for model in models:
        # Shortened after validation (the demo's [expect] settle time exceeds a warm-up's flight).
        run_scenario(replace(load_scenario(DEFAULT_SCENARIO, model=model), duration_s=duration_s))
    misses, hits = _kernel_stats()
    return WarmupReport(folder, misses - misses0, hits - hits0, time.perf_counter() - t0)


def warmup_command(
    models: list[str] | None, export: str | None = None, import_: str | None = None, jobs: int = 1
) -> int:
    from pathlib import Path

    from flowtrack.sim.tools.kernel_pack import export_pack, import_pack

    if import_:
        try:
            unpacked = import_pack(Path(import_))
        except ValueError as exc:
            print(f"flowtrack warmup: {exc}", file=sys.stderr)
            return 2
        print(f"flowtrack warmup: {unpacked.files} cache files unpacked from {import_}")
    try:
        report = warm_up(tuple(models) if models else DEFAULT_MODELS, jobs=jobs)
    except RuntimeError as exc:  # a compile process failed (flowtrack.sim.tools.warmup_split)
        print(exc, file=sys.stderr)
        return 1
    print(
        f"flowtrack warmup: {report.compiled} kernel specialisations compiled, {report.loaded} "
        f"loaded from the cache, in {report.seconds:.1f} s"
        + (f" (the planner's kernels compiled first in {jobs} processes)" if jobs > 1 else "")
        + f"; cache: {report.cache_dir}"
    )
    if export:
        packed = export_pack(Path(export))
        print(
            f"flowtrack warmup: {packed.files} cache files packed into {export} (CPU target {packed.manifest['cpu']})"
        )
    return 0


def register_cli(subparsers) -> None:
    p = subparsers.add_parser(
        "warmup",
        help="compile the kernels a run uses into numba's cache (once per machine and kernel version)",
        description="Fly the bundled demo for a few simulated seconds on point-mass and on its 6-DOF "
        "aircraft, so numba compiles every kernel the default planner, the vehicle models "
        "and the metrics use into its cache folder (keyed on the kernel sources); the "
        "next run loads them instead of compiling.",
    )
    p.add_argument(
        "--model",
        action="append",
        metavar="NAME",
        help="warm this vehicle model only (repeatable; default: point-mass and the demo's own)",
    )
    p.add_argument(
        "--export",
        metavar="FILE",
        help="then pack the cache into FILE (a zip) for other checkouts or machines of this architecture",
    )
    p.add_argument(
        "--import",
        dest="import_",
        metavar="FILE",
        help="first unpack a pack made by --export (refused, with the reason, if made for other kernel sources)",
    )
    p.add_argument(
        "--jobs",
        type=int,
        default=DEFAULT_JOBS,
        metavar="N",
        help=f"compile in N processes at once (default {DEFAULT_JOBS}: one per core, at most 4; 1: in this one)",
    )
    p.set_defaults(func=lambda args: warmup_command(args.model, args.export, args.import_, args.jobs))


if __name__ == "__main__":  # python -m flowtrack.sim.tools.warmup [options]: what `make install` runs beside pip
    import argparse

    parser = argparse.ArgumentParser(prog="python -m flowtrack.sim.tools.warmup")
    register_cli(parser.add_subparsers())
    arguments = parser.parse_args(["warmup", *sys.argv[1:]])
    sys.exit(arguments.func(arguments))
