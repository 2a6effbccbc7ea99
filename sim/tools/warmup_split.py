"""A cold compile shared out between processes: ``flowtrack warmup --jobs N``.

numba compiles one kernel at a time on one core, and a planner's warm-up is a minute of that on
an empty cache.  Its steps (the planner's ``warm_up_steps()``: the field, the tracker, the flow
ahead, the surrogates, the optimiser, the turn guard, the guard beside the optimiser) compile
different kernels, so :func:`split_compile` runs them in ``jobs`` processes at once, all filling
the same cache folder (flowtrack.planner.jit_cache; numba writes each entry atomically).  Process
k of n starts at step k·len/n and goes round the list; before a step it claims it with a file in a
shared folder, and skips the steps another process has claimed.  A kernel two steps share (the
rollout inside the optimiser and the guard beside it) may be compiled by both; the flights that
follow (flowtrack.sim.tools.warmup.warm_up) then load everything and compile the vehicles' and
the metrics' kernels.
"""

from __future__ import annotations

import os
import subprocess
import sys
import tempfile
from pathlib import Path

_CHILD = "flowtrack.sim.tools.warmup_split"


def claim_order(count: int, index: int, jobs: int) -> list[int]:
    """The step indices process ``index`` of ``jobs`` tries, in order: from step
    index·count/jobs round the list."""
    start = (index * count) // jobs
    return [(start + i) % count for i in range(count)]


def run_steps(steps, index: int, jobs: int, claims: Path) -> list[str]:
    """Run the ``steps`` (name, callable) that this process claims first; returns their names."""
    done = []
    for i in claim_order(len(steps), index, jobs):
        name, step = steps[i]
        try:
            os.close(os.open(claims / f"{i:02d}-{name}", os.O_CREAT | os.O_EXCL | os.O_WRONLY))
        except FileExistsError:
            continue  # another process has it
        step()
        done.append(name)
    return done


def _demo_steps(model: str | None):
    """The bundled demo's planner, built without its warm-up, and its warm-up steps ([] for a
    planner kind without steps: its flight compiles instead)."""
    from flowtrack.planner.interface import build_planner
    from flowtrack.sim.run.loop import uav_limits
    from flowtrack.sim.scenario.loader import load_scenario
    from flowtrack.sim.scenario.paths import DEFAULT_SCENARIO

    scn = load_scenario(DEFAULT_SCENARIO, model=model)
    known = [o.known() for o in scn.obstacles]
    planner = build_planner(
        scn.planner, uav_limits(scn), known, kind=scn.planner_kind, options=scn.planner_options, warm=False
    )
    steps = getattr(planner, "warm_up_steps", None)
    return steps() if callable(steps) else []


def split_compile(jobs: int, model: str | None = None, timeout_s: float = 1800.0) -> None:
    """Compile the demo planner's kernels in ``jobs`` processes at once (module docstring).
    Raises RuntimeError with a child's error output when one fails."""
    with tempfile.TemporaryDirectory(prefix="flowtrack-warmup-") as claims:
        children = [
            subprocess.Popen(
                [sys.executable, "-m", _CHILD, str(k), str(jobs), claims, model or "-"],
                stdout=subprocess.DEVNULL,
                stderr=subprocess.PIPE,
                text=True,
            )
            for k in range(jobs)
        ]
        failed = []
        for child in children:
            _, err = child.communicate(timeout=timeout_s)
            if child.returncode != 0:
                lines = err.strip().splitlines()
                failed.append(lines[-1] if lines else f"exit status {child.returncode}")
    if failed:
        raise RuntimeError(f"flowtrack warmup: a compile process failed: {failed[0]}")


if __name__ == "__main__":  # one compile process of split_compile: INDEX JOBS CLAIMS MODEL
    index, jobs, claims, model = int(sys.argv[1]), int(sys.argv[2]), Path(sys.argv[3]), sys.argv[4]
    run_steps(_demo_steps(None if model == "-" else model), index, jobs, claims)
