"""Cold and warm start of the bundled demo: seconds from a new Python process to the end of its
first planner cycles, with an empty numba cache and again with the cache that run filled.

:func:`cold_warm_start` runs ``python -c`` twice, each flying the demo (its own model, 6-DOF) for
:data:`START_DURATION_S` simulated seconds through flowtrack.sim.tools.warmup.warm_up, with
``FLOWTRACK_NUMBA_CACHE`` pointing at a fresh temporary folder (flowtrack.planner.jit_cache): the
first process compiles every kernel (cold), the second loads them (warm).  Each time is the
child's whole wall time as its parent sees it: interpreter start, imports, the scenario, the
planner's warm-up, the flight and its metrics.  The folder is removed afterwards.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
import time
from dataclasses import asdict, dataclass

START_DURATION_S = 2.0
"""Simulated seconds flown: the demo's first planner cycles (10 Hz planner: about 20)."""

_CHILD = (
    "import json, sys; from flowtrack.sim.tools.warmup import warm_up; "
    "r = warm_up(models=(None if sys.argv[2] == '-' else sys.argv[2],), duration_s=float(sys.argv[1])); "
    "print(json.dumps({'compiled': r.compiled, 'loaded': r.loaded}))"
)


@dataclass(frozen=True, slots=True)
class StartTimes:
    """``cold_start_s`` and ``warm_start_s`` (wall seconds), and the kernel specialisations each
    child compiled and loaded (a warm start compiles none)."""

    cold_start_s: float
    warm_start_s: float
    cold_compiled: int
    warm_compiled: int
    warm_loaded: int


def _timed_child(env: dict, duration_s: float, model: str | None, timeout_s: float) -> tuple[float, dict]:
    t0 = time.perf_counter()
    done = subprocess.run(
        [sys.executable, "-c", _CHILD, repr(duration_s), model or "-"],
        env=env,
        capture_output=True,
        text=True,
        timeout=timeout_s,
    )
    seconds = time.perf_counter() - t0
    if done.returncode != 0:
        raise RuntimeError(f"cold/warm start child failed ({done.returncode}): {done.stderr.strip()[-2000:]}")
    return seconds, json.loads(done.stdout.strip().splitlines()[-1])


def cold_warm_start(
    duration_s: float = START_DURATION_S, model: str | None = None, timeout_s: float = 1800.0
) -> StartTimes:
    """Fly the demo's first ``duration_s`` seconds in a new process from an empty numba cache
    folder, then again from the folder it filled (``model`` None: the demo's own)."""
    from flowtrack.planner.jit_cache import CACHE_ENV

    with tempfile.TemporaryDirectory(prefix="flowtrack-coldstart-") as root:
        env = dict(os.environ, **{CACHE_ENV: root})
        env.pop("NUMBA_CACHE_DIR", None)
        cold, c = _timed_child(env, duration_s, model, timeout_s)
        warm, w = _timed_child(env, duration_s, model, timeout_s)
    return StartTimes(round(cold, 2), round(warm, 2), c["compiled"], w["compiled"], w["loaded"])


def bench_start() -> dict[str, float]:
    """``flowtrack bench``'s start part: :func:`cold_warm_start` of the demo as bench keys, with
    their ratio (``cold_over_warm_start``) and the kernel specialisations each child compiled."""
    times = cold_warm_start()
    return {
        "cold_start_s": times.cold_start_s,
        "warm_start_s": times.warm_start_s,
        "cold_over_warm_start": times.cold_start_s / times.warm_start_s,
        "cold_start_compiled": float(times.cold_compiled),
        "warm_start_compiled": float(times.warm_compiled),
    }


if __name__ == "__main__":  # python -m flowtrack.sim.tools.coldstart: one measurement as JSON
    print(json.dumps(asdict(cold_warm_start())))
