"""Start times of the bundled demo: seconds from a new Python process to the end of its first
planner cycles, compiling from nothing, on a machine that got the kernels as a pack, and warm.

:func:`cold_warm_start` runs ``python -c`` three times, each flying the demo (its own model,
6-DOF) for :data:`START_DURATION_S` simulated seconds through flowtrack.sim.tools.warmup.warm_up,
each with ``FLOWTRACK_NUMBA_CACHE`` (flowtrack.planner.jit_cache) pointing at a fresh temporary
folder of its own kind:

- ``compile_start_s``: an empty cache folder; the process compiles every kernel it uses (what
  the first machine to run a kernel version pays once);
- ``cold_start_s``: a new, empty folder into which the pack of the first folder
  (flowtrack.sim.tools.kernel_pack) was unpacked, as on another machine or checkout that got the
  travelling cache; the process should compile nothing;
- ``warm_start_s``: that folder again, after the cold process used it.

Each time is the child's whole wall time as its parent sees it: interpreter start, imports, the
scenario, the planner's warm-up, the flight and its metrics.  The folders are removed afterwards.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
import time
from dataclasses import asdict, dataclass
from pathlib import Path

START_DURATION_S = 2.0
"""Simulated seconds flown: the demo's first planner cycles (10 Hz planner: about 20)."""

_CHILD = (
    "import json, sys; from flowtrack.sim.tools.warmup import warm_up; "
    "r = warm_up(models=(None if sys.argv[2] == '-' else sys.argv[2],), duration_s=float(sys.argv[1])); "
    "print(json.dumps({'compiled': r.compiled, 'loaded': r.loaded}))"
)


@dataclass(frozen=True, slots=True)
class StartTimes:
    """The three wall times (seconds) and the kernel specialisations each child compiled (and the
    warm one loaded); ``pack_mb``: the size of the pack that travelled."""

    cold_start_s: float
    warm_start_s: float
    cold_compiled: int
    warm_compiled: int
    warm_loaded: int
    compile_start_s: float = float("nan")
    compile_compiled: int = 0
    pack_mb: float = float("nan")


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
    folder, then from a new folder holding that one's pack, twice (``model`` None: the demo's own)."""
    from flowtrack.planner.jit_cache import CACHE_ENV, source_key
    from flowtrack.sim.tools.kernel_pack import pack_bytes, unpack_bytes

    with tempfile.TemporaryDirectory(prefix="flowtrack-coldstart-") as root:
        empty, travelled = Path(root) / "empty", Path(root) / "travelled"
        env = {k: v for k, v in os.environ.items() if k != "NUMBA_CACHE_DIR"}
        compiled, c = _timed_child(dict(env, **{CACHE_ENV: str(empty)}), duration_s, model, timeout_s)
        data, _ = pack_bytes(empty / source_key())
        unpack_bytes(data, travelled / source_key(), source="the compiled folder's pack")
        there = dict(env, **{CACHE_ENV: str(travelled)})
        cold, k = _timed_child(there, duration_s, model, timeout_s)
        warm, w = _timed_child(there, duration_s, model, timeout_s)
    return StartTimes(
        round(cold, 2),
        round(warm, 2),
        k["compiled"],
        w["compiled"],
        w["loaded"],
        compile_start_s=round(compiled, 2),
        compile_compiled=c["compiled"],
        pack_mb=round(len(data) / 1e6, 2),
    )


def bench_start() -> dict[str, float]:
    """``flowtrack bench``'s start part: :func:`cold_warm_start` of the demo as bench keys, with
    their ratios (``cold_over_warm_start``, ``compile_over_warm_start``), the kernel
    specialisations each child compiled and the pack's size."""
    times = cold_warm_start()
    return {
        "compile_start_s": times.compile_start_s,
        "cold_start_s": times.cold_start_s,
        "warm_start_s": times.warm_start_s,
        "cold_over_warm_start": times.cold_start_s / times.warm_start_s,
        "compile_over_warm_start": times.compile_start_s / times.warm_start_s,
        "compile_start_compiled": float(times.compile_compiled),
        "cold_start_compiled": float(times.cold_compiled),
        "warm_start_compiled": float(times.warm_compiled),
        "kernel_pack_mb": times.pack_mb,
    }


if __name__ == "__main__":  # python -m flowtrack.sim.tools.coldstart: one measurement as JSON
    print(json.dumps(asdict(cold_warm_start())))
